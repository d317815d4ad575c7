//! Per-vertex normals of a triangle mesh (used by the fitting stage and the writers).

use glam::DVec3;

/// Area-weighted vertex normals, unit length and always finite.
///
/// Each triangle adds its (unnormalized) cross product, i.e. twice its area times its unit
/// normal, to its three vertices. A vertex whose sum vanishes (only zero-area triangles, or none)
/// gets the direction from the centroid of the positions to the vertex, and if that vanishes too,
/// `+Z`. Triangles with an out-of-range index or a non-finite cross product are ignored.
pub fn vertex_normals(positions: &[DVec3], triangles: &[[u32; 3]]) -> Vec<DVec3> {
    let n = positions.len();
    let mut acc = vec![DVec3::ZERO; n];
    for tri in triangles {
        let [a, b, c] = tri.map(|i| i as usize);
        if a >= n || b >= n || c >= n {
            continue;
        }
        let cross = (positions[b] - positions[a]).cross(positions[c] - positions[a]);
        if !cross.is_finite() {
            continue;
        }
        acc[a] += cross;
        acc[b] += cross;
        acc[c] += cross;
    }
    let finite: Vec<DVec3> = positions
        .iter()
        .copied()
        .filter(|p| p.is_finite())
        .collect();
    let centroid = if finite.is_empty() {
        DVec3::ZERO
    } else {
        finite.iter().sum::<DVec3>() / finite.len() as f64
    };
    acc.iter()
        .zip(positions)
        .map(|(&sum, &p)| {
            let scale = sum.abs().max_element();
            // Rescale before normalizing so that tiny (but non-zero) areas do not underflow.
            if scale > 0.0 && scale.is_finite() {
                let u = (sum / scale).normalize();
                if u.is_finite() {
                    return u;
                }
            }
            let d = p - centroid;
            let scale = d.abs().max_element();
            if scale > 0.0 && scale.is_finite() {
                let u = (d / scale).normalize();
                if u.is_finite() {
                    return u;
                }
            }
            DVec3::Z
        })
        .collect()
}
