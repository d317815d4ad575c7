use std::sync::atomic::AtomicBool;

use glam::DVec3;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::mesh::{orient, solid_angle, RemeshMesh};
use super::*;
use crate::engine::dome::Dome;

fn dome_mesh(f: u32) -> RemeshMesh {
    let d = Dome::new(f);
    RemeshMesh::new(d.positions.clone(), d.positions.clone(), &d.triangles).unwrap()
}

/// How many of the mesh's spherical triangles hold direction `q` (by the three plane sides,
/// not by the orientation code under test): exactly one for every `q` off the edges when the
/// triangulation is an embedding of the sphere.
fn covering(sph: &[DVec3], tris: &[[u32; 3]], q: DVec3) -> usize {
    tris.iter()
        .filter(|t| {
            let [a, b, c] = t.map(|v| sph[v as usize]);
            a.cross(b).dot(q) > 0.0 && b.cross(c).dot(q) > 0.0 && c.cross(a).dot(q) > 0.0
        })
        .count()
}

fn random_unit(rng: &mut ChaCha8Rng) -> DVec3 {
    loop {
        let v = DVec3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        if v.length() > 0.1 && v.length() < 1.0 {
            return v.normalize();
        }
    }
}

#[test]
fn the_dome_is_taken_in_and_passes_its_own_check() {
    let m = dome_mesh(4);
    assert_eq!(m.vertex_count(), 162);
    assert_eq!(m.face_count(), 320);
    m.check().unwrap();
    assert!(m.valence(0) == 5 && m.valence(100) == 6);
}

#[test]
fn an_open_or_pinched_mesh_is_refused() {
    let d = Dome::new(2);
    let mut tris = d.triangles.clone();
    tris.pop();
    assert!(matches!(
        RemeshMesh::new(d.positions.clone(), d.positions.clone(), &tris),
        Err(mesh::MeshError::NotManifold(..))
    ));
    let mut tris = d.triangles.clone();
    tris[0].swap(1, 2);
    assert!(RemeshMesh::new(d.positions.clone(), d.positions.clone(), &tris).is_err());
}

#[test]
fn a_split_into_a_folded_spherical_triangle_is_refused_and_changes_nothing() {
    let mut m = dome_mesh(3);
    let e = m.edges().next().unwrap();
    let (a, b) = (m.from(e), m.to(e));
    // The antipode of the midpoint lies on the far side of the sphere: every new triangle
    // through it is negative.
    let far = -(m.sph[a as usize] + m.sph[b as usize]).normalize();
    let before = m.triangles();
    assert!(m.split(e, DVec3::ZERO, far).is_none());
    assert_eq!(m.triangles(), before);
    m.check().unwrap();
}

#[test]
fn a_collapse_that_folds_the_sphere_is_refused() {
    let mut m = dome_mesh(3);
    let e = m.edges().find(|&e| m.link_condition(e)).unwrap();
    let b = m.to(e);
    // Moving the kept vertex to its antipode turns its whole fan over.
    let far = -m.sph[b as usize];
    assert!(!m.collapse(e, m.pos[b as usize], far));
    m.check().unwrap();
    assert_eq!(m.vertex_count(), 92);
}

