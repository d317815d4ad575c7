//! Section 10 of `RESULTS.md`: shapes with limbs (issue 9). The default schedule at f = 16
//! and 32 on `horse-50k.ply` and `armadillo-50k.ply`, one ablation row per stage of the
//! default (the equal-area placement, the refine stage), the sphere schedule (the default's
//! fallback) and the paper's schedule beside it, and with `--anchor` Open3D's
//! screened Poisson (depth 9, normals and orientation included) decimated by QEM to the same
//! vertex counts, run by `tools/anchor/` in the same process and measured with the same
//! measure against the same ground truth.
//!
//! `cssm experiments --limbs` runs this section alone and splices it into an existing
//! `RESULTS.md`, as `--large` does for section 9.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use glam::DVec3;

use super::surface::GroundTruthFit;
use super::{as_arrays, lab_scale, pct, side, table, Lab, Run, DIST_RANGE};
use crate::bench::shapes::{anchor_script, angle_quality, read_mesh_path, run_anchor};
use crate::engine::measure;
use crate::engine::wrap::WrapParams;
use crate::engine::{Params, Preset, Start};
use crate::figures::render::{self, View};

/// The section's heading (what the splice looks for).
pub const HEADING: &str = "## 10. Shapes with limbs";

/// Cloud, ground truth, id prefix, label.
const SHAPES: [(&str, &str, &str, &str); 2] = [
    ("horse-50k.ply", "horse.ply", "horse", "horse"),
    (
        "armadillo-50k.ply",
        "armadillo.obj",
        "armadillo",
        "armadillo",
    ),
];

const VIEWS: [View; 4] = [
    View {
        yaw_deg: 0.0,
        pitch_deg: 0.0,
    },
    View {
        yaw_deg: 90.0,
        pitch_deg: 0.0,
    },
    View {
        yaw_deg: 180.0,
        pitch_deg: 0.0,
    },
    View {
        yaw_deg: 270.0,
        pitch_deg: 0.0,
    },
];

/// One row of the table that is not a run of ours: a Poisson + QEM mesh.
struct AnchorRow {
    label: String,
    vertices: usize,
    poisson_wall_s: f64,
    fit: GroundTruthFit,
    below_30: f64,
    dev60: f64,
    topology: measure::Topology,
    far_area_share: f64,
    picture: String,
}

/// The runs of one shape: the default at f = 16 first, then the others.
fn schedules(quick: bool) -> Vec<(&'static str, String, Params)> {
    let default = Params::preset(Preset::Default);
    let mut no_equalize = default.clone();
    if let Some(w) = no_equalize.wrap.as_mut() {
        w.equalize_iterations = 0;
    }
    let mut no_fit = default.clone();
    no_fit.refine.iterations = 0;
    let mut sphere_no_coarse = Params::sphere();
    sphere_no_coarse.coarse = None;
    let mut more_equalize = default.clone();
    if let Some(w) = more_equalize.wrap.as_mut() {
        w.equalize_iterations = MORE_EQUALIZE;
    }
    let mut runs = vec![
        ("default-f16", "default, f = 16".to_string(), default),
        ("default-f32", "default, f = 32".to_string(), Params::wrapped(32)),
        (
            "no-equalize",
            "default f = 16 without the equal-area placement (the conformal map's dome pulled back)"
                .to_string(),
            no_equalize,
        ),
        (
            "no-fit",
            "default f = 16 without the refine stage (the placement alone)".to_string(),
            no_fit,
        ),
        (
            "sphere",
            "sphere schedule, f = 16 (the default where the wrapping stage declines)".to_string(),
            Params::sphere(),
        ),
        (
            "paper",
            "the paper's schedule, f = 16".to_string(),
            Params::preset(Preset::Paper),
        ),
    ];
    if !quick {
        runs.insert(
            4,
            (
                "more-equalize",
                format!(
                    "default f = 16 with {MORE_EQUALIZE} equal-area iterations per level instead of {}",
                    WrapParams::DEFAULT.equalize_iterations
                ),
                more_equalize,
            ),
        );
        runs.insert(
            6,
            (
                "sphere-no-coarse",
                "sphere schedule f = 16 without its coarse stage".to_string(),
                sphere_no_coarse,
            ),
        );
    }
    runs
}

