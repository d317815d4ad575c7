//! Distances between a reconstruction and a ground-truth surface, and the point sets the
//! experiments build (subsamples, the hole region, the mixed cloud).
//!
//! Every distance here is point-to-surface through `engine::measure::point_to_mesh_distances`
//! (rstar over triangles, exact closest point): mesh vertices to the ground-truth triangles and
//! ground-truth vertices to the mesh triangles. Relative figures divide by the ground truth's
//! bounding-box diagonal.

use std::collections::HashSet;

use glam::{DMat3, DVec3};
use serde::Serialize;

use crate::engine::geom::bbox::bbox_diagonal;
use crate::engine::geom::triangle_tree::point_to_mesh_distances;
use crate::engine::measure::nearest_point_distances;
use crate::io::read::MeshData;

/// Mean and max of a set of distances, relative to a diagonal.
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct Side {
    pub count: usize,
    pub mean_rel: f64,
    pub max_rel: f64,
}

impl Side {
    pub fn of(d: &[f64], diag: f64) -> Side {
        let finite: Vec<f64> = d.iter().copied().filter(|x| x.is_finite()).collect();
        if finite.is_empty() {
            return Side::default();
        }
        Side {
            count: finite.len(),
            mean_rel: finite.iter().sum::<f64>() / finite.len() as f64 / diag,
            max_rel: finite.iter().fold(0.0f64, |m, &x| m.max(x)) / diag,
        }
    }

    /// Pools two sides: the mean over both sets of distances, the larger max (Hausdorff).
    pub fn pooled(a: Side, b: Side) -> Side {
        let n = a.count + b.count;
        if n == 0 {
            return Side::default();
        }
        Side {
            count: n,
            mean_rel: (a.mean_rel * a.count as f64 + b.mean_rel * b.count as f64) / n as f64,
            max_rel: a.max_rel.max(b.max_rel),
        }
    }
}

/// A mesh against its ground truth, both directions kept per point so that regions can be
/// cut out afterwards.
#[derive(Debug, Clone)]
pub struct GroundTruthFit {
    /// Mesh vertex → ground-truth surface.
    pub mesh_to_gt: Vec<f64>,
    /// Ground-truth vertex (those in `gt_queries`) → mesh surface.
    pub gt_to_mesh: Vec<f64>,
    /// Which ground-truth vertices were queried (all, or every k-th in quick mode).
    pub gt_queries: Vec<u32>,
    pub diagonal: f64,
}

impl GroundTruthFit {
    /// `gt_stride` > 1 queries every k-th ground-truth vertex only (quick mode).
    pub fn measure(
        positions: &[DVec3],
        triangles: &[[u32; 3]],
        gt: &MeshData,
        gt_stride: usize,
    ) -> GroundTruthFit {
        let gt_queries: Vec<u32> = (0..gt.points.len() as u32)
            .step_by(gt_stride.max(1))
            .collect();
        let qpoints: Vec<DVec3> = gt_queries.iter().map(|&i| gt.points[i as usize]).collect();
        GroundTruthFit {
            mesh_to_gt: point_to_mesh_distances(positions, &gt.points, &gt.triangles),
            gt_to_mesh: point_to_mesh_distances(&qpoints, positions, triangles),
            gt_queries,
            diagonal: bbox_diagonal(&gt.points).max(f64::MIN_POSITIVE),
        }
    }

    pub fn mesh_side(&self) -> Side {
        Side::of(&self.mesh_to_gt, self.diagonal)
    }

    pub fn gt_side(&self) -> Side {
        Side::of(&self.gt_to_mesh, self.diagonal)
    }

    pub fn two_sided(&self) -> Side {
        Side::pooled(self.mesh_side(), self.gt_side())
    }

    /// The two sides restricted to a region of the ground truth (`in_region[v]` for every
    /// ground-truth vertex): ground-truth vertices in it, and mesh vertices whose nearest
    /// ground-truth vertex is in it. Returns (inside, outside).
    pub fn split(&self, positions: &[DVec3], gt: &MeshData, in_region: &[bool]) -> (Side, Side) {
        let nearest = nearest_indices(positions, &gt.points);
        let mut m_in = Vec::new();
        let mut m_out = Vec::new();
        for (d, &n) in self.mesh_to_gt.iter().zip(&nearest) {
            if in_region[n] {
                m_in.push(*d)
            } else {
                m_out.push(*d)
            }
        }
        let mut g_in = Vec::new();
        let mut g_out = Vec::new();
        for (d, &q) in self.gt_to_mesh.iter().zip(&self.gt_queries) {
            if in_region[q as usize] {
                g_in.push(*d)
            } else {
                g_out.push(*d)
            }
        }
        let diag = self.diagonal;
        (
            Side::pooled(Side::of(&m_in, diag), Side::of(&g_in, diag)),
            Side::pooled(Side::of(&m_out, diag), Side::of(&g_out, diag)),
        )
    }
}

