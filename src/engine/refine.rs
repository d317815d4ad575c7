//! The final refine stage: pulls the trained mesh onto the sampled surface while keeping its
//! triangles regular. Not in the paper; SPEC §3.1 allows a better default than the paper's
//! schedule, and the paper's final σ (0.1 rad, wider than the dome's spacing) leaves the mesh
//! smoothed away from the data. The `paper` preset turns this stage off.
//!
//! Each iteration, in normalized coordinates:
//! 1. *Data term.* Every input point `p` finds its closest point `q` on the mesh, in triangle
//!    `t` with barycentric weights `b`. Vertex `v` moves by the weighted mean residual
//!    `Σ b_v² (p − q) / Σ b_v²`: if every point near `v` is off by the same `r`, all vertices
//!    move by `r` and the surface lands on the points in one step (the plain Jacobi step
//!    `Σ b r / Σ b²` would overshoot by about 2× and oscillate), and the squared weights let
//!    the points nearest a vertex decide its move. The whole residual is applied, not only its
//!    normal part: sliding along the surface lets vertices gather where the surface bends,
//!    which lowers the fit error by about a tenth at f = 16 on Igea.
//! 2. *Regularity term.* Each vertex moves a fraction of the way to its ring's centroid within
//!    its tangent plane (tangential Laplacian smoothing), which evens out edge lengths and
//!    angles without shrinking the surface. The fraction falls linearly from `smoothing.0`
//!    at the first iteration to `smoothing.1` at the last: regular first, then close to the
//!    data. Vertices that no point chose (a hole in the scan) take the full Laplacian step
//!    instead, so holes close smoothly.
//!
//! The vertex-to-sphere correspondence (neuron `i` ↔ `n_i`) is unchanged: the stage moves
//! weights, never reconnects them.

use std::sync::atomic::{AtomicBool, Ordering};

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::engine::dome::Dome;
use rayon::prelude::*;

use crate::engine::cloud::normalize::Points;
use crate::engine::geom::intersect::{self_intersecting_pairs, self_intersections};
use crate::engine::geom::mesh::vertex_normals;
use crate::engine::geom::triangle::{closest_point_on_triangle, project_barycentric};
use crate::engine::geom::triangle_tree::closest_on_mesh;
use rstar::RTree;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RefineParams {
    /// Number of iterations (0 = stage off).
    pub iterations: u32,
    /// Fraction of the data-term displacement applied per iteration (0..=1).
    pub step: f64,
    /// Fraction of the tangential step to the ring centroid, at the first and the last
    /// iteration (0..=1 each).
    pub smoothing: (f64, f64),
    /// Shrink-wrapping: each vertex also moves this fraction of the way, along its normal, to
    /// its nearest input point (0 = off). Pulls vertices that no point chose (a membrane
    /// over a concavity) down onto the data. Not serialized when 0 (the presets' value).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub attract: f64,
    /// The stage fits at most `points_per_neuron · V` of the points (a seeded sample, the
    /// same at every iteration), so its cost follows the mesh, not the cloud; 0 fits every
    /// point. Not serialized when 0.
    #[serde(default, skip_serializing_if = "is_zero_u32")]
    pub points_per_neuron: u32,
    /// Leave folded edges as they are instead of relaxing their vertices toward their rings'
    /// centroids after each iteration ([`relieve_creases`]). The relief keeps a mesh trained
    /// from the sphere free of folds, but on a mesh that already reaches into thin limbs (the
    /// wrapping stage's) the folds sit at the limbs' tips, and relaxing them there pulls each
    /// tip up its limb by about 1% of the diagonal per iteration (horse at f = 16: the worst
    /// distance to the ground truth 3.5% of the diagonal with the creases kept, 16% with them
    /// relieved). With the shrink-wrap term on (`attract` > 0), the folds it finds off the
    /// data (spikes) are still relieved ([`relieve_creases`]). Not serialized when false (the
    /// sphere schedule's value).
    #[serde(default, skip_serializing_if = "is_false")]
    pub keep_creases: bool,
}

