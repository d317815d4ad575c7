//! The remeshing stage (SPEC §3.9): the trained dome remeshed with free connectivity, each
//! vertex's sphere point carried along, so that the default mesh can put its vertices where
//! the surface needs them (the ends of limbs, cavities) instead of where the dome's fixed
//! triangles leave them.
//!
//! In the family of Botsch and Kobbelt 2004 ("A remeshing approach to multiresolution
//! modeling"), a few iterations of, in normalized coordinates:
//! 1. a target edge length per vertex ([`sizing`]): uniform, scaled so that the mesh ends at
//!    the job's vertex budget, and shorter where input points are uncovered (far from the mesh:
//!    the part of a limb the dome did not reach), which sends vertices there;
//! 2. splits of edges longer than 4/3 of their target (the new sphere point is the
//!    normalized great-arc midpoint);
//! 3. collapses of edges shorter than 4/5 of theirs (link condition; no new edge too long; no
//!    3D triangle turned over);
//! 4. flips toward valence 6, and toward larger angles where the surface is flat there;
//! 5. tangential relaxation in 3D;
//! 6. the data term: every sampled input point pulls the closest point of the mesh to itself
//!    (as the refine stage does), each vertex's move limited to half its ring's mean edge.
//!
//! Every operation that changes connectivity is refused where a new spherical triangle would
//! not be positive, by an exact `orient3d` ([`mesh::RemeshMesh`]), so the piecewise-linear map
//! from the sphere stays a bijection whatever the 3D positions do. An iteration that leaves
//! more self-intersecting triangle pairs than it found is undone and tried again with half the
//! data step; after a few in a row the stage stops there. The report says how often that
//! happened. Folded edges (neighbouring normals more than 120° apart) are relieved where they
//! appear; what remains the measures count.
//!
//! The last step sets the vertex count to the budget exactly (splitting the longest or
//! collapsing the shortest edges), then relaxes and fits once more without changing it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use glam::DVec3;
use rayon::prelude::*;
use rstar::RTree;
use serde::{Deserialize, Serialize};

use crate::engine::cloud::normalize::Points;
use crate::engine::dome::Dome;
use crate::engine::geom::intersect::self_intersecting_pairs;
use crate::engine::geom::mesh::vertex_normals;
use crate::engine::geom::triangle::{project_barycentric, triangle_angles};
use crate::engine::geom::triangle_tree::closest_on_mesh;

pub mod mesh;
pub mod sizing;

use mesh::{prev, solid_angle, RemeshMesh, NONE};

/// How many times in a row an iteration that added flaws is tried again, with half the step.
const RETRIES: u32 = 3;

/// How far the data term may move a vertex in one iteration, in mean ring edges.
const REACH: f64 = 0.5;

/// The stage's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RemeshParams {
    /// Iterations of split, collapse, flip, relax and fit (0 = stage off).
    pub iterations: u32,
    /// Fraction of the way to the ring's centroid, in the tangent plane, per iteration.
    pub relax: f64,
    /// An input point farther from the mesh than this many sample spacings is uncovered; the
    /// vertices of its nearest triangle get the shorter target length.
    pub uncovered_spacings: f64,
    /// The target edge length where points are uncovered, as a fraction of the uniform one.
    pub uncovered_scale: f64,
    /// The stage fits a seeded sample of at most this many points per vertex of the budget.
    pub points_per_vertex: u32,
    /// The vertex budget: 0 for the dome's own count (`10 f² + 2`). Not serialized when 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub target_vertices: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl RemeshParams {
    pub const DEFAULT: RemeshParams = RemeshParams {
        iterations: 16,
        relax: 0.5,
        uncovered_spacings: 2.0,
        uncovered_scale: 0.5,
        points_per_vertex: 10,
        target_vertices: 0,
    };

    /// The vertex count the stage ends at on a dome of `dome_vertices` vertices.
    pub fn budget(&self, dome_vertices: usize) -> usize {
        if self.target_vertices > 0 {
            self.target_vertices
        } else {
            dome_vertices
        }
    }
}

/// Operations the stage refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Refused {
    /// A new spherical triangle would not have been positive (the map's bijection).
    pub sphere: u64,
    /// The link condition failed (a collapse would have pinched the mesh).
    pub link: u64,
    /// A 3D triangle would have turned over or become degenerate.
    pub normal: u64,
    /// A collapse would have made an edge too long.
    pub length: u64,
}

