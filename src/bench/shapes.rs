//! `cssm bench --shapes [--anchor]`: the default job on four shapes and several frequencies,
//! each mesh measured against its ground-truth mesh, and with `--anchor` the same figures
//! for Open3D's screened Poisson run on the same cloud in the same run
//! (`tools/anchor/run.sh`), so speed and accuracy can be given as ratios to it.
//!
//! The Poisson mesh (depth 9) is QEM-decimated by the tool to the dome's vertex count
//! (10 f² + 2), so both meshes have about as many vertices. Both are measured with the
//! experiments' measure ([`GroundTruthFit`], distances relative to the ground truth's
//! bounding-box diagonal) and the same angle figures ([`angle_quality`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use glam::DVec3;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use super::BenchArgs;
use crate::cli::read_input;
use crate::engine::measure::{topology, triangle_angles};
use crate::engine::{self, dome};
use crate::experiments::surface::{GroundTruthFit, Side};
use crate::io::read::{self, MeshData};

/// The benchmark's shapes: name, cloud, ground-truth mesh (files in `--data`).
pub const SHAPES: [(&str, &str, &str); 4] = [
    ("igea", "igea-50k.ply", "igea.ply"),
    ("spot", "spot-50k.ply", "spot.obj"),
    ("horse", "horse-50k.ply", "horse.ply"),
    ("armadillo", "armadillo-50k.ply", "armadillo.obj"),
];

/// The vector extensions reported with the machine (names as in `/proc/cpuinfo`'s flags).
pub const VECTOR_EXTENSIONS: [&str; 3] = ["avx2", "avx512f", "fma"];

/// The anchor script, `tools/anchor/run.sh` of this checkout.
pub fn anchor_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/anchor/run.sh")
}

/// Which of [`VECTOR_EXTENSIONS`] the first `flags` line of a `/proc/cpuinfo` text lists
/// (whole words: `avx512fp16` is not `avx512f`, `fma4` is not `fma`).
pub fn vector_extensions(cpuinfo: &str) -> BTreeMap<&'static str, bool> {
    let flags: Vec<&str> = cpuinfo
        .lines()
        .find(|l| l.split(':').next().is_some_and(|k| k.trim() == "flags"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.split_whitespace().collect())
        .unwrap_or_default();
    VECTOR_EXTENSIONS
        .iter()
        .map(|&x| (x, flags.contains(&x)))
        .collect()
}