/// The equal-area placement's iterations per level in the `more-equalize` row.
const MORE_EQUALIZE: u32 = 10;

/// Runs the section and appends it to `doc`.
pub(super) fn section(lab: &mut Lab, doc: &mut String, anchor: bool) -> Result<()> {
    let quick = lab.scale.quick;
    let anchor = anchor && !quick;
    let _ = writeln!(doc, "{HEADING}\n");
    let _ = writeln!(
        doc,
        "Issue 9: shapes with limbs and deep concavities, where an online SOM started from the \
         sphere spans a membrane (a *web*) across the gaps. Clouds `horse-50k.ply` (four legs, \
         ears, tail) and `armadillo-50k.ply` (arms held away from the body, claws, ears), each \
         measured against its ground-truth mesh. The default is the wrapping stage (the \
         dome placed on the cloud's own closed surface, with equal areas), one short epoch and \
         the shrink-wrapping fit; the rows under it take one stage away each: the equal-area \
         placement, then the fit (and, in the full run, one with more of the placement's \
         iterations). The sphere schedule (what the default runs where the \
         wrapping stage declines, and the default before it) follows, with its coarse stage \
         taken away in the full run, then the paper's schedule. \"× Poisson\" is the run's wall time over Open3D's Poisson \
         (normals, orientation and depth 9, without the decimation) on the same cloud in this \
         same run. \"Web\" is the share of the mesh's area farther than 0.5% of the diagonal \
         from every input point (the report's `fit.surface_to_cloud.far_area_share`).\n"
    );
    if !anchor {
        let _ = writeln!(
            doc,
            "This run had no Poisson rows: `cssm experiments --anchor` (or `--limbs --anchor`) \
             adds them (Open3D in `tools/anchor/.venv`, made on first use).\n"
        );
    }
    let load_before = super::load_average();
    let cpu = crate::bench::shapes::machine_detail();
    for (cloud, gt, prefix, name) in SHAPES {
        eprintln!("10. {name}");
        let points = lab.cloud(cloud)?;
        let anchors = if anchor {
            poisson_rows(lab, cloud, gt, prefix, &points)?
        } else {
            Vec::new()
        };
        let poisson_s = anchors.first().map(|a| a.poisson_wall_s);
        let mut runs = Vec::new();
        for (id, label, p) in schedules(quick) {
            runs.push(lab.run(
                &format!("limbs-{prefix}-{id}"),
                &label,
                cloud,
                &points,
                Some(gt),
                lab_scale(quick, p),
                Start::Sphere,
            )?);
        }
        let _ = writeln!(doc, "### {name}\n");
        let mut rows: Vec<Vec<String>> = runs
            .iter()
            .map(|&i| run_row(&lab.runs[i], poisson_s))
            .collect();
        rows.extend(anchors.iter().map(anchor_row));
        doc.push_str(&table(
            &[
                "run",
                "f (V)",
                "time (s)",
                "× Poisson",
                "to ground truth: mean / max (% diag)",
                "mesh → truth max",
                "truth → mesh max",
                "angles < 30°",
                "mean deviation from 60°",
                "folded edges",
                "self-int. pairs",
                "web",
            ],
            &rows,
        ));
        doc.push('\n');
        let _ = writeln!(
            doc,
            "Coloured by each vertex's distance to the ground truth (blue 0, red {}% of the \
             diagonal and beyond; colour bar in section 5), four views 90° apart:\n",
            100.0 * DIST_RANGE.1
        );
        let mut pictures = Vec::new();
        for &i in runs.iter().filter(|&&i| {
            let id = &lab.runs[i].id;
            ["default-f16", "default-f32", "sphere", "paper"]
                .iter()
                .any(|s| id.ends_with(s))
        }) {
            let run = &lab.runs[i];
            let path = lab.views(run, &VIEWS, lab.distance_colors(run))?;
            pictures.push(vec![run.label.clone(), format!("![{}]({path})", run.label)]);
        }
        for a in &anchors {
            pictures.push(vec![
                a.label.clone(),
                format!("![{}]({})", a.label, a.picture),
            ]);
        }
        doc.push_str(&table(&["mesh", "views"], &pictures));
        doc.push('\n');
    }
    let _ = writeln!(
        doc,
        "**Reach against angles.** The dome's connectivity is fixed (vertex i is neuron i: a \
         valence-6 mesh with twelve valence-5 vertices), and on a limb that fixes a trade. A cap \
         of the dome with isotropic triangles, laid on a tube of circumference C, covers a \
         length of about (C/6)·ln r with its first r rings (ring r has 6r vertices), so a \
         lower leg (length about 3C) would need some e^18 rings; triangles k times longer than \
         wide only divide the exponent by k. So a limb gets either few, long triangles (the \
         distance to the hooves and claws above) or stretched ones, with the body's pulled \
         towards it (the angles): the `more-equalize` row, in the full run, moves the default \
         along that trade. Poisson + QEM escapes it by putting vertices of any valence where \
         they are needed.\n"
    );
    let load = |l: Option<f64>| l.map_or("unknown".to_string(), |l| format!("{l:.1}"));
    let _ = writeln!(
        doc,
        "Machine: {} ({} hardware threads; {}); 1-minute load average {} before these runs and \
         {} after. The times (and so the ratios) move with the load; Open3D uses both hardware \
         threads in its normal estimation and Poisson solve; the default's refine stage, \
         equal-area placement, flow solve and measures use both, the sphere schedule's and the \
         paper's training one.\n",
        cpu["cpu"].as_str().unwrap_or("an unknown CPU"),
        cpu["threads"],
        crate::bench::shapes::extension_list(&cpu),
        load(load_before),
        load(super::load_average()),
    );
    Ok(())
}

