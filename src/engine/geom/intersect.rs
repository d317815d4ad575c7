//! Triangle-triangle intersection and a mesh's self-intersecting pairs.

use glam::DVec3;
use rayon::prelude::*;
use rstar::RTreeObject;

use super::triangle_tree::triangle_tree;

/// Does segment `p → q` cross triangle `(a, b, c)`? (Möller–Trumbore restricted to the segment.)
fn segment_hits_triangle(p: DVec3, q: DVec3, a: DVec3, b: DVec3, c: DVec3) -> bool {
    let dir = q - p;
    let (e1, e2) = (b - a, c - a);
    let h = dir.cross(e2);
    let det = e1.dot(h);
    if det.abs() < 1e-300 {
        return false;
    }
    let inv = 1.0 / det;
    let s = p - a;
    let u = s.dot(h) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let qv = s.cross(e1);
    let v = dir.dot(qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let t = e2.dot(qv) * inv;
    (0.0..=1.0).contains(&t)
}

/// Do two triangles intersect? Non-coplanar pairs intersect exactly when an edge of one
/// crosses the other; coplanar overlaps (measure zero for trained meshes) are not reported.
pub fn triangles_intersect(t: [DVec3; 3], u: [DVec3; 3]) -> bool {
    (0..3).any(|k| segment_hits_triangle(t[k], t[(k + 1) % 3], u[0], u[1], u[2]))
        || (0..3).any(|k| segment_hits_triangle(u[k], u[(k + 1) % 3], t[0], t[1], t[2]))
}

/// The pairs of triangles (by index, `a < b`) without a shared vertex that intersect.
pub fn self_intersections(positions: &[DVec3], triangles: &[[u32; 3]]) -> Vec<(u32, u32)> {
    let tree = triangle_tree(positions, triangles);
    let per_triangle: Vec<Vec<(u32, u32)>> = tree
        .iter()
        .collect::<Vec<_>>()
        .par_iter()
        .map(|tri| {
            let ta = &triangles[tri.index as usize];
            tree.locate_in_envelope_intersecting(&tri.envelope())
                .filter(|other| other.index > tri.index)
                .filter(|other| {
                    !triangles[other.index as usize]
                        .iter()
                        .any(|i| ta.contains(i))
                })
                .filter(|other| triangles_intersect(tri.v, other.v))
                .map(|other| (tri.index, other.index))
                .collect()
        })
        .collect();
    let mut pairs: Vec<(u32, u32)> = per_triangle.into_iter().flatten().collect();
    pairs.sort_unstable();
    pairs
}

/// How many pairs [`self_intersections`] finds.
pub fn self_intersecting_pairs(positions: &[DVec3], triangles: &[[u32; 3]]) -> usize {
    self_intersections(positions, triangles).len()
}
