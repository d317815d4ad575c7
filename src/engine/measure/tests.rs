use glam::DVec3;

use super::*;
use crate::engine::dome::Dome;
use crate::engine::geom::bbox::bbox_diagonal;
use crate::engine::geom::triangle_tree::point_to_mesh_distances;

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
    assert!((s.far_distance - 0.2).abs() < 1e-9 && (s.far_distance_rel - 0.2 / diag).abs() < 1e-12);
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
    use super::*;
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