fn is_false(x: &bool) -> bool {
    !*x
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn is_zero_u32(x: &u32) -> bool {
    *x == 0
}

impl RefineParams {
    pub const OFF: RefineParams = RefineParams {
        iterations: 0,
        ..RefineParams::DEFAULT
    };
    /// The default schedule's stage (measured on Igea at f = 16; see the README).
    pub const DEFAULT: RefineParams = RefineParams {
        iterations: 30,
        step: 1.0,
        smoothing: (0.2, 0.0),
        attract: 0.0,
        points_per_neuron: 40,
        keep_creases: false,
    };
}

/// Runs the stage on normalized weights in place. Returns `false` if cancelled.
pub fn refine<P: Points + ?Sized>(
    dome: &Dome,
    points: &P,
    weights: &mut [DVec3],
    params: &RefineParams,
    cancel: &AtomicBool,
    mut on_iteration: impl FnMut(u32),
) -> bool {
    let tris = &dome.triangles;
    let sample = fitted_sample(points, dome.vertex_count(), params.points_per_neuron);
    let points: &[DVec3] = &sample;
    let mut last: Vec<u32> = Vec::new();
    // The stage must never make the mesh intersect itself (on thin parts, such as a cow's
    // legs, points can pull one sheet through its neighbour). Every CHECK_EVERY iterations
    // and at the end, the vertices of intersecting triangles go back to where they were at
    // the last check (a few rounds); if that does not restore the starting count, the whole
    // mesh goes back and the stage ends there.
    let baseline = self_intersecting_pairs(weights, tris);
    let mut good = weights.to_vec();
    let cloud_tree = (params.attract > 0.0).then(|| cloud_tree(points));
    for it in 0..params.iterations {
        if cancel.load(Ordering::Relaxed) {
            return false;
        }
        let frac = if params.iterations > 1 {
            it as f64 / (params.iterations - 1) as f64
        } else {
            1.0
        };
        let smoothing = params.smoothing.0 + (params.smoothing.1 - params.smoothing.0) * frac;
        let normals = vertex_normals(weights, tris);
        let mut num = vec![DVec3::ZERO; weights.len()];
        let mut den = vec![0.0f64; weights.len()];
        let nearest = if it == 0 {
            closest_on_mesh(points, weights, tris)
        } else {
            walk_to_closest(dome, points, weights, &last)
        };
        last = nearest.iter().map(|&(t, _)| t).collect();
        for (&(t, q), p) in nearest.iter().zip(points) {
            if t == u32::MAX {
                continue;
            }
            let tri = tris[t as usize];
            let [a, b, c] = tri.map(|i| weights[i as usize]);
            let bary = project_barycentric(a, b, c, q)
                .map(|(l, _)| l.map(|x| x.clamp(0.0, 1.0)))
                .unwrap_or([1.0 / 3.0; 3]);
            for k in 0..3 {
                let v = tri[k] as usize;
                let weight = bary[k] * bary[k];
                num[v] += (*p - q) * weight;
                den[v] += weight;
            }
        }
        let old = weights.to_vec();
        // The shrink-wrap pull of each vertex (only when the term is on).
        let attract: Option<Vec<DVec3>> = cloud_tree.as_ref().map(|tree| {
            old.par_iter()
                .zip(normals.par_iter())
                .map(|(w, n)| {
                    tree.nearest_neighbor(&w.to_array())
                        .map_or(DVec3::ZERO, |q| {
                            *n * (DVec3::from_array(*q) - *w).dot(*n) * params.attract
                        })
                })
                .collect()
        });
        let pull = |v: usize| attract.as_ref().map_or(DVec3::ZERO, |a| a[v]);
        for v in 0..weights.len() {
            let ring = &dome.ring[v];
            let centroid = ring.iter().map(|&j| old[j as usize]).sum::<DVec3>() / ring.len() as f64;
            let to_centroid = centroid - old[v];
            let nv = normals[v];
            if den[v] > 1e-12 {
                let reach = reach(ring, &old, v);
                let data = (num[v] / den[v] * params.step + pull(v)).clamp_length_max(reach);
                let tangential = (to_centroid - to_centroid.dot(nv) * nv) * smoothing;
                weights[v] = old[v] + data + tangential;
            } else if params.attract > 0.0 {
                let reach = reach(ring, &old, v);
                let tangential = (to_centroid - to_centroid.dot(nv) * nv) * smoothing.max(0.2);
                weights[v] = old[v] + pull(v).clamp_length_max(reach) + tangential;
            } else {
                weights[v] = old[v] + to_centroid * smoothing.max(0.5);
            }
        }
        if !params.keep_creases {
            relieve_creases(dome, weights, None);
        } else if let Some(tree) = &cloud_tree {
            // Kept creases are the data's (a limb's tip); a fold whose vertex is off the data
            // is a spike, and goes (at f = 32: armadillo 167 folded edges → 136, mean distance
            // to the ground truth 0.127% → 0.111%; horse 93 → 70, 0.107% → 0.092%).
            relieve_creases(dome, weights, Some(tree));
        }
        if (it + 1) % CHECK_EVERY == 0 || it + 1 == params.iterations {
            let mut pairs = self_intersections(weights, tris);
            for _ in 0..4 {
                if pairs.len() <= baseline {
                    break;
                }
                for &(a, b) in &pairs {
                    for &v in tris[a as usize].iter().chain(&tris[b as usize]) {
                        weights[v as usize] = good[v as usize];
                    }
                }
                pairs = self_intersections(weights, tris);
            }
            if pairs.len() > baseline {
                weights.copy_from_slice(&good);
                on_iteration(params.iterations);
                return true;
            }
            good.copy_from_slice(weights);
        }
        on_iteration(it + 1);
    }
    true
}

/// The points the stage fits: all of them, or a seeded sample of `points_per_neuron · V`
/// (the tail of a shuffle, put back in the cloud's order so that neighbouring points stay
/// together).
pub fn fitted_points(
    points: &[DVec3],
    neurons: usize,
    points_per_neuron: u32,
) -> std::borrow::Cow<'_, [DVec3]> {
    let m = crate::engine::train::epoch_steps(points.len(), neurons, points_per_neuron);
    if m >= points.len() {
        return std::borrow::Cow::Borrowed(points);
    }
    let mut pick = crate::engine::train::epoch_visits(points.len(), REFINE_SAMPLE_SEED, 0, m);
    pick.sort_unstable();
    std::borrow::Cow::Owned(pick.iter().map(|&i| points[i as usize]).collect())
}

