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

pub mod large;
pub mod limbs;
mod splice;
pub mod surface;

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;
use glam::DVec3;

use crate::engine::measures::triangle_angles;
use crate::engine::train::Method;
use crate::engine::{self, Event, Params, Preset, Reconstruction, Start};
use crate::figures::chart::{self, Series};
use crate::figures::render::{self, View};
use crate::io::read::{self, MeshData};
use crate::io::write;
use crate::report;
use surface::{GroundTruthFit, Side};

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

/// The paper's published conformality measures (Tables 1–3), quoted for comparison.
/// A quoted row: method, Q_total, K_total, E_total.
type PaperRow = (&'static str, f64, f64, f64);

const PAPER_TABLES: [(&str, [PaperRow; 2]); 3] = [
    (
        "Table 1 (Venus, f = 16)",
        [
            ("CSSM", 1.0188, 1.001, 0.006007),
            ("SSOM", 1.0191, 1.0011, 0.0061),
        ],
    ),
    (
        "Table 2 (Venus, f = 24)",
        [
            ("CSSM", 1.0088, 1.0002, 0.0012869),
            ("SSOM", 1.0088, 1.0002, 0.0012563),
        ],
    ),
    (
        "Table 3 (second model, f = 16)",
        [
            ("CSSM", 1.1821, 1.175, 1.0549),
            ("SSOM σ0 = 0.4", 2.7646, 23.003, 1949.3),
        ],
    ),
];

/// Fixed colour range of the per-vertex quasi-conformal distortion in every rendering.
const QC_RANGE: (f64, f64) = (1.0, 1.6);
/// Fixed colour range of distance-to-ground-truth renderings, relative to its diagonal.
const DIST_RANGE: (f64, f64) = (0.0, 0.005);

/// One reconstruction and what was measured of it.
struct Run {
    id: String,
    label: String,
    cloud: String,
    points: usize,
    params: Params,
    rec: Reconstruction,
    wall_s: f64,
    gt: Option<GroundTruthFit>,
    snapshots: Vec<(u32, Vec<DVec3>)>,
}

impl Run {
    fn fit_cloud(&self) -> Side {
        let f = &self.rec.measures.fit;
        Side {
            count: 1,
            mean_rel: f.two_sided_mean_rel,
            max_rel: f.cloud_to_mesh.max_rel.max(f.mesh_to_cloud.max_rel),
        }
    }
}

/// The sizes of a run, full or quick.
struct Scale {
    quick: bool,
}

impl Scale {
    fn params(&self, mut p: Params) -> Params {
        if self.quick {
            p.frequency = p.frequency.div_ceil(4).max(3);
            p.train.epochs = p.train.epochs.div_ceil(10).max(4);
            if p.train.snapshot_every > 0 {
                p.train.snapshot_every = 1;
            }
            p.refine.iterations = p.refine.iterations.min(4);
            p.refit_to_size();
        }
        p
    }
    fn cloud(&self, points: Vec<DVec3>) -> Vec<DVec3> {
        if self.quick {
            surface::subsample(&points, 3000)
        } else {
            points
        }
    }
    fn gt_stride(&self) -> usize {
        if self.quick {
            25
        } else {
            1
        }
    }
}

type ValidatorResult = Result<(u64, u64), String>;

struct Lab {
    data: PathBuf,
    figures: PathBuf,
    scale: Scale,
    runs: Vec<Run>,
    gts: BTreeMap<&'static str, MeshData>,
    /// Each `.glb` written and the validator's (errors, warnings), or why it could not run.
    validator: Vec<(String, ValidatorResult)>,
    /// The load average when the runs began and ended.
    load: (Option<f64>, Option<f64>),
    /// The commit the runs were made with (read when they began).
    commit: String,
}

impl Lab {
    fn new(args: &ExperimentsArgs) -> Result<Lab> {
        let figures = args.out.join("figures");
        std::fs::create_dir_all(&figures)
            .with_context(|| format!("cannot create {}", figures.display()))?;
        Ok(Lab {
            data: args.data.clone(),
            figures,
            scale: Scale { quick: args.quick },
            runs: Vec::new(),
            gts: BTreeMap::new(),
            validator: Vec::new(),
            load: (load_average(), None),
            commit: git_commit(),
        })
    }

    fn read_points(&self, name: &str) -> Result<Vec<DVec3>> {
        let path = self.data.join(name);
        let (cloud, _) = read::read_cloud_path(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        Ok(cloud.points)
    }

    fn cloud(&self, name: &str) -> Result<Vec<DVec3>> {
        Ok(self.scale.cloud(self.read_points(name)?))
    }

    fn ground_truth(&mut self, name: &'static str) -> Result<&MeshData> {
        if !self.gts.contains_key(name) {
            let path = self.data.join(name);
            let bytes =
                std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
            let mesh = read::read_mesh(&bytes, None)
                .with_context(|| format!("cannot read the mesh {}", path.display()))?;
            self.gts.insert(name, mesh);
        }
        Ok(&self.gts[name])
    }

    /// Runs one reconstruction (parameters already scaled), measures it against `gt`, and
    /// keeps it; returns its index in `runs`.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        id: &str,
        label: &str,
        cloud_name: &str,
        cloud: &[DVec3],
        gt: Option<&'static str>,
        params: Params,
        start: Start,
    ) -> Result<usize> {
        let t = Instant::now();
        let mut snapshots = Vec::new();
        let rec = engine::reconstruct(
            cloud,
            &params,
            start,
            &AtomicBool::new(false),
            Duration::from_secs(3600),
            &mut |ev| {
                if let Event::Snapshot { epoch, weights } = ev {
                    snapshots.push((epoch, weights))
                }
            },
        )
        .with_context(|| format!("run {id}"))?;
        let wall_s = t.elapsed().as_secs_f64();
        let stride = self.scale.gt_stride();
        let gt = match gt {
            Some(name) => {
                let mesh = self.ground_truth(name)?;
                Some(GroundTruthFit::measure(
                    &rec.vertices,
                    &rec.dome.triangles,
                    mesh,
                    stride,
                ))
            }
            None => None,
        };
        eprintln!(
            "  {id}: {wall_s:.1} s, fit {:.4}%",
            100.0 * rec.measures.fit.two_sided_mean_rel
        );
        self.runs.push(Run {
            id: id.to_string(),
            label: label.to_string(),
            cloud: cloud_name.to_string(),
            points: cloud.len(),
            params,
            rec,
            wall_s,
            gt,
            snapshots,
        });
        Ok(self.runs.len() - 1)
    }

    fn write(&self, name: &str, bytes: &[u8]) -> Result<String> {
        let path = self.figures.join(name);
        crate::cli::write_atomically(&path, bytes)?;
        Ok(format!("figures/{name}"))
    }

    /// Two orthographic views of a run's mesh, coloured by per-vertex quasi-conformal
    /// distortion (or by `colors` when given).
    fn views(&self, run: &Run, views: &[View], colors: Option<Vec<[u8; 3]>>) -> Result<String> {
        let colors = colors.unwrap_or_else(|| {
            render::colormap(
                &run.rec.measures.distortion.per_vertex_qc,
                QC_RANGE.0,
                QC_RANGE.1,
            )
        });
        let png = render::render_views_png(
            &as_arrays(&run.rec.vertices),
            &run.rec.dome.triangles,
            Some(&colors),
            views,
            300,
            run.params.frequency <= 24,
        );
        self.write(&format!("{}-views.png", run.id), &png)
    }

    fn distance_colors(&self, run: &Run) -> Option<Vec<[u8; 3]>> {
        let gt = run.gt.as_ref()?;
        let rel: Vec<f64> = gt.mesh_to_gt.iter().map(|d| d / gt.diagonal).collect();
        Some(render::colormap(&rel, DIST_RANGE.0, DIST_RANGE.1))
    }

    fn angle_histogram(&self, name: &str, title: &str, runs: &[usize]) -> Result<String> {
        let angles: Vec<Vec<f64>> = runs
            .iter()
            .map(|&i| mesh_angles_deg(&self.runs[i]))
            .collect();
        let series: Vec<Series> = runs
            .iter()
            .zip(&angles)
            .map(|(&i, a)| Series {
                label: &self.runs[i].label,
                values: a,
            })
            .collect();
        let svg = chart::histogram_svg(
            title,
            "mesh angle (degrees)",
            &series,
            0.0,
            120.0,
            48,
            &[30.0, 60.0],
        );
        self.write(name, svg.as_bytes())
    }

    fn fit_chart(&self, name: &str, title: &str, runs: &[usize]) -> Result<String> {
        let labels: Vec<&str> = runs.iter().map(|&i| self.runs[i].label.as_str()).collect();
        let cloud: Vec<f64> = runs
            .iter()
            .map(|&i| 100.0 * self.runs[i].fit_cloud().mean_rel)
            .collect();
        let gt: Vec<f64> = runs
            .iter()
            .map(|&i| {
                self.runs[i]
                    .gt
                    .as_ref()
                    .map_or(f64::NAN, |g| 100.0 * g.two_sided().mean_rel)
            })
            .collect();
        let svg = chart::bar_chart_svg(
            title,
            "two-sided mean distance (% of diagonal)",
            &labels,
            &[
                Series {
                    label: "to the cloud",
                    values: &cloud,
                },
                Series {
                    label: "to the ground truth",
                    values: &gt,
                },
            ],
            true,
        );
        self.write(name, svg.as_bytes())
    }

    fn distortion_chart(&self, name: &str, title: &str, runs: &[usize]) -> Result<String> {
        let labels: Vec<&str> = runs.iter().map(|&i| self.runs[i].label.as_str()).collect();
        let ad: Vec<f64> = runs
            .iter()
            .map(|&i| self.runs[i].rec.measures.angles.angle_distortion_deg.mean)
            .collect();
        let dev: Vec<f64> = runs
            .iter()
            .map(|&i| self.runs[i].rec.measures.angles.mean_abs_dev_from_60_deg)
            .collect();
        let svg = chart::bar_chart_svg(
            title,
            "degrees",
            &labels,
            &[
                Series {
                    label: "angle distortion |θ_mesh − θ_sphere|, mean",
                    values: &ad,
                },
                Series {
                    label: "|θ − 60°|, mean",
                    values: &dev,
                },
            ],
            false,
        );
        self.write(name, svg.as_bytes())
    }

    fn validate(&mut self, rel: &str, path: &Path) {
        let r = crate::gltf_validator::validate(path).map(|v| {
            (
                v["numErrors"].as_u64().unwrap_or(u64::MAX),
                v["numWarnings"].as_u64().unwrap_or(0),
            )
        });
        self.validator.push((rel.to_string(), r));
    }
}

fn as_arrays(v: &[DVec3]) -> Vec<[f64; 3]> {
    v.iter().map(|p| p.to_array()).collect()
}

/// Every interior angle of the run's mesh, in degrees (computed here from the mesh, not taken
/// from the report's binned histogram).
fn mesh_angles_deg(run: &Run) -> Vec<f64> {
    let v = &run.rec.vertices;
    run.rec
        .dome
        .triangles
        .iter()
        .flat_map(|t| {
            triangle_angles(v[t[0] as usize], v[t[1] as usize], v[t[2] as usize])
                .map(f64::to_degrees)
        })
        .collect()
}

// ---------------------------------------------------------------- tables

fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{:.4}", 100.0 * x)
    } else {
        "–".into()
    }
}

