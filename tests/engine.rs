//! The engine's public API used the way the CLI and the service use it.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use cssm::engine::dome::Dome;
use cssm::engine::train::coarse::CoarseStage;
use cssm::engine::train::{self, Checkpoint, Mapping, Method, TrainParams};
use cssm::engine::{reconstruct, Params, Preset, Start};
use glam::DVec3;

#[test]
fn paper_preset_is_the_papers_venus_run() {
    let p = Params::preset(Preset::Paper);
    assert_eq!(p.frequency, 16);
    assert_eq!(p.train.epochs, 80);
    assert_eq!(p.train.alpha, (0.01, 0.001));
    assert_eq!(p.train.sigma, (0.3, 0.1));
    assert_eq!(p.train.method, Method::Cssm);
    assert_eq!(p.train.mapping, Mapping::Conformal);
    assert_eq!(p.refine.iterations, 0);
}

#[test]
fn one_training_step_adds_ln_k_to_exactly_the_two_relative_synapses() {
    // One point, one epoch: one step at t = 0 with α = α0, σ = σ0.
    let dome = Dome::new(2);
    let c = 20usize;
    let (j, k) = (dome.ring[c][1] as usize, dome.ring[c][2] as usize);
    let n = &dome.positions;
    // Slightly above a point inside the fan triangle (c, j, k), nearest to n_c.
    let x = (n[c] * 0.6 + n[j] * 0.25 + n[k] * 0.15) * 1.02;
    let (alpha, sigma) = (0.3, 0.4);
    let params = TrainParams {
        method: Method::Cssm,
        mapping: Mapping::Conformal,
        epochs: 1,
        alpha: (alpha, alpha),
        sigma: (sigma, sigma),
        seed: 0,
        cutoff: 0.0,
        snapshot_every: 0,
        steps_per_neuron: 0,
    };
    let start = Checkpoint {
        epoch: 0,
        weights: n.clone(),
        log_m: vec![0.0; n.len()],
    };
    let out = train::train(
        &dome,
        &[x],
        &params,
        start,
        &AtomicBool::new(false),
        Duration::from_secs(60),
        &mut |_| {},
    )
    .unwrap();

    // ln K by hand from the paper's eqs. 17 and 20 with n = 2.
    let ln_k = |v: DVec3| {
        let d = ((x - n[c]) - v).length_squared();
        let h = (-d / (2.0 * sigma * sigma)).exp();
        let l1 = 1.0 - alpha * h;
        let l2 = -2.0 * alpha * (-h / (2.0 * sigma * sigma)) * d + l1;
        ((l2 * l2 + l1 * l1) / (2.0 * l2 * l1)).ln()
    };
    for (i, &m) in out.log_m.iter().enumerate() {
        let want = if i == j {
            ln_k(n[j] - n[c])
        } else if i == k {
            ln_k(n[k] - n[c])
        } else {
            0.0
        };
        assert!((m - want).abs() < 1e-12, "log M[{i}] = {m}, want {want}");
    }
    assert!(out.log_m[j] > 0.0 && out.log_m[k] > 0.0);
    // The update moved the winner towards x by α·h(d(r, n_c)).
    assert!((out.weights[c] - x).length() < (n[c] - x).length());
}