/// The 1-, 5- and 15-minute load averages (Linux).
pub fn load_averages() -> Option<[f64; 3]> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = s.split_whitespace().map(|x| x.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

/// The machine as `cssm bench` gives it, plus the vector extensions present.
pub(crate) fn machine_detail() -> Value {
    let mut m = super::machine();
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    m["vector_extensions"] = json!(vector_extensions(&cpuinfo));
    m
}

/// The vector extensions `machine_detail` found present, as `avx2, avx512f, fma`.
pub(crate) fn extension_list(machine: &Value) -> String {
    machine["vector_extensions"]
        .as_object()
        .map(|m| {
            m.iter()
                .filter(|(_, on)| on.as_bool() == Some(true))
                .map(|(name, _)| name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default()
}

/// `a / b`, or `None` when `b` is not a positive finite number (or `a` is not finite).
pub fn ratio(a: f64, b: f64) -> Option<f64> {
    (a.is_finite() && b.is_finite() && b > 0.0).then(|| a / b)
}

/// Angle quality of a mesh from its own triangles: the share of angles below 30°, the mean
/// |θ − 60°| and the smallest angle, in degrees (the figures of
/// [`engine::measure::angles`], without the comparison with a sphere).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct AngleQuality {
    pub below_30_share: f64,
    pub mean_abs_dev_from_60_deg: f64,
    pub min_deg: f64,
}

pub fn angle_quality(positions: &[DVec3], triangles: &[[u32; 3]]) -> AngleQuality {
    let (mut below, mut dev, mut min, mut n) = (0usize, 0.0, f64::INFINITY, 0usize);
    for t in triangles {
        let [a, b, c] = t.map(|i| positions[i as usize]);
        for th in triangle_angles(a, b, c).map(f64::to_degrees) {
            below += (th < 30.0) as usize;
            dev += (th - 60.0).abs();
            min = min.min(th);
            n += 1;
        }
    }
    AngleQuality {
        below_30_share: below as f64 / n.max(1) as f64,
        mean_abs_dev_from_60_deg: dev / n.max(1) as f64,
        min_deg: if min.is_finite() { min } else { 0.0 },
    }
}

/// What `tools/anchor/anchor.py` prints (the fields this benchmark reads; the rest is kept
/// as it came in the output JSON).
#[derive(Debug, Clone, Deserialize)]
pub struct AnchorReport {
    pub open3d_version: String,
    pub points: usize,
    pub normals_s: f64,
    pub orient_s: f64,
    pub poisson_s: f64,
    pub poisson_wall_s: f64,
    pub poisson_vertices: usize,
    pub poisson_triangles: usize,
    pub targets: Vec<AnchorTarget>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct AnchorTarget {
    pub target_vertices: usize,
    pub vertices: usize,
    pub triangles: usize,
    pub decimate_s: f64,
    pub path: PathBuf,
}

/// The anchor's JSON object: the last line of its stdout that starts with `{` (Open3D may
/// print lines of its own before it). Returns the typed report and the whole object.
pub fn parse_anchor_output(stdout: &str) -> Result<(AnchorReport, Value)> {
    let line = stdout
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('{'))
        .context("the anchor printed no JSON object")?;
    let value: Value = serde_json::from_str(line)
        .with_context(|| format!("the anchor's JSON is unreadable: {line}"))?;
    let report: AnchorReport = serde_json::from_value(value.clone())
        .with_context(|| format!("the anchor's JSON lacks a field: {line}"))?;
    Ok((report, value))
}

/// Runs the anchor script on one cloud for the given vertex counts; its meshes go to `out`.
pub(crate) fn run_anchor(
    script: &Path,
    cloud: &Path,
    vertices: &[usize],
    out: &Path,
) -> Result<(AnchorReport, Value, f64)> {
    let list = vertices
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",");
    let t = Instant::now();
    let output = Command::new(script)
        .arg(cloud)
        .arg("--vertices")
        .arg(&list)
        .arg("--out")
        .arg(out)
        .stderr(std::process::Stdio::inherit())
        .output()
        .with_context(|| format!("cannot run {}", script.display()))?;
    let process_s = t.elapsed().as_secs_f64();
    if !output.status.success() {
        bail!(
            "{} {} failed ({}): {}",
            script.display(),
            cloud.display(),
            output.status,
            String::from_utf8_lossy(&output.stdout)
        );
    }
    let (report, value) = parse_anchor_output(&String::from_utf8_lossy(&output.stdout))?;
    for &v in vertices {
        if !report.targets.iter().any(|t| t.target_vertices == v) {
            bail!("the anchor gave no mesh for {v} vertices");
        }
    }
    Ok((report, value, process_s))
}

fn side_json(s: Side) -> Value {
    json!({ "count": s.count, "mean_rel": s.mean_rel, "max_rel": s.max_rel })
}

/// The ground-truth fit of a mesh: pooled (two-sided) and each side.
pub(crate) fn fit_json(
    positions: &[DVec3],
    triangles: &[[u32; 3]],
    gt: &MeshData,
) -> (Value, Side) {
    let fit = GroundTruthFit::measure(positions, triangles, gt, 1);
    let pooled = fit.two_sided();
    (
        json!({
            "two_sided": side_json(pooled),
            "mesh_to_gt": side_json(fit.mesh_side()),
            "gt_to_mesh": side_json(fit.gt_side()),
            "units": "relative to the ground truth's bounding-box diagonal",
        }),
        pooled,
    )
}

pub(crate) fn read_mesh_path(path: &Path) -> Result<MeshData> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    read::read_mesh(&bytes, None)
        .with_context(|| format!("cannot read the mesh {}", path.display()))
}

pub fn run_shapes(args: &BenchArgs) -> Result<()> {
    if args.train.frequency.is_some() || args.train.target_vertices.is_some() {
        bail!("--shapes takes its frequencies from --frequencies");
    }
    if args.frequencies.is_empty() {
        bail!("--frequencies is empty");
    }
    let mut runs_params = Vec::new();
    for &f in &args.frequencies {
        let mut train = args.train.clone();
        train.frequency = Some(f);
        runs_params.push(if args.sphere {
            engine::Params::sphere_at(f)
        } else {
            train.to_params()?
        });
    }
    let script = anchor_script();
    if args.anchor && !script.exists() {
        bail!("the anchor script {} is missing", script.display());
    }
    let anchor_dir = match &args.anchor_out {
        Some(d) => {
            std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
            None
        }
        None => Some(tempfile::tempdir()?),
    };
    let anchor_out: PathBuf = match (&args.anchor_out, &anchor_dir) {
        (Some(d), _) => d.clone(),
        (None, Some(t)) => t.path().to_path_buf(),
        (None, None) => unreachable!(),
    };

    let load_start = load_averages();
    let started = Instant::now();
    let vertices: Vec<usize> = args
        .frequencies
        .iter()
        .map(|&f| dome::vertex_count(f))
        .collect();
    let mut shapes = Vec::new();
    for (name, cloud_name, gt_name) in SHAPES {
        let cloud_path = args.data.join(cloud_name);
        let (points, _) = read_input(&cloud_path)?;
        let gt = read_mesh_path(&args.data.join(gt_name))?;
        eprintln!(
            "{name}: {} points, ground truth {} vertices",
            points.len(),
            gt.points.len()
        );

        let anchor =
            if args.anchor {
                let (report, value, process_s) =
                    run_anchor(&script, &cloud_path, &vertices, &anchor_out)?;
                eprintln!(
                "  poisson: {:.1} s (normals {:.1}, orientation {:.1}, poisson {:.1}), {} vertices",
                report.poisson_wall_s, report.normals_s, report.orient_s, report.poisson_s,
                report.poisson_vertices
            );
                if report.points != points.len() {
                    eprintln!(
                        "  warning: Open3D read {} points, cssm {}",
                        report.points,
                        points.len()
                    );
                }
                Some((report, value, process_s))
            } else {
                None
            };

        let mut runs = Vec::new();
        for params in &runs_params {
            let f = params.frequency;
            let (rec, wall_s) = super::timed_reconstruct(&points, params)?;
            let (cssm_fit, cssm_side) = fit_json(&rec.mesh.positions, &rec.mesh.triangles, &gt);
            let cssm_angles = angle_quality(&rec.mesh.positions, &rec.mesh.triangles);
            let topo = &rec.measures.topology;
            let cssm = json!({
                "vertices": rec.mesh.positions.len(),
                "triangles": rec.mesh.triangles.len(),
                "wall_s": wall_s,
                "timing": rec.timing,
                "ground_truth_fit": cssm_fit,
                "angles": cssm_angles,
                "closed": topo.closed,
                "genus": topo.genus,
                "self_intersecting_pairs": topo.self_intersecting_pairs,
                "folded_edges": topo.folded_edges,
                "remesh": rec.remesh,
            });
            eprintln!(
                "  cssm f = {f}: {wall_s:.1} s, fit {:.4}% (max {:.3}%)",
                100.0 * cssm_side.mean_rel,
                100.0 * cssm_side.max_rel
            );
            let (poisson, ratios) = match &anchor {
                Some((report, _, _)) => {
                    let v = dome::vertex_count(f);
                    let target = report
                        .targets
                        .iter()
                        .find(|t| t.target_vertices == v)
                        .expect("checked in run_anchor");
                    let mesh = read_mesh_path(&target.path)?;
                    let (fit, side) = fit_json(&mesh.points, &mesh.triangles, &gt);
                    let angles = angle_quality(&mesh.points, &mesh.triangles);
                    let topo = topology(&mesh.points, &mesh.triangles);
                    eprintln!(
                        "  poisson at {} vertices: fit {:.4}% (max {:.3}%)",
                        mesh.points.len(),
                        100.0 * side.mean_rel,
                        100.0 * side.max_rel
                    );
                    let train_refine_s = wall_s - rec.timing.measures_s;
                    (
                        json!({
                            "vertices": mesh.points.len(),
                            "triangles": mesh.triangles.len(),
                            "reported_vertices": target.vertices,
                            "reported_triangles": target.triangles,
                            "decimate_s": target.decimate_s,
                            "mesh": target.path,
                            "ground_truth_fit": fit,
                            "angles": angles,
                            "closed": topo.closed,
                            "genus": topo.genus,
                            "self_intersecting_pairs": topo.self_intersecting_pairs,
                        }),
                        json!({
                            "time_cssm_wall_over_poisson_wall": ratio(wall_s, report.poisson_wall_s),
                            "time_cssm_without_measures_over_poisson_wall":
                                ratio(train_refine_s, report.poisson_wall_s),
                            "fit_mean_cssm_over_poisson": ratio(cssm_side.mean_rel, side.mean_rel),
                            "fit_max_cssm_over_poisson": ratio(cssm_side.max_rel, side.max_rel),
                        }),
                    )
                }
                None => (Value::Null, Value::Null),
            };
            runs.push(json!({
                "frequency": f,
                "dome_vertices": dome::vertex_count(f),
                "cssm": cssm,
                "poisson": poisson,
                "ratios": ratios,
            }));
        }
        shapes.push(json!({
            "name": name,
            "cloud": cloud_path.display().to_string(),
            "points": points.len(),
            "ground_truth": args.data.join(gt_name).display().to_string(),
            "ground_truth_vertices": gt.points.len(),
            "anchor": anchor.as_ref().map(|(_, v, process_s)| {
                let mut v = v.clone();
                v["process_wall_s"] = json!(process_s);
                v
            }),
            "runs": runs,
        }));
    }
    let out = json!({
        "machine": machine_detail(),
        "load_average": { "start": load_start, "end": load_averages(), "units": "1, 5, 15 minutes" },
        "data": args.data.display().to_string(),
        "frequencies": args.frequencies,
        "schedule": if args.sphere { "sphere" } else { "preset" },
        "params": runs_params,
        "anchor_script": args.anchor.then(|| script.display().to_string()),
        "anchor_meshes": if args.anchor_out.is_some() { json!(anchor_out) } else { Value::Null },
        "total_wall_s": started.elapsed().as_secs_f64(),
        "shapes": shapes,
    });
    drop(anchor_dir);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_table(&out);
    }
    Ok(())
}