fn side(s: Option<Side>) -> String {
    match s {
        Some(s) if s.count > 0 => format!("{} / {}", pct(s.mean_rel), pct(s.max_rel)),
        _ => "–".into(),
    }
}

fn table(headers: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = format!("| {} |\n|", headers.join(" | "));
    for _ in headers {
        s.push_str(" --- |");
    }
    s.push('\n');
    for r in rows {
        let _ = writeln!(s, "| {} |", r.join(" | "));
    }
    s
}

fn schedule(p: &Params) -> (String, String) {
    let t = &p.train;
    let pair = |a: f64, b: f64| {
        if a == b {
            format!("{a}")
        } else {
            format!("{a}→{b}")
        }
    };
    (pair(t.alpha.0, t.alpha.1), pair(t.sigma.0, t.sigma.1))
}

fn method(p: &Params) -> &'static str {
    match p.train.method {
        Method::Cssm => "CSSM",
        Method::Ssom => "SSOM",
    }
}

/// The main table: the paper's measures and this project's quality and fit figures.
fn runs_table(lab: &Lab, runs: &[usize]) -> String {
    let headers = [
        "run",
        "method",
        "f (V)",
        "epochs",
        "α",
        "σ",
        "fitting stage",
        "Q_total",
        "K_total",
        "E_total",
        "quasi-conf. mean",
        "angle dist. mean (°)",
        "conformal map: quasi-conf. mean / p95, angle dist. mean (°), flipped",
        "angles < 30°",
        "fit to cloud: mean / max (% diag)",
        "to ground truth: mean / max (% diag)",
        "closed, genus",
        "self-int. pairs",
        "time (s)",
    ];
    let rows: Vec<Vec<String>> = runs
        .iter()
        .map(|&i| {
            let r = &lab.runs[i];
            let m = &r.rec.measures;
            let (a, s) = schedule(&r.params);
            vec![
                r.label.clone(),
                method(&r.params).into(),
                format!("{} ({})", r.params.frequency, r.rec.dome.vertex_count()),
                r.params.train.epochs.to_string(),
                a,
                s,
                if r.params.refine.iterations > 0 {
                    format!("{} it.", r.params.refine.iterations)
                } else {
                    "none".into()
                },
                one_plus(m.paper.Q_total),
                one_plus(m.paper.K_total),
                format!("{:.4e}", m.paper.E_total),
                format!("{:.4}", m.distortion.quasi_conformal.mean),
                format!("{:.2}", m.angles.angle_distortion_deg.mean),
                m.conformal_map.as_ref().map_or("–".into(), |c| {
                    format!(
                        "{:.4} / {:.4}, {:.2}, {}",
                        c.quasi_conformal.mean,
                        c.quasi_conformal.p95,
                        c.angle_distortion_deg.mean,
                        c.flipped_triangles
                    )
                }),
                format!("{:.2}%", 100.0 * m.angles.below_30_share),
                side(Some(r.fit_cloud())),
                side(r.gt.as_ref().map(|g| g.two_sided())),
                format!(
                    "{}, {}",
                    if m.topology.closed { "yes" } else { "no" },
                    m.topology.genus.map_or("–".to_string(), |g| g.to_string())
                ),
                m.topology.self_intersecting_pairs.to_string(),
                format!("{:.1}", r.wall_s),
            ]
        })
        .collect();
    table(&headers, &rows)
}

