//! The remeshing stage's sizing field: a target edge length per vertex.
//!
//! Uniform first: a mesh of `V` vertices (about `2V` triangles) with equilateral triangles of
//! edge `h` has area `A = 2V · √3/4 · h²`, so `h = √(2A / (√3 V))` for the job's budget `V`.
//! Where input points are uncovered (farther from the mesh than a few sample spacings: the end
//! of a limb the dome did not reach) the target is shorter, so splits put vertices there and the
//! data term can pull them onto the points. The stage scales the whole field between iterations
//! so that the vertex count follows the budget.

use super::mesh::RemeshMesh;

/// Area of the mesh's live triangles.
pub fn area(m: &RemeshMesh) -> f64 {
    (0..m.face_slots() as u32)
        .filter(|&f| m.is_live_face(f))
        .map(|f| {
            let [a, b, c] = m.face(f).map(|v| m.pos[v as usize]);
            0.5 * (b - a).cross(c - a).length()
        })
        .sum()
}

/// The uniform edge length of a mesh of `vertices` vertices over `area`.
pub fn uniform_length(area: f64, vertices: usize) -> f64 {
    (2.0 * area / (3f64.sqrt() * vertices.max(4) as f64)).sqrt()
}

/// The target length of every vertex slot: the uniform length for `target` vertices times
/// `scale`, times `uncovered_scale` at vertices flagged in `uncovered` (a vertex added since
/// the flags were made takes the flag of any neighbour that has one).
pub fn target_lengths(
    m: &RemeshMesh,
    target: usize,
    scale: f64,
    uncovered: &[bool],
    uncovered_scale: f64,
) -> Vec<f64> {
    let h0 = uniform_length(area(m), target) * scale;
    let flagged = |v: u32| -> bool {
        match uncovered.get(v as usize) {
            Some(&f) => f,
            None => m
                .neighbours(v)
                .any(|x| uncovered.get(x as usize).copied().unwrap_or(false)),
        }
    };
    (0..m.vertex_slots() as u32)
        .map(|v| {
            if m.is_live_vertex(v) && flagged(v) {
                h0 * uncovered_scale
            } else {
                h0
            }
        })
        .collect()
}
