//! How far a mesh is from its data (SPEC §5.3): point-to-surface distances both ways, the
//! share of the mesh's area far from every input point, and, for mesh input, the distances
//! to the input surface itself.

use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;

use super::Summary;
use crate::engine::cloud::point_tree::PointTree;
use crate::engine::geom::bbox::bbox_diagonal;
use crate::engine::geom::triangle_tree::point_to_mesh_distances;

/// A mesh against the surface an uploaded mesh gave (not only against its samples): exact
/// point-to-triangle distances both ways, relative to the surface's bounding-box diagonal.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SurfaceFit {
    /// Every mesh vertex to the input surface.
    pub mesh_to_surface: DistanceSummary,
    /// Every sample of the input surface to the mesh.
    pub surface_to_mesh: DistanceSummary,
    /// Both sets pooled: `(Σ + Σ) / (V + S)`.
    pub two_sided_mean_rel: f64,
    pub diagonal: f64,
}

/// Mean, 99th percentile and maximum of a set of distances, relative to a diagonal.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct DistanceSummary {
    pub mean_rel: f64,
    pub p99_rel: f64,
    pub max_rel: f64,
}

impl DistanceSummary {
    fn of(d: &[f64], diag: f64) -> DistanceSummary {
        let mut v: Vec<f64> = d.iter().map(|x| x / diag).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len().max(1);
        DistanceSummary {
            mean_rel: v.iter().sum::<f64>() / n as f64,
            p99_rel: v.get((n - 1) * 99 / 100).copied().unwrap_or(0.0),
            max_rel: v.last().copied().unwrap_or(0.0),
        }
    }
}

/// [`SurfaceFit`] of the mesh `(positions, triangles)` against `surface` and its `samples`.
pub fn surface_fit(
    positions: &[DVec3],
    triangles: &[[u32; 3]],
    surface: (&[DVec3], &[[u32; 3]]),
    samples: &[DVec3],
) -> SurfaceFit {
    let diag = bbox_diagonal(surface.0).max(1e-300);
    let a = point_to_mesh_distances(positions, surface.0, surface.1);
    let b = point_to_mesh_distances(samples, positions, triangles);
    SurfaceFit {
        mesh_to_surface: DistanceSummary::of(&a, diag),
        surface_to_mesh: DistanceSummary::of(&b, diag),
        two_sided_mean_rel: (a.iter().sum::<f64>() + b.iter().sum::<f64>())
            / (a.len() + b.len()).max(1) as f64
            / diag,
        diagonal: diag,
    }
}

/// Distances from every query to its nearest point of `cloud`.
pub fn nearest_point_distances(queries: &[DVec3], cloud: &[DVec3]) -> Vec<f64> {
    nearest_in(&PointTree::new(cloud), queries)
}

/// Distances from every query to its nearest point in `tree` (infinite for an empty tree).
fn nearest_in(tree: &PointTree, queries: &[DVec3]) -> Vec<f64> {
    queries
        .par_iter()
        .map(|q| tree.nearest_distance(*q))
        .collect()
}

/// One direction of the fit, in the cloud's units and relative to its bounding-box diagonal.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FitSide {
    pub mean: f64,
    pub rms: f64,
    pub p95: f64,
    pub max: f64,
    pub mean_rel: f64,
    pub rms_rel: f64,
    pub p95_rel: f64,
    pub max_rel: f64,
}

impl FitSide {
    fn of(d: &[f64], diag: f64) -> FitSide {
        let s = Summary::of(d);
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len().max(1) as f64).sqrt();
        FitSide {
            mean: s.mean,
            rms,
            p95: s.p95,
            max: s.max,
            mean_rel: s.mean / diag,
            rms_rel: rms / diag,
            p95_rel: s.p95 / diag,
            max_rel: s.max / diag,
        }
    }
}

/// [`SurfaceToCloud::far_area_share`] counts the mesh area farther than this fraction of the
/// cloud's bounding-box diagonal from every input point, or [`FAR_SPACINGS`] sample
/// spacings where that is more.
pub const FAR_DISTANCE_REL: f64 = 0.005;

/// The far distance is at least this many sample spacings `s`
/// ([`crate::engine::cloud::topology::sample_spacing`]): a surface sampled uniformly with `1/s²`
/// points per unit area has a share `exp(−π r²/s²)` of its area farther than `r` from every
/// sample, 1.6% at `r = 0.5%` of Igea's diagonal with 50k points (which would flag a perfect
/// mesh), 0.001% at `r = 2 s`.
pub const FAR_SPACINGS: f64 = 2.0;

/// The fixed barycentric samples of every triangle for [`SurfaceToCloud`]: the centroid and
/// the three points halfway between it and a corner (`(2/3, 1/6, 1/6)` and its rotations);
/// each stands for a quarter of the triangle's area.
pub const SURFACE_SAMPLES: [[f64; 3]; 4] = [
    [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
    [2.0 / 3.0, 1.0 / 6.0, 1.0 / 6.0],
    [1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0],
    [1.0 / 6.0, 1.0 / 6.0, 2.0 / 3.0],
];

/// The worst region of the fit: distances from points spread over the mesh *surface* (not
/// only its vertices) to the nearest input point, weighted by the area each sample stands
/// for. A membrane of triangles spanning a concavity or a through-hole (a "web") lies far
/// from every input point and shows here even where the vertices around it sit on the data.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct SurfaceToCloud {
    /// Area-weighted 99th percentile of the surface samples' distance to the nearest point.
    pub p99: f64,
    /// Largest distance over the surface samples and the vertices.
    pub max: f64,
    pub p99_rel: f64,
    pub max_rel: f64,
    /// Share of the mesh's area (by its samples) farther than `far_distance` from every
    /// input point.
    pub far_area_share: f64,
    /// The distance `far_area_share` counts from: the larger of [`FAR_DISTANCE_REL`] × the
    /// diagonal and [`FAR_SPACINGS`] × `sample_spacing`.
    pub far_distance: f64,
    pub far_distance_rel: f64,
    /// The cloud's sample spacing `s` (twice the median nearest-neighbour distance).
    pub sample_spacing: f64,
    /// [`SURFACE_SAMPLES`] per triangle.
    pub samples_per_triangle: usize,
}

