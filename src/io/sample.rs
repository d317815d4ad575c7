//! Uniform samples of a mesh's surface (SPEC §6 "In"): an uploaded mesh has its vertices where
//! its detail is, not evenly over its surface, so the SOM is given points spread by area.
//!
//! Each sample picks a triangle with probability proportional to its area (binary search in
//! the running sum of areas) and a point in it uniformly (`√u` barycentric warp). Seeded
//! (ChaCha8), so the same mesh, count and seed give the same points on every machine.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::read::{validate_cloud, MeshData, ReadError};

/// The samples of an upload with faces when the request names no count.
pub const DEFAULT_SAMPLE_POINTS: usize = 50_000;

/// Why a file gives no points to train on.
#[derive(Debug)]
pub enum InputError {
    /// The points (a cloud's own, or a mesh's samples) fail [`validate_cloud`].
    Invalid(ReadError),
    /// The file has faces, all of them degenerate.
    NoArea,
}

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            InputError::Invalid(e) => e.fmt(f),
            InputError::NoArea => f.write_str("the mesh's faces have no area to sample"),
        }
    }
}

impl std::error::Error for InputError {}

/// The points a reconstruction of a file trains on: a file without faces is its own points;
/// a file with faces gives `n` samples of its surface by area with `seed`, and the mesh is
/// kept (the result is measured against it). Either way the points are validated.
pub fn training_points(
    surface: MeshData,
    n: usize,
    seed: u64,
) -> Result<(Vec<DVec3>, Option<MeshData>), InputError> {
    if surface.triangles.is_empty() {
        validate_cloud(&surface.points).map_err(InputError::Invalid)?;
        return Ok((surface.points, None));
    }
    let samples = sample_surface(&surface.points, &surface.triangles, n, seed);
    if samples.is_empty() {
        return Err(InputError::NoArea);
    }
    validate_cloud(&samples).map_err(InputError::Invalid)?;
    Ok((samples, Some(surface)))
}

/// What a mesh input records: its faces, vertices and area, and how it was sampled.
pub fn mesh_summary(mesh: &MeshData, n: usize, seed: u64) -> serde_json::Value {
    serde_json::json!({
        "faces": mesh.triangles.len(),
        "vertices": mesh.points.len(),
        "area": surface_area(&mesh.points, &mesh.triangles),
        "sample_points": n,
        "seed": seed,
    })
}

/// The total area of the triangles.
pub fn surface_area(points: &[DVec3], triangles: &[[u32; 3]]) -> f64 {
    triangles.iter().map(|t| triangle_area(points, t)).sum()
}

fn triangle_area(points: &[DVec3], t: &[u32; 3]) -> f64 {
    let [a, b, c] = t.map(|k| points[k as usize]);
    0.5 * (b - a).cross(c - a).length()
}

/// `n` points uniform over the surface (by area), seeded. Empty if the surface has no area.
pub fn sample_surface(points: &[DVec3], triangles: &[[u32; 3]], n: usize, seed: u64) -> Vec<DVec3> {
    let mut cumulative = Vec::with_capacity(triangles.len());
    let mut total = 0.0;
    for t in triangles {
        total += triangle_area(points, t);
        cumulative.push(total);
    }
    if !(total > 0.0) || !total.is_finite() {
        return Vec::new();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let x = rng.gen::<f64>() * total;
            // The first triangle whose running sum exceeds x (zero-area ones are never hit).
            let i = cumulative
                .partition_point(|&c| c <= x)
                .min(triangles.len() - 1);
            let [a, b, c] = triangles[i].map(|k| points[k as usize]);
            let (u, v): (f64, f64) = (rng.gen(), rng.gen());
            let s = u.sqrt();
            a * (1.0 - s) + b * (s * (1.0 - v)) + c * (s * v)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unit cube's surface as 12 triangles.
    fn cube() -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let p: Vec<DVec3> = (0..8)
            .map(|i| DVec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
            .collect();
        let quads = [
            [0, 1, 3, 2],
            [4, 6, 7, 5],
            [0, 4, 5, 1],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 5, 7, 3],
        ];
        let t = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        (p, t)
    }

    #[test]
    fn samples_lie_on_the_surface_and_spread_by_area() {
        // A box 1 × 1 × 4 (faces of area 1, 1 and four of 4): the share of samples on each
        // face must follow its area, whatever its triangles' count or shape.
        let (mut p, t) = cube();
        for q in p.iter_mut() {
            q.z *= 4.0;
        }
        assert!((surface_area(&p, &t) - 18.0).abs() < 1e-12);
        let n = 90_000;
        let s = sample_surface(&p, &t, n, 7);
        assert_eq!(s.len(), n);
        let mut ends = 0;
        for q in &s {
            let on_x = q.x.abs() < 1e-12 || (q.x - 1.0).abs() < 1e-12;
            let on_y = q.y.abs() < 1e-12 || (q.y - 1.0).abs() < 1e-12;
            let on_z = q.z.abs() < 1e-12 || (q.z - 4.0).abs() < 1e-12;
            assert!(on_x || on_y || on_z, "{q} is not on the box");
            assert!(
                q.cmpge(DVec3::splat(-1e-12)).all()
                    && q.cmple(DVec3::new(1.0, 1.0, 4.0) + 1e-12).all(),
                "{q} is outside the box"
            );
            if on_z && !on_x && !on_y {
                ends += 1;
            }
        }
        // The two end faces hold 2/18 of the area: 10,000 expected, sd ≈ 94.
        assert!((ends as f64 - 10_000.0).abs() < 500.0, "{ends}");
        // Uniform within the side faces: the mean height is 2.
        let side: Vec<f64> = s
            .iter()
            .filter(|q| q.z > 1e-9 && q.z < 4.0 - 1e-9)
            .map(|q| q.z)
            .collect();
        let mean = side.iter().sum::<f64>() / side.len() as f64;
        assert!((mean - 2.0).abs() < 0.03, "{mean}");
    }

    #[test]
    fn a_split_triangle_is_sampled_like_the_whole() {
        // One triangle, and the same triangle cut into a sliver and the rest: the samples'
        // mean is the centroid either way (a per-triangle rather than per-area draw would
        // put half the samples in the sliver).
        let p = vec![
            DVec3::ZERO,
            DVec3::new(3.0, 0.0, 0.0),
            DVec3::new(0.0, 3.0, 0.0),
            DVec3::new(0.3, 0.0, 0.0),
        ];
        let whole = [[0u32, 1, 2]];
        let split = [[0u32, 3, 2], [3, 1, 2]];
        for tris in [&whole[..], &split[..]] {
            let s = sample_surface(&p, tris, 40_000, 1);
            let mean = s.iter().copied().sum::<DVec3>() / s.len() as f64;
            assert!((mean - DVec3::new(1.0, 1.0, 0.0)).length() < 0.02, "{mean}");
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_points_and_another_seed_others() {
        let (p, t) = cube();
        assert_eq!(
            sample_surface(&p, &t, 100, 3),
            sample_surface(&p, &t, 100, 3)
        );
        assert_ne!(
            sample_surface(&p, &t, 100, 3),
            sample_surface(&p, &t, 100, 4)
        );
        assert!(sample_surface(&p, &[[0, 0, 1]], 10, 0).is_empty());
    }
}
