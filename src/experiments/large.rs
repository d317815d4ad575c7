//! Section 9 of `RESULTS.md`, "Large clouds" (issue 13): the default job on clouds of 50k to
//! 10M points that this experiment samples itself, uniformly by area, from a ground-truth
//! mesh (Igea's), so nothing large is stored or committed.
//!
//! Each size runs in a fresh process of this binary, `cssm bench --large N --json`
//! ([`crate::bench::large`]), so that one size's peak memory is not another's: the figure is
//! the job's high-water mark (`VmHWM` reset just before the job), its cloud included. The
//! section gives, for each size, the wall time and its stages, the job's peak memory and the
//! fit to the ground-truth mesh, and least-squares lines through them: how time and memory
//! grow with the number of points.
//!
//! `cssm experiments --large 50000,…` runs this section alone and splices it into an existing
//! `RESULTS.md` ([`splice`]), leaving every other section as it was; the whole run
//! (`cssm experiments`) writes it with the others, at [`FULL_SIZES`] (at [`QUICK_SIZES`] and
//! the quick schedule with `--quick`).

use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

use anyhow::{bail, Context, Result};
use serde_json::Value;

/// The sizes of the full run.
pub const FULL_SIZES: [usize; 5] = [50_000, 200_000, 1_000_000, 5_000_000, 10_000_000];
/// The sizes of `--quick` (CI).
pub const QUICK_SIZES: [usize; 2] = [20_000, 50_000];
/// The section's heading (what [`splice`] looks for).
pub const HEADING: &str = "## 9. Large clouds";

/// One size, as the child process measured it.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub points: usize,
    pub wall_s: f64,
    pub train_s: f64,
    pub refine_s: f64,
    pub measures_s: f64,
    pub steps: u64,
    pub job_peak_mib: Option<f64>,
    pub process_peak_mib: Option<f64>,
    /// Pooled mean and the larger maximum of the distances to the ground truth, relative to
    /// its diagonal.
    pub gt_mean_rel: f64,
    pub gt_max_rel: f64,
}

impl Row {
    /// A row from one entry of `cssm bench --large --json`'s `sizes`.
    pub fn from_bench(v: &Value) -> Result<Row> {
        let f = |x: &Value, what: &str| {
            x.as_f64()
                .with_context(|| format!("the benchmark's JSON lacks {what}"))
        };
        let t = &v["timing"];
        let two = &v["fit"]["two_sided"];
        Ok(Row {
            points: v["points"].as_u64().context("no points")? as usize,
            wall_s: f(&v["wall_s"], "wall_s")?,
            train_s: f(&t["train_s"], "timing.train_s")?,
            refine_s: f(&t["refine_s"], "timing.refine_s")?,
            measures_s: f(&t["measures_s"], "timing.measures_s")?,
            steps: t["steps"].as_u64().unwrap_or(0),
            job_peak_mib: v["job_peak_rss_mib"].as_f64(),
            process_peak_mib: v["peak_rss_mib"].as_f64(),
            gt_mean_rel: f(&two["mean_rel"], "fit.two_sided.mean_rel")?,
            gt_max_rel: f(&two["max_rel"], "fit.two_sided.max_rel")?,
        })
    }
}