/// What the stage did (`report.json`'s `remesh`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RemeshReport {
    pub iterations: u32,
    pub splits: u64,
    pub collapses: u64,
    pub flips: u64,
    pub refused: Refused,
    /// Iterations undone because they left more self-intersecting pairs.
    pub undone: u32,
    pub vertices: usize,
    pub faces: usize,
    /// The vertex budget the stage aimed at.
    pub target_vertices: usize,
    /// Edge lengths, relative to their mean: the coefficient of variation and the 5th and
    /// 95th percentiles.
    pub edge_length_cv: f64,
    pub edge_length_p5_rel: f64,
    pub edge_length_p95_rel: f64,
    /// `|Σ spherical areas − 4π|`: 0 up to rounding for an embedding.
    pub sphere_area_error: f64,
    pub time_s: f64,
}

/// The remeshed surface: positions (normalized coordinates), sphere points, triangles.
#[derive(Debug, Clone)]
pub struct Remeshed {
    pub positions: Vec<DVec3>,
    pub sphere: Vec<DVec3>,
    pub triangles: Vec<[u32; 3]>,
    pub report: RemeshReport,
}

/// Runs the stage on the trained dome (`weights`, normalized) against the normalized cloud.
/// `target` is the vertex budget. `None` when cancelled.
pub fn remesh<P: Points + ?Sized>(
    dome: &Dome,
    weights: &[DVec3],
    points: &P,
    params: &RemeshParams,
    target: usize,
    cancel: &AtomicBool,
) -> Option<Remeshed> {
    let began = Instant::now();
    let sample = crate::engine::refine::fitted_sample(points, target, params.points_per_vertex);
    let mut m = RemeshMesh::new(weights.to_vec(), dome.positions.clone(), &dome.triangles)
        .expect("the dome is a closed manifold");
    let mut report = RemeshReport {
        target_vertices: target,
        ..RemeshReport::default()
    };
    let spacing = crate::engine::cloud::topology::sample_spacing(&sample);
    let cloud = RTree::bulk_load(sample.iter().map(|p| p.to_array()).collect());
    let mut uncovered = vec![false; m.vertex_slots()];
    let mut scale = 1.0;
    let far = spacing * params.uncovered_spacings;
    // The last state without more flaws than the dome came with, and what it was measured at.
    let mut good = (m.clone(), uncovered.clone(), scale);
    let mut good_flaws = flaws(&m);
    // An iteration that adds flaws is undone and tried again with half the data step (at most
    // `RETRIES` times in a row); a good one doubles the step back toward 1.
    let (mut step, mut retries) = (1.0, 0);
    let mut tries = 0;
    while report.iterations < params.iterations && tries < 4 * params.iterations {
        tries += 1;
        if cancel.load(Ordering::Relaxed) {
            return None;
        }
        let h = sizing::target_lengths(&m, target, scale, &uncovered, params.uncovered_scale);
        split_long(&mut m, &h, &mut report);
        let h = sizing::target_lengths(&m, target, scale, &uncovered, params.uncovered_scale);
        collapse_short(&mut m, &h, &mut report);
        flip_toward_regular(&mut m, &mut report);
        relax(&mut m, params.relax);
        uncovered = fit_to_data(&mut m, &sample, &cloud, far, step);
        relieve_folds(&mut m);
        // The budget: the uniform length follows the vertex count.
        scale *= (m.vertex_count() as f64 / target as f64)
            .sqrt()
            .clamp(0.8, 1.25);
        let bad = flaws(&m);
        // Self-intersections are never traded; a folded edge is relieved where it appears and
        // counted by the measures (undoing a whole iteration for one fold at a limb's tip
        // stopped the stage after 4 of 8 iterations on the armadillo, its worst distance to
        // the ground truth 5.9% of the diagonal instead of 3.9%).
        if bad.0 > good_flaws.0 {
            (m, uncovered, scale) = good.clone();
            report.undone += 1;
            retries += 1;
            if retries > RETRIES {
                break;
            }
            step *= 0.5;
            continue;
        }
        report.iterations += 1;
        retries = 0;
        step = (step * 2.0).min(1.0);
        good = (m.clone(), uncovered.clone(), scale);
        good_flaws = bad;
    }
    if cancel.load(Ordering::Relaxed) {
        return None;
    }
    if report.iterations > 0 {
        set_count(&mut m, target, &mut report);
        let counted = m.clone();
        for _ in 0..2 {
            flip_toward_regular(&mut m, &mut report);
            relax(&mut m, params.relax);
            fit_to_data(&mut m, &sample, &cloud, far, 1.0);
            relieve_folds(&mut m);
        }
        let bad = flaws(&m);
        if bad.0 > good_flaws.0 {
            // Keep the count: only the last relaxation and fit are given up.
            m = counted;
            report.undone += 1;
        }
    }
    let (positions, sphere, triangles) = m.compact();
    finish_report(&mut report, &positions, &sphere, &triangles);
    report.time_s = began.elapsed().as_secs_f64();
    Some(Remeshed {
        positions,
        sphere,
        triangles,
        report,
    })
}

