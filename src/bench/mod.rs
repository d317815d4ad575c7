//! `cssm bench`: the performance and quality targets measured on a real cloud,
//! printed as JSON (or a readable table). Figures, not pass/fail: the targets are judged by
//! whoever reads them, never by a timed test. `--shapes` (in [`shapes`]) benchmarks four
//! shapes against their ground truths and, with `--anchor`, against Open3D's screened Poisson.

pub mod large;
pub mod shapes;

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Args;
use serde_json::{json, Value};

use crate::cli::{read_input, TrainArgs};
use crate::engine::cloud::normalize::Normalization;
use crate::engine::dome::Dome;
use crate::engine::train::scmap;
use crate::engine::train::{self, Checkpoint, Method};
use crate::engine::{self, Start};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// The cloud to benchmark on.
    #[arg(long, default_value = "../shared/data/igea-50k.ply")]
    pub input: PathBuf,
    #[command(flatten)]
    pub train: TrainArgs,
    /// Also run the SSOM with the same parameters and seed, for the comparison table.
    #[arg(long)]
    pub compare: bool,
    /// Print JSON (default: a short table).
    #[arg(long)]
    pub json: bool,
    /// Benchmark the default job on igea, spot, horse and armadillo (`--data`), each mesh
    /// measured against its ground-truth mesh, instead of the one-cloud benchmark.
    #[arg(long, conflicts_with_all = ["input", "compare", "large"])]
    pub shapes: bool,
    /// Benchmark the default job on samples of `--large-mesh` of these sizes (points,
    /// comma-separated): time, peak memory and fit as the cloud grows.
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["input", "compare"])]
    pub large: Vec<usize>,
    /// With --large: the mesh the clouds are sampled from, and measured against.
    #[arg(long, default_value = "../shared/data/igea.ply")]
    pub large_mesh: PathBuf,
    /// With --shapes or --large: also run Open3D's screened Poisson on each cloud
    /// (tools/anchor/run.sh; installs Open3D into tools/anchor/.venv on first use) and report
    /// ratios to it.
    #[arg(long)]
    pub anchor: bool,
    /// With --shapes: the dome frequencies, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "16", requires = "shapes")]
    pub frequencies: Vec<u32>,
    /// With --shapes: the folder with the clouds and ground-truth meshes.
    #[arg(long, default_value = "../shared/data", requires = "shapes")]
    pub data: PathBuf,
    /// With --shapes: run the sphere schedule (`Params::sphere`: the default's without the
    /// wrapping stage, what it runs where that stage declines) instead of the preset.
    #[arg(long, requires = "shapes")]
    pub sphere: bool,
    /// With --anchor: keep the decimated Poisson meshes in this folder (default: a temporary
    /// folder, removed at the end).
    #[arg(long, requires = "anchor")]
    pub anchor_out: Option<PathBuf>,
}

/// Resets this process's peak resident memory (`VmHWM`) to its current resident memory
/// (Linux ≥ 4.0: `5` written to `/proc/self/clear_refs`), so that [`peak_rss_mib`] after a
/// job is that job's peak (with what was resident when it began: its cloud, the binary).
/// `false` where the kernel does not allow it.
pub fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Peak resident memory of this process (Linux `VmHWM`), in MiB.
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Seconds for one online epoch at a fixed σ on the calling thread.
fn one_epoch_s(points: &[glam::DVec3], params: &engine::Params, sigma: f64) -> f64 {
    let norm = Normalization::of(points);
    let xs = norm.normalize_all(points);
    let dome = Dome::new(params.frequency);
    let mut tp = params.train.clone();
    tp.epochs = 1;
    tp.sigma = (sigma, sigma);
    tp.alpha = (params.train.alpha.1, params.train.alpha.1);
    let ck = Checkpoint {
        epoch: 0,
        weights: dome.positions.clone(),
        log_m: vec![0.0; dome.vertex_count()],
    };
    let t = Instant::now();
    let _ = train::train(
        &dome,
        &xs,
        &tp,
        ck,
        &AtomicBool::new(false),
        Duration::from_secs(3600),
        &mut |_| {},
    );
    t.elapsed().as_secs_f64()
}

/// One whole job from the sphere, no events: the result and its wall time in seconds.
pub(crate) fn timed_reconstruct(
    points: &[glam::DVec3],
    params: &engine::Params,
) -> Result<(engine::Reconstruction, f64)> {
    let t = Instant::now();
    let rec = engine::reconstruct(
        points,
        params,
        Start::Sphere,
        &AtomicBool::new(false),
        Duration::from_secs(3600),
        &mut |_| {},
    )?;
    Ok((rec, t.elapsed().as_secs_f64()))
}

