//! The command-line front end: `cssm reconstruct` and `cssm bench`.
//!
//! Parsing is clap's; every command turns its arguments into engine [`Params`] and calls the
//! same [`crate::engine::reconstruct`] the service will call.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};

use crate::engine::dome;
use crate::engine::train::{Mapping, Method};
use crate::engine::{self, Event, Params, Preset, Start};
use crate::io::{read, write};
use crate::report;

#[derive(Parser, Debug)]
#[command(
    name = "cssm",
    version,
    about = "Conformal spherical self-organizing map: point cloud → closed regular mesh + conformal sphere map"
)]
pub struct Cli {
    /// What to do; without one, `serve` with its defaults (and `CSSM_*` variables).
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run the HTTP service (the default when no command is given).
    Serve(crate::service::ServeArgs),
    /// Reconstruct a closed mesh from a point cloud (PLY, OBJ, XYZ/CSV, glTF/GLB).
    Reconstruct(ReconstructArgs),
    /// Run the benchmark on a real cloud and print its figures.
    Bench(crate::bench::BenchArgs),
    /// Rerun the paper's experiments on ../shared/data and write RESULTS.md with its figures.
    Experiments(crate::experiments::ExperimentsArgs),
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MethodArg {
    Cssm,
    Ssom,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MappingArg {
    Conformal,
    Barycentric,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PresetArg {
    /// The paper's Venus run: f = 16, 80 epochs, α 0.01→0.001, σ 0.3→0.1, no refine stage.
    Paper,
    /// The project's default: the dome placed on the cloud's own closed surface, then a short
    /// CSSM and the refine stage; where that surface is not a closed genus-0 solid, the
    /// paper's schedule with σ ending at 0.03 (the sphere schedule), then the refine stage.
    Default,
}

/// Engine parameters shared by every command that trains.
#[derive(Args, Debug, Clone)]
pub struct TrainArgs {
    /// Starting parameter set; the options below override it.
    #[arg(long, value_enum, default_value = "default")]
    pub preset: PresetArg,
    #[arg(long, value_enum)]
    pub method: Option<MethodArg>,
    /// Dome frequency f (V = 10 f² + 2), 1..=128.
    #[arg(long, conflicts_with = "target_vertices")]
    pub frequency: Option<u32>,
    /// Smallest dome with at least this many vertices.
    #[arg(long)]
    pub target_vertices: Option<usize>,
    #[arg(long)]
    pub epochs: Option<u32>,
    /// Learning rate end points, `A0:A1`.
    #[arg(long, value_parser = parse_pair)]
    pub alpha: Option<(f64, f64)>,
    /// Neighbourhood width end points in radians, `S0:S1`.
    #[arg(long, value_parser = parse_pair)]
    pub sigma: Option<(f64, f64)>,
    #[arg(long, value_enum)]
    pub mapping: Option<MappingArg>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Skip neurons whose neighbourhood weight is below this (0 = none).
    #[arg(long)]
    pub cutoff: Option<f64>,
    /// Iterations of the final refine stage (0 = off).
    #[arg(long)]
    pub refine_iterations: Option<u32>,
    /// Leave out the mesh's own conformal sphere map (`_SPHERE_CONFORMAL`, the report's
    /// `conformal_map`).
    #[arg(long)]
    pub no_conformal_map: bool,
    /// Train the job's own dome from the first epoch (no coarse-to-fine stage).
    #[arg(long)]
    pub no_coarse: bool,
    /// Remesh the refined dome with free connectivity (the remeshing stage; its sphere map
    /// carried along). Work in progress: not yet the default.
    #[arg(long)]
    pub remesh: bool,
}

fn parse_pair(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once(':')
        .ok_or_else(|| format!("expected A:B, got {s:?}"))?;
    let p = |x: &str| x.trim().parse::<f64>().map_err(|e| format!("{x:?}: {e}"));
    Ok((p(a)?, p(b)?))
}

impl TrainArgs {
    pub fn to_params(&self) -> Result<Params> {
        let overrides = engine::params::Overrides {
            preset: Some(match self.preset {
                PresetArg::Paper => Preset::Paper,
                PresetArg::Default => Preset::Default,
            }),
            method: self.method.map(|m| match m {
                MethodArg::Cssm => Method::Cssm,
                MethodArg::Ssom => Method::Ssom,
            }),
            mapping: self.mapping.map(|m| match m {
                MappingArg::Conformal => Mapping::Conformal,
                MappingArg::Barycentric => Mapping::Barycentric,
            }),
            frequency: self.frequency,
            target_vertices: self.target_vertices,
            epochs: self.epochs,
            alpha: self.alpha,
            sigma: self.sigma,
            seed: self.seed,
            cutoff: self.cutoff,
            snapshot_every: None,
            refine_iterations: self.refine_iterations,
            conformal_map: self.no_conformal_map.then_some(false),
            coarse_to_fine: self.no_coarse.then_some(false),
            remesh: self.remesh.then_some(true),
        };
        overrides.resolve().map_err(|e| anyhow::anyhow!("{e}"))
    }
}

#[derive(Args, Debug)]
pub struct ReconstructArgs {
    /// Input cloud: .ply, .obj, .xyz/.csv/.txt, .glb/.gltf (format also detected from content).
    pub input: PathBuf,
    /// Output mesh; the format follows the extension: .glb, .ply or .obj.
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub train: TrainArgs,
    /// Start from a previous result's vertices (a .glb written by cssm with the same frequency).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Write a snapshot mesh every K epochs (OUTPUT's stem + `.snapshots/`), plus a morph-sequence .glb.
    #[arg(long, value_name = "K")]
    pub snapshots: Option<u32>,
    /// Write the JSON report here (an SVG figure goes next to it).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// An input with faces is sampled uniformly over its area: this many points.
    #[arg(long, value_name = "N", default_value_t = crate::io::sample::DEFAULT_SAMPLE_POINTS)]
    pub sample_points: usize,
    /// The seed of that sampling.
    #[arg(long, value_name = "SEED", default_value_t = 0)]
    pub sample_seed: u64,
    /// No progress bar even on a terminal.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum MeshFormat {
    Glb,
    Ply,
    Obj,
}

fn mesh_format(path: &Path) -> Result<MeshFormat> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("glb") => Ok(MeshFormat::Glb),
        Some("ply") => Ok(MeshFormat::Ply),
        Some("obj") => Ok(MeshFormat::Obj),
        _ => bail!(
            "cannot tell the output format of {}: use a .glb, .ply or .obj extension",
            path.display()
        ),
    }
}

/// Writes `bytes` next to `path` and renames it into place, so no partial file is ever visible.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let mut tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("cannot create a file in {}", dir.display()))?;
    std::io::Write::write_all(&mut tmp, bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path)
        .map_err(|e| e.error)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn mesh_bytes(format: MeshFormat, mesh: &write::ExportMesh) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    match format {
        MeshFormat::Glb => write::write_glb(mesh, &mut out)?,
        MeshFormat::Ply => write::write_ply(mesh, &mut out)?,
        MeshFormat::Obj => write::write_obj(mesh, &mut out)?,
    }
    Ok(out)
}