fn paper_comparison(lab: &Lab, table_no: usize, ours: &[usize]) -> String {
    let (name, rows) = PAPER_TABLES[table_no];
    let mut out = Vec::new();
    for (k, (label, q, kk, e)) in rows.iter().enumerate() {
        let r = &lab.runs[ours[k]];
        let m = &r.rec.measures.paper;
        out.push(vec![
            format!("paper {name}: {label}"),
            format!("{q}"),
            format!("{kk}"),
            format!("{e}"),
        ]);
        out.push(vec![
            format!("here: {}", r.label),
            one_plus(m.Q_total),
            one_plus(m.K_total),
            format!("{:.4e}", m.E_total),
        ]);
    }
    table(&["", "Q_total", "K_total", "E_total"], &out)
}

/// A measure close to 1 as `1 + x` (x in scientific notation), so that its digits show.
fn one_plus(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    let d = v - 1.0;
    if d.abs() >= 0.01 {
        format!("{v:.4}")
    } else if d >= 0.0 {
        format!("1 + {d:.2e}")
    } else {
        format!("1 − {:.2e}", -d)
    }
}

fn img(alt: &str, path: &str) -> String {
    format!("![{alt}]({path})\n")
}

/// `lower`/`higher`/`equal` of a against b: generated wording for the comparisons.
fn cmp_word(a: f64, b: f64) -> &'static str {
    if a < b {
        "lower"
    } else if a > b {
        "higher"
    } else {
        "equal"
    }
}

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
    let spot_norm = engine::normalize::Normalization::of(&spot);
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