#[test]
fn cssm_and_ssom_differ_only_in_the_reference_vector() {
    // With σ tiny, only the neuron nearest to r moves. For the SSOM r = n_c always; for the CSSM
    // r lies inside the fan triangle, so r ≠ n_c and the update of n_c is weaker.
    let dome = Dome::new(3);
    let n = &dome.positions;
    let c = 40usize;
    let (j, k) = (dome.ring[c][0] as usize, dome.ring[c][1] as usize);
    let x = (n[c] * 0.5 + n[j] * 0.3 + n[k] * 0.2) * 1.01;
    let run = |method| {
        let p = TrainParams {
            method,
            mapping: Mapping::Conformal,
            epochs: 1,
            alpha: (0.5, 0.5),
            sigma: (0.05, 0.05),
            seed: 0,
            cutoff: 0.0,
            snapshot_every: 0,
            steps_per_neuron: 0,
        };
        let start = Checkpoint {
            epoch: 0,
            weights: n.clone(),
            log_m: vec![0.0; n.len()],
        };
        train::train(
            &dome,
            &[x],
            &p,
            start,
            &AtomicBool::new(false),
            Duration::from_secs(60),
            &mut |_| {},
        )
        .unwrap()
        .weights
    };
    let (cssm, ssom) = (run(Method::Cssm), run(Method::Ssom));
    // SSOM: h(n_c, n_c) = 1, so w_c moves exactly halfway to x.
    assert!((ssom[c] - (n[c] + (x - n[c]) * 0.5)).length() < 1e-15);
    let moved = |w: &[DVec3]| (w[c] - n[c]).length();
    assert!(moved(&cssm) < moved(&ssom));
    assert!(moved(&cssm) > 0.0);
}

#[test]
fn reconstruct_reports_in_original_coordinates_and_is_deterministic() {
    // A sphere of radius 50 around (100, 0, 0) sampled by a fine dome.
    let cloud: Vec<DVec3> = Dome::new(25)
        .positions
        .iter()
        .map(|p| *p * 50.0 + DVec3::new(100.0, 0.0, 0.0))
        .collect();
    let mut params = Params::sphere();
    params.frequency = 6;
    params.train.epochs = 4;
    params.refit_to_size();
    let run = || {
        reconstruct(
            &cloud,
            &params,
            Start::Sphere,
            &AtomicBool::new(false),
            Duration::from_secs(60),
            &mut |_| {},
        )
        .unwrap()
    };
    let (a, b) = (run(), run());
    assert_eq!(a.vertices, b.vertices);
    assert_eq!(a.log_m, b.log_m);
    let worst = a
        .vertices
        .iter()
        .map(|v| ((*v - DVec3::new(100.0, 0.0, 0.0)).length() - 50.0).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 1.0,
        "vertices up to {worst} off the sphere of radius 50"
    );
    assert!(a.measures.topology.closed);
    assert_eq!(a.measures.topology.genus, Some(0));
    assert_eq!(a.measures.topology.self_intersecting_pairs, 0);
    assert!(a.measures.fit.two_sided_mean_rel < 0.01);
}

type Mutation = Box<dyn Fn(&mut Params)>;

#[test]
fn invalid_parameters_are_rejected_before_any_work() {
    let cloud: Vec<DVec3> = Dome::new(3).positions;
    let cases: Vec<(Mutation, &str)> = vec![
        (Box::new(|p| p.frequency = 0), "frequency"),
        (Box::new(|p| p.frequency = 129), "frequency"),
        (Box::new(|p| p.train.alpha = (0.0, 0.1)), "alpha"),
        (Box::new(|p| p.train.alpha = (f64::NAN, 0.1)), "alpha"),
        (Box::new(|p| p.train.sigma = (0.3, -1.0)), "sigma"),
        (Box::new(|p| p.train.cutoff = 1.5), "cutoff"),
        (Box::new(|p| p.refine.step = 2.0), "refine"),
        (
            Box::new(|p| {
                p.coarse = Some(CoarseStage {
                    frequency: 16,
                    epochs: 4,
                })
            }),
            "coarse",
        ),
        (
            Box::new(|p| {
                p.coarse = Some(CoarseStage {
                    frequency: 8,
                    epochs: 80,
                })
            }),
            "coarse",
        ),
    ];
    for (mutate, field) in cases {
        let mut p = Params::sphere();
        mutate(&mut p);
        let err = reconstruct(
            &cloud,
            &p,
            Start::Sphere,
            &AtomicBool::new(false),
            Duration::from_secs(1),
            &mut |_| {},
        )
        .unwrap_err();
        assert!(err.to_string().contains(field), "{err} should name {field}");
    }
}