/// Runs one size in a fresh process of this binary and returns its row and machine.
fn run_size(mesh: &Path, n: usize, quick: bool) -> Result<(Row, Value)> {
    let exe = std::env::current_exe().context("cannot find this binary")?;
    let mut cmd = Command::new(exe);
    cmd.arg("bench")
        .arg("--large")
        .arg(n.to_string())
        .arg("--json")
        .arg("--large-mesh")
        .arg(mesh);
    if quick {
        // The quick schedule of the other sections (Scale::params of the default preset).
        cmd.args([
            "--frequency",
            "4",
            "--epochs",
            "8",
            "--refine-iterations",
            "4",
        ]);
    }
    let out = cmd.output().context("cannot run cssm bench --large")?;
    if !out.status.success() {
        bail!(
            "cssm bench --large {n} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let v: Value = serde_json::from_slice(&out.stdout).context("cssm bench --large: bad JSON")?;
    let row = Row::from_bench(&v["sizes"][0])?;
    Ok((row, v["machine"].clone()))
}

/// The least-squares line `y = a + b·x`; `None` for fewer than two distinct `x`.
pub fn line(xy: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = xy.len() as f64;
    let mx = xy.iter().map(|p| p.0).sum::<f64>() / n;
    let my = xy.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = xy.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = xy.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (xy.len() >= 2 && sxx > 0.0).then(|| {
        let b = sxy / sxx;
        (my - b * mx, b)
    })
}

/// Runs every size (increasing) and writes the section.
pub fn section(data: &Path, mesh_name: &str, sizes: &[usize], quick: bool) -> Result<String> {
    let mesh = data.join(mesh_name);
    if !mesh.exists() {
        bail!("the ground-truth mesh {} is missing", mesh.display());
    }
    let mut sizes = sizes.to_vec();
    sizes.sort_unstable();
    sizes.dedup();
    if sizes.is_empty() || sizes[0] == 0 {
        bail!("the large-cloud sizes must be point counts above 0");
    }
    let load_before = super::load_average();
    let mut rows = Vec::new();
    let mut machine = Value::Null;
    let began = std::time::Instant::now();
    for &n in &sizes {
        eprintln!("9. Large clouds: {n} points");
        let (row, m) = run_size(&mesh, n, quick)?;
        rows.push(row);
        machine = m;
    }
    let total = began.elapsed().as_secs_f64();
    Ok(render(
        &rows,
        &super::git_commit(),
        &machine,
        mesh_name,
        quick,
        (load_before, super::load_average()),
        total,
    ))
}

fn mib(x: Option<f64>) -> String {
    x.map_or("–".into(), |m| format!("{m:.0}"))
}

/// The section's Markdown from measured rows (kept apart from the runs so that it is tested
/// on its own).
pub fn render(
    rows: &[Row],
    commit: &str,
    machine: &Value,
    mesh_name: &str,
    quick: bool,
    load: (Option<f64>, Option<f64>),
    total_s: f64,
) -> String {
    let mut s = format!("{HEADING}\n\n");
    if quick {
        s.push_str(
            "> Quick mode: small clouds and the quick schedule; these figures check the \
             experiment's code path only.\n\n",
        );
    }
    let ext = crate::bench::shapes::extension_list(machine);
    let threads = machine["threads"].as_f64().unwrap_or(1.0);
    let loads = match load {
        (Some(a), Some(b)) => format!(
            "; 1-minute load average {a:.1} before, {b:.1} after{}",
            if a.max(b) > 1.5 * threads {
                ": busy with other work, so the times are longer and noisier than on a quiet \
                 machine; the memory figures are not affected"
            } else {
                ""
            }
        ),
        _ => String::new(),
    };
    let default = crate::engine::Params::preset(crate::engine::Preset::Default);
    let _ = writeln!(
        s,
        "Issue 13, at commit `{}`: the default job (f = {}, {} vertices; {}an epoch of the job's \
         dome visits at most `train.steps_per_neuron` = {} points per neuron, the refine stage \
         fits a sample of at most `refine.points_per_neuron` = {} points per neuron) on clouds sampled \
         uniformly by area from `{mesh_name}` (seed 1) by this experiment, so nothing large \
         is stored. Each size ran in a fresh process (`cssm bench --large N --json`) on {} \
         ({} hardware threads{}{}), {:.0} s in all. \"Job peak\" is the process's peak \
         resident memory from just before the job to its end (the mark reset then), which \
         counts the cloud itself (24 bytes a point); the fit is to the ground-truth mesh \
         (mean over both directions pooled / the larger maximum, % of its diagonal).\n",
        commit,
        default.frequency,
        crate::engine::dome::vertex_count(default.frequency),
        default.coarse.map_or(String::new(), |c| format!(
            "its first {} epochs on the f = {} dome, ",
            c.epochs, c.frequency
        )),
        default.train.steps_per_neuron,
        default.refine.points_per_neuron,
        machine["cpu"].as_str().unwrap_or("an unknown CPU"),
        machine["threads"],
        if ext.is_empty() {
            String::new()
        } else {
            format!("; {ext}")
        },
        loads,
        total_s,
    );
    let base = rows.first().map_or(f64::NAN, |r| r.wall_s);
    let table_rows: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                format!("{}", r.points),
                format!("{:.1}", r.wall_s),
                format!("{:.2}×", r.wall_s / base),
                format!("{:.1} / {:.1} / {:.1}", r.train_s, r.refine_s, r.measures_s),
                format!("{}", r.steps),
                mib(r.job_peak_mib),
                format!(
                    "{:.4}% / {:.3}%",
                    100.0 * r.gt_mean_rel,
                    100.0 * r.gt_max_rel
                ),
            ]
        })
        .collect();
    s.push_str(&super::table(
        &[
            "points",
            "wall s",
            "× smallest",
            "training / fitting / measures s",
            "training steps",
            "job peak MiB",
            "fit to ground truth mean / max",
        ],
        &table_rows,
    ));
    let time = line(
        &rows
            .iter()
            .map(|r| (r.points as f64, r.wall_s))
            .collect::<Vec<_>>(),
    );
    let mem = line(
        &rows
            .iter()
            .filter_map(|r| Some((r.points as f64, r.job_peak_mib?)))
            .collect::<Vec<_>>(),
    );
    s.push_str("\nHow they grow (least-squares lines through the rows above):\n\n");
    if let Some((a, b)) = time {
        let _ = writeln!(
            s,
            "- **Time**: {a:.1} s + {:.2} s per million points. The online stage and the \
             refine stage cost a fixed number of steps once the cloud is above their \
             budgets; what grows with the cloud is each epoch's shuffle of all point indices \
             and, above all, the measures, which visit every point (every point's distance \
             to the mesh surface, the paper's Q, K, E, the genus estimate's voxels): at the \
             largest size they are most of the job.",
            b * 1e6
        );
    }
    if let Some((a, b)) = mem {
        let _ = writeln!(
            s,
            "- **Memory**: {a:.0} MiB + {:.1} bytes per point. The cloud (24 bytes a point, \
             one copy: training reads it normalized on the fly), one distance per point (8) \
             and its sorted copy for the percentiles (8), the shuffled indices (4) and the \
             nearest-point index (4) are what grows; the dome's own arrays are fixed.",
            b * 1_048_576.0
        );
    }
    s.push_str(
        "- **Fit**: the same at every size: the budgets sample the cloud evenly, so more \
         points do not move the mesh closer to the surface at f = 16 (a finer dome would).\n\
         - `--preset paper` keeps the paper's schedule, 80 epochs over every point, so its \
         time grows in proportion to the cloud.\n\n\
         Screened Poisson on the same clouds, for the ratios the issue asks for, is \
         `cssm bench --large 50000,1000000 --anchor` (Open3D through `tools/anchor/run.sh`); \
         it is not part of this document.\n\n",
    );
    s
}