fn section_igea(
    lab: &Lab,
    doc: &mut String,
    t12: &[usize],
    defaults: &[usize],
    all: &[usize],
) -> Result<()> {
    let _ = writeln!(doc, "## 1. Igea: the paper's Tables 1 and 2\n");
    let r = &lab.runs[t12[0]];
    let (a, s) = schedule(&r.params);
    let _ = writeln!(
        doc,
        "CSSM and SSOM on `{}` ({} points) with the paper's schedule (α {a}, σ {s}, seed {}), \
         at f = {} ({} epochs) and f = {} ({} epochs), then the default's sphere schedule \
         (σ ending at {}, then {} iterations of the fitting stage; what the default preset runs \
         where its wrapping stage declines, and the default before it). Ground truth: `igea.ply`.\n",
        r.cloud,
        r.points,
        r.params.train.seed,
        lab.runs[t12[0]].params.frequency,
        lab.runs[t12[0]].params.train.epochs,
        lab.runs[t12[2]].params.frequency,
        lab.runs[t12[2]].params.train.epochs,
        lab.runs[defaults[0]].params.train.sigma.1,
        lab.runs[defaults[0]].params.refine.iterations,
    );
    doc.push_str(&runs_table(lab, all));
    doc.push('\n');
    let _ = writeln!(doc, "The paper's published measures beside ours:\n");
    doc.push_str(&paper_comparison(lab, 0, &t12[0..2]));
    doc.push('\n');
    doc.push_str(&paper_comparison(lab, 1, &t12[2..4]));
    doc.push('\n');
    for pair in [&t12[0..2], &t12[2..4], defaults] {
        let (c, s) = (&lab.runs[pair[0]], &lab.runs[pair[1]]);
        let _ = writeln!(
            doc,
            "- {} vs {}: the CSSM's mean angle distortion is {} ({:.2}° vs {:.2}°), its \
             quasi-conformal distortion {} ({:.4} vs {:.4}), its two-sided distance to the \
             ground truth {} ({}% vs {}%).",
            c.label,
            s.label,
            cmp_word(
                c.rec.measures.angles.angle_distortion_deg.mean,
                s.rec.measures.angles.angle_distortion_deg.mean
            ),
            c.rec.measures.angles.angle_distortion_deg.mean,
            s.rec.measures.angles.angle_distortion_deg.mean,
            cmp_word(
                c.rec.measures.distortion.quasi_conformal.mean,
                s.rec.measures.distortion.quasi_conformal.mean
            ),
            c.rec.measures.distortion.quasi_conformal.mean,
            s.rec.measures.distortion.quasi_conformal.mean,
            cmp_word(gt_mean(c), gt_mean(s)),
            pct(gt_mean(c)),
            pct(gt_mean(s)),
        );
    }
    doc.push('\n');
    doc.push_str(&img(
        "fit of the Igea runs",
        &lab.fit_chart(
            "igea-fit.svg",
            "Igea: distance to the cloud and to the ground truth",
            all,
        )?,
    ));
    doc.push_str(&img(
        "distortion of the Igea runs",
        &lab.distortion_chart("igea-distortion.svg", "Igea: angle distortion", all)?,
    ));
    let _ = writeln!(
        doc,
        "\nRenderings (front and side, orthographic), coloured by the per-vertex \
         quasi-conformal distortion s1/s2 (colour bar below):\n"
    );
    doc.push_str(&img(
        "quasi-conformal colour bar",
        &lab.write(
            "qc-colorbar.svg",
            render::colorbar_svg("quasi-conformal distortion s1/s2", QC_RANGE.0, QC_RANGE.1)
                .as_bytes(),
        )?,
    ));
    doc.push('\n');
    render_grid(lab, doc, all, &[FRONT, SIDE])?;
    Ok(())
}

fn gt_mean(r: &Run) -> f64 {
    r.gt.as_ref().map_or(f64::NAN, |g| g.two_sided().mean_rel)
}

fn render_grid(lab: &Lab, doc: &mut String, runs: &[usize], views: &[View]) -> Result<()> {
    let mut rows = Vec::new();
    for &i in runs {
        let r = &lab.runs[i];
        let path = lab.views(r, views, None)?;
        rows.push(vec![r.label.clone(), format!("![{}]({path})", r.label)]);
    }
    doc.push_str(&table(&["run", "mesh"], &rows));
    doc.push('\n');
    Ok(())
}

fn section_spot(lab: &Lab, doc: &mut String, t3: &[usize]) -> Result<()> {
    let _ = writeln!(doc, "## 2. Spot: the paper's Table 3 and Fig. 11\n");
    let r = &lab.runs[t3[0]];
    let (a, s) = schedule(&r.params);
    let _ = writeln!(
        doc,
        "A shape with protrusions (legs, horns, ears): `{}` ({} points), f = {}, {} epochs, \
         α {a}, σ {s} for the CSSM; the SSOM with σ starting at {} and at {} as in the paper \
         (which reports that its SSOM failed to learn at σ0 = 0.3); and the project's default \
         CSSM. Ground truth: `spot.obj`.\n",
        r.cloud,
        r.points,
        r.params.frequency,
        r.params.train.epochs,
        lab.runs[t3[1]].params.train.sigma.0,
        lab.runs[t3[2]].params.train.sigma.0,
    );
    doc.push_str(&runs_table(lab, t3));
    doc.push('\n');
    doc.push_str(&paper_comparison(lab, 2, &[t3[0], t3[2]]));
    doc.push('\n');
    for &k in &t3[1..3] {
        let (c, s) = (&lab.runs[t3[0]], &lab.runs[k]);
        let t = &s.rec.measures.topology;
        let _ = writeln!(
            doc,
            "- {} vs {}: the SSOM {} ({} self-intersecting pairs, {} folded edges, distance to \
             the ground truth {}%); the CSSM's mean angle distortion is {} ({:.2}° vs {:.2}°), \
             its K_total {} ({} vs {}), its distance to the ground truth {} ({}% vs {}%).",
            c.label,
            s.label,
            if t.self_intersecting_pairs == 0 && gt_mean(s) < 2.0 * gt_mean(c) {
                "learned the shape (unlike the paper's at σ0 = 0.3)"
            } else {
                "did not learn the shape cleanly"
            },
            t.self_intersecting_pairs,
            t.folded_edges,
            pct(gt_mean(s)),
            cmp_word(
                c.rec.measures.angles.angle_distortion_deg.mean,
                s.rec.measures.angles.angle_distortion_deg.mean
            ),
            c.rec.measures.angles.angle_distortion_deg.mean,
            s.rec.measures.angles.angle_distortion_deg.mean,
            cmp_word(c.rec.measures.paper.K_total, s.rec.measures.paper.K_total),
            one_plus(c.rec.measures.paper.K_total),
            one_plus(s.rec.measures.paper.K_total),
            cmp_word(gt_mean(c), gt_mean(s)),
            pct(gt_mean(c)),
            pct(gt_mean(s)),
        );
    }
    let _ = writeln!(
        doc,
        "\nThe paper saw a large gap between the two methods on its second model; whether the \
         gap appears here can be read from the rows above. Neither method reaches Spot's legs \
         and horns fully at f = {} (the paper's conclusion says protrusions need extra nodes), \
         which the distance maxima and the renderings show.\n",
        lab.runs[t3[0]].params.frequency
    );
    doc.push_str(&img(
        "fit of the Spot runs",
        &lab.fit_chart(
            "spot-fit.svg",
            "Spot: distance to the cloud and to the ground truth",
            t3,
        )?,
    ));
    doc.push_str(&img(
        "distortion of the Spot runs",
        &lab.distortion_chart("spot-distortion.svg", "Spot: angle distortion", t3)?,
    ));
    doc.push('\n');
    render_grid(lab, doc, t3, &[SIDE, SPOT_FRONT])?;
    Ok(())
}