#[test]
fn the_fitting_stage_never_makes_a_thin_legged_shape_intersect_itself() {
    // Spot the cow: on its legs and ears the data term alone pulls sheets through each other
    // (157 intersecting pairs at this size before the stage checked for it).
    let (cloud, _) =
        cssm::io::read::read_cloud_path(std::path::Path::new("../shared/data/spot-50k.ply"))
            .unwrap();
    let mut params = Params::sphere();
    params.frequency = 12;
    params.train.epochs = 8;
    params.refit_to_size();
    let never = AtomicBool::new(false);
    let run = |p: &Params| {
        reconstruct(
            &cloud.points,
            p,
            Start::Sphere,
            &never,
            Duration::from_secs(60),
            &mut |_| {},
        )
        .unwrap()
    };
    let refined = run(&params);
    let mut som_only = params.clone();
    som_only.refine.iterations = 0;
    let som = run(&som_only);
    assert_eq!(
        som.measures.topology.self_intersecting_pairs, 0,
        "the online stage alone is embedded"
    );
    assert_eq!(refined.measures.topology.self_intersecting_pairs, 0);
    assert!(
        refined.measures.fit.two_sided_mean_rel < som.measures.fit.two_sided_mean_rel,
        "the stage still improves the fit"
    );
}

/// The cloud-topology estimate on the real clouds: the rocker arm has a through-hole, every
/// other model is genus 0 (the bunny is an open scan with holes in its base; Igea's variants
/// have a hole and 1% outliers).
#[test]
fn the_cloud_genus_estimate_on_the_shared_clouds() {
    use cssm::engine::cloud::topology::estimate;
    for (name, genus) in [
        ("rocker-arm-50k.ply", 1),
        ("igea-50k.ply", 0),
        ("igea-50k-hole.ply", 0),
        ("igea-50k-noise1pct.ply", 0),
        ("spot-50k.ply", 0),
        ("bunny-50k.ply", 0),
        ("horse-50k.ply", 0),
        ("armadillo-50k.ply", 0),
    ] {
        let path = std::path::Path::new("../shared/data").join(name);
        let (cloud, _) = cssm::io::read::read_cloud_path(&path).unwrap();
        let e = estimate(&cloud.points);
        assert_eq!(e.genus, Some(genus), "{name}: {e:?}");
        assert_eq!(e.components, 1, "{name}: {e:?}");
    }
}

/// The wrapping stage on the shared clouds: it wraps the closed ones (their solids are far
/// wider than a shell) and declines the scan with a hole (the flood went in: its solid is
/// the scan's own shell, thin and about 2 cells wide) and the rocker arm (a real handle,
/// kept on the finer lattices it tries).
#[test]
fn the_wrapping_stage_on_the_shared_clouds() {
    use cssm::engine::cloud::normalize::Normalization;
    use cssm::engine::wrap::{wrap, WrapParams};
    let dome = Dome::new(4);
    for (name, used) in [
        ("igea-50k.ply", true),
        ("horse-50k.ply", true),
        ("igea-50k-hole.ply", false),
        ("rocker-arm-50k.ply", false),
    ] {
        let path = std::path::Path::new("../shared/data").join(name);
        let (cloud, _) = cssm::io::read::read_cloud_path(&path).unwrap();
        let points = Normalization::of(&cloud.points).normalize_all(&cloud.points);
        let (weights, info) = wrap(&dome, &points, &WrapParams::DEFAULT);
        assert_eq!(weights.is_some(), used, "{name}: {info:?}");
        match name {
            "igea-50k-hole.ply" => assert!(info.is_shell(&WrapParams::DEFAULT), "{info:?}"),
            "rocker-arm-50k.ply" => {
                assert_eq!(info.surface_genus, 1, "{info:?}");
                assert!(info.handle_retries >= 1, "{info:?}");
            }
            _ => assert!(info.mean_width_cells > 3.0, "{name}: {info:?}"),
        }
    }
}

