//! An R*-tree over a mesh's triangles (`rstar`): the nearest triangle and closest point of a
//! query point, the distance to a surface, and the candidate pairs of the intersection test.

use glam::DVec3;
use rayon::prelude::*;
use rstar::{PointDistance, RTree, RTreeObject, AABB};

use super::triangle::closest_point_on_triangle;

/// A mesh triangle in the R*-tree used for point-to-surface distances.
pub(crate) struct TreeTri {
    pub(crate) v: [DVec3; 3],
    pub(crate) index: u32,
}

impl RTreeObject for TreeTri {
    type Envelope = AABB<[f64; 3]>;
    fn envelope(&self) -> Self::Envelope {
        let lo = self.v[0].min(self.v[1]).min(self.v[2]);
        let hi = self.v[0].max(self.v[1]).max(self.v[2]);
        AABB::from_corners(lo.to_array(), hi.to_array())
    }
}

impl PointDistance for TreeTri {
    fn distance_2(&self, p: &[f64; 3]) -> f64 {
        let p = DVec3::from_array(*p);
        (closest_point_on_triangle(self.v[0], self.v[1], self.v[2], p) - p).length_squared()
    }
}

pub(crate) fn triangle_tree(positions: &[DVec3], triangles: &[[u32; 3]]) -> RTree<TreeTri> {
    RTree::bulk_load(
        triangles
            .iter()
            .enumerate()
            .map(|(i, t)| TreeTri {
                v: t.map(|k| positions[k as usize]),
                index: i as u32,
            })
            .collect(),
    )
}

/// For every point, the nearest triangle of the mesh and the closest point on it
/// (`(u32::MAX, point)` for an empty mesh).
pub fn closest_on_mesh(
    points: &[DVec3],
    positions: &[DVec3],
    triangles: &[[u32; 3]],
) -> Vec<(u32, DVec3)> {
    let tree = triangle_tree(positions, triangles);
    points
        .par_iter()
        .map(|p| match tree.nearest_neighbor(&p.to_array()) {
            Some(t) => (
                t.index,
                closest_point_on_triangle(t.v[0], t.v[1], t.v[2], *p),
            ),
            None => (u32::MAX, *p),
        })
        .collect()
}

/// Distances from every point to a mesh surface (point-to-triangle); infinite for an empty
/// mesh. The distances of [`closest_on_mesh`]'s points, without holding those (8 bytes a
/// point instead of 40).
pub fn point_to_mesh_distances(
    points: &[DVec3],
    positions: &[DVec3],
    triangles: &[[u32; 3]],
) -> Vec<f64> {
    let tree = triangle_tree(positions, triangles);
    points
        .par_iter()
        .map(|p| match tree.nearest_neighbor(&p.to_array()) {
            Some(t) => (closest_point_on_triangle(t.v[0], t.v[1], t.v[2], *p) - *p).length(),
            None => f64::INFINITY,
        })
        .collect()
}