/// [`fitted_points`] of any [`Points`] (a cloud normalized as it is read, say), always as a
/// vector of its own: the same points in the same order.
pub fn fitted_sample<P: Points + ?Sized>(
    points: &P,
    neurons: usize,
    points_per_neuron: u32,
) -> Vec<DVec3> {
    let n = points.len();
    let m = crate::engine::train::epoch_steps(n, neurons, points_per_neuron);
    if m >= n {
        return (0..n).map(|i| points.point(i)).collect();
    }
    let mut pick = crate::engine::train::epoch_visits(n, REFINE_SAMPLE_SEED, 0, m);
    pick.sort_unstable();
    pick.iter().map(|&i| points.point(i as usize)).collect()
}

/// The seed of [`fitted_points`]' sample ("refine").
const REFINE_SAMPLE_SEED: u64 = 0x656e_6966_6572;

/// How far vertex `v` may move in one iteration: a third of its mean ring edge (a longer
/// step can carry it across a neighbour and fold the fan).
fn reach(ring: &[u32], w: &[DVec3], v: usize) -> f64 {
    ring.iter()
        .map(|&j| (w[j as usize] - w[v]).length())
        .sum::<f64>()
        / ring.len() as f64
        / 3.0
}

/// How often the stage checks that it has not made the mesh intersect itself.
const CHECK_EVERY: u32 = 10;

/// Closest point on the mesh for every point, found by walking from the triangle that was
/// closest at the previous iteration: move to the closest triangle among those sharing a
/// vertex with the current one until none is closer. The mesh moves little between
/// iterations, so this is the exact answer almost always and costs ~20 point-triangle tests
/// instead of a tree search; it is a heuristic used only by this stage (the reported fit is
/// always measured exactly, by [`closest_on_mesh`]).
fn walk_to_closest(
    dome: &Dome,
    points: &[DVec3],
    weights: &[DVec3],
    start: &[u32],
) -> Vec<(u32, DVec3)> {
    let tris = &dome.triangles;
    points
        .par_iter()
        .zip(start)
        .map(|(&p, &t0)| {
            if t0 == u32::MAX {
                return (t0, p);
            }
            let closest = |t: u32| {
                let [a, b, c] = tris[t as usize].map(|i| weights[i as usize]);
                let q = closest_point_on_triangle(a, b, c, p);
                ((q - p).length_squared(), q)
            };
            let (mut best_t, (mut best_d, mut best_q)) = (t0, closest(t0));
            // Each triangle is tested once a round (a triangle in the fans of two of the
            // current one's vertices is skipped at the second), and not again in the round
            // after: that round's current triangle shares a vertex with this one, and every
            // triangle on this one's vertices was tested here. Skipping cannot change the
            // answer: a skipped triangle lost to a best that has only improved since.
            let mut before: Option<[u32; 3]> = None;
            for _ in 0..64 {
                let current = best_t;
                let around = tris[current as usize];
                for (k, &v) in around.iter().enumerate() {
                    for &t in &dome.fans[v as usize] {
                        let tri = tris[t as usize];
                        if t == current
                            || around[..k].iter().any(|u| tri.contains(u))
                            || before.is_some_and(|b| b.iter().any(|u| tri.contains(u)))
                        {
                            continue;
                        }
                        let (d, q) = closest(t);
                        if d < best_d || (d == best_d && t < best_t) {
                            (best_t, best_d, best_q) = (t, d, q);
                        }
                    }
                }
                if best_t == current {
                    break;
                }
                before = Some(around);
            }
            (best_t, best_q)
        })
        .collect()
}

