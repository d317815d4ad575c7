//! Development harness for the default schedule on shapes with limbs: runs the engine on one
//! cloud, measures the mesh against the ground-truth mesh (the experiments' measure) and
//! renders four views coloured by that distance (0 blue … 0.5% of the diagonal red).
//!
//! `cargo run --release --example shape_lab -- CLOUD GROUND_TRUTH [FREQUENCY] [OUT.png] [paper]`
//!
//! `LAB_SPHERE=1` runs the sphere schedule (`Params::sphere`, the default's fallback) instead
//! of the preset; the other `LAB_*` variables (see below) override single parameters.
//!
//! Prints one JSON line: time, the fit against the ground truth (pooled mean, max, both
//! sides, % of the diagonal), angle quality and topology.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use cssm::engine::{self, Params, Preset, Start};
use cssm::experiments::surface::GroundTruthFit;
use cssm::figures::render::{colormap, render_views_png, View};
use cssm::io::read;
use glam::DVec3;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cloud = PathBuf::from(&args[0]);
    let gt_path = PathBuf::from(&args[1]);
    let f: u32 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(16);
    let png = args.get(3).cloned();
    let preset = if args.get(4).map(String::as_str) == Some("paper") {
        Preset::Paper
    } else {
        Preset::Default
    };
    let (points, _) = cssm::cli::read_input(&cloud).expect("cloud");
    let gt = read::read_mesh(&std::fs::read(&gt_path).expect("gt"), None).expect("gt mesh");
    let mut params = Params::preset(preset);
    params.frequency = f;
    if std::env::var("LAB_SPHERE").as_deref() == Ok("1") {
        params = Params::sphere_at(f);
    }
    // Experiment knobs, each overriding one parameter: LAB_EPOCHS, LAB_SIGMA=a:b,
    // LAB_ALPHA=a:b, LAB_REFINE (iterations), LAB_ATTRACT, LAB_SMOOTH=a:b; with the wrapping
    // stage on: LAB_EQ (equalizer iterations per level), LAB_EQC
    // (its coarsest frequency), LAB_RADIUS (spacings), LAB_RCELLS, LAB_ERODE, LAB_ROUND,
    // LAB_CELLS, LAB_MINTHICK (min_thickness_cells), LAB_RETRY (handle_retry_cells).
    knob("LAB_EPOCHS", &mut params.train.epochs);
    knob("LAB_SPN", &mut params.train.steps_per_neuron);
    knob_pair("LAB_SIGMA", &mut params.train.sigma);
    knob_pair("LAB_ALPHA", &mut params.train.alpha);
    knob("LAB_REFINE", &mut params.refine.iterations);
    knob("LAB_RPN", &mut params.refine.points_per_neuron);
    knob("LAB_ATTRACT", &mut params.refine.attract);
    knob_pair("LAB_SMOOTH", &mut params.refine.smoothing);
    if let Some(w) = params.wrap.as_mut() {
        knob("LAB_EQ", &mut w.equalize_iterations);
        knob("LAB_RADIUS", &mut w.radius_spacings);
        knob("LAB_EQC", &mut w.equalize_coarsest);
        knob("LAB_ROUND", &mut w.roundness);
        knob("LAB_ERODE", &mut w.erode_margin);
        knob("LAB_RCELLS", &mut w.radius_cells);
        knob("LAB_CELLS", &mut w.max_cells);
        knob("LAB_MINTHICK", &mut w.min_thickness_cells);
        knob("LAB_RETRY", &mut w.handle_retry_cells);
        knob("LAB_FLOWK", &mut w.equalize_flow_step);
        knob("LAB_FLOWT", &mut w.equalize_flow_tau);
    }
    let t = Instant::now();
    // LAB_C2F=fc:frac: coarse to fine (Params::coarse), the first `frac` of the epochs on the
    // dome of frequency fc.
    if let Ok(spec) = std::env::var("LAB_C2F") {
        let (fc, frac) = spec.split_once(':').expect("LAB_C2F=fc:frac");
        let (fc, frac): (u32, f64) = (fc.parse().unwrap(), frac.parse().unwrap());
        params.coarse = Some(cssm::engine::train::coarse::CoarseStage {
            frequency: fc,
            epochs: ((params.train.epochs as f64 * frac).round() as u32).max(1),
        });
    }
    let rec = engine::reconstruct(
        &points,
        &params,
        Start::Sphere,
        &AtomicBool::new(false),
        Duration::from_secs(3600),
        &mut |ev| {
            if let engine::Event::Stage(s) = ev {
                eprintln!("  {:.2} s: {s:?}", t.elapsed().as_secs_f64());
            }
        },
    )
    .expect("reconstruct");
    let wall = t.elapsed().as_secs_f64();
    let fit = GroundTruthFit::measure(&rec.vertices, &rec.dome.triangles, &gt, 1);
    let (two, mesh, gts) = (fit.two_sided(), fit.mesh_side(), fit.gt_side());
    let m = &rec.measures;
    println!(
        "{}",
        serde_json::json!({
            "cloud": cloud.file_name().unwrap().to_string_lossy(),
            "f": f,
            "wall_s": (wall * 100.0).round() / 100.0,
            "timing": rec.timing,
            "gt_mean_pct": 100.0 * two.mean_rel,
            "gt_max_pct": 100.0 * two.max_rel,
            "mesh_to_gt_mean_pct": 100.0 * mesh.mean_rel,
            "mesh_to_gt_max_pct": 100.0 * mesh.max_rel,
            "gt_to_mesh_mean_pct": 100.0 * gts.mean_rel,
            "gt_to_mesh_max_pct": 100.0 * gts.max_rel,
            "below_30_pct": 100.0 * m.angles.below_30_share,
            "dev60": m.angles.mean_abs_dev_from_60_deg,
            "min_angle": m.angles.min_deg,
            "self_int": m.topology.self_intersecting_pairs,
            "folded": m.topology.folded_edges,
            "genus": m.topology.genus,
            "wrap": rec.wrap,
            "conformal_map": m.conformal_map,
        })
    );
    if let (Ok(path), Some(wp)) = (std::env::var("LAB_M0PNG"), params.wrap.as_ref()) {
        // The wrapping stage's closed surface M0 (built in normalized coordinates, mapped
        // back): the ground truth coloured by its distance to M0, 0 … 3% of the diagonal.
        let norm = cssm::engine::cloud::normalize::Normalization::of(&points);
        let (m0, _) =
            cssm::engine::wrap::closed_surface_without_bridges(&norm.normalize_all(&points), wp);
        let pos3 = norm.denormalize_all(&m0.positions);
        let d = cssm::engine::geom::triangle_tree::point_to_mesh_distances(
            &gt.points,
            &pos3,
            &m0.triangles,
        );
        let rel: Vec<f64> = d.iter().map(|d| d / fit.diagonal).collect();
        write_views(&path, &gt.points, &gt.triangles, &rel, 0.03, false);
    }
    if let Ok(path) = std::env::var("LAB_GTPNG") {
        // The ground truth coloured by its distance to the mesh (LAB_RANGE: the red end).
        let rel: Vec<f64> = fit.gt_to_mesh.iter().map(|d| d / fit.diagonal).collect();
        let hi: f64 = std::env::var("LAB_RANGE").map_or(0.005, |s| s.parse().unwrap());
        write_views(&path, &gt.points, &gt.triangles, &rel, hi, false);
    }
    if let Ok(path) = std::env::var("LAB_QPNG") {
        // The mesh coloured by the smallest angle at each vertex's triangles: 60° blue, 30° red.
        let mut worst = vec![60.0f64; rec.vertices.len()];
        for t in &rec.dome.triangles {
            let [a, b, c] = t.map(|i| rec.vertices[i as usize]);
            let least = cssm::engine::measure::triangle_angles(a, b, c)
                .into_iter()
                .fold(f64::INFINITY, f64::min)
                .to_degrees();
            for &i in t {
                worst[i as usize] = worst[i as usize].min(least);
            }
        }
        let rel: Vec<f64> = worst.iter().map(|w| (60.0 - w).max(0.0) / 60.0).collect();
        write_views(
            &path,
            &rec.vertices,
            &rec.dome.triangles,
            &rel,
            0.5,
            f <= 24,
        );
    }
    if let Some(png) = png {
        // The mesh coloured by each vertex's distance to the ground truth.
        let rel: Vec<f64> = fit.mesh_to_gt.iter().map(|d| d / fit.diagonal).collect();
        write_views(
            &png,
            &rec.vertices,
            &rec.dome.triangles,
            &rel,
            0.005,
            f <= 24,
        );
    }
}