fn run_row(run: &Run, poisson_s: Option<f64>) -> Vec<String> {
    let m = &run.rec.measures;
    let gt = run.gt.as_ref();
    vec![
        run.label.clone(),
        format!(
            "{} ({})",
            run.params.frequency,
            run.rec.mesh.positions.len()
        ),
        format!("{:.1}", run.wall_s),
        poisson_s.map_or("–".into(), |p| format!("{:.2}", run.wall_s / p)),
        side(gt.map(|g| g.two_sided())),
        gt.map_or("–".into(), |g| pct(g.mesh_side().max_rel)),
        gt.map_or("–".into(), |g| pct(g.gt_side().max_rel)),
        format!("{:.1}%", 100.0 * m.angles.below_30_share),
        format!("{:.1}°", m.angles.mean_abs_dev_from_60_deg),
        m.topology.folded_edges.to_string(),
        m.topology.self_intersecting_pairs.to_string(),
        format!("{:.1}%", 100.0 * m.fit.surface_to_cloud.far_area_share),
    ]
}

fn anchor_row(a: &AnchorRow) -> Vec<String> {
    vec![
        a.label.clone(),
        format!("– ({})", a.vertices),
        format!("{:.1}", a.poisson_wall_s),
        "1".into(),
        side(Some(a.fit.two_sided())),
        pct(a.fit.mesh_side().max_rel),
        pct(a.fit.gt_side().max_rel),
        format!("{:.1}%", 100.0 * a.below_30),
        format!("{:.1}°", a.dev60),
        a.topology.folded_edges.to_string(),
        a.topology.self_intersecting_pairs.to_string(),
        format!("{:.1}%", 100.0 * a.far_area_share),
    ]
}