/// Smooths the four vertices around every edge whose two triangles' normals point more than
/// 90° apart. The data can pull a mesh into a V-groove sharper than its resolution can hold
/// (a lip line, a nostril); left alone, such a groove ends as a folded edge. With `off_data`,
/// only those of the four farther from every point of the tree than a quarter of their mean
/// ring edge: a crease on the data (a thin limb's tip) stays, a spike off it goes (a fifth
/// of the edge already retracts the horse's legs: worst distance 12% at f = 16; half of it
/// leaves more spikes: armadillo at f = 32, 145 folded edges against 136).
fn relieve_creases(dome: &Dome, weights: &mut [DVec3], off_data: Option<&RTree<[f64; 3]>>) {
    let tris = &dome.triangles;
    let normals: Vec<DVec3> = tris
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| weights[i as usize]);
            (b - a).cross(c - a).normalize_or_zero()
        })
        .collect();
    let mut sharp = vec![false; weights.len()];
    for (v, fan) in dome.fans.iter().enumerate() {
        for k in 0..fan.len() {
            let (t0, t1) = (fan[k] as usize, fan[(k + 1) % fan.len()] as usize);
            if normals[t0].dot(normals[t1]) < 0.0 {
                sharp[v] = true;
                for &i in tris[t0].iter().chain(&tris[t1]) {
                    sharp[i as usize] = true;
                }
            }
        }
    }
    if let Some(tree) = off_data {
        for (v, s) in sharp.iter_mut().enumerate() {
            if *s {
                let w = weights[v];
                let near = tree
                    .nearest_neighbor(&w.to_array())
                    .map_or(f64::INFINITY, |q| (DVec3::from_array(*q) - w).length());
                *s = near > 0.75 * reach(&dome.ring[v], weights, v);
            }
        }
    }
    let old = weights.to_vec();
    for (v, w) in weights.iter_mut().enumerate() {
        if sharp[v] {
            let ring = &dome.ring[v];
            let centroid = ring.iter().map(|&j| old[j as usize]).sum::<DVec3>() / ring.len() as f64;
            *w = old[v] + (centroid - old[v]) * 0.5;
        }
    }
}