/// `doc` with its large-cloud section replaced by `section` (from [`HEADING`] to the next
/// `## ` heading), or the section inserted before "## Differences from the paper" (at the end
/// if that is missing too); the contents line gains the entry if it lacks it.
pub fn splice(doc: &str, section: &str) -> String {
    super::splice::splice_section(
        doc,
        HEADING,
        section,
        " · 9. Large clouds",
        "8. Genus 1 and an open scan",
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_line_through_exact_points_is_recovered() {
        let xy: Vec<(f64, f64)> = [1e4, 5e4, 2e5, 1e6]
            .iter()
            .map(|&x| (x, 3.0 + 2e-6 * x))
            .collect();
        let (a, b) = line(&xy).unwrap();
        assert!((a - 3.0).abs() < 1e-9 && (b - 2e-6).abs() < 1e-15);
        assert_eq!(line(&[(1.0, 2.0)]), None);
        assert_eq!(line(&[(1.0, 2.0), (1.0, 3.0)]), None);
    }

    fn row(points: usize, wall_s: f64, mib: f64) -> Row {
        Row {
            points,
            wall_s,
            train_s: wall_s * 0.8,
            refine_s: 1.0,
            measures_s: 0.5,
            steps: 4_000_000,
            job_peak_mib: Some(mib),
            process_peak_mib: Some(mib + 10.0),
            gt_mean_rel: 0.000_44,
            gt_max_rel: 0.004,
        }
    }

    #[test]
    fn rows_read_the_benchmarks_json() {
        let v = json!({
            "points": 50000, "wall_s": 18.5, "job_peak_rss_mib": 40.0, "peak_rss_mib": 50.0,
            "timing": {"train_s": 15.0, "refine_s": 2.0, "measures_s": 1.0, "steps": 4000000},
            "fit": {"two_sided": {"mean_rel": 0.00044, "max_rel": 0.004}},
        });
        let r = Row::from_bench(&v).unwrap();
        assert_eq!(r.points, 50_000);
        assert_eq!(r.job_peak_mib, Some(40.0));
        assert_eq!(r.steps, 4_000_000);
        assert!(Row::from_bench(&json!({"points": 3})).is_err());
    }

    #[test]
    fn the_section_has_a_row_per_size_and_the_growth_lines() {
        let rows = [row(50_000, 18.0, 60.0), row(1_000_000, 21.0, 110.0)];
        let m = json!({"cpu": "Test CPU", "threads": 2,
                       "vector_extensions": {"avx2": true, "avx512f": false, "fma": true}});
        let s = render(
            &rows,
            "abc",
            &m,
            "igea.ply",
            false,
            (Some(0.5), Some(1.0)),
            40.0,
        );
        assert!(s.starts_with(HEADING));
        assert!(s.contains("| 50000 | 18.0 | 1.00× |"), "{s}");
        assert!(s.contains("| 1000000 | 21.0 | 1.17× |"), "{s}");
        // (21 − 18) s over 950k points; (110 − 60) MiB over 950k points.
        assert!(s.contains("+ 3.16 s per million points"), "{s}");
        assert!(s.contains(&format!(
            "+ {:.1} bytes per point",
            50.0 * 1_048_576.0 / 950_000.0
        )));
        assert!(s.contains("Test CPU (2 hardware threads; avx2, fma; 1-minute load average 0.5"));
        assert!(!s.contains("busy"));
        assert!(!s.contains("NaN"));
        let busy = render(
            &rows,
            "abc",
            &m,
            "igea.ply",
            false,
            (Some(3.5), Some(1.0)),
            40.0,
        );
        assert!(busy.contains("3.5 before, 1.0 after: busy with other work"));
    }

    #[test]
    fn splicing_replaces_the_section_or_inserts_it_before_the_differences() {
        let doc = "# R\n\nContents: 8. Genus 1 and an open scan · Differences from the paper\n\n\
                   ## 8. Beyond\n\ntext\n\n## Differences from the paper\n\nend\n";
        let one = splice(doc, "## 9. Large clouds\n\nfirst\n\n");
        assert!(one.contains("text\n\n## 9. Large clouds\n\nfirst\n\n## Differences"));
        assert!(one.contains("open scan · 9. Large clouds · Differences"));
        let two = splice(&one, "## 9. Large clouds\n\nsecond\n\n");
        assert!(two.contains("## 9. Large clouds\n\nsecond\n\n## Differences"));
        assert!(!two.contains("first"));
        assert_eq!(two.matches(HEADING).count(), 1);
        assert_eq!(two.matches("9. Large clouds ·").count(), 1);
        assert_eq!(splice(&two, "## 9. Large clouds\n\nsecond\n\n"), two);
    }
}