fn section_histograms(
    lab: &Lab,
    doc: &mut String,
    t12: &[usize],
    defaults: &[usize],
    t3: &[usize],
) -> Result<()> {
    let _ = writeln!(doc, "## 3. Mesh angles: the paper's Fig. 12\n");
    let _ = writeln!(
        doc,
        "Every interior angle of each mesh (share per 2.5° bin; 60° is the ideal, 30° the \
         threshold of the angle target).\n"
    );
    let groups: [(&str, &str, &[usize]); 4] = [
        (
            "angles-igea-f16.svg",
            "Igea, f = 16, paper schedule",
            &t12[0..2],
        ),
        (
            "angles-igea-f24.svg",
            "Igea, f = 24, paper schedule",
            &t12[2..4],
        ),
        (
            "angles-igea-default.svg",
            "Igea, default schedule",
            defaults,
        ),
        ("angles-spot.svg", "Spot", t3),
    ];
    for (name, title, runs) in groups {
        doc.push_str(&img(title, &lab.angle_histogram(name, title, runs)?));
    }
    doc.push('\n');
    Ok(())
}

fn section_morph(lab: &mut Lab, doc: &mut String, morph: usize, from: Vec<DVec3>) -> Result<()> {
    let _ = writeln!(
        doc,
        "## 4. Morphing Igea into Spot: the paper's Figs. 13 and 14\n"
    );
    let r = &lab.runs[morph];
    let (a, s) = schedule(&r.params);
    let _ = writeln!(
        doc,
        "The default-schedule Igea CSSM mesh (carried into Spot's normalized frame) is the \
         starting network; the CSSM then learns `{}` for {} epochs, α {a}, σ {s}, keeping a \
         snapshot every {} epochs.\n",
        r.cloud, r.params.train.epochs, r.params.train.snapshot_every
    );
    // The sequence as one .glb: the start, every snapshot, the final mesh.
    let frames: Vec<Vec<DVec3>> = r
        .snapshots
        .iter()
        .map(|(_, w)| w.clone())
        .chain(std::iter::once(r.rec.vertices.clone()))
        .collect();
    let first = report::snapshot_mesh(
        &r.rec.dome,
        &from,
        serde_json::json!({ "frames": frames.len() + 1, "from": "igea-default-cssm", "to": "spot-50k.ply" }),
    );
    let glb = write::glb_morph_sequence(&first, &frames, 0.5)?;
    let glb_rel = lab.write("morph-igea-to-spot.glb", &glb)?;
    let _ = writeln!(
        doc,
        "[`{glb_rel}`]({glb_rel}): the whole sequence ({} keyframes) as one glTF binary with \
         morph targets and an animation `morph` that plays it (open it in any glTF viewer).\n",
        frames.len() + 1
    );
    // A strip of frames.
    let mut epochs: Vec<String> = vec!["start".into()];
    epochs.extend(r.snapshots.iter().map(|(e, _)| format!("epoch {e}")));
    epochs.push("final".into());
    let all_frames: Vec<&[DVec3]> = std::iter::once(from.as_slice())
        .chain(frames.iter().map(|f| f.as_slice()))
        .collect();
    let step = (all_frames.len() / 6).max(1);
    let mut picks: Vec<usize> = (0..all_frames.len()).step_by(step).collect();
    if *picks.last().unwrap() != all_frames.len() - 1 {
        picks.push(all_frames.len() - 1);
    }
    let mut cells = Vec::new();
    for &k in &picks {
        let png = render::render_views_png(
            &as_arrays(all_frames[k]),
            &r.rec.dome.triangles,
            None,
            &[SIDE],
            200,
            false,
        );
        let path = lab.write(&format!("morph-frame-{k:02}.png"), &png)?;
        cells.push(format!("![{}]({path})", epochs[k]));
    }
    let headers: Vec<&str> = picks.iter().map(|&k| epochs[k].as_str()).collect();
    doc.push_str(&table(&headers, &[cells]));
    doc.push('\n');
    // Fig. 14: per-vertex total non-conformality log M_i, double-logged.
    let ll: Vec<f64> = r.rec.log_m.iter().map(|m| m.max(0.0).ln_1p()).collect();
    let mut sorted: Vec<f64> = ll.iter().copied().filter(|x| x.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    let q = |f: f64| sorted[((sorted.len() - 1) as f64 * f) as usize];
    let (lo, hi) = (q(0.02), q(0.98).max(q(0.02) + 1e-12));
    let colors = render::colormap(&ll, lo, hi);
    let png = render::render_views_png(
        &as_arrays(&r.rec.vertices),
        &r.rec.dome.triangles,
        Some(&colors),
        &[SIDE, SPOT_FRONT],
        300,
        false,
    );
    let path = lab.write("morph-log-m.png", &png)?;
    let bar = lab.write(
        "morph-log-m-colorbar.svg",
        render::colorbar_svg("ln(1 + ln M_i), 2nd to 98th percentile", lo, hi).as_bytes(),
    )?;
    let _ = writeln!(
        doc,
        "Per-vertex total non-conformality metric M_i accumulated over the morph (the paper's \
         Fig. 14, double-logged: colour = ln(1 + ln M_i)), on the final mesh:\n"
    );
    doc.push_str(&img("log M on the morphed mesh", &path));
    doc.push_str(&img("log M colour bar", &bar));
    doc.push('\n');
    doc.push_str(&runs_table(lab, &[morph]));
    doc.push('\n');
    let abs = lab.figures.join("morph-igea-to-spot.glb");
    lab.validate(&glb_rel, &abs);
    Ok(())
}

fn section_hole(lab: &mut Lab, doc: &mut String, defaults: &[usize]) -> Result<()> {
    let _ = writeln!(doc, "## 5. Hole recovery: the paper's Fig. 15\n");
    let full = lab.read_points("igea-50k.ply")?;
    let holed_full = lab.read_points("igea-50k-hole.ply")?;
    let gt = lab.ground_truth("igea.ply")?.clone();
    let (region, removed) = surface::hole_region(&full, &holed_full, &gt);
    let in_region = region.iter().filter(|&&r| r).count();
    let holed = lab.scale.cloud(holed_full);
    let mut p = Params::preset(Preset::Paper);
    p.frequency = 36;
    p.train.alpha = (0.01, 0.01);
    p.train.sigma = (0.2, 0.01);
    let paper_run = lab.run(
        "hole-paper",
        "hole, paper schedule",
        "igea-50k-hole.ply",
        &holed,
        Some("igea.ply"),
        lab_scale(lab.scale.quick, p),
        Start::Sphere,
    )?;
    let default_run = lab.run(
        "hole-default",
        "hole, default schedule",
        "igea-50k-hole.ply",
        &holed,
        Some("igea.ply"),
        lab_scale(lab.scale.quick, default_params(Method::Cssm)),
        Start::Sphere,
    )?;
    let r = &lab.runs[paper_run];
    let (a, s) = schedule(&r.params);
    let _ = writeln!(
        doc,
        "`igea-50k-hole.ply` lacks {removed} of the cloud's points around the right cheek. \
         The hole region is the part of the ground truth nearest to those points ({in_region} \
         of its {} vertices). Two runs: the paper's (f = {}, {} vertices, α {a}, σ {s}, {} \
         epochs) and the default's sphere schedule (the cloud has a hole, so the default's \
         wrapping stage declines); and, for reference, that schedule on the \
         complete cloud (section 1) measured in the same region.\n",
        gt.points.len(),
        r.params.frequency,
        r.rec.dome.vertex_count(),
        r.params.train.epochs,
    );
    let mut rows = Vec::new();
    for &i in &[paper_run, default_run, defaults[0]] {
        let run = &lab.runs[i];
        let g = run.gt.as_ref().expect("measured against igea.ply");
        let (inside, outside) = g.split(&run.rec.vertices, &gt, &region);
        let t = &run.rec.measures.topology;
        rows.push(vec![
            format!("{} (`{}`)", run.label, run.cloud),
            format!(
                "{}, genus {}",
                if t.closed { "closed" } else { "open" },
                t.genus.map_or("–".into(), |g| g.to_string())
            ),
            t.self_intersecting_pairs.to_string(),
            side(Some(inside)),
            side(Some(outside)),
            format!("{:.1}", run.wall_s),
        ]);
    }
    doc.push_str(&table(
        &[
            "run",
            "mesh",
            "self-int. pairs",
            "to ground truth inside the hole: mean / max (% diag)",
            "outside the hole",
            "time (s)",
        ],
        &rows,
    ));
    doc.push('\n');
    let _ = writeln!(
        doc,
        "Renderings from the hole's side, coloured by each vertex's distance to the ground \
         truth (0 to {}% of the diagonal):\n",
        100.0 * DIST_RANGE.1
    );
    doc.push_str(&img(
        "distance colour bar",
        &lab.write(
            "distance-colorbar.svg",
            render::colorbar_svg(
                "distance to the ground truth (% of diagonal)",
                100.0 * DIST_RANGE.0,
                100.0 * DIST_RANGE.1,
            )
            .as_bytes(),
        )?,
    ));
    distance_grid(
        lab,
        doc,
        &[paper_run, default_run],
        &[SIDE, FRONT, OTHER_SIDE],
    )
}

/// A table of renderings coloured by each vertex's distance to the ground truth.
fn distance_grid(lab: &Lab, doc: &mut String, runs: &[usize], views: &[View]) -> Result<()> {
    let mut rows = Vec::new();
    for &i in runs {
        let run = &lab.runs[i];
        let path = lab.views(run, views, lab.distance_colors(run))?;
        rows.push(vec![run.label.clone(), format!("![{}]({path})", run.label)]);
    }
    doc.push_str(&table(&["run", "mesh"], &rows));
    doc.push('\n');
    Ok(())
}

fn section_mixed(lab: &mut Lab, doc: &mut String, igea: &[DVec3]) -> Result<()> {
    let _ = writeln!(doc, "## 6. Mixed patterns: the paper's Fig. 16\n");
    let (deg, scale) = (15.0, 1.05);
    let t = surface::similarity(igea, deg, scale);
    let mixed: Vec<DVec3> = igea
        .iter()
        .copied()
        .chain(igea.iter().map(|&p| t(p)))
        .collect();
    let gt = lab.ground_truth("igea.ply")?.clone();
    let gt2 = MeshData {
        points: gt.points.iter().map(|&p| t(p)).collect(),
        triangles: gt.triangles.clone(),
    };
    let mut runs = Vec::new();
    for s1 in [0.1, 0.01] {
        let mut p = Params::preset(Preset::Paper);
        p.frequency = 36;
        p.train.alpha = (0.01, 0.01);
        p.train.sigma = (0.2, s1);
        runs.push(lab.run(
            &format!("mixed-s{}", s1.to_string().replace('.', "")),
            &format!("mixed, σ 0.2→{s1}"),
            "igea-50k.ply + its copy",
            &mixed,
            None,
            lab_scale(lab.scale.quick, p),
            Start::Sphere,
        )?);
    }
    let r = &lab.runs[runs[0]];
    let _ = writeln!(
        doc,
        "`igea-50k.ply` together with a copy of itself rotated by {deg}° about the vertical \
         (y) axis through its centroid and scaled by {scale} ({} points in all); f = {} ({} \
         vertices), α {}, {} epochs, σ from {} to {} and to {}. The paper's point: the mesh is \
         a new head between the two, smoother with the larger final σ.\n",
        r.points,
        r.params.frequency,
        r.rec.dome.vertex_count(),
        r.params.train.alpha.0,
        r.params.train.epochs,
        r.params.train.sigma.0,
        r.params.train.sigma.1,
        lab.runs[runs[1]].params.train.sigma.1,
    );
    let stride = lab.scale.gt_stride();
    let mut rows = Vec::new();
    for &i in &runs {
        let run = &lab.runs[i];
        let a = GroundTruthFit::measure(&run.rec.vertices, &run.rec.dome.triangles, &gt, stride);
        let b = GroundTruthFit::measure(&run.rec.vertices, &run.rec.dome.triangles, &gt2, stride);
        let m = &run.rec.measures;
        rows.push(vec![
            run.label.clone(),
            side(Some(a.mesh_side())),
            side(Some(b.mesh_side())),
            side(Some(run.fit_cloud())),
            format!("{:.2}", m.angles.mean_abs_dev_from_60_deg),
            format!("{:.2}%", 100.0 * m.angles.below_30_share),
            format!("{:.4}", m.distortion.quasi_conformal.mean),
            m.topology.self_intersecting_pairs.to_string(),
            format!("{:.1}", run.wall_s),
        ]);
    }
    doc.push_str(&table(
        &[
            "run",
            "mesh → first head: mean / max (% diag)",
            "mesh → second head",
            "fit to the mixed cloud",
            "|θ − 60°| mean (°)",
            "angles < 30°",
            "quasi-conf. mean",
            "self-int. pairs",
            "time (s)",
        ],
        &rows,
    ));
    doc.push('\n');
    render_grid(lab, doc, &runs, &[FRONT, SIDE])?;
    Ok(())
}

fn section_noise(lab: &mut Lab, doc: &mut String) -> Result<()> {
    let _ = writeln!(doc, "## 7. Noise: the paper's Fig. 17\n");
    let noisy = lab.cloud("igea-50k-noise1pct.ply")?;
    let clean = lab.cloud("igea-50k.ply")?;
    let mut runs = Vec::new();
    for (name, cloud, tag) in [
        ("igea-50k-noise1pct.ply", &noisy, "noisy"),
        ("igea-50k.ply", &clean, "clean"),
    ] {
        let mut p = Params::preset(Preset::Paper);
        p.frequency = 36;
        p.train.alpha = (0.01, 0.01);
        p.train.sigma = (0.6, 0.03);
        runs.push(lab.run(
            &format!("noise-{tag}"),
            &format!("{tag} cloud"),
            name,
            cloud,
            Some("igea.ply"),
            lab_scale(lab.scale.quick, p),
            Start::Sphere,
        )?);
    }
    let r = &lab.runs[runs[0]];
    let (a, s) = schedule(&r.params);
    let _ = writeln!(
        doc,
        "`igea-50k-noise1pct.ply` is the Igea cloud plus 1% of points uniform in its bounding \
         box. f = {} ({} vertices), α {a}, σ {s}, {} epochs; the same run on the clean cloud \
         for comparison. The distance that matters is the one to the clean ground truth.\n",
        r.params.frequency,
        r.rec.dome.vertex_count(),
        r.params.train.epochs,
    );
    let mut rows = Vec::new();
    for &i in &runs {
        let run = &lab.runs[i];
        let g = run.gt.as_ref().expect("measured against igea.ply");
        rows.push(vec![
            format!("{} (`{}`, {} points)", run.label, run.cloud, run.points),
            side(Some(g.two_sided())),
            side(Some(g.mesh_side())),
            side(Some(run.fit_cloud())),
            format!("{:.4}", run.rec.measures.distortion.quasi_conformal.mean),
            format!("{:.2}%", 100.0 * run.rec.measures.angles.below_30_share),
            run.rec
                .measures
                .topology
                .self_intersecting_pairs
                .to_string(),
            format!("{:.1}", run.wall_s),
        ]);
    }
    doc.push_str(&table(
        &[
            "run",
            "to the clean ground truth: mean / max (% diag)",
            "mesh → ground truth only",
            "fit to its own cloud (outliers included)",
            "quasi-conf. mean",
            "angles < 30°",
            "self-int. pairs",
            "time (s)",
        ],
        &rows,
    ));
    doc.push('\n');
    let _ = writeln!(
        doc,
        "Coloured by the distance to the ground truth (colour bar in section 5):\n"
    );
    distance_grid(lab, doc, &runs, &[FRONT, SIDE])
}

fn section_beyond(lab: &mut Lab, doc: &mut String) -> Result<()> {
    let _ = writeln!(
        doc,
        "## 8. Beyond the paper: a genus-1 part and an open scan\n"
    );
    let mut runs = Vec::new();
    for (cloud, gt, id, label) in [
        (
            "rocker-arm-50k.ply",
            "rocker-arm.obj",
            "rocker-arm",
            "rocker arm (genus 1)",
        ),
        (
            "bunny-50k.ply",
            "stanford-bunny.obj",
            "bunny",
            "bunny (open scan)",
        ),
    ] {
        let points = lab.cloud(cloud)?;
        runs.push(lab.run(
            id,
            label,
            cloud,
            &points,
            Some(gt),
            lab_scale(lab.scale.quick, default_params(Method::Cssm)),
            Start::Sphere,
        )?);
    }
    let _ = writeln!(
        doc,
        "The default's sphere schedule on `rocker-arm-50k.ply` (a part with a through-hole: \
         no map from the sphere onto it is conformal) and on `bunny-50k.ply` (a scan with \
         holes in its base). The mesh is a deformed sphere, so it is always closed and of genus \
         0; what a job's report says about such an input is below: the distortion, the folds \
         and self-intersections, and the fit, which shows where the surface could not \
         follow.\n"
    );
    let mut rows = Vec::new();
    for &i in &runs {
        let run = &lab.runs[i];
        let m = &run.rec.measures;
        rows.push(vec![
            run.label.clone(),
            format!(
                "{}, genus {}",
                if m.topology.closed { "closed" } else { "open" },
                m.topology.genus.map_or("–".into(), |g| g.to_string())
            ),
            format!(
                "{:.4} / {:.4} / {:.4}",
                m.distortion.quasi_conformal.mean,
                m.distortion.quasi_conformal.p95,
                m.distortion.quasi_conformal.max
            ),
            format!("{:.2}", m.angles.angle_distortion_deg.mean),
            format!("{:.2}%", 100.0 * m.angles.below_30_share),
            m.topology.folded_edges.to_string(),
            m.topology.self_intersecting_pairs.to_string(),
            side(Some(run.fit_cloud())),
            format!(
                "{} / {}",
                pct(m.fit.cloud_to_mesh.p95_rel),
                pct(m.fit.cloud_to_mesh.max_rel)
            ),
            side(run.gt.as_ref().map(|g| g.two_sided())),
            format!("{:.1}", run.wall_s),
        ]);
    }
    doc.push_str(&table(
        &[
            "run",
            "mesh",
            "quasi-conf. mean / p95 / max",
            "angle dist. mean (°)",
            "angles < 30°",
            "folded edges",
            "self-int. pairs",
            "fit to cloud: mean / max (% diag)",
            "cloud → mesh p95 / max",
            "to ground truth: mean / max",
            "time (s)",
        ],
        &rows,
    ));
    doc.push('\n');
    let _ = writeln!(
        doc,
        "Coloured by the distance to the ground truth (colour bar in section 5):\n"
    );
    distance_grid(lab, doc, &runs, &[FRONT, SIDE])
}

fn git_commit() -> String {
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    match run(&["rev-parse", "--short=12", "HEAD"]) {
        Some(c) => {
            let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{c} (with uncommitted changes)")
            } else {
                c
            }
        }
        None => "unknown (not a git checkout)".into(),
    }
}

