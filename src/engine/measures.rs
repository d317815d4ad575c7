//! Quality measures of a trained map (SPEC §5).
//!
//! - [`paper_measures`]: the paper's `Q_total`, `K_total`, `E_total` (normalized units, final α, σ);
//! - [`distortion`]: per-triangle quasi-conformal distortion `s1/s2` of the linear map from the
//!   network triangle to the mesh triangle, and the log area ratio;
//! - [`angles`]: mesh angles, their histogram in 5° bins, angle distortion against the dome;
//! - [`fit`]: point-to-surface distances both ways (through an `rstar` R*-tree), and the
//!   worst region: the mesh surface's distance to the data, the share of its area far off;
//! - [`topology`]: V, E, F, Euler characteristic, closedness, self-intersections, folds.
//!
//! All inputs are plain slices, so the measures apply to any closed triangle mesh with a
//! vertex-to-sphere correspondence, not only to this engine's output.

use std::collections::HashMap;

use glam::DVec3;
use rayon::prelude::*;
use rstar::{PointDistance, RTree, RTreeObject, AABB};
use serde::Serialize;

use super::conformality::step_measures;
use super::dome::Dome;
use super::fan::{self, closest_point_on_triangle};
use super::normalize::Points;
use super::point_tree::PointTree;
use super::winner::WinnerIndex;

/// Mean, median, 95th percentile and maximum of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Summary {
    pub mean: f64,
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

impl Summary {
    /// Summary of finite values (non-finite ones are dropped); zeros for an empty sample.
    pub fn of(values: &[f64]) -> Summary {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return Summary::default();
        }
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Summary {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            p50: rank(0.5),
            p95: rank(0.95),
            max: v[v.len() - 1],
        }
    }
}

/// The paper's totals (means over all points and both relative synapses).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[allow(non_snake_case)]
pub struct PaperMeasures {
    pub Q_total: f64,
    pub K_total: f64,
    pub E_total: f64,
    /// α and σ the measures were evaluated with (the final ones of training).
    pub alpha: f64,
    pub sigma: f64,
    /// Share of points whose projection fell inside none of the winner's fan triangles.
    pub outside_fan_share: f64,
    pub units: &'static str,
}

/// Points per block of [`paper_measures`]: its per-point terms are held one block at a time.
const MEASURE_BLOCK: usize = 1 << 16;

/// `Q_total`, `K_total`, `E_total` for normalized points (a slice, or a cloud normalized as it
/// is read, [`super::normalize::NormalizedCloud`]) and weights.
pub fn paper_measures<P: Points + ?Sized>(
    dome: &Dome,
    weights: &[DVec3],
    points: &P,
    alpha: f64,
    sigma: f64,
) -> PaperMeasures {
    let index = WinnerIndex::new(weights);
    // Per-point terms in parallel, block by block, summed in point order: a parallel float
    // reduction would add in an order that depends on scheduling, and the totals must be
    // bit-reproducible (and are the same for every block size).
    let mut sums = (0.0, 0.0, 0.0, 0u64);
    let mut terms: Vec<(f64, f64, f64, u64)> = Vec::new();
    for start in (0..points.len()).step_by(MEASURE_BLOCK) {
        let end = (start + MEASURE_BLOCK).min(points.len());
        (start..end)
            .into_par_iter()
            .map(|i| {
                let x = points.point(i);
                let c = index.winner(weights, x);
                let ch = fan::choose(dome, weights, c, x);
                let wc = weights[c];
                let xr = x - wc;
                let m1 = step_measures(xr, weights[ch.tri[1] as usize] - wc, alpha, sigma);
                let m2 = step_measures(xr, weights[ch.tri[2] as usize] - wc, alpha, sigma);
                (m1.q + m2.q, m1.k + m2.k, m1.e + m2.e, (!ch.inside) as u64)
            })
            .collect_into_vec(&mut terms);
        sums = terms
            .iter()
            .fold(sums, |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3 + b.3));
    }
    let (q, k, e, outside) = sums;
    let n = (2 * points.len()).max(1) as f64;
    PaperMeasures {
        Q_total: q / n,
        K_total: k / n,
        E_total: e / n,
        alpha,
        sigma,
        outside_fan_share: outside as f64 / points.len().max(1) as f64,
        units: "normalized (centroid at 0, farthest point at radius 1)",
    }
}