/// Sets `value` from the environment variable `name` when it is set.
fn knob<T: std::str::FromStr>(name: &str, value: &mut T)
where
    T::Err: std::fmt::Debug,
{
    if let Ok(s) = std::env::var(name) {
        *value = s.parse().unwrap_or_else(|e| panic!("{name}={s}: {e:?}"));
    }
}

/// [`knob`] for a pair written `a:b`.
fn knob_pair(name: &str, value: &mut (f64, f64)) {
    if let Ok(s) = std::env::var(name) {
        let (a, b) = s
            .split_once(':')
            .unwrap_or_else(|| panic!("{name}={s}: want a:b"));
        *value = (a.parse().unwrap(), b.parse().unwrap());
    }
}

/// Four views (yaw 0, 90, 180, 270°) of a mesh coloured by `rel` from 0 (blue) to `hi` (red).
fn write_views(
    path: &str,
    positions: &[DVec3],
    triangles: &[[u32; 3]],
    rel: &[f64],
    hi: f64,
    wireframe: bool,
) {
    let colors = colormap(rel, 0.0, hi);
    let pos: Vec<[f64; 3]> = positions.iter().map(|v| v.to_array()).collect();
    // LAB_PITCH: the views' pitch in degrees (0: level; negative looks up from below).
    let pitch_deg = std::env::var("LAB_PITCH")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.0);
    let views = [0.0, 90.0, 180.0, 270.0].map(|yaw_deg| View { yaw_deg, pitch_deg });
    let bytes = render_views_png(&pos, triangles, Some(&colors), &views, 400, wireframe);
    std::fs::write(path, bytes).expect("png");
}