/// The 1-minute load average (Linux), to say how busy the machine was.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

fn header(lab: &Lab, args: &ExperimentsArgs, total_s: f64) -> String {
    let m = crate::bench::machine();
    let mut s = String::from("# Results: the paper's experiments, rerun\n\n");
    if args.quick {
        s.push_str(
            "> **Quick mode**: every experiment at a reduced size (subsampled clouds, small \
             domes, few epochs). These figures check that the pipeline runs; they say \
             nothing about the method.\n\n",
        );
    }
    let _ = writeln!(
        s,
        "Written by `cssm experiments{}` at commit `{}` on {} ({} hardware threads); {} runs, \
         {:.0} s of wall time in all (each run's time is in its table). Every number and \
         figure below comes from that run; only the paper's own values are quoted, and say \
         so. Rerunning gives the same document apart from the times.\n",
        if args.quick { " --quick" } else { "" },
        lab.commit,
        m["cpu"].as_str().unwrap_or("unknown CPU"),
        m["threads"],
        lab.runs.len(),
        total_s
    );
    if let (Some(a), Some(b)) = lab.load {
        let _ = writeln!(
            s,
            "The machine's 1-minute load average was {a:.1} when the runs began and {b:.1} when \
             they ended{}.\n",
            if a.max(b) > 1.5 * m["threads"].as_f64().unwrap_or(1.0) {
                ": it was busy with other work, so the times are longer than on a quiet machine"
            } else {
                ""
            }
        );
    }
    s.push_str(
        "Units: fit and ground-truth distances are relative to the bounding-box diagonal of \
         the cloud (fit) or of the ground-truth mesh, in percent; \"mean / max\" is the mean \
         over both directions pooled (cloud or ground-truth points to the mesh surface, mesh \
         vertices to the cloud or surface) and the larger of the two maxima. Q_total, K_total \
         and E_total are the paper's eqs. 17–21 evaluated in the normalized frame (SPEC §2, \
         §5) at the final α and σ. Angle distortion is |θ_mesh − θ_sphere| per corner; \
         quasi-conformal distortion s1/s2 per triangle (1 = conformal). Both are of the \
         dome map (`_SPHERE`, neuron i at n_i) unless a column says \"conformal map\": the \
         finished mesh's own conformal sphere map (`_SPHERE_CONFORMAL`, README \"Two sphere \
         maps\"), with its count of triangles turned over on the sphere.\n\n",
    );
    s.push_str(
        "Contents: 1. Igea (Tables 1, 2) · 2. Spot (Table 3, Fig. 11) · 3. Mesh angles \
         (Fig. 12) · 4. Morphing (Figs. 13, 14) · 5. Hole recovery (Fig. 15) · 6. Mixed \
         patterns (Fig. 16) · 7. Noise (Fig. 17) · 8. Genus 1 and an open scan · 9. Large \
         clouds · 10. Shapes with limbs · Differences from the paper\n\n",
    );
    s
}

