//! The mesh's topology (SPEC §5.4): counts, Euler characteristic, closedness, genus,
//! self-intersecting pairs and folded edges.

use std::collections::HashMap;

use glam::DVec3;
use serde::Serialize;

use crate::engine::geom::intersect::self_intersecting_pairs;

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Topology {
    pub vertices: usize,
    pub edges: usize,
    pub faces: usize,
    pub euler_characteristic: i64,
    /// Every edge in exactly two triangles.
    pub closed: bool,
    /// Edges in fewer or more than two triangles (0 exactly when `closed`).
    pub boundary_edges: usize,
    /// `(2 − χ) / 2` for a closed connected mesh.
    pub genus: Option<i64>,
    /// Pairs of triangles without a shared vertex that intersect.
    pub self_intersecting_pairs: usize,
    /// Edges whose two triangles' normals have `dot < −0.5`.
    pub folded_edges: usize,
}

pub fn topology(positions: &[DVec3], triangles: &[[u32; 3]]) -> Topology {
    let mut edges: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
    for (ti, t) in triangles.iter().enumerate() {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            edges
                .entry((a.min(b), a.max(b)))
                .or_default()
                .push(ti as u32);
        }
    }
    let boundary_edges = edges.values().filter(|v| v.len() != 2).count();
    let closed = boundary_edges == 0;
    let chi = positions.len() as i64 - edges.len() as i64 + triangles.len() as i64;
    let normal = |t: &[u32; 3]| {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        (b - a).cross(c - a).normalize_or_zero()
    };
    let folded_edges = edges
        .values()
        .filter(|v| {
            v.len() == 2
                && normal(&triangles[v[0] as usize]).dot(normal(&triangles[v[1] as usize])) < -0.5
        })
        .count();
    let self_intersecting_pairs = self_intersecting_pairs(positions, triangles);
    Topology {
        vertices: positions.len(),
        edges: edges.len(),
        faces: triangles.len(),
        euler_characteristic: chi,
        closed,
        boundary_edges,
        genus: (closed && chi % 2 == 0).then_some((2 - chi) / 2),
        self_intersecting_pairs,
        folded_edges,
    }
}
