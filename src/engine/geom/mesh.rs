//! Per-vertex quantities of a triangle mesh: normals, lumped areas, and the triangles a map
//! onto the sphere turns over.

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

/// Lumped vertex areas (a third of each incident triangle's area).
pub fn vertex_areas(positions: &[DVec3], triangles: &[[u32; 3]]) -> Vec<f64> {
    let mut m = vec![0.0; positions.len()];
    for t in triangles {
        let [a, b, c] = t.map(|v| positions[v as usize]);
        let area = 0.5 * (b - a).cross(c - a).length();
        for &v in t {
            m[v as usize] += area / 3.0;
        }
    }
    m
}

/// How many triangles of the mesh, mapped to the sphere by `u`, are wound clockwise seen
/// from outside (0 for a valid spherical embedding of an outward-wound mesh).
pub fn flipped(u: &[DVec3], triangles: &[[u32; 3]]) -> usize {
    triangles
        .iter()
        .filter(|t| {
            let [a, b, c] = t.map(|v| u[v as usize]);
            a.dot(b.cross(c)) <= 0.0
        })
        .count()
}
