//! `cssm bench --large 50000,200000,1000000`: how the default job's time, memory and fit grow
//! with the number of points (issue 13). Each size is a fresh seeded sample, uniform by area,
//! of a ground-truth mesh (`--large-mesh`, Igea by default), so nothing large is stored; the
//! job is measured against that mesh with the experiments' measure. With `--anchor`, Open3D's
//! screened Poisson runs on the same sample (written to a temporary binary PLY) in the same
//! run, and the ratios to it are reported.
//!
//! Memory, per size: `job_peak_rss_mib` is the process's high-water mark (`VmHWM`) from just
//! before the job to its end (the mark is reset first, [`reset_peak_rss`]), so it counts the
//! job's cloud, which was resident when it began, and everything the job allocated;
//! `peak_rss_mib` is the process's mark over everything so far (sampling the cloud and
//! measuring it against the ground truth included). Sizes run in increasing order.

use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{bail, Context, Result};
use glam::DVec3;
use serde_json::{json, Value};

use super::shapes::{anchor_script, fit_json, machine_detail, ratio, read_mesh_path, run_anchor};
use super::{peak_rss_mib, reset_peak_rss, timed_reconstruct, BenchArgs};
use crate::io::sample::sample_surface;

/// Writes `points` as a binary little-endian PLY of float `x y z` (what a scanner hands over).
pub fn write_cloud_ply(points: &[DVec3], path: &Path) -> Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut w = BufWriter::new(file);
    write!(
        w,
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nend_header\n",
        points.len()
    )?;
    for p in points {
        for c in p.to_array() {
            w.write_all(&(c as f32).to_le_bytes())?;
        }
    }
    w.flush()?;
    Ok(())
}

pub fn run_large(args: &BenchArgs) -> Result<()> {
    let mut sizes = args.large.clone();
    sizes.sort_unstable();
    if sizes.is_empty() || sizes[0] == 0 {
        bail!("--large wants point counts above 0");
    }
    let params = args.train.to_params()?;
    let mesh_path = &args.large_mesh;
    let gt = read_mesh_path(mesh_path)?;
    let script = anchor_script();
    if args.anchor && !script.exists() {
        bail!("the anchor script {} is missing", script.display());
    }
    let tmp = tempfile::tempdir()?;
    let vertices = crate::engine::dome::vertex_count(params.frequency);
    let mut rows = Vec::new();
    for &n in &sizes {
        let points = sample_surface(&gt.points, &gt.triangles, n, 1);
        eprintln!("{n} points: the default job at f = {}", params.frequency);
        let before = peak_rss_mib();
        let reset = reset_peak_rss();
        let (rec, wall_s) = timed_reconstruct(&points, &params)?;
        let job_peak = peak_rss_mib().filter(|_| reset);
        let (fit, side) = fit_json(&rec.mesh.positions, &rec.mesh.triangles, &gt);
        let anchor = if args.anchor {
            let cloud = tmp.path().join(format!("cloud-{n}.ply"));
            write_cloud_ply(&points, &cloud)?;
            let out = tmp.path().join(format!("anchor-{n}"));
            let (report, _, _) = run_anchor(&script, &cloud, &[vertices], &out)?;
            let target = report
                .targets
                .iter()
                .find(|t| t.target_vertices == vertices)
                .expect("checked in run_anchor");
            let poisson = read_mesh_path(&target.path)?;
            let (pfit, pside) = fit_json(&poisson.points, &poisson.triangles, &gt);
            std::fs::remove_file(&cloud).ok();
            Some(json!({
                "poisson_wall_s": report.poisson_wall_s,
                "normals_s": report.normals_s,
                "orient_s": report.orient_s,
                "poisson_s": report.poisson_s,
                "decimate_s": target.decimate_s,
                "fit": pfit,
                "time_cssm_wall_over_poisson_wall": ratio(wall_s, report.poisson_wall_s),
                "fit_mean_cssm_over_poisson": ratio(side.mean_rel, pside.mean_rel),
            }))
        } else {
            None
        };
        drop(points);
        let peak = [before, job_peak, peak_rss_mib()]
            .into_iter()
            .flatten()
            .reduce(f64::max);
        rows.push(json!({
            "points": n,
            "wall_s": wall_s,
            "timing": rec.timing,
            "job_peak_rss_mib": job_peak,
            "peak_rss_mib": peak,
            "fit": fit,
            "poisson": anchor,
        }));
    }
    let first_wall = rows[0]["wall_s"].as_f64().unwrap_or(0.0);
    for r in &mut rows {
        let w = r["wall_s"].as_f64().unwrap_or(0.0);
        r["wall_over_smallest"] = json!(ratio(w, first_wall));
    }
    let out: Value = json!({
        "benchmark": "large clouds",
        "machine": machine_detail(),
        "mesh": mesh_path.display().to_string(),
        "frequency": params.frequency,
        "vertices": vertices,
        "params": params,
        "sizes": rows,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "points      wall s   ×smallest  job MiB  peak MiB  mean % diag  max % diag  Poisson s"
        );
        for r in out["sizes"].as_array().into_iter().flatten() {
            let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
            println!(
                "{:<10} {:>8.2} {:>10.2} {:>8.0} {:>9.0} {:>12.4} {:>11.3} {:>10.2}",
                r["points"],
                f(&r["wall_s"]),
                f(&r["wall_over_smallest"]),
                f(&r["job_peak_rss_mib"]),
                f(&r["peak_rss_mib"]),
                100.0 * f(&r["fit"]["two_sided"]["mean_rel"]),
                100.0 * f(&r["fit"]["two_sided"]["max_rel"]),
                f(&r["poisson"]["poisson_wall_s"]),
            );
        }
    }
    Ok(())
}