fn print_table(out: &Value) {
    let m = &out["machine"];
    println!(
        "{} ({} threads, {}), load {} → {}",
        m["cpu"].as_str().unwrap_or("?"),
        m["threads"],
        m["vector_extensions"],
        out["load_average"]["start"],
        out["load_average"]["end"]
    );
    let pct = |v: &Value| match v.as_f64() {
        Some(x) => format!("{:.4}%", 100.0 * x),
        None => "-".into(),
    };
    let num = |v: &Value, d: usize| match v.as_f64() {
        Some(x) => format!("{x:.d$}"),
        None => "-".into(),
    };
    println!(
        "{:10} {:>3} {:>6} | {:>8} {:>10} {:>8} {:>7} {:>6} | {:>8} {:>10} {:>8} {:>7} {:>6} | {:>6} {:>6}",
        "shape", "f", "V", "cssm s", "fit mean", "fit max", "<30°", "|θ−60|",
        "poiss s", "fit mean", "fit max", "<30°", "|θ−60|", "t×", "fit×"
    );
    for s in out["shapes"].as_array().into_iter().flatten() {
        for r in s["runs"].as_array().into_iter().flatten() {
            let c = &r["cssm"];
            let p = &r["poisson"];
            let pw = &s["anchor"]["poisson_wall_s"];
            println!(
                "{:10} {:>3} {:>6} | {:>8} {:>10} {:>8} {:>7} {:>6} | {:>8} {:>10} {:>8} {:>7} {:>6} | {:>6} {:>6}",
                s["name"].as_str().unwrap_or(""),
                r["frequency"].to_string(),
                r["dome_vertices"].to_string(),
                num(&c["wall_s"], 2),
                pct(&c["ground_truth_fit"]["two_sided"]["mean_rel"]),
                pct(&c["ground_truth_fit"]["two_sided"]["max_rel"]),
                pct(&c["angles"]["below_30_share"]),
                num(&c["angles"]["mean_abs_dev_from_60_deg"], 2),
                num(pw, 2),
                pct(&p["ground_truth_fit"]["two_sided"]["mean_rel"]),
                pct(&p["ground_truth_fit"]["two_sided"]["max_rel"]),
                pct(&p["angles"]["below_30_share"]),
                num(&p["angles"]["mean_abs_dev_from_60_deg"], 2),
                num(&r["ratios"]["time_cssm_wall_over_poisson_wall"], 2),
                num(&r["ratios"]["fit_mean_cssm_over_poisson"], 2),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::dome::Dome;

    #[test]
    fn vector_extensions_are_whole_flags_of_the_flags_line() {
        let cpuinfo = "processor\t: 0\nmodel name\t: Some CPU with avx2 in its name\n\
                       flags\t\t: fpu sse2 fma4 avx avx512fp16 avx512dq\nbugs\t\t: avx2\n\n\
                       processor\t: 1\nflags\t\t: avx2 avx512f fma\n";
        let x = vector_extensions(cpuinfo);
        assert!(
            !x["avx2"],
            "only the first flags line counts, not names or bugs"
        );
        assert!(!x["avx512f"], "avx512fp16 is not avx512f");
        assert!(!x["fma"], "fma4 is not fma");
        let y = vector_extensions("flags : sse4_2 avx2 fma avx512f avx512bw\n");
        assert!(y.values().all(|&b| b), "{y:?}");
        assert!(vector_extensions("").values().all(|&b| !b));
    }

    #[test]
    fn the_anchor_json_is_its_last_object_line_even_after_open3d_noise() {
        let stdout = "[Open3D WARNING] Read PLY failed: {not json}\n\
            {\"open3d_version\": \"0.20.0\", \"points\": 50000, \"normals_s\": 1.0, \
             \"orient_s\": 9.5, \"poisson_s\": 25.0, \"poisson_wall_s\": 35.5, \
             \"poisson_vertices\": 171874, \"poisson_triangles\": 343744, \"extra\": [1], \
             \"targets\": [{\"target_vertices\": 2562, \"target_triangles\": 5120, \
             \"vertices\": 2560, \"triangles\": 5116, \"decimate_s\": 11.1, \
             \"path\": \"/tmp/a/igea-50k-poisson-d9-v2562.ply\"}]}\n\n";
        let (r, v) = parse_anchor_output(stdout).unwrap();
        assert_eq!(r.open3d_version, "0.20.0");
        assert_eq!(r.poisson_wall_s, 35.5);
        assert_eq!(r.targets[0].vertices, 2560);
        assert_eq!(
            r.targets[0].path,
            Path::new("/tmp/a/igea-50k-poisson-d9-v2562.ply")
        );
        assert_eq!(v["extra"], json!([1]), "the whole object is kept");
        assert!(parse_anchor_output("[Open3D] nothing\n").is_err());
        // A report without timings is an error, not zeros.
        assert!(parse_anchor_output("{\"open3d_version\": \"0.20.0\"}").is_err());
    }

    #[test]
    fn ratios_are_none_without_a_positive_denominator() {
        assert_eq!(ratio(3.0, 1.5), Some(2.0));
        assert_eq!(ratio(1.0, 0.0), None);
        assert_eq!(ratio(1.0, f64::NAN), None);
        assert_eq!(ratio(f64::INFINITY, 1.0), None);
    }

    #[test]
    fn angle_quality_agrees_with_the_engine_measure_and_known_triangles() {
        let dome = Dome::new(4);
        let mut bumpy = dome.positions.clone();
        for (i, p) in bumpy.iter_mut().enumerate() {
            *p *= 1.0 + 0.05 * ((i * 7919) % 13) as f64 / 13.0;
        }
        let engine = engine::measure::angles(&dome.positions, &bumpy, &dome.triangles);
        let q = angle_quality(&bumpy, &dome.triangles);
        assert_eq!(q.below_30_share, engine.below_30_share);
        assert!((q.mean_abs_dev_from_60_deg - engine.mean_abs_dev_from_60_deg).abs() < 1e-12);
        assert_eq!(q.min_deg, engine.min_deg);
        // A right isosceles triangle: 90°, 45°, 45° ⇒ none below 30°, mean |θ − 60°| = 20°;
        // a sliver has two angles below 30°.
        let pts = [
            DVec3::ZERO,
            DVec3::X,
            DVec3::Y,
            DVec3::new(10.0, 0.0, 0.0),
            DVec3::new(5.0, 0.1, 0.0),
        ];
        let right = angle_quality(&pts, &[[0, 1, 2]]);
        assert_eq!(right.below_30_share, 0.0);
        assert!((right.mean_abs_dev_from_60_deg - 20.0).abs() < 1e-9);
        assert!((right.min_deg - 45.0).abs() < 1e-9);
        let sliver = angle_quality(&pts, &[[0, 3, 4]]);
        assert!((sliver.below_30_share - 2.0 / 3.0).abs() < 1e-12);
    }
}