/// One random operation on a random edge.
fn random_op(m: &mut RemeshMesh, rng: &mut ChaCha8Rng, jitter: f64) {
    let edges: Vec<u32> = m.edges().collect();
    let e = edges[rng.gen_range(0..edges.len())];
    let (a, b) = (m.from(e), m.to(e));
    let (ua, ub) = (m.sph[a as usize], m.sph[b as usize]);
    match rng.gen_range(0..3) {
        0 => {
            // Off the arc's midpoint by up to `jitter` of the edge: sometimes folds.
            let t: f64 = rng.gen_range(0.0..1.0);
            let off = random_unit(rng) * jitter * (ua - ub).length();
            let u = (ua * (1.0 - t) + ub * t + off).normalize();
            m.split(e, (m.pos[a as usize] + m.pos[b as usize]) * 0.5, u);
        }
        1 => {
            let t: f64 = rng.gen_range(0.0..1.0);
            let u = (ua * (1.0 - t) + ub * t).normalize();
            m.collapse(e, m.pos[b as usize], u);
        }
        _ => {
            m.flip(e);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Any sequence of splits, collapses and flips, accepted or refused, leaves the spherical
    /// triangulation an embedding: the mesh's own check passes, the solid angles add up to 4π,
    /// and random directions each fall in exactly one spherical triangle.
    #[test]
    fn random_operations_keep_the_sphere_map_an_embedding(
        seed in any::<u64>(), f in 2u32..6, ops in 50usize..400, jitter in 0.0f64..2.0
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut m = dome_mesh(f);
        for _ in 0..ops {
            random_op(&mut m, &mut rng, jitter);
        }
        prop_assert!(m.check().is_ok(), "{:?}", m.check());
        let (_, sph, tris) = m.compact();
        let total: f64 = tris
            .iter()
            .map(|t| solid_angle(sph[t[0] as usize], sph[t[1] as usize], sph[t[2] as usize]))
            .sum();
        prop_assert!((total - 4.0 * std::f64::consts::PI).abs() < 1e-9, "{}", total);
        for _ in 0..200 {
            let q = random_unit(&mut rng);
            prop_assert_eq!(covering(&sph, &tris, q), 1);
        }
        prop_assert_eq!(sph.len() as i64 - 3 * tris.len() as i64 / 2 + tris.len() as i64, 2);
    }
}

#[test]
fn the_orientation_is_exact_where_plain_arithmetic_cannot_tell() {
    // Three points on one great circle (the plane through the origin): exactly 0, where the
    // naive triple product of the rounded vectors need not be.
    let a = DVec3::new(1.0, 0.0, 0.0);
    let b = DVec3::new(0.1, 0.3, 0.0).normalize();
    let c = DVec3::new(-0.7, 0.2, 0.0).normalize();
    assert_eq!(orient(a, b, c), 0.0);
    let up = DVec3::new(0.0, 1e-300, 1.0);
    assert!(orient(DVec3::X, DVec3::Y, up) > 0.0);
}

/// A star-shaped limb: the surface `r(θ) u` with `r(θ) = 0.6 + height · exp(−θ²/2w)`, `θ` the
/// angle from +x, so a horn of length `height` grows out of a sphere of radius 0.6.
fn limb_radius(u: DVec3, height: f64) -> (f64, f64) {
    const W: f64 = 0.03;
    let theta = u.x.clamp(-1.0, 1.0).acos();
    let bump = (-theta * theta / (2.0 * W)).exp();
    (0.6 + height * bump, -height * theta / W * bump)
}

/// Points drawn evenly by area from the limbed surface of height 0.4 (rejection on the area
/// element `r √(r² + r'²)` against the sphere's).
fn limb_cloud(n: usize) -> Vec<DVec3> {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let stretch = |u: DVec3| {
        let (r, dr) = limb_radius(u, 0.4);
        r * (r * r + dr * dr).sqrt()
    };
    let top = (0..2000)
        .map(|i| {
            stretch(DVec3::new(
                (i as f64 / 2000.0).cos(),
                (i as f64 / 2000.0).sin(),
                0.0,
            ))
        })
        .fold(0.0, f64::max)
        * 1.1;
    let mut pts = Vec::with_capacity(n);
    while pts.len() < n {
        let u = random_unit(&mut rng);
        if rng.gen_range(0.0..top) < stretch(u) {
            pts.push(u * limb_radius(u, 0.4).0);
        }
    }
    pts
}

#[test]
fn the_stage_reaches_a_limbs_tip_the_dome_left_short_and_keeps_the_map_an_embedding() {
    let cloud = limb_cloud(40_000);
    let dome = Dome::new(16);
    // The dome as an earlier stage leaves it on a limb: a quarter of the limb short.
    let weights: Vec<DVec3> = dome
        .positions
        .iter()
        .map(|&u| u * limb_radius(u, 0.3).0)
        .collect();
    let tip_reach = |pos: &[DVec3]| pos.iter().map(|p| p.x).fold(f64::MIN, f64::max);
    assert!(tip_reach(&weights) < 0.91);
    let target = dome.vertex_count();
    let params = RemeshParams::DEFAULT;
    let out = remesh(
        &dome,
        &weights,
        &cloud[..],
        &params,
        target,
        &AtomicBool::new(false),
    )
    .unwrap();
    let r = out.report;
    assert_eq!(out.positions.len(), target, "{r:?}");
    assert!(r.sphere_area_error < 1e-9, "{r:?}");
    let m = RemeshMesh::new(out.positions.clone(), out.sphere.clone(), &out.triangles).unwrap();
    m.check().unwrap();
    let tip = tip_reach(&out.positions);
    assert!(tip > 0.97, "tip at {tip}: {r:?}");
    let pairs =
        crate::engine::geom::intersect::self_intersecting_pairs(&out.positions, &out.triangles);
    assert_eq!(pairs, 0, "{r:?}");
    // Every vertex on the sampled surface (the samples are about 0.011 apart), none left
    // behind on the dome's short limb or sticking out past the true one.
    let tree = crate::engine::cloud::point_tree::PointTree::new(&cloud);
    let worst = out
        .positions
        .iter()
        .map(|p| tree.nearest_distance(*p))
        .fold(0.0, f64::max);
    assert!(worst < 0.03, "a vertex {worst} off the data: {r:?}");
}