/// Poisson + QEM at the default's vertex counts (f = 16 and 32), measured as our runs are.
fn poisson_rows(
    lab: &mut Lab,
    cloud: &str,
    gt: &'static str,
    prefix: &str,
    points: &[DVec3],
) -> Result<Vec<AnchorRow>> {
    let script = anchor_script();
    let tmp = tempfile::tempdir().context("a temporary folder for the Poisson meshes")?;
    let counts = [2562, 10242];
    let (report, _, _) = run_anchor(&script, &lab.data.join(cloud), &counts, tmp.path())?;
    let mut rows = Vec::new();
    for v in counts {
        let target = report
            .targets
            .iter()
            .find(|t| t.target_vertices == v)
            .expect("checked in run_anchor");
        let mesh = read_mesh_path(Path::new(&target.path))?;
        let truth = lab.ground_truth(gt)?;
        let fit = GroundTruthFit::measure(&mesh.points, &mesh.triangles, truth, 1);
        let angles = angle_quality(&mesh.points, &mesh.triangles);
        let topology = measure::topology(&mesh.points, &mesh.triangles);
        let far = measure::fit(points, &mesh.points, &mesh.triangles)
            .surface_to_cloud
            .far_area_share;
        let rel: Vec<f64> = fit.mesh_to_gt.iter().map(|d| d / fit.diagonal).collect();
        let colors = render::colormap(&rel, DIST_RANGE.0, DIST_RANGE.1);
        let png = render::render_views_png(
            &as_arrays(&mesh.points),
            &mesh.triangles,
            Some(&colors),
            &VIEWS,
            300,
            v <= 5762,
        );
        let picture = lab.write(&format!("limbs-{prefix}-poisson-v{v}-views.png"), &png)?;
        rows.push(AnchorRow {
            label: format!(
                "Open3D {} Poisson d9 + QEM to {} vertices",
                report.open3d_version, target.vertices
            ),
            vertices: target.vertices,
            poisson_wall_s: report.poisson_wall_s,
            fit,
            below_30: angles.below_30_share,
            dev60: angles.mean_abs_dev_from_60_deg,
            topology,
            far_area_share: far,
            picture,
        });
    }
    Ok(rows)
}

/// `doc` with its limbs section replaced by `section` (or inserted before the differences).
pub fn splice(doc: &str, section: &str) -> String {
    super::splice::splice_section(
        doc,
        HEADING,
        section,
        " · 10. Shapes with limbs",
        "9. Large clouds",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splicing_puts_the_section_after_the_large_clouds_and_replaces_it_later() {
        let doc = "# R\n\nContents: 8. Genus 1 and an open scan · 9. Large clouds · Differences \
                   from the paper\n\n## 9. Large clouds\n\nbig\n\n## Differences from the paper\n\nend\n";
        let one = splice(doc, "## 10. Shapes with limbs\n\nfirst\n\n");
        assert!(one.contains("big\n\n## 10. Shapes with limbs\n\nfirst\n\n## Differences"));
        assert!(one.contains("9. Large clouds · 10. Shapes with limbs · Differences"));
        let two = splice(&one, "## 10. Shapes with limbs\n\nsecond\n\n");
        assert!(!two.contains("first") && two.contains("second\n\n## Differences"));
        assert_eq!(two.matches("10. Shapes with limbs").count(), 2);
    }

    #[test]
    fn each_ablation_takes_away_one_stage_of_the_default() {
        let runs = schedules(false);
        let get = |id: &str| &runs.iter().find(|r| r.0 == id).unwrap().2;
        let default = get("default-f16");
        assert_eq!(default, &Params::preset(Preset::Default));
        assert!(default.wrap.is_some());
        let no_eq = get("no-equalize");
        assert_eq!(no_eq.wrap.map(|w| w.equalize_iterations), Some(0));
        assert_eq!(
            Params {
                wrap: default.wrap,
                ..no_eq.clone()
            },
            *default
        );
        let no_fit = get("no-fit");
        assert_eq!(no_fit.refine.iterations, 0);
        assert_eq!(
            Params {
                refine: default.refine,
                ..no_fit.clone()
            },
            *default
        );
        let more = get("more-equalize");
        assert_eq!(
            more.wrap.map(|w| w.equalize_iterations),
            Some(MORE_EQUALIZE)
        );
        assert_eq!(
            Params {
                wrap: default.wrap,
                ..more.clone()
            },
            *default
        );
        assert_eq!(get("default-f32").frequency, 32);
        assert_eq!(get("sphere"), &Params::sphere());
        let no_coarse = get("sphere-no-coarse");
        assert_eq!(
            Params {
                coarse: Params::sphere().coarse,
                ..no_coarse.clone()
            },
            Params::sphere()
        );
        assert_eq!(get("paper"), &Params::preset(Preset::Paper));
    }
}