fn run_one(points: &[glam::DVec3], params: &engine::Params) -> Result<Value> {
    let (rec, wall) = timed_reconstruct(points, params)?;
    let m = &rec.measures;
    Ok(json!({
        "method": params.train.method,
        "wall_s": wall,
        "timing": rec.timing,
        "mean_epoch_s": rec.timing.train_s / params.train.epochs.max(1) as f64,
        "paper": { "Q_total": m.paper.Q_total, "K_total": m.paper.K_total, "E_total": m.paper.E_total },
        "quasi_conformal": m.distortion.quasi_conformal,
        "angle_distortion_deg": m.angles.angle_distortion_deg,
        "angles_below_30_share": m.angles.below_30_share,
        "mean_abs_dev_from_60_deg": m.angles.mean_abs_dev_from_60_deg,
        "min_angle_deg": m.angles.min_deg,
        "fit_two_sided_mean_rel": m.fit.two_sided_mean_rel,
        "fit_cloud_to_mesh_mean_rel": m.fit.cloud_to_mesh.mean_rel,
        "fit_mesh_to_cloud_mean_rel": m.fit.mesh_to_cloud.mean_rel,
        "closed": m.topology.closed,
        "genus": m.topology.genus,
        "self_intersecting_pairs": m.topology.self_intersecting_pairs,
        "folded_edges": m.topology.folded_edges,
    }))
}

pub fn machine() -> Value {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    json!({ "cpu": cpu, "threads": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) })
}

pub fn run_bench(args: &BenchArgs) -> Result<()> {
    if args.shapes {
        return shapes::run_shapes(args);
    }
    if !args.large.is_empty() {
        return large::run_large(args);
    }
    if args.anchor {
        anyhow::bail!("--anchor goes with --shapes or --large");
    }
    let params = args.train.to_params()?;
    let (points, _) = read_input(&args.input)?;
    let sc_rate = scmap::bench_throughput(200_000);
    let epoch_start = one_epoch_s(&points, &params, params.train.sigma.0);
    let epoch_end = one_epoch_s(&points, &params, params.train.sigma.1);
    let main = run_one(&points, &params)?;
    let ssom = if args.compare {
        let mut p = params.clone();
        p.train.method = if p.train.method == Method::Cssm {
            Method::Ssom
        } else {
            Method::Cssm
        };
        Some(run_one(&points, &p)?)
    } else {
        None
    };
    let out = json!({
        "input": args.input.display().to_string(),
        "points": points.len(),
        "machine": machine(),
        "params": params,
        "one_epoch_one_core_s": { "at_sigma_start": epoch_start, "at_sigma_end": epoch_end },
        "scmap_evaluations_per_s_one_core": sc_rate,
        "run": main,
        "compare": ssom,
        "peak_rss_mib": peak_rss_mib(),
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        let r = &out["run"];
        println!(
            "input {} ({} points) on {}",
            out["input"], out["points"], out["machine"]["cpu"]
        );
        println!(
            "whole job {:.2}s, mean epoch {:.3}s, epoch on one core at σ0 {:.3}s / σ1 {:.3}s",
            r["wall_s"].as_f64().unwrap_or(0.0),
            r["mean_epoch_s"].as_f64().unwrap_or(0.0),
            epoch_start,
            epoch_end
        );
        println!(
            "SC map {:.0} evaluations/s/core, peak RSS {:.1} MiB",
            sc_rate,
            out["peak_rss_mib"].as_f64().unwrap_or(0.0)
        );
        for (name, r) in std::iter::once(("run", r)).chain(
            out["compare"]
                .as_object()
                .map(|_| ("compare", &out["compare"])),
        ) {
            println!(
                "{name:8} {:5}: Q {:.6} K {:.6} E {:.3e} qc {:.3} angles<30 {:.2}% |θ−60| {:.2}° fit {:.4}% closed {} self-int {}",
                r["method"].as_str().unwrap_or(""),
                r["paper"]["Q_total"].as_f64().unwrap_or(0.0),
                r["paper"]["K_total"].as_f64().unwrap_or(0.0),
                r["paper"]["E_total"].as_f64().unwrap_or(0.0),
                r["quasi_conformal"]["mean"].as_f64().unwrap_or(0.0),
                100.0 * r["angles_below_30_share"].as_f64().unwrap_or(0.0),
                r["mean_abs_dev_from_60_deg"].as_f64().unwrap_or(0.0),
                100.0 * r["fit_two_sided_mean_rel"].as_f64().unwrap_or(0.0),
                r["closed"],
                r["self_intersecting_pairs"],
            );
        }
    }
    Ok(())
}