/// Reads a cloud file, with the file name in every error.
pub fn read_input(path: &Path) -> Result<(Vec<glam::DVec3>, read::Format)> {
    let (cloud, format) =
        read::read_cloud_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok((cloud.points, format))
}

pub fn run_reconstruct(args: &ReconstructArgs) -> Result<()> {
    let format = mesh_format(&args.output)?;
    let mut params = args.train.to_params()?;
    if let Some(k) = args.snapshots {
        params.train.snapshot_every = k;
    }
    let (surface, in_format) = read::read_surface_path(&args.input)
        .with_context(|| format!("cannot read {}", args.input.display()))?;
    // A mesh is sampled by area (its vertices sit where its detail is); a cloud stays.
    if args.sample_points == 0 {
        bail!("--sample-points must be at least 1");
    }
    let (points, input_mesh) =
        crate::io::sample::training_points(surface, args.sample_points, args.sample_seed)
            .with_context(|| format!("cannot read {}", args.input.display()))?;
    let start = match &args.init {
        None => Start::Sphere,
        Some(p) => {
            let (w, _) = read_input(p)?;
            let want = dome::vertex_count(params.frequency);
            if w.len() != want {
                bail!(
                    "--init {} has {} vertices but frequency {} needs {want}",
                    p.display(),
                    w.len(),
                    params.frequency
                );
            }
            Start::Weights(w)
        }
    };

    let bar = (!args.quiet && std::io::stderr().is_terminal()).then(|| {
        let b = ProgressBar::new(1000);
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:40} {percent:>3}% {msg}",
            )
            .expect("valid template"),
        );
        b
    });
    let mut snapshots: Vec<(u32, Vec<glam::DVec3>)> = Vec::new();
    let cancel = AtomicBool::new(false);
    let rec = engine::reconstruct(
        &points,
        &params,
        start,
        &cancel,
        Duration::from_millis(200),
        &mut |ev| match ev {
            Event::Progress(p) => {
                if let Some(b) = &bar {
                    b.set_position((p.fraction * 1000.0) as u64);
                    b.set_message(format!(
                        "epoch {}/{} α {:.4} σ {:.4} dist {:.4}",
                        p.epoch, p.epochs, p.alpha, p.sigma, p.mean_winner_distance
                    ));
                }
            }
            Event::Stage(s) => {
                if let Some(b) = &bar {
                    b.set_message(format!("{s:?}"));
                }
            }
            Event::Snapshot { epoch, weights } => snapshots.push((epoch, weights)),
            Event::Checkpoint(_) => {}
            Event::Refine {
                iteration,
                iterations,
            } => {
                if let Some(b) = &bar {
                    b.set_message(format!("fitting {iteration}/{iterations}"));
                }
            }
        },
    )?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }

    let extras = report::mesh_extras(&rec);
    let mesh = report::export_mesh(&rec, extras);
    write_atomically(&args.output, &mesh_bytes(format, &mesh)?)?;

    if !snapshots.is_empty() {
        let stem = args.output.with_extension("");
        let dir = PathBuf::from(format!("{}.snapshots", stem.display()));
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        for (epoch, w) in &snapshots {
            let snap = report::snapshot_mesh(&rec.dome, w, serde_json::json!({"epoch": epoch}));
            write_atomically(
                &dir.join(format!("epoch-{epoch:04}.glb")),
                &write::glb_bytes(&snap)?,
            )?;
        }
        let frames: Vec<Vec<glam::DVec3>> = snapshots
            .iter()
            .map(|(_, w)| w.clone())
            .chain(std::iter::once(rec.vertices.clone()))
            .collect();
        let first = report::snapshot_mesh(
            &rec.dome,
            &frames[0],
            serde_json::json!({"frames": frames.len()}),
        );
        write_atomically(
            &PathBuf::from(format!("{}.morph.glb", stem.display())),
            &write::glb_morph_sequence(&first, &frames[1..], 0.5)?,
        )?;
    }

    let (lo, hi) = crate::engine::geom::bbox::bbox(&points);
    let input = report::InputInfo {
        name: args.input.display().to_string(),
        format: format!("{in_format:?}").to_lowercase(),
        points: points.len(),
        bbox_min: lo.to_array(),
        bbox_max: hi.to_array(),
        mesh: input_mesh
            .as_ref()
            .map(|m| crate::io::sample::mesh_summary(m, args.sample_points, args.sample_seed)),
        surface_fit: input_mesh.as_ref().map(|m| {
            crate::engine::measure::surface_fit(
                &rec.vertices,
                &rec.dome.triangles,
                (&m.points, &m.triangles),
                &points,
            )
        }),
    };
    if let Some(path) = &args.report {
        let json = report::report_json(&input, &rec);
        write_atomically(path, serde_json::to_string_pretty(&json)?.as_bytes())?;
        let title = format!(
            "{} — {:?}, f = {}, {} epochs",
            args.input.display(),
            params.train.method,
            params.frequency,
            params.train.epochs
        );
        write_atomically(
            &path.with_extension("svg"),
            report::report_svg(&title, &rec).as_bytes(),
        )?;
    }
    let m = &rec.measures;
    eprintln!(
        "wrote {} ({} vertices, {} triangles) in {:.2}s: fit {:.4}% of diagonal, angles<30° {:.2}%, mean|θ−60°| {:.2}°, closed {}, self-intersections {}",
        args.output.display(),
        m.topology.vertices,
        m.topology.faces,
        rec.timing.total_s,
        100.0 * m.fit.two_sided_mean_rel,
        100.0 * m.angles.below_30_share,
        m.angles.mean_abs_dev_from_60_deg,
        m.topology.closed,
        m.topology.self_intersecting_pairs
    );
    if let (Some(f), Some(mesh)) = (&input.surface_fit, &input_mesh) {
        eprintln!(
            "input mesh ({} faces, sampled at {} points): result to its surface mean {:.4}% / max {:.4}% of its diagonal",
            mesh.triangles.len(),
            points.len(),
            100.0 * f.mesh_to_surface.mean_rel,
            100.0 * f.mesh_to_surface.max_rel,
        );
    }
    for w in &m.warnings {
        eprintln!("warning: {}", w.message);
    }
    Ok(())
}