/// Points on the ellipsoid with semi-axes (3, 2, 1), from a fine dome stretched onto it.
fn ellipsoid_cloud() -> Vec<DVec3> {
    Dome::new(30)
        .positions
        .iter()
        .map(|p| DVec3::new(3.0 * p.x, 2.0 * p.y, p.z))
        .collect()
}

/// Distance of `v` from the ellipsoid x²/9 + y²/4 + z² = 1, to first order.
fn off_ellipsoid(v: DVec3) -> f64 {
    let f = (v.x / 3.0).powi(2) + (v.y / 2.0).powi(2) + v.z * v.z - 1.0;
    let g = DVec3::new(2.0 * v.x / 9.0, 2.0 * v.y / 4.0, 2.0 * v.z);
    f.abs() / g.length()
}

#[test]
fn coarse_to_fine_snapshots_progress_and_resume_hold_across_the_two_domes() {
    let cloud = ellipsoid_cloud();
    let mut params = Params::sphere();
    params.frequency = 6;
    params.train.epochs = 8;
    params.refit_to_size();
    params.train.snapshot_every = 1;
    params.coarse = Some(CoarseStage {
        frequency: 3,
        epochs: 4,
    });
    let v = Dome::new(6).vertex_count();
    let mut snapshots = Vec::new();
    let mut fractions = Vec::new();
    let mut checkpoints = Vec::new();
    let full = reconstruct(
        &cloud,
        &params,
        Start::Sphere,
        &AtomicBool::new(false),
        Duration::ZERO,
        &mut |ev| match ev {
            cssm::engine::Event::Snapshot { epoch, weights } => {
                snapshots.push((epoch, weights.len()))
            }
            cssm::engine::Event::Progress(p) => {
                assert_eq!(p.epochs, 8);
                fractions.push(p.fraction)
            }
            cssm::engine::Event::Checkpoint(ck) => checkpoints.push(ck.clone()),
            _ => {}
        },
    )
    .unwrap();
    // One snapshot per epoch, coarse epochs included, all on the job's dome.
    assert_eq!(snapshots, (1..=8).map(|e| (e, v)).collect::<Vec<_>>());
    // Progress runs once from 0 to 1 over both stages.
    assert!(fractions.windows(2).all(|w| w[0] <= w[1]), "{fractions:?}");
    assert!(fractions.iter().any(|&f| f > 0.0 && f <= 0.5));
    assert!((fractions.last().unwrap() - 1.0).abs() < 1e-9);
    // Checkpoints only from the full dome: epochs 5..=8, each resumable bit for bit.
    assert_eq!(
        checkpoints.iter().map(|c| c.epoch).collect::<Vec<_>>(),
        vec![5, 6, 7, 8]
    );
    assert!(checkpoints.iter().all(|c| c.weights.len() == v));
    let resumed = reconstruct(
        &cloud,
        &params,
        Start::Resume(checkpoints[1].clone()),
        &AtomicBool::new(false),
        Duration::from_secs(60),
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(resumed.vertices, full.vertices);
    // And the mesh is on the ellipsoid.
    let worst = full
        .vertices
        .iter()
        .map(|&x| off_ellipsoid(x))
        .fold(0.0, f64::max);
    assert!(worst < 0.05, "a vertex {worst} off the ellipsoid");
    assert!(full.measures.topology.closed);
    assert_eq!(full.measures.topology.self_intersecting_pairs, 0);
}

#[test]
fn coarse_to_fine_fits_as_closely_as_the_full_dome_alone() {
    let cloud = ellipsoid_cloud();
    let mut params = Params::sphere();
    params.frequency = 8;
    params.train.epochs = 10;
    params.refit_to_size();
    let run = |p: &Params| {
        reconstruct(
            &cloud,
            p,
            Start::Sphere,
            &AtomicBool::new(false),
            Duration::from_secs(60),
            &mut |_| {},
        )
        .unwrap()
    };
    // The saving (fewer neurons per coarse step, a quarter of the steps per coarse epoch) is
    // measured by the benchmark; here: fewer steps, and as close a fit.
    assert_eq!(params.coarse, CoarseStage::for_job(8, 10));
    let c2f = run(&params);
    params.coarse = None;
    let plain = run(&params);
    let mean = |r: &cssm::engine::Reconstruction| {
        r.vertices.iter().map(|&x| off_ellipsoid(x)).sum::<f64>() / r.vertices.len() as f64
    };
    let (a, b) = (mean(&plain), mean(&c2f));
    assert!(b < 1.5 * a + 1e-4, "coarse to fine {b} vs plain {a}");
    assert!(c2f.timing.steps < plain.timing.steps);
}

/// The remeshing stage through the engine's entry point, on a real cloud: the job's mesh has
/// exactly the vertices asked for, its sphere map is an embedding (every spherical triangle
/// positive by the triple product, their solid angles summing to 4π), it is closed, genus 0
/// and free of self-intersections, the dome under it is kept whole, and both `.glb` files are
/// valid glTF. Without the stage the mesh is the dome itself.
#[test]
fn the_remeshing_stage_keeps_the_budget_and_a_bijective_sphere_map() {
    use cssm::engine::params::Overrides;
    let path = std::path::Path::new("../shared/data/spot-50k.ply");
    let (cloud, _) = cssm::io::read::read_cloud_path(path).unwrap();
    let run = |o: Overrides| {
        let params = o.resolve().unwrap();
        reconstruct(
            &cloud.points,
            &params,
            Start::Sphere,
            &AtomicBool::new(false),
            Duration::from_secs(3600),
            &mut |_| {},
        )
        .unwrap()
    };
    let rec = run(Overrides {
        target_vertices: Some(3000),
        remesh: Some(true),
        ..Overrides::default()
    });
    let mesh = &rec.mesh;
    assert_eq!(mesh.positions.len(), 3000);
    assert!(rec.dome.vertex_count() >= 3000);
    assert_eq!(rec.vertices.len(), rec.dome.vertex_count());
    assert_ne!(mesh.triangles, rec.dome.triangles);
    let mut total = 0.0;
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|v| mesh.sphere[v as usize]);
        assert!(
            a.dot(b.cross(c)) > 0.0,
            "a spherical triangle is not positive"
        );
        let num = a.dot(b.cross(c));
        let den = 1.0 + a.dot(b) + b.dot(c) + c.dot(a);
        total += 2.0 * num.atan2(den);
    }
    assert!((total - 4.0 * std::f64::consts::PI).abs() < 1e-8, "{total}");
    assert!(mesh.sphere.iter().all(|u| (u.length() - 1.0).abs() < 1e-12));
    let t = &rec.measures.topology;
    assert!(t.closed && t.genus == Some(0), "{t:?}");
    assert_eq!(t.self_intersecting_pairs, 0);
    let report = rec.remesh.expect("the stage ran");
    assert_eq!(report.vertices, 3000);
    assert!(
        report.splits > 0 && report.collapses > 0 && report.flips > 0,
        "{report:?}"
    );
    let dir = tempfile::tempdir().unwrap();
    for (name, m) in [
        (
            "mesh.glb",
            cssm::report::export_mesh(&rec, serde_json::json!({})),
        ),
        (
            "dome.glb",
            cssm::report::export_dome(&rec, serde_json::json!({})),
        ),
    ] {
        let p = dir.path().join(name);
        std::fs::write(&p, cssm::io::write::glb_bytes(&m).unwrap()).unwrap();
        let v = cssm::gltf_validator::validate(&p).unwrap();
        assert_eq!(v["numErrors"], 0, "{name}: {v}");
    }

    let plain = run(Overrides {
        preset: Some(Preset::Paper),
        frequency: Some(8),
        epochs: Some(4),
        ..Overrides::default()
    });
    assert!(plain.remesh.is_none());
    assert_eq!(plain.mesh.positions, plain.vertices);
    assert_eq!(plain.mesh.triangles, plain.dome.triangles);
    assert_eq!(plain.mesh.sphere, plain.dome.positions);
}