/// [`SurfaceToCloud`] of a mesh against a cloud's R*-tree; `vertex_max` is the largest
/// vertex-to-cloud distance (the samples do not include the vertices).
pub(super) fn surface_to_cloud(
    tree: &PointTree,
    cloud: &[DVec3],
    positions: &[DVec3],
    triangles: &[[u32; 3]],
    diag: f64,
    vertex_max: f64,
) -> SurfaceToCloud {
    let k = SURFACE_SAMPLES.len();
    let samples: Vec<DVec3> = triangles
        .iter()
        .flat_map(|t| {
            let [a, b, c] = t.map(|i| positions[i as usize]);
            SURFACE_SAMPLES.map(|w| a * w[0] + b * w[1] + c * w[2])
        })
        .collect();
    let d = nearest_in(tree, &samples);
    let spacing = crate::engine::cloud::topology::sample_spacing_in(tree, cloud);
    let far_distance = (FAR_DISTANCE_REL * diag).max(FAR_SPACINGS * spacing);
    // (distance, weight) per sample, the weight a quarter of its triangle's area.
    let mut weighted: Vec<(f64, f64)> = triangles
        .iter()
        .zip(d.chunks_exact(k))
        .flat_map(|(t, ds)| {
            let [a, b, c] = t.map(|i| positions[i as usize]);
            let w = 0.5 * (b - a).cross(c - a).length() / k as f64;
            ds.iter().map(move |&x| (x, w))
        })
        .filter(|(x, w)| x.is_finite() && w.is_finite())
        .collect();
    // Summed in sample order from +0.0 (an empty float `sum()` is −0.0).
    let total = weighted.iter().fold(0.0, |a, s| a + s.1);
    let far = weighted
        .iter()
        .filter(|s| s.0 > far_distance)
        .fold(0.0, |a, s| a + s.1);
    weighted.sort_by(|x, y| x.0.total_cmp(&y.0));
    // Area-weighted nearest-rank p99: the smallest distance with 99% of the area at or below.
    let mut acc = 0.0;
    let mut p99 = weighted.last().map_or(0.0, |s| s.0);
    for &(x, w) in &weighted {
        acc += w;
        if acc >= 0.99 * total {
            p99 = x;
            break;
        }
    }
    let max = weighted
        .last()
        .map_or(0.0, |s| s.0)
        .max(if vertex_max.is_finite() {
            vertex_max
        } else {
            0.0
        });
    SurfaceToCloud {
        p99,
        max,
        p99_rel: p99 / diag,
        max_rel: max / diag,
        far_area_share: if total > 0.0 { far / total } else { 0.0 },
        far_distance,
        far_distance_rel: far_distance / diag,
        sample_spacing: spacing,
        samples_per_triangle: k,
    }
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Fit {
    /// Every input point to the mesh surface.
    pub cloud_to_mesh: FitSide,
    /// Every mesh vertex to its nearest input point.
    pub mesh_to_cloud: FitSide,
    /// The average symmetric surface distance: the mean over both sets of distances pooled,
    /// `(Σ cloud→mesh + Σ mesh→cloud) / (P + V)`, relative to the diagonal. The mesh→cloud
    /// side alone is floored by the cloud's sampling (a vertex between samples is about half
    /// the sample spacing from the nearest one), which is why both sides are reported too.
    pub two_sided_mean_rel: f64,
    /// The worst region: the mesh surface (sampled) to its nearest input point.
    pub surface_to_cloud: SurfaceToCloud,
    pub bbox_diagonal: f64,
    pub units: &'static str,
}

/// Fit of a mesh to a cloud, all in the cloud's original units.
pub fn fit(cloud: &[DVec3], positions: &[DVec3], triangles: &[[u32; 3]]) -> Fit {
    fit_with_vertex_distances(cloud, positions, triangles).0
}

/// [`fit`], and each vertex's distance to its nearest input point (the mesh → cloud side's
/// distances, in the cloud's units).
pub fn fit_with_vertex_distances(
    cloud: &[DVec3],
    positions: &[DVec3],
    triangles: &[[u32; 3]],
) -> (Fit, Vec<f64>) {
    let diag = bbox_diagonal(cloud).max(f64::MIN_POSITIVE);
    let c2m_d = point_to_mesh_distances(cloud, positions, triangles);
    let tree = PointTree::new(cloud);
    let m2c_d = nearest_in(&tree, positions);
    let pooled = (c2m_d.iter().sum::<f64>() + m2c_d.iter().sum::<f64>())
        / (c2m_d.len() + m2c_d.len()).max(1) as f64;
    let mesh_to_cloud = FitSide::of(&m2c_d, diag);
    let fit = Fit {
        cloud_to_mesh: FitSide::of(&c2m_d, diag),
        mesh_to_cloud,
        two_sided_mean_rel: pooled / diag,
        surface_to_cloud: surface_to_cloud(
            &tree,
            cloud,
            positions,
            triangles,
            diag,
            mesh_to_cloud.max,
        ),
        bbox_diagonal: diag,
        units: "the cloud's units; *_rel divided by the bounding-box diagonal",
    };
    (fit, m2c_d)
}
