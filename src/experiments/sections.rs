//! Sections 1–8 of `RESULTS.md`, one function each: Igea (Tables 1, 2), Spot (Table 3,
//! Fig. 11), mesh angles (Fig. 12), morphing, hole recovery, mixed patterns, noise, and genus 1
//! with an open scan.

use std::fmt::Write as _;

use anyhow::Result;
use glam::DVec3;

use super::lab::{as_arrays, Lab, Run};
use super::surface::{self, GroundTruthFit};
use super::tables::{
    cmp_word, img, one_plus, paper_comparison, pct, runs_table, schedule, side, table,
};
use super::{default_params, lab_scale, DIST_RANGE, FRONT, OTHER_SIDE, QC_RANGE, SIDE, SPOT_FRONT};
use crate::engine::train::Method;
use crate::engine::{Params, Preset, Start};
use crate::figures::render::{self, View};
use crate::io::read::MeshData;
use crate::io::write;
use crate::report;

pub(super) fn section_igea(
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
         (σ ending at {}, then {} iterations of the refine stage; what the default preset runs \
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

pub(super) fn section_spot(lab: &Lab, doc: &mut String, t3: &[usize]) -> Result<()> {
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

pub(super) fn section_histograms(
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

pub(super) fn section_morph(
    lab: &mut Lab,
    doc: &mut String,
    morph: usize,
    from: Vec<DVec3>,
) -> Result<()> {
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
        &as_arrays(&r.rec.mesh.positions),
        &r.rec.mesh.triangles,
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

pub(super) fn section_hole(lab: &mut Lab, doc: &mut String, defaults: &[usize]) -> Result<()> {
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
        let (inside, outside) = g.split(&run.rec.mesh.positions, &gt, &region);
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

pub(super) fn section_mixed(lab: &mut Lab, doc: &mut String, igea: &[DVec3]) -> Result<()> {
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
        let a = GroundTruthFit::measure(
            &run.rec.mesh.positions,
            &run.rec.mesh.triangles,
            &gt,
            stride,
        );
        let b = GroundTruthFit::measure(
            &run.rec.mesh.positions,
            &run.rec.mesh.triangles,
            &gt2,
            stride,
        );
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

pub(super) fn section_noise(lab: &mut Lab, doc: &mut String) -> Result<()> {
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

pub(super) fn section_beyond(lab: &mut Lab, doc: &mut String) -> Result<()> {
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
