//! `cssm experiments`: reruns the paper's section 4 on the models in `../shared/data` and
//! writes `RESULTS.md` with its tables and figures (SVG charts, PNG renderings, a morph `.glb`).
//!
//! Everything in the document comes from this run: the measures from `engine::reconstruct`,
//! the distances to the ground-truth meshes from [`surface`], the pictures from
//! [`crate::figures`]. Apart from the paper's own published values (quoted as such) no number
//! is written by hand. The same commit, data and mode give the same document except for the
//! wall times. `--quick` runs every experiment at a reduced size (subsampled clouds, small
//! domes, few epochs) so that CI can check the whole pipeline in well under two minutes; its
//! figures say nothing about the method.
//!
//! `mod.rs` holds the command's arguments, the schedules and views shared by the sections, and
//! the entry point [`run_experiments`]; `lab.rs` the runs and their figures, `sections.rs` the
//! sections 1–8, `tables.rs` the Markdown tables, `document.rs` the document's header, footer
//! and provenance (commit, load average).

mod document;
mod lab;
pub mod large;
pub mod limbs;
mod sections;
mod splice;
pub mod surface;
mod tables;

pub use document::load_average;
use document::{footer, git_commit, header};
use lab::{as_arrays, Lab, Run, Scale};
use sections::{
    section_beyond, section_histograms, section_hole, section_igea, section_mixed, section_morph,
    section_noise, section_spot,
};
use tables::{method, pct, side, table};

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

use crate::engine::train::Method;
use crate::engine::{self, Params, Preset, Start};
use crate::figures::render::View;

#[derive(Args, Debug, Clone)]
pub struct ExperimentsArgs {
    /// The folder with the models and clouds (see its README).
    #[arg(long, default_value = "../shared/data")]
    pub data: PathBuf,
    /// Where `RESULTS.md` and `figures/` go (created; existing files of the same names are
    /// replaced).
    #[arg(long, default_value = "docs")]
    pub out: PathBuf,
    /// Every experiment at a reduced size (for CI): subsampled clouds, small domes, few epochs.
    #[arg(long)]
    pub quick: bool,
    /// Run only section 9, large clouds, at these sizes (points, comma-separated), and put
    /// it into the existing `RESULTS.md` in `--out` in place of the old one (the other
    /// sections are left as they are). Without it, the whole run writes section 9 at
    /// 50k, 200k, 1M, 5M and 10M points (20k and 50k with `--quick`).
    #[arg(long, value_delimiter = ',')]
    pub large: Vec<usize>,
    /// The ground-truth mesh in `--data` that section 9 samples its clouds from.
    #[arg(long, default_value = "igea.ply")]
    pub large_mesh: String,
    /// Run only section 10, shapes with limbs, and put it into the existing `RESULTS.md` in
    /// `--out` in place of the old one (the other sections are left as they are).
    #[arg(long, conflicts_with = "large")]
    pub limbs: bool,
    /// Section 10 also runs Open3D's Poisson + QEM on the same clouds (`tools/anchor/`,
    /// which makes its virtual environment on first use); not with `--quick`.
    #[arg(long)]
    pub anchor: bool,
}

/// Fixed colour range of the per-vertex quasi-conformal distortion in every rendering.
const QC_RANGE: (f64, f64) = (1.0, 1.6);
/// Fixed colour range of distance-to-ground-truth renderings, relative to its diagonal.
const DIST_RANGE: (f64, f64) = (0.0, 0.005);

// ---------------------------------------------------------------- the experiments

fn paper_params(method: Method, frequency: u32, epochs: u32, sigma: (f64, f64)) -> Params {
    let mut p = Params::preset(Preset::Paper);
    p.frequency = frequency;
    p.train.method = method;
    p.train.epochs = epochs;
    p.train.sigma = sigma;
    p
}

/// The sphere schedule ([`Params::sphere`], the default's before the wrapping stage and its
/// fallback): sections 1–7 compare CSSM and SSOM on it.
fn default_params(method: Method) -> Params {
    let mut p = Params::sphere();
    p.train.method = method;
    p
}

const FRONT: View = View {
    yaw_deg: 0.0,
    pitch_deg: 0.0,
};
const SIDE: View = View {
    yaw_deg: 90.0,
    pitch_deg: 0.0,
};
/// Spot faces −z (Igea faces +z).
const SPOT_FRONT: View = View {
    yaw_deg: 180.0,
    pitch_deg: 0.0,
};
const OTHER_SIDE: View = View {
    yaw_deg: -90.0,
    pitch_deg: 0.0,
};