fn footer(lab: &Lab) -> String {
    let mut s = String::from("## Differences from the paper\n\n");
    s.push_str(
        "- **Models.** The paper's Venus and male heads are not available; Igea (a Cyberware \
         head of the same family) stands in for them, Spot for its second model, and \
         the clouds have 50,000 points drawn from the ground-truth meshes (see \
         `../shared/data/README.md`). Its mixed-pattern test used two different heads; here \
         the second head is a rotated, scaled copy of the first.\n\
         - **Q, K, E.** The paper does not say in which units its clouds were, and Q_total and \
         E_total depend on the scale of the data and of the step sizes; ours are evaluated in \
         the normalized frame of SPEC §2, so only their closeness to 1 (Q, K) and to 0 (E) and \
         the CSSM-vs-SSOM ordering are comparable with its tables, not the digits.\n\
         - **Schedules.** Where the paper gives no epoch count (hole, mixed, noise) 80 epochs \
         are used, as in its Table 1 run; where it gives a constant α, α is constant. The \
         default's sphere schedule (σ to a smaller final value, then a fitting stage) is \
         reported beside the paper's; the service's default starts from the wrapping stage \
         (section 10) and falls back to it.\n\
         - **Ground truth.** The paper shows pictures; the distances to the ground-truth \
         meshes here are this project's addition.\n\n",
    );
    if !lab.validator.is_empty() {
        s.push_str("## Files checked by the Khronos glTF Validator\n\n");
        for (name, r) in &lab.validator {
            let _ = match r {
                Ok((e, w)) => writeln!(s, "- `{name}`: {e} errors, {w} warnings"),
                Err(e) => writeln!(s, "- `{name}`: the validator could not run ({e})"),
            };
        }
        s.push('\n');
    }
    s.push_str(
        "## Reproduce\n\n```sh\ncargo run --release -- experiments --data ../shared/data --out docs\n```\n\n\
         `--quick` runs everything at a reduced size in well under two minutes (CI runs it \
         through `cargo test --release`, test `experiments_quick_mode_writes_every_section`).\n",
    );
    s
}