/// For every query, the index of its nearest point of `cloud`.
pub fn nearest_indices(queries: &[DVec3], cloud: &[DVec3]) -> Vec<usize> {
    use rayon::prelude::*;
    use rstar::primitives::GeomWithData;
    use rstar::RTree;
    let tree = RTree::bulk_load(
        cloud
            .iter()
            .enumerate()
            .map(|(i, p)| GeomWithData::new(p.to_array(), i))
            .collect(),
    );
    queries
        .par_iter()
        .map(|q| tree.nearest_neighbor(&q.to_array()).map_or(0, |n| n.data))
        .collect()
}

/// Every k-th point, starting with the first: a deterministic subsample of about `n` points.
pub fn subsample(points: &[DVec3], n: usize) -> Vec<DVec3> {
    let k = points.len().div_ceil(n.max(1)).max(1);
    points.iter().step_by(k).copied().collect()
}

/// The hole of `holed` in `full`: the ground-truth vertices whose nearest point of the full
/// cloud is one of the points `holed` lacks (points compared bit for bit: the holed cloud is
/// the full one with points removed).
pub fn hole_region(full: &[DVec3], holed: &[DVec3], gt: &MeshData) -> (Vec<bool>, usize) {
    let key = |p: &DVec3| p.to_array().map(f64::to_bits);
    let kept: HashSet<[u64; 3]> = holed.iter().map(key).collect();
    let removed: Vec<bool> = full.iter().map(|p| !kept.contains(&key(p))).collect();
    let nearest = nearest_indices(&gt.points, full);
    let region: Vec<bool> = nearest.iter().map(|&i| removed[i]).collect();
    (region, removed.iter().filter(|&&r| r).count())
}

/// The similarity the mixed-pattern experiment applies to the second copy: a rotation by
/// `degrees` about the vertical (y) axis through the centroid, then a uniform scale about it.
pub fn similarity(points: &[DVec3], degrees: f64, scale: f64) -> impl Fn(DVec3) -> DVec3 {
    let c = points.iter().copied().sum::<DVec3>() / points.len().max(1) as f64;
    let r = DMat3::from_rotation_y(degrees.to_radians());
    move |p| c + scale * (r * (p - c))
}

/// Share of a cloud's points that are farther from the mesh than `rel` of its diagonal: how
/// many outliers the mesh ignored.
pub fn share_farther_than(cloud: &[DVec3], positions: &[DVec3], rel: f64) -> f64 {
    let diag = bbox_diagonal(cloud);
    let d = nearest_point_distances(cloud, positions);
    d.iter().filter(|&&x| x > rel * diag).count() as f64 / cloud.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> MeshData {
        MeshData {
            points: vec![
                DVec3::new(1.0, 1.0, 1.0),
                DVec3::new(1.0, -1.0, -1.0),
                DVec3::new(-1.0, 1.0, -1.0),
                DVec3::new(-1.0, -1.0, 1.0),
            ],
            triangles: vec![[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]],
        }
    }

    #[test]
    fn a_mesh_measured_against_itself_is_at_distance_zero() {
        let t = tetra();
        let f = GroundTruthFit::measure(&t.points, &t.triangles, &t, 1);
        assert!(f.two_sided().max_rel < 1e-12);
        assert_eq!(f.two_sided().count, 8);
    }

    #[test]
    fn a_scaled_copy_is_as_far_as_the_scaling_moves_its_vertices() {
        let t = tetra();
        let big: Vec<DVec3> = t.points.iter().map(|p| *p * 2.0).collect();
        let f = GroundTruthFit::measure(&big, &t.triangles, &t, 1);
        // Each big vertex is sqrt(3) from the original vertex, which is its closest point.
        let diag = bbox_diagonal(&t.points);
        assert!((f.mesh_side().max_rel - 3f64.sqrt() / diag).abs() < 1e-12);
    }

    #[test]
    fn the_hole_region_is_what_the_removed_points_were_nearest_to() {
        let full: Vec<DVec3> = (0..10).map(|i| DVec3::new(i as f64, 0.0, 0.0)).collect();
        let holed: Vec<DVec3> = full.iter().copied().filter(|p| p.x < 7.0).collect();
        let gt = MeshData {
            points: vec![DVec3::new(1.1, 0.0, 0.0), DVec3::new(8.2, 0.5, 0.0)],
            triangles: vec![],
        };
        let (region, removed) = hole_region(&full, &holed, &gt);
        assert_eq!(removed, 3);
        assert_eq!(region, vec![false, true]);
    }

    #[test]
    fn the_similarity_keeps_the_centroid_and_scales_distances() {
        let pts = tetra().points;
        let t = similarity(&pts, 15.0, 1.05);
        assert!(t(DVec3::ZERO).length() < 1e-12);
        let d = (t(pts[0]) - t(pts[1])).length() / (pts[0] - pts[1]).length();
        assert!((d - 1.05).abs() < 1e-12);
    }
}