/// An R*-tree over a cloud's points, for this stage's nearest-point queries on its
/// (bounded) sample; the measures use the leaner [`PointTree`].
fn cloud_tree(cloud: &[DVec3]) -> RTree<[f64; 3]> {
    RTree::bulk_load(cloud.iter().map(|p| p.to_array()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refinement_moves_a_too_small_sphere_onto_the_sampled_sphere() {
        let dome = Dome::new(6);
        let points: Vec<DVec3> = Dome::new(30).positions;
        let mut w: Vec<DVec3> = dome.positions.iter().map(|p| *p * 0.9).collect();
        let params = RefineParams {
            iterations: 10,
            step: 1.0,
            smoothing: (0.5, 0.5),
            attract: 0.0,
            points_per_neuron: 0,
            keep_creases: false,
        };
        assert!(refine(
            &dome,
            &points,
            &mut w,
            &params,
            &AtomicBool::new(false),
            |_| {}
        ));
        let worst = w
            .iter()
            .map(|p| (p.length() - 1.0).abs())
            .fold(0.0, f64::max);
        // Flat triangles through a unit sphere: vertices settle slightly outside, by less than
        // the triangles' sagitta (edge ≈ 0.19 ⇒ sagitta ≈ edge²/8 ≈ 0.0045).
        assert!(worst < 0.006, "worst radial error {worst}");
    }

    /// A mesh already on its data, with one vertex pushed through the far side of its fan
    /// (its triangles fold over): without smoothing nothing else moves it, so the folded
    /// vertex stays exactly where it is with `keep_creases` and is relaxed toward its ring
    /// without.
    #[test]
    fn kept_creases_are_left_where_the_data_holds_them() {
        let dome = Dome::new(4);
        let mut start = dome.positions.clone();
        start[7] = -0.2 * start[7];
        let points = start.clone();
        let run = |keep_creases: bool| {
            let mut w = start.clone();
            let params = RefineParams {
                iterations: 3,
                step: 1.0,
                smoothing: (0.0, 0.0),
                attract: 0.0,
                points_per_neuron: 0,
                keep_creases,
            };
            refine(
                &dome,
                &points,
                &mut w,
                &params,
                &AtomicBool::new(false),
                |_| {},
            );
            w
        };
        let kept = run(true);
        assert_eq!(kept[7], start[7]);
        let relieved = run(false);
        assert!(
            (relieved[7] - start[7]).length() > 0.1,
            "the folded vertex was not relaxed: {:?}",
            relieved[7]
        );
    }

    #[test]
    fn with_the_shrink_wrap_a_kept_crease_on_the_data_stays_and_a_spike_off_it_goes() {
        let dome = Dome::new(4);
        let mut start = dome.positions.clone();
        start[7] = -0.2 * start[7];
        let run = |points: &[DVec3]| {
            let mut w = start.clone();
            let params = RefineParams {
                iterations: 1,
                step: 1.0,
                smoothing: (0.0, 0.0),
                // Only to give the stage its tree of the points.
                attract: 1e-9,
                points_per_neuron: 0,
                keep_creases: true,
            };
            refine(
                &dome,
                points,
                &mut w,
                &params,
                &AtomicBool::new(false),
                |_| {},
            );
            w
        };
        // The folded vertex is a point of the data: a crease the data holds.
        let on_data = run(&start);
        assert!((on_data[7] - start[7]).length() < 1e-6, "{:?}", on_data[7]);
        // No point near it: a spike, relaxed toward its ring (about 0.6 from where it was).
        let without: Vec<DVec3> = start
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != 7)
            .map(|(_, p)| *p)
            .collect();
        let off_data = run(&without);
        assert!(
            (off_data[7] - start[7]).length() > 0.3,
            "the spike was not relaxed: {:?}",
            off_data[7]
        );
    }

    #[test]
    fn vertices_without_data_are_smoothed_not_left_behind() {
        let dome = Dome::new(5);
        // Only the upper hemisphere is sampled.
        let points: Vec<DVec3> = Dome::new(25)
            .positions
            .into_iter()
            .filter(|p| p.z > 0.2)
            .collect();
        let mut w = dome.positions.clone();
        let params = RefineParams {
            iterations: 5,
            step: 1.0,
            smoothing: (0.5, 0.5),
            attract: 0.0,
            points_per_neuron: 0,
            keep_creases: false,
        };
        refine(
            &dome,
            &points,
            &mut w,
            &params,
            &AtomicBool::new(false),
            |_| {},
        );
        assert!(w.iter().all(|p| p.is_finite()));
        assert!(w.iter().all(|p| p.length() < 1.1));
    }

    #[test]
    fn the_fitted_sample_is_a_seeded_subset_in_cloud_order_or_the_whole_cloud() {
        let points: Vec<DVec3> = (0..5000).map(|i| DVec3::new(i as f64, 0.0, 0.0)).collect();
        // 0 per neuron, or a budget at least the cloud: the cloud itself.
        assert_eq!(fitted_points(&points, 42, 0).len(), 5000);
        assert!(matches!(
            fitted_points(&points, 42, 200),
            std::borrow::Cow::Borrowed(_)
        ));
        let a = fitted_points(&points, 42, 10);
        assert_eq!(a.len(), 420);
        assert_eq!(a, fitted_points(&points, 42, 10));
        // The same points through the generic form, of the slice and of a normalized view.
        assert_eq!(fitted_sample(&points, 42, 10), a.to_vec());
        assert_eq!(fitted_sample(&points, 42, 200), points);
        let t = crate::engine::cloud::normalize::Normalization::of(&points);
        let lazy = crate::engine::cloud::normalize::NormalizedCloud::new(&points, t);
        assert_eq!(
            fitted_sample(&lazy, 42, 10),
            fitted_points(&t.normalize_all(&points), 42, 10).to_vec()
        );
        // Distinct points of the cloud, in increasing order, spread over all of it.
        assert!(a.windows(2).all(|w| w[0].x < w[1].x));
        assert!(a.iter().all(|p| p.x.fract() == 0.0 && p.x < 5000.0));
        assert!(a[0].x < 100.0 && a[a.len() - 1].x > 4900.0);
    }
}