pub fn run_experiments(args: &ExperimentsArgs) -> Result<()> {
    if !args.large.is_empty() {
        return run_large_only(args);
    }
    if args.limbs {
        return run_limbs_only(args);
    }
    let began = Instant::now();
    let mut lab = Lab::new(args)?;
    let sc = |p| lab_scale(args.quick, p);
    let mut doc = String::new();

    // 1. Tables 1 and 2: Igea, CSSM vs SSOM, f = 16 and f = 24, and the default schedule.
    eprintln!("1. Igea, Tables 1 and 2");
    let igea = lab.cloud("igea-50k.ply")?;
    let mut t12 = Vec::new();
    for (f, epochs) in [(16, 80), (24, 69)] {
        for m in [Method::Cssm, Method::Ssom] {
            let p = sc(paper_params(m, f, epochs, (0.3, 0.1)));
            let name = method(&p).to_lowercase();
            t12.push(lab.run(
                &format!("igea-f{f}-{name}"),
                &format!("Igea f={} {}", p.frequency, method(&p)),
                "igea-50k.ply",
                &igea,
                Some("igea.ply"),
                p,
                Start::Sphere,
            )?);
        }
    }
    let mut defaults = Vec::new();
    for m in [Method::Cssm, Method::Ssom] {
        let p = sc(default_params(m));
        defaults.push(lab.run(
            &format!("igea-default-{}", method(&p).to_lowercase()),
            &format!("Igea default {}", method(&p)),
            "igea-50k.ply",
            &igea,
            Some("igea.ply"),
            p,
            Start::Sphere,
        )?);
    }
    let igea_runs: Vec<usize> = t12.iter().chain(&defaults).copied().collect();
    section_igea(&lab, &mut doc, &t12, &defaults, &igea_runs)?;

    // 2. Table 3 / Fig. 11: Spot.
    eprintln!("2. Spot, Table 3");
    let spot = lab.cloud("spot-50k.ply")?;
    let mut t3 = Vec::new();
    for (m, s0, tag) in [
        (Method::Cssm, 0.3, "cssm"),
        (Method::Ssom, 0.3, "ssom-s03"),
        (Method::Ssom, 0.4, "ssom-s04"),
    ] {
        let p = sc(paper_params(m, 16, 88, (s0, 0.1)));
        t3.push(lab.run(
            &format!("spot-f16-{tag}"),
            &format!("Spot {} σ0={s0}", method(&p)),
            "spot-50k.ply",
            &spot,
            Some("spot.obj"),
            p,
            Start::Sphere,
        )?);
    }
    let p = sc(default_params(Method::Cssm));
    t3.push(lab.run(
        "spot-default-cssm",
        "Spot default CSSM",
        "spot-50k.ply",
        &spot,
        Some("spot.obj"),
        p,
        Start::Sphere,
    )?);
    section_spot(&lab, &mut doc, &t3)?;

    // 3. Fig. 12: the angle histograms of every run so far.
    section_histograms(&lab, &mut doc, &t12, &defaults, &t3)?;

    // 4. Figs. 13 and 14: morphing Igea into Spot.
    eprintln!("4. Morphing");
    let base = &lab.runs[defaults[0]];
    let spot_norm = engine::cloud::normalize::Normalization::of(&spot);
    let from = spot_norm.denormalize_all(&base.rec.weights_normalized);
    let mut p = Params::preset(Preset::Paper);
    p.frequency = base.params.frequency;
    p.train.epochs = 88;
    p.train.alpha = (0.001, 0.001);
    p.train.sigma = (0.26, 0.1);
    p.train.snapshot_every = 8;
    let mut p = sc(p);
    p.frequency = base.params.frequency;
    let morph = lab.run(
        "morph-igea-spot",
        "Igea → Spot",
        "spot-50k.ply",
        &spot,
        Some("spot.obj"),
        p,
        Start::Weights(from.clone()),
    )?;
    section_morph(&mut lab, &mut doc, morph, from)?;

    // 5. Fig. 15: hole recovery.
    eprintln!("5. Hole recovery");
    section_hole(&mut lab, &mut doc, &defaults)?;

    // 6. Fig. 16: mixed patterns.
    eprintln!("6. Mixed patterns");
    section_mixed(&mut lab, &mut doc, &igea)?;

    // 7. Fig. 17: noise.
    eprintln!("7. Noise");
    section_noise(&mut lab, &mut doc)?;

    // 8. Beyond the paper: genus 1 and an open scan.
    eprintln!("8. Rocker arm and bunny");
    section_beyond(&mut lab, &mut doc)?;

    // 9. Large clouds (issue 13), each size in its own process.
    let sizes: &[usize] = if args.quick {
        &large::QUICK_SIZES
    } else {
        &large::FULL_SIZES
    };
    doc.push_str(&large::section(
        &args.data,
        &args.large_mesh,
        sizes,
        args.quick,
    )?);

    // 10. Shapes with limbs (issue 9).
    limbs::section(&mut lab, &mut doc, args.anchor)?;

    let total = began.elapsed().as_secs_f64();
    lab.load.1 = load_average();
    let head = header(&lab, args, total);
    let tail = footer(&lab);
    let text = format!("{head}{doc}{tail}");
    let path = args.out.join("RESULTS.md");
    crate::cli::write_atomically(&path, text.as_bytes())?;
    eprintln!("wrote {} in {total:.0} s", path.display());
    if lab.validator.iter().any(|(_, r)| !matches!(r, Ok((0, _)))) {
        anyhow::bail!("the glTF validator rejected a file: see {}", path.display());
    }
    Ok(())
}

/// `--large SIZES`: section 9 alone, spliced into the existing document.
fn run_large_only(args: &ExperimentsArgs) -> Result<()> {
    let path = args.out.join("RESULTS.md");
    let doc = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "--large replaces section 9 of an existing {}; run cssm experiments first",
            path.display()
        )
    })?;
    let section = large::section(&args.data, &args.large_mesh, &args.large, args.quick)?;
    crate::cli::write_atomically(&path, large::splice(&doc, &section).as_bytes())?;
    eprintln!("wrote section 9 of {}", path.display());
    Ok(())
}

/// `--limbs`: section 10 alone, spliced into the existing document.
fn run_limbs_only(args: &ExperimentsArgs) -> Result<()> {
    let path = args.out.join("RESULTS.md");
    let doc = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "--limbs replaces section 10 of an existing {}; run cssm experiments first",
            path.display()
        )
    })?;
    let mut lab = Lab::new(args)?;
    let mut section = String::new();
    limbs::section(&mut lab, &mut section, args.anchor)?;
    crate::cli::write_atomically(&path, limbs::splice(&doc, &section).as_bytes())?;
    eprintln!("wrote section 10 of {}", path.display());
    Ok(())
}

fn lab_scale(quick: bool, p: Params) -> Params {
    Scale { quick }.params(p)
}