/// The edges whose two triangles' normals are more than 120° apart (as the measures count
/// folded edges).
fn folded_edges(m: &RemeshMesh) -> Vec<u32> {
    let face_normal = |f: u32| {
        let [a, b, c] = m.face(f).map(|v| m.pos[v as usize]);
        normal(a, b, c).normalize_or_zero()
    };
    m.edges()
        .filter(|&e| face_normal(e / 3).dot(face_normal(m.opp(e) / 3)) < -0.5)
        .collect()
}

/// Self-intersecting pairs and folded edges of the mesh as it stands.
fn flaws(m: &RemeshMesh) -> (usize, usize) {
    // The arrays' own numbering: removed vertices are in no triangle, so nothing to compact.
    (
        self_intersecting_pairs(&m.pos, &m.triangles()),
        folded_edges(m).len(),
    )
}

/// Moves the four vertices around each folded edge half way to their rings' centroids (in
/// space, not only in the tangent plane), a few rounds while folds remain: a fold the data
/// term or the relaxation made at a concave corner opens up; one the data holds (a thin
/// limb's tip) comes back at the next fit.
fn relieve_folds(m: &mut RemeshMesh) {
    for _ in 0..3 {
        let folded = folded_edges(m);
        if folded.is_empty() {
            return;
        }
        let mut verts: Vec<u32> = folded
            .iter()
            .flat_map(|&e| {
                let o = m.opp(e);
                [m.from(e), m.to(e), m.from(prev(e)), m.from(prev(o))]
            })
            .collect();
        verts.sort_unstable();
        verts.dedup();
        let old = m.pos.clone();
        for v in verts {
            m.pos[v as usize] = 0.5 * (old[v as usize] + ring_mean(m, &old, v));
        }
    }
}

/// Whether half-edge `e`, listed as `a → b` before other operations ran, still is.
fn still(m: &RemeshMesh, e: u32, a: u32, b: u32) -> bool {
    m.is_live_face(e / 3) && m.from(e) == a && m.to(e) == b
}

/// Splits `e` at its midpoint, the new sphere point the normalized great-arc midpoint.
fn split_at_midpoint(m: &mut RemeshMesh, e: u32) -> bool {
    let (a, b) = (m.from(e) as usize, m.to(e) as usize);
    let p = 0.5 * (m.pos[a] + m.pos[b]);
    let u = (m.sph[a] + m.sph[b]).normalize();
    m.split(e, p, u).is_some()
}

/// The mean of `pos` over `v`'s neighbours.
fn ring_mean(m: &RemeshMesh, pos: &[DVec3], v: u32) -> DVec3 {
    let (mut sum, mut k) = (DVec3::ZERO, 0);
    for x in m.neighbours(v) {
        sum += pos[x as usize];
        k += 1;
    }
    sum / k as f64
}

fn len(m: &RemeshMesh, h: u32) -> f64 {
    (m.pos[m.to(h) as usize] - m.pos[m.from(h) as usize]).length()
}

fn target_of(h: &[f64], a: u32, b: u32) -> f64 {
    0.5 * (h[a as usize] + h[b as usize])
}

/// Splits every edge longer than 4/3 of its target, longest first.
fn split_long(m: &mut RemeshMesh, h: &[f64], report: &mut RemeshReport) {
    let mut long: Vec<(f64, u32, u32, u32)> = m
        .edges()
        .filter_map(|e| {
            let (a, b) = (m.from(e), m.to(e));
            let l = len(m, e);
            (l > 4.0 / 3.0 * target_of(h, a, b)).then_some((l, e, a, b))
        })
        .collect();
    long.sort_by(|x, y| y.0.total_cmp(&x.0));
    for (_, e, a, b) in long {
        if !still(m, e, a, b) {
            continue;
        }
        if split_at_midpoint(m, e) {
            report.splits += 1;
        } else {
            report.refused.sphere += 1;
        }
    }
}