/// Coordinates of a triangle in its own plane: `[[|e1|, e2·u], [0, e2·v]]` as columns
/// `(e1, e2)`, with `u = e1/|e1|`, `v = n × u`.
fn planar_frame(a: DVec3, b: DVec3, c: DVec3) -> Option<[[f64; 2]; 2]> {
    let (e1, e2) = (b - a, c - a);
    let l1 = e1.length();
    let n = e1.cross(e2);
    if !(l1 > 0.0) || !(n.length() > 0.0) {
        return None;
    }
    let u = e1 / l1;
    let v = n.normalize().cross(u);
    Some([[l1, 0.0], [e2.dot(u), e2.dot(v)]])
}

/// Singular values `(s1 ≥ s2)` of the linear map taking triangle `src` onto triangle `dst`
/// (each in its own plane), or `None` for a degenerate triangle.
pub fn triangle_singular_values(src: [DVec3; 3], dst: [DVec3; 3]) -> Option<(f64, f64)> {
    let s = planar_frame(src[0], src[1], src[2])?;
    let d = planar_frame(dst[0], dst[1], dst[2])?;
    // Columns: s = [s_e1, s_e2], J s_e = d_e  ⇒  J = D S⁻¹.
    let (sa, sb, sc, sd) = (s[0][0], s[1][0], s[0][1], s[1][1]); // S = [[sa, sb], [sc, sd]]
    let det_s = sa * sd - sb * sc;
    let inv = [[sd / det_s, -sb / det_s], [-sc / det_s, sa / det_s]];
    let (da, db, dc, dd) = (d[0][0], d[1][0], d[0][1], d[1][1]);
    let j00 = da * inv[0][0] + db * inv[1][0];
    let j01 = da * inv[0][1] + db * inv[1][1];
    let j10 = dc * inv[0][0] + dd * inv[1][0];
    let j11 = dc * inv[0][1] + dd * inv[1][1];
    let frob = j00 * j00 + j01 * j01 + j10 * j10 + j11 * j11;
    let det = (j00 * j11 - j01 * j10).abs();
    let disc = (frob * frob - 4.0 * det * det).max(0.0).sqrt();
    let s1 = ((frob + disc) / 2.0).sqrt();
    let s2 = det / s1;
    (s1.is_finite() && s2 > 0.0).then_some((s1, s2))
}

/// Ceiling for the distortion of degenerate triangles, so that reports stay finite JSON.
pub const DEGENERATE_QC: f64 = 1e9;

#[derive(Debug, Clone, Serialize)]
pub struct Distortion {
    /// `s1/s2` per triangle (1 = conformal).
    pub quasi_conformal: Summary,
    /// `ln((A_mesh/ΣA_mesh) / (A_net/ΣA_net))` per triangle: area distortion relative to the
    /// mean, independent of the mesh's scale.
    pub log_area_ratio: Summary,
    pub degenerate_triangles: usize,
    /// Mean `s1/s2` of the triangles around each vertex.
    #[serde(skip)]
    pub per_vertex_qc: Vec<f64>,
}