fn normal(a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    (b - a).cross(c - a)
}

/// Collapses every edge shorter than 4/5 of its target, shortest first, into the endpoint
/// whose fan stays better (`a → b` removes `a`, `b` stays where it is).
fn collapse_short(m: &mut RemeshMesh, h: &[f64], report: &mut RemeshReport) {
    let mut short: Vec<(f64, u32, u32, u32)> = m
        .edges()
        .filter_map(|e| {
            let (a, b) = (m.from(e), m.to(e));
            let l = len(m, e);
            (l < 0.8 * target_of(h, a, b)).then_some((l, e, a, b))
        })
        .collect();
    short.sort_by(|x, y| x.0.total_cmp(&y.0));
    for (_, e, a, b) in short {
        if !still(m, e, a, b) {
            continue;
        }
        // Remove the endpoint of lower valence first (its removal evens out valences), and
        // try the other way if that is refused.
        let order = if m.valence(a) <= m.valence(b) {
            [e, m.opp(e)]
        } else {
            [m.opp(e), e]
        };
        let mut last = None;
        for g in order {
            match try_collapse(m, g, h) {
                Ok(()) => {
                    report.collapses += 1;
                    last = None;
                    break;
                }
                Err(why) => last = Some(why),
            }
        }
        match last {
            Some(Why::Sphere) => report.refused.sphere += 1,
            Some(Why::Link) => report.refused.link += 1,
            Some(Why::Normal) => report.refused.normal += 1,
            Some(Why::Length) => report.refused.length += 1,
            None => {}
        }
    }
}

enum Why {
    Sphere,
    Link,
    Normal,
    Length,
}

/// Collapses `g` (`a → b`) if the link condition holds, no edge of `b`'s new fan is longer
/// than 4/3 of its target, and no triangle of it turns over (its normal stays within 60° of
/// the one it replaces and it keeps some area).
fn try_collapse(m: &mut RemeshMesh, g: u32, h: &[f64]) -> Result<(), Why> {
    if !m.link_condition(g) {
        return Err(Why::Link);
    }
    let (a, b) = (m.from(g), m.to(g));
    let pb = m.pos[b as usize];
    for k in m.outgoing(a) {
        let x = m.to(k);
        if x != b && (m.pos[x as usize] - pb).length() > 4.0 / 3.0 * target_of(h, b, x) {
            return Err(Why::Length);
        }
    }
    let (f0, f1) = (g / 3, m.opp(g) / 3);
    for k in m.outgoing(a) {
        if k / 3 == f0 || k / 3 == f1 {
            continue;
        }
        let (x, y) = (m.to(k), m.from(prev(k)));
        let (px, py) = (m.pos[x as usize], m.pos[y as usize]);
        let old = normal(m.pos[a as usize], px, py);
        let new = normal(pb, px, py);
        let (lo, ln) = (old.length(), new.length());
        if !(ln > 1e-6 * lo.max(1e-300)) || old.dot(new) < 0.5 * lo * ln {
            return Err(Why::Normal);
        }
    }
    if m.collapse(g, pb, m.sph[b as usize]) {
        Ok(())
    } else {
        Err(Why::Sphere)
    }
}

/// The smallest angle of triangle `(a, b, c)`.
fn min_angle(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    triangle_angles(a, b, c)
        .into_iter()
        .fold(f64::INFINITY, f64::min)
}

/// Flips every edge whose flip brings the four valences closer to 6 without making the
/// smallest angle worse than 20° (or than it was), and every edge of a flat enough region whose
/// flip raises its smallest angle (the Delaunay flip), neither turning a 3D triangle over.
fn flip_toward_regular(m: &mut RemeshMesh, report: &mut RemeshReport) {
    let edges: Vec<u32> = m.edges().collect();
    for e in edges {
        if !m.is_live_face(e / 3) {
            continue;
        }
        let o = m.opp(e);
        let (a, b) = (m.from(e), m.to(e));
        let (c, d) = (m.from(prev(e)), m.from(prev(o)));
        if c == d {
            continue;
        }
        let [pa, pb, pc, pd] = [a, b, c, d].map(|v| m.pos[v as usize]);
        let (n0, n1) = (normal(pa, pb, pc), normal(pb, pa, pd));
        let (m0, m1) = (normal(pa, pd, pc), normal(pb, pc, pd));
        let (l0, l1, k0, k1) = (n0.length(), n1.length(), m0.length(), m1.length());
        if !(k0 > 1e-12 * l0.max(l1) && k1 > 1e-12 * l0.max(l1)) {
            continue;
        }
        // The new pair must face the way the old pair did, and each other.
        let old = n0 / l0.max(1e-300) + n1 / l1.max(1e-300);
        let agree = |n: DVec3, l: f64| n.dot(old) > 0.5 * l * old.length();
        if !(agree(m0, k0) && agree(m1, k1) && m0.dot(m1) > 0.5 * k0 * k1) {
            continue;
        }
        let val = |v: u32| m.valence(v) as i64;
        let dev = |x: i64| (x - 6).abs();
        let (va, vb, vc, vd) = (val(a), val(b), val(c), val(d));
        let before = dev(va) + dev(vb) + dev(vc) + dev(vd);
        let after = dev(va - 1) + dev(vb - 1) + dev(vc + 1) + dev(vd + 1);
        let old_min = min_angle(pa, pb, pc).min(min_angle(pb, pa, pd));
        let new_min = min_angle(pa, pd, pc).min(min_angle(pb, pc, pd));
        let flat = n0.dot(n1) > 0.9 * l0 * l1;
        let by_valence = after < before && new_min >= old_min.min(20f64.to_radians());
        let by_angle = flat && after <= before + 2 && new_min > old_min * 1.2 + 1e-9;
        if !(by_valence || by_angle) {
            continue;
        }
        if m.flip(e) {
            report.flips += 1;
        } else {
            report.refused.sphere += 1;
        }
    }
}

/// Each live vertex moves `relax` of the way to its ring's centroid, within its tangent plane.
fn relax(m: &mut RemeshMesh, relax: f64) {
    let tris = m.triangles();
    let normals = vertex_normals(&m.pos, &tris);
    let moved: Vec<DVec3> = (0..m.vertex_slots() as u32)
        .into_par_iter()
        .map(|v| {
            let p = m.pos[v as usize];
            if !m.is_live_vertex(v) {
                return p;
            }
            let d = ring_mean(m, &m.pos, v) - p;
            let n = normals[v as usize];
            p + (d - d.dot(n) * n) * relax
        })
        .collect();
    let old = std::mem::replace(&mut m.pos, moved);
    keep_faces_facing(m, &old);
}

/// After vertices moved from `old`: every triangle whose normal turned by more than 90° gets
/// its three vertices back (a few rounds, since a vertex put back can turn a neighbour).
fn keep_faces_facing(m: &mut RemeshMesh, old: &[DVec3]) {
    for _ in 0..4 {
        let back: Vec<u32> = (0..m.face_slots() as u32)
            .into_par_iter()
            .filter(|&f| m.is_live_face(f))
            .filter(|&f| {
                let [a, b, c] = m.face(f);
                let now = normal(m.pos[a as usize], m.pos[b as usize], m.pos[c as usize]);
                let was = normal(old[a as usize], old[b as usize], old[c as usize]);
                now.dot(was) <= 0.0
            })
            .collect();
        if back.is_empty() {
            return;
        }
        for f in back {
            for v in m.face(f) {
                m.pos[v as usize] = old[v as usize];
            }
        }
    }
}