/// Distortion of the map from the network triangles (`sphere`) to the mesh (`positions`).
pub fn distortion(sphere: &[DVec3], positions: &[DVec3], triangles: &[[u32; 3]]) -> Distortion {
    let area = |p: &[DVec3], t: &[u32; 3]| {
        let [a, b, c] = t.map(|i| p[i as usize]);
        0.5 * (b - a).cross(c - a).length()
    };
    let total_mesh: f64 = triangles.iter().map(|t| area(positions, t)).sum();
    let total_net: f64 = triangles.iter().map(|t| area(sphere, t)).sum();
    let mut qc = Vec::with_capacity(triangles.len());
    let mut lar = Vec::with_capacity(triangles.len());
    let mut degenerate = 0;
    for t in triangles {
        let src = t.map(|i| sphere[i as usize]);
        let dst = t.map(|i| positions[i as usize]);
        match triangle_singular_values(src, dst) {
            Some((s1, s2)) => qc.push((s1 / s2).min(DEGENERATE_QC)),
            None => {
                degenerate += 1;
                qc.push(DEGENERATE_QC);
            }
        }
        let ratio = (area(positions, t) / total_mesh) / (area(sphere, t) / total_net);
        if ratio > 0.0 && ratio.is_finite() {
            lar.push(ratio.ln());
        }
    }
    let mut sum = vec![0.0; positions.len()];
    let mut count = vec![0u32; positions.len()];
    for (t, &q) in triangles.iter().zip(&qc) {
        for &i in t {
            sum[i as usize] += q;
            count[i as usize] += 1;
        }
    }
    let per_vertex_qc = sum
        .iter()
        .zip(&count)
        .map(|(s, &c)| if c > 0 { s / c as f64 } else { 1.0 })
        .collect();
    Distortion {
        quasi_conformal: Summary::of(&qc),
        log_area_ratio: Summary::of(&lar),
        degenerate_triangles: degenerate,
        per_vertex_qc,
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Angles {
    /// Counts of mesh angles in 5° bins: `[0, 5)`, `[5, 10)`, … `[175, 180]`.
    pub histogram_5deg: Vec<u64>,
    pub below_30_share: f64,
    pub min_deg: f64,
    pub mean_abs_dev_from_60_deg: f64,
    /// `|θ_mesh − θ_network|` per corner, degrees.
    pub angle_distortion_deg: Summary,
    pub units: &'static str,
}

/// The three interior angles (radians) of a triangle; zeros when degenerate.
pub fn triangle_angles(a: DVec3, b: DVec3, c: DVec3) -> [f64; 3] {
    let corner = |p: DVec3, q: DVec3, r: DVec3| {
        let (u, v) = (q - p, r - p);
        v.cross(u).length().atan2(u.dot(v))
    };
    [corner(a, b, c), corner(b, c, a), corner(c, a, b)]
}

pub fn angles(sphere: &[DVec3], positions: &[DVec3], triangles: &[[u32; 3]]) -> Angles {
    let mut hist = vec![0u64; 36];
    let (mut below, mut min, mut dev, mut n) = (0usize, f64::INFINITY, 0.0, 0usize);
    let mut distortion = Vec::with_capacity(triangles.len() * 3);
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        let [na, nb, nc] = t.map(|i| sphere[i as usize]);
        let mesh = triangle_angles(a, b, c).map(f64::to_degrees);
        let net = triangle_angles(na, nb, nc).map(f64::to_degrees);
        for k in 0..3 {
            let th = mesh[k];
            hist[((th / 5.0) as usize).min(35)] += 1;
            below += (th < 30.0) as usize;
            min = min.min(th);
            dev += (th - 60.0).abs();
            distortion.push((th - net[k]).abs());
            n += 1;
        }
    }
    Angles {
        histogram_5deg: hist,
        below_30_share: below as f64 / n.max(1) as f64,
        min_deg: if min.is_finite() { min } else { 0.0 },
        mean_abs_dev_from_60_deg: dev / n.max(1) as f64,
        angle_distortion_deg: Summary::of(&distortion),
        units: "degrees",
    }
}

/// A mesh triangle in the R*-tree used for point-to-surface distances.
struct TreeTri {
    v: [DVec3; 3],
    index: u32,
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

fn triangle_tree(positions: &[DVec3], triangles: &[[u32; 3]]) -> RTree<TreeTri> {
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

/// An R*-tree over a cloud's points, for the fitting stage's nearest-point queries on its
/// (bounded) sample; the measures use the leaner [`PointTree`].
pub(crate) fn cloud_tree(cloud: &[DVec3]) -> RTree<[f64; 3]> {
    RTree::bulk_load(cloud.iter().map(|p| p.to_array()).collect())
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
/// ([`super::cloud_topology::sample_spacing`]): a surface sampled uniformly with `1/s²`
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
fn surface_to_cloud(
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
    let spacing = super::cloud_topology::sample_spacing_in(tree, cloud);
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

/// Corners `(min, max)` of the axis-aligned bounding box (infinite for no points).
pub fn bbox(points: &[DVec3]) -> (DVec3, DVec3) {
    points.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(l, h), &p| (l.min(p), h.max(p)),
    )
}

/// Length of the diagonal of the axis-aligned bounding box.
pub fn bbox_diagonal(points: &[DVec3]) -> f64 {
    let (lo, hi) = bbox(points);
    (hi - lo).length()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_uses_nearest_rank_percentiles() {
        let v: Vec<f64> = (1..=100).map(|x| x as f64).collect();
        let s = Summary::of(&v);
        assert_eq!((s.mean, s.p50, s.p95, s.max), (50.5, 50.0, 95.0, 100.0));
    }

    #[test]
    fn similar_triangles_have_unit_quasi_conformal_distortion() {
        let src = [DVec3::ZERO, DVec3::X, DVec3::new(0.3, 0.7, 0.0)];
        // Rotate, scale by 2.5 and translate.
        let rot = glam::DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 3.0).normalize(), 0.7);
        let dst = src.map(|p| rot * p * 2.5 + DVec3::new(4.0, -1.0, 2.0));
        let (s1, s2) = triangle_singular_values(src, dst).unwrap();
        assert!((s1 - 2.5).abs() < 1e-12 && (s2 - 2.5).abs() < 1e-12);
    }

    #[test]
    fn stretching_a_triangle_gives_the_stretch_as_distortion() {
        // Stretch by 3 along x: singular values 3 and 1, worked out by hand.
        let src = [DVec3::ZERO, DVec3::X, DVec3::Y];
        let dst = [DVec3::ZERO, DVec3::new(3.0, 0.0, 0.0), DVec3::Y];
        let (s1, s2) = triangle_singular_values(src, dst).unwrap();
        assert!((s1 - 3.0).abs() < 1e-12 && (s2 - 1.0).abs() < 1e-12);
        // A shear (x += y): J = [[1, 1], [0, 1]], s1,2 = (√5 ± 1)/2.
        let dst = [DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0)];
        let (s1, s2) = triangle_singular_values(src, dst).unwrap();
        assert!((s1 - (5f64.sqrt() + 1.0) / 2.0).abs() < 1e-12);
        assert!((s2 - (5f64.sqrt() - 1.0) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn the_dome_against_itself_is_undistorted_closed_genus_zero() {
        let d = Dome::new(4);
        let dist = distortion(&d.positions, &d.positions, &d.triangles);
        assert!((dist.quasi_conformal.max - 1.0).abs() < 1e-9);
        assert!(dist.log_area_ratio.max.abs() < 1e-9);
        let topo = topology(&d.positions, &d.triangles);
        assert!(topo.closed);
        assert_eq!(topo.euler_characteristic, 2);
        assert_eq!(topo.genus, Some(0));
        assert_eq!(topo.self_intersecting_pairs, 0);
        assert_eq!(topo.folded_edges, 0);
        let ang = angles(&d.positions, &d.positions, &d.triangles);
        assert_eq!(
            ang.histogram_5deg.iter().sum::<u64>(),
            3 * d.triangles.len() as u64
        );
        assert!(ang.angle_distortion_deg.max < 1e-9);
    }

    #[test]
    fn a_pushed_through_vertex_is_reported_as_self_intersection_and_fold() {
        let d = Dome::new(3);
        let mut w = d.positions.clone();
        // Pull a vertex straight through the sphere and out of the far side.
        w[20] = -w[20] * 1.5;
        let topo = topology(&w, &d.triangles);
        assert!(topo.self_intersecting_pairs > 0);
        assert!(topo.folded_edges > 0 || topo.self_intersecting_pairs > 0);
        // A vertex dragged sideways past its neighbour: the fan triangles behind it flip over.
        let mut w = d.positions.clone();
        let c = 30;
        let j = d.ring[c][0] as usize;
        w[c] = w[c] + (w[j] - w[c]) * 2.5;
        assert!(topology(&w, &d.triangles).folded_edges > 0);
    }

    #[test]
    fn fit_distances_to_a_sphere_mesh_match_the_analytic_gap() {
        // Points on a sphere of radius 2; mesh a fine dome of radius 2: distances are below
        // the sagitta of the dome's triangles and the vertex side is exactly zero.
        let d = Dome::new(8);
        let mesh: Vec<DVec3> = d.positions.iter().map(|p| *p * 2.0).collect();
        let fine = Dome::new(20);
        let cloud: Vec<DVec3> = fine.positions.iter().map(|p| *p * 2.0).collect();
        let f = fit(&cloud, &mesh, &d.triangles);
        let edge = 2.0 * d.mean_edge_angle();
        assert!(
            f.cloud_to_mesh.max <= edge * edge / 2.0,
            "{:?}",
            f.cloud_to_mesh
        );
        assert!(f.cloud_to_mesh.mean > 0.0);
        // A cloud point strictly above a triangle's centre at known height.
        let t = d.triangles[0].map(|i| mesh[i as usize]);
        let centre = (t[0] + t[1] + t[2]) / 3.0;
        let n = (t[1] - t[0]).cross(t[2] - t[0]).normalize();
        let dist = point_to_mesh_distances(&[centre + n * 1e-3], &mesh, &d.triangles);
        assert!((dist[0] - 1e-3).abs() < 1e-12);
        // Vertices of the mesh that are also in the cloud have zero distance.
        let m2c = nearest_point_distances(&mesh[..12], &cloud);
        assert!(m2c.iter().all(|&x| x < 1e-12));
    }

    /// A flat `nx × ny` grid of unit squares (two triangles each) at height `z`, from `x0`.
    fn flat_grid(nx: usize, ny: usize, x0: f64, z: f64) -> (Vec<DVec3>, Vec<[u32; 3]>) {
        let pos = (0..=ny)
            .flat_map(|j| (0..=nx).map(move |i| DVec3::new(x0 + i as f64, j as f64, z)))
            .collect();
        let id = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
        let tris = (0..ny)
            .flat_map(|j| {
                (0..nx).flat_map(move |i| {
                    [
                        [id(i, j), id(i + 1, j), id(i + 1, j + 1)],
                        [id(i, j), id(i + 1, j + 1), id(i, j + 1)],
                    ]
                })
            })
            .collect();
        (pos, tris)
    }

    /// Points on a regular lattice of step `h` over `[x0, x1] × [0, y1]` at height 0.
    fn lattice(x0: f64, x1: f64, y1: f64, h: f64) -> Vec<DVec3> {
        let (nx, ny) = (((x1 - x0) / h).round() as usize, (y1 / h).round() as usize);
        (0..=ny)
            .flat_map(|j| (0..=nx).map(move |i| DVec3::new(x0 + i as f64 * h, j as f64 * h, 0.0)))
            .collect()
    }

    #[test]
    fn far_area_share_of_a_sheet_beside_the_data_is_its_area_share() {
        // The data cover a 4 × 4 square; the mesh is that square plus a 12 × 4 sheet 50 units
        // above it: 12/16 = 75% of the area is far, whatever the sampling of the triangles.
        let cloud = lattice(0.0, 4.0, 4.0, 0.05);
        let (mut pos, mut tris) = flat_grid(4, 4, 0.0, 0.0);
        let (p2, t2) = flat_grid(12, 4, 0.0, 50.0);
        let off = pos.len() as u32;
        pos.extend(p2);
        tris.extend(t2.iter().map(|t| t.map(|i| i + off)));
        let s = fit(&cloud, &pos, &tris).surface_to_cloud;
        assert!((s.far_area_share - 0.75).abs() < 1e-12, "{s:?}");
        assert_eq!(s.samples_per_triangle, 4);
        // The far sheet's samples are 50 (straight above the data) to √(50² + 8²) away.
        assert!(
            (s.max - (50f64.powi(2) + 8f64.powi(2)).sqrt()).abs() < 0.1,
            "{s:?}"
        );
        assert!(s.p99 >= 50.0 && s.p99 <= s.max, "{s:?}");
        let diag = 32f64.sqrt();
        assert!((s.max_rel - s.max / diag).abs() < 1e-12);
        // Spacing: twice the lattice step; far distance 0.5% of the diagonal is less than 2 s.
        assert!((s.sample_spacing - 0.1).abs() < 1e-9, "{s:?}");
        assert!(
            (s.far_distance - 0.2).abs() < 1e-9 && (s.far_distance_rel - 0.2 / diag).abs() < 1e-12
        );
        // The mesh on the data alone: nothing far, p99 within the lattice's half diagonal.
        let (pos, tris) = flat_grid(4, 4, 0.0, 0.0);
        let s = fit(&cloud, &pos, &tris).surface_to_cloud;
        assert_eq!(s.far_area_share, 0.0);
        assert!(
            s.p99 <= 0.05 / 2f64.sqrt() + 1e-12 && s.max <= s.p99 + 1e-12,
            "{s:?}"
        );
    }

    #[test]
    fn far_area_share_of_a_partly_covered_sheet_matches_the_uncovered_part() {
        // A 10 × 0.02 strip in 1000 × 2 small squares; the data cover x ≤ 3 only, on a
        // lattice of step 0.002 (so 0.5% of the diagonal, 0.015, exceeds 2 s = 0.008). A
        // surface point is far when x > 3 + r (r = the far distance); the known share is
        // (10 − 3 − r) / 10, up to the squares' size.
        let cloud = lattice(0.0, 3.0, 0.02, 0.002);
        let (pos, tris) = flat_grid(1000, 2, 0.0, 0.0);
        let pos: Vec<DVec3> = pos.iter().map(|p| *p * 0.01).collect();
        let s = fit(&cloud, &pos, &tris).surface_to_cloud;
        let diag = (9.0f64 + 0.02 * 0.02).sqrt();
        assert!(
            (s.far_distance - 0.005 * diag).abs() < 1e-12,
            "0.5% D > 2 s here: {s:?}"
        );
        let want = (10.0 - 3.0 - s.far_distance) / 10.0;
        assert!(
            (s.far_area_share - want).abs() < 0.002,
            "{} vs {want}",
            s.far_area_share
        );
        // Area-weighted p99: 1% of the area is within 0.1 of the strip's far end.
        assert!((s.p99 - 6.9).abs() < 0.02, "{s:?}");
        assert!((s.max - 7.0).abs() < 0.01, "{s:?}");
    }

    #[test]
    fn paper_measures_on_an_untrained_sphere_are_at_least_one() {
        let d = Dome::new(4);
        let pts: Vec<DVec3> = Dome::new(7).positions.iter().map(|p| *p * 0.95).collect();
        let m = paper_measures(&d, &d.positions, &pts, 0.001, 0.1);
        assert!(m.Q_total >= 1.0 && m.K_total >= 1.0 && m.E_total >= 0.0);
        assert!(m.outside_fan_share >= 0.0 && m.outside_fan_share <= 1.0);
    }

    mod props {
        use super::super::*;
        use glam::DQuat;
        use proptest::prelude::*;
        use std::f64::consts::PI;

        fn arb_point(r: f64) -> impl Strategy<Value = DVec3> {
            (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| DVec3::new(x, y, z))
        }

        /// Distance from `p` to triangle `(a, b, c)` written independently of `fan`: the plane
        /// distance when the projection falls inside, else the nearest of the three edges.
        fn brute_triangle_distance(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> f64 {
            let seg = |u: DVec3, v: DVec3| {
                let d = v - u;
                let t = ((p - u).dot(d) / d.length_squared()).clamp(0.0, 1.0);
                (u + d * t).distance(p)
            };
            let n = (b - a).cross(c - a);
            let edges = seg(a, b).min(seg(b, c)).min(seg(c, a));
            if n.length_squared() == 0.0 {
                return edges;
            }
            let n = n.normalize();
            let q = p - n * (p - a).dot(n);
            let inside = [(a, b), (b, c), (c, a)]
                .iter()
                .all(|&(u, v)| (v - u).cross(q - u).dot(n) >= 0.0);
            if inside {
                (p - a).dot(n).abs()
            } else {
                edges
            }
        }

        /// A torus of `n × m` quads split into triangles, wound consistently.
        fn torus(n: usize, m: usize) -> (Vec<DVec3>, Vec<[u32; 3]>) {
            let mut pos = Vec::new();
            for i in 0..n {
                for j in 0..m {
                    let (u, v) = (
                        2.0 * PI * i as f64 / n as f64,
                        2.0 * PI * j as f64 / m as f64,
                    );
                    let r = 2.0 + 0.7 * v.cos();
                    pos.push(DVec3::new(r * u.cos(), r * u.sin(), 0.7 * v.sin()));
                }
            }
            let id = |i: usize, j: usize| ((i % n) * m + (j % m)) as u32;
            let mut tris = Vec::new();
            for i in 0..n {
                for j in 0..m {
                    tris.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                    tris.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
                }
            }
            (pos, tris)
        }

        /// A flat patch of equilateral triangles (rows of a triangular lattice).
        fn equilateral_patch(k: usize, side: f64) -> (Vec<DVec3>, Vec<[u32; 3]>) {
            let h = side * 3f64.sqrt() / 2.0;
            let mut pos = Vec::new();
            let mut row_start = Vec::new();
            for r in 0..=k {
                row_start.push(pos.len() as u32);
                for c in 0..=(k - r) {
                    pos.push(DVec3::new(
                        side * (c as f64 + 0.5 * r as f64),
                        h * r as f64,
                        0.0,
                    ));
                }
            }
            let mut tris = Vec::new();
            for r in 0..k {
                for c in 0..(k - r) {
                    let (a, b) = (row_start[r] + c as u32, row_start[r] + c as u32 + 1);
                    let up = row_start[r + 1] + c as u32;
                    tris.push([a, b, up]);
                    if c + 1 < k - r {
                        tris.push([b, up + 1, up]);
                    }
                }
            }
            (pos, tris)
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(128))]

            #[test]
            fn angles_of_any_triangle_sum_to_pi(a in arb_point(10.0), b in arb_point(10.0), c in arb_point(10.0)) {
                let n = (b - a).cross(c - a).length();
                prop_assume!(n > 1e-6 * (b - a).length().max((c - a).length()).powi(2));
                let t = triangle_angles(a, b, c);
                prop_assert!(t.iter().all(|&x| x > 0.0 && x < PI));
                prop_assert!((t.iter().sum::<f64>() - PI).abs() < 1e-12, "{:?}", t);
                // The law of sines, an independent check of which angle is which.
                let (la, lb, lc) = ((b - c).length(), (c - a).length(), (a - b).length());
                let k = la / t[0].sin();
                prop_assert!((lb / t[1].sin() - k).abs() < 1e-6 * k);
                prop_assert!((lc / t[2].sin() - k).abs() < 1e-6 * k);
            }
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(24))]

            #[test]
            fn an_equilateral_mesh_has_only_sixty_degree_angles(k in 1usize..12, side in 0.01..100.0f64) {
                let (pos, tris) = equilateral_patch(k, side);
                prop_assert_eq!(tris.len(), k * k);
                let a = angles(&pos, &pos, &tris);
                let n = 3 * tris.len() as u64;
                // 60° sits on the boundary of bins 11 and 12; rounding may put it in either.
                prop_assert_eq!(a.histogram_5deg[11] + a.histogram_5deg[12], n);
                prop_assert_eq!(a.below_30_share, 0.0);
                prop_assert!((a.min_deg - 60.0).abs() < 1e-9);
                prop_assert!(a.mean_abs_dev_from_60_deg < 1e-9);
                prop_assert!(a.angle_distortion_deg.max < 1e-9);
                let d = distortion(&pos, &pos, &tris);
                prop_assert!((d.quasi_conformal.max - 1.0).abs() < 1e-9);
            }

            /// `fit` (R*-tree, fan's closest point) against brute force over every triangle and
            /// every point, on a jittered dome and a random cloud.
            #[test]
            fn fit_matches_brute_force_nearest_distances(
                f in 1u32..4,
                jitter in proptest::collection::vec(arb_point(0.2), 162),
                cloud in proptest::collection::vec(arb_point(1.5), 1..60),
            ) {
                let d = Dome::new(f);
                let mesh: Vec<DVec3> = d.positions.iter().zip(&jitter).map(|(p, j)| *p + *j).collect();
                let got = fit(&cloud, &mesh, &d.triangles);
                let c2m: Vec<f64> = cloud.iter().map(|&p| {
                    d.triangles.iter().map(|t| {
                        let [a, b, c] = t.map(|i| mesh[i as usize]);
                        brute_triangle_distance(p, a, b, c)
                    }).fold(f64::INFINITY, f64::min)
                }).collect();
                let m2c: Vec<f64> = mesh.iter().map(|&q| {
                    cloud.iter().map(|p| p.distance(q)).fold(f64::INFINITY, f64::min)
                }).collect();
                let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * (1.0 + y.abs());
                let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
                let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
                prop_assert!(close(got.cloud_to_mesh.mean, mean(&c2m)), "{} vs {}", got.cloud_to_mesh.mean, mean(&c2m));
                prop_assert!(close(got.cloud_to_mesh.max, max(&c2m)));
                prop_assert!(close(got.mesh_to_cloud.mean, mean(&m2c)));
                prop_assert!(close(got.mesh_to_cloud.max, max(&m2c)));
                let diag = bbox_diagonal(&cloud).max(f64::MIN_POSITIVE);
                let pooled = (c2m.iter().sum::<f64>() + m2c.iter().sum::<f64>()) / (c2m.len() + m2c.len()) as f64;
                prop_assert!(close(got.two_sided_mean_rel, pooled / diag));
            }

            /// Scale-free measures do not change under a rotation, a uniform scaling and a
            /// translation of the mesh (and, for the fit, of the cloud with it).
            #[test]
            fn scale_free_measures_are_invariant_under_similarity(
                jitter in proptest::collection::vec(arb_point(0.1), 92),
                axis in arb_point(1.0),
                angle in 0.0..(2.0 * PI),
                scale in 0.01..100.0f64,
                shift in arb_point(50.0),
                cloud in proptest::collection::vec(arb_point(1.2), 8..40),
            ) {
                prop_assume!(axis.length() > 0.1);
                let d = Dome::new(3);
                let mesh: Vec<DVec3> = d.positions.iter().zip(&jitter).map(|(p, j)| *p + *j).collect();
                let q = DQuat::from_axis_angle(axis.normalize(), angle);
                let tf = |p: &DVec3| q * *p * scale + shift;
                let mesh2: Vec<DVec3> = mesh.iter().map(tf).collect();
                let cloud2: Vec<DVec3> = cloud.iter().map(tf).collect();
                let rel = |x: f64, y: f64| (x - y).abs() <= 1e-7 * (1.0 + x.abs());

                let (d1, d2) = (distortion(&d.positions, &mesh, &d.triangles), distortion(&d.positions, &mesh2, &d.triangles));
                prop_assert!(rel(d1.quasi_conformal.mean, d2.quasi_conformal.mean));
                prop_assert!(rel(d1.quasi_conformal.max, d2.quasi_conformal.max));
                prop_assert!(rel(d1.log_area_ratio.mean, d2.log_area_ratio.mean));
                prop_assert!(rel(d1.log_area_ratio.max, d2.log_area_ratio.max));
                let (a1, a2) = (angles(&d.positions, &mesh, &d.triangles), angles(&d.positions, &mesh2, &d.triangles));
                prop_assert!(rel(a1.min_deg, a2.min_deg));
                prop_assert!(rel(a1.mean_abs_dev_from_60_deg, a2.mean_abs_dev_from_60_deg));
                prop_assert!(rel(a1.angle_distortion_deg.mean, a2.angle_distortion_deg.mean));
                // Fit distances scale with the similarity; the *_rel ones divide by the
                // axis-aligned bounding box's diagonal, which a rotation changes, so they are
                // invariant under scaling and translation only.
                let (f1, f2) = (fit(&cloud, &mesh, &d.triangles), fit(&cloud2, &mesh2, &d.triangles));
                prop_assert!(rel(f1.cloud_to_mesh.mean * scale, f2.cloud_to_mesh.mean));
                prop_assert!(rel(f1.cloud_to_mesh.max * scale, f2.cloud_to_mesh.max));
                prop_assert!(rel(f1.mesh_to_cloud.rms * scale, f2.mesh_to_cloud.rms));
                let st = |p: &DVec3| *p * scale + shift;
                let (mesh3, cloud3): (Vec<DVec3>, Vec<DVec3>) = (mesh.iter().map(st).collect(), cloud.iter().map(st).collect());
                let f3 = fit(&cloud3, &mesh3, &d.triangles);
                prop_assert!(rel(f1.cloud_to_mesh.mean_rel, f3.cloud_to_mesh.mean_rel));
                prop_assert!(rel(f1.cloud_to_mesh.max_rel, f3.cloud_to_mesh.max_rel));
                prop_assert!(rel(f1.mesh_to_cloud.rms_rel, f3.mesh_to_cloud.rms_rel));
                prop_assert!(rel(f1.two_sided_mean_rel, f3.two_sided_mean_rel));
                let (t1, t2) = (topology(&mesh, &d.triangles), topology(&mesh2, &d.triangles));
                prop_assert_eq!(t1.euler_characteristic, t2.euler_characteristic);
                prop_assert_eq!(t1.genus, t2.genus);
                prop_assert_eq!(t1.folded_edges, t2.folded_edges);
            }

            #[test]
            fn topology_of_known_meshes(f in 1u32..8, n in 3usize..12, m in 3usize..12, drop in 0usize..80) {
                let d = Dome::new(f);
                let t = topology(&d.positions, &d.triangles);
                prop_assert!(t.closed);
                prop_assert_eq!((t.euler_characteristic, t.genus), (2, Some(0)));
                prop_assert_eq!(t.edges, 30 * (f as usize).pow(2));
                prop_assert_eq!(t.self_intersecting_pairs, 0);

                let (pos, tris) = torus(n, m);
                let t = topology(&pos, &tris);
                prop_assert!(t.closed);
                prop_assert_eq!((t.vertices, t.edges, t.faces), (n * m, 3 * n * m, 2 * n * m));
                prop_assert_eq!((t.euler_characteristic, t.genus), (0, Some(1)));

                // An open mesh: the dome with one triangle removed has a boundary.
                let mut open = d.triangles.clone();
                open.remove(drop % open.len());
                let t = topology(&d.positions, &open);
                prop_assert!(!t.closed);
                prop_assert_eq!(t.euler_characteristic, 1);
                prop_assert_eq!(t.genus, None);
            }
        }
    }
}