/// The data term: each sampled point pulls the closest point of the mesh onto itself (the
/// refine stage's weighted mean residual); a vertex no point chose goes half way to its
/// nearest point. Each move is at most [`REACH`] of the vertex's mean ring edge, times
/// `step`, and a triangle turned over puts its vertices back. Returns, per vertex slot,
/// whether a point farther than `far` is nearest to one of its triangles (uncovered data).
fn fit_to_data(
    m: &mut RemeshMesh,
    sample: &[DVec3],
    cloud: &RTree<[f64; 3]>,
    far: f64,
    step: f64,
) -> Vec<bool> {
    let tris = m.triangles();
    let nearest = closest_on_mesh(sample, &m.pos, &tris);
    let n = m.vertex_slots();
    let mut num = vec![DVec3::ZERO; n];
    let mut den = vec![0.0f64; n];
    let mut uncovered = vec![false; n];
    for (&(t, q), p) in nearest.iter().zip(sample) {
        if t == NONE {
            continue;
        }
        let tri = tris[t as usize];
        let [a, b, c] = tri.map(|i| m.pos[i as usize]);
        let bary = project_barycentric(a, b, c, q)
            .map(|(l, _)| l.map(|x| x.clamp(0.0, 1.0)))
            .unwrap_or([1.0 / 3.0; 3]);
        let d = (*p - q).length();
        let off = d > far;
        // An uncovered point pulls harder, by its distance in units of `far` squared (at most
        // 25 times): a vertex at the end of a limb it has not reached sees mostly covered
        // points around it, whose zero residuals would otherwise hold it back.
        let boost = (d / far).clamp(1.0, 5.0).powi(2);
        for k in 0..3 {
            let v = tri[k] as usize;
            let w = bary[k] * bary[k] * boost;
            num[v] += (*p - q) * w;
            den[v] += w;
            uncovered[v] |= off;
        }
    }
    let old = m.pos.clone();
    for v in 0..n as u32 {
        if !m.is_live_vertex(v) {
            continue;
        }
        let (mut sum, mut k) = (0.0, 0);
        for x in m.neighbours(v) {
            sum += (old[x as usize] - old[v as usize]).length();
            k += 1;
        }
        let reach = sum / k as f64 * REACH;
        let d = if den[v as usize] > 1e-12 {
            num[v as usize] / den[v as usize]
        } else {
            // No point chose this vertex (it is left behind, or spans a gap in the data):
            // half way to its nearest point.
            cloud
                .nearest_neighbor(&old[v as usize].to_array())
                .map_or(DVec3::ZERO, |q| {
                    0.5 * (DVec3::from_array(*q) - old[v as usize])
                })
        };
        m.pos[v as usize] = old[v as usize] + d.clamp_length_max(reach) * step;
    }
    keep_faces_facing(m, &old);
    uncovered
}

/// Splits the longest or collapses the shortest edges until the mesh has `target` vertices
/// (or no operation is left that the checks allow).
fn set_count(m: &mut RemeshMesh, target: usize, report: &mut RemeshReport) {
    for _ in 0..64 {
        let count = m.vertex_count();
        if count == target {
            return;
        }
        let mut edges: Vec<(f64, u32, u32, u32)> = m
            .edges()
            .map(|e| (len(m, e), e, m.from(e), m.to(e)))
            .collect();
        if count < target {
            edges.sort_by(|x, y| y.0.total_cmp(&x.0));
            let want = target - count;
            let mut done = 0;
            for (_, e, a, b) in edges {
                if done == want {
                    break;
                }
                if !still(m, e, a, b) {
                    continue;
                }
                if split_at_midpoint(m, e) {
                    report.splits += 1;
                    done += 1;
                }
            }
        } else {
            edges.sort_by(|x, y| x.0.total_cmp(&y.0));
            let want = count - target;
            let mut done = 0;
            // No length limit here: the count decides.
            let h = vec![f64::INFINITY; m.vertex_slots()];
            for (_, e, a, b) in edges {
                if done == want {
                    break;
                }
                if !still(m, e, a, b) {
                    continue;
                }
                if try_collapse(m, e, &h).is_ok() || try_collapse(m, m.opp(e), &h).is_ok() {
                    report.collapses += 1;
                    done += 1;
                }
            }
        }
    }
}

fn finish_report(r: &mut RemeshReport, pos: &[DVec3], sph: &[DVec3], tris: &[[u32; 3]]) {
    r.vertices = pos.len();
    r.faces = tris.len();
    let mut lens: Vec<f64> = tris
        .iter()
        .flat_map(|t| (0..3).map(move |k| (t[k], t[(k + 1) % 3])))
        .filter(|(a, b)| a < b)
        .map(|(a, b)| (pos[b as usize] - pos[a as usize]).length())
        .collect();
    lens.sort_by(f64::total_cmp);
    let n = lens.len().max(1) as f64;
    let mean = lens.iter().sum::<f64>() / n;
    let var = lens.iter().map(|l| (l - mean) * (l - mean)).sum::<f64>() / n;
    let rank =
        |q: f64| lens.get(((q * lens.len() as f64) as usize).min(lens.len().saturating_sub(1)));
    r.edge_length_cv = var.sqrt() / mean.max(1e-300);
    r.edge_length_p5_rel = rank(0.05).copied().unwrap_or(0.0) / mean.max(1e-300);
    r.edge_length_p95_rel = rank(0.95).copied().unwrap_or(0.0) / mean.max(1e-300);
    let total: f64 = tris
        .iter()
        .map(|t| solid_angle(sph[t[0] as usize], sph[t[1] as usize], sph[t[2] as usize]))
        .sum();
    r.sphere_area_error = (total - 4.0 * std::f64::consts::PI).abs();
}

#[cfg(test)]
mod tests;
