//! The run report: JSON (SPEC §6: top-level `params`, `paper`, `distortion`, `angles`, `fit`,
//! `topology`, `timing`; beyond it `cloud_topology` and `warnings`) and an SVG figure (angle
//! histogram, distortion, fit).
//!
//! The report is built from a finished [`Reconstruction`] only; it computes nothing new.

use std::fmt::Write as _;

use serde::Serialize;
use serde_json::{json, Value};

use crate::engine::dome::Dome;
use crate::engine::Reconstruction;
use crate::io::write::ExportMesh;

/// What the input was, for the report's `input` object.
#[derive(Debug, Clone, Serialize)]
pub struct InputInfo {
    pub name: String,
    pub format: String,
    pub points: usize,
    pub bbox_min: [f64; 3],
    pub bbox_max: [f64; 3],
    /// An uploaded mesh (sampled by area): its faces, vertices, area and sampling, and the
    /// result against its surface. Absent for a cloud of points.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mesh: Option<Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surface_fit: Option<crate::engine::measure::SurfaceFit>,
}

/// The report as JSON.
/// Its `params` are those that ran (`rec.params`: the sphere schedule where the wrapping stage
/// declined); `wrap` is what that stage found (`null` where it did not run).
pub fn report_json(input: &InputInfo, rec: &Reconstruction) -> Value {
    let m = &rec.measures;
    let mut report = json!({
        "params": rec.params,
        "wrap": rec.wrap,
        "paper": m.paper,
        "distortion": m.distortion,
        "angles": m.angles,
        "fit": m.fit,
        "topology": m.topology,
        "cloud_topology": m.cloud_topology,
        "warnings": m.warnings,
        "conformal_map": m.conformal_map,
        "timing": rec.timing,
        "input": input,
        "normalization": rec.normalization,
        "generator": crate::io::write::GENERATOR,
    });
    // The remeshing stage's block, where it ran (the measures above are of its mesh; `paper`
    // and the meshes' `_LOG_M` stay the dome's).
    if let Some(r) = &rec.remesh {
        report["remesh"] = json!(r);
    }
    report
}

/// The short summary that goes into a mesh's `extras`.
pub fn mesh_extras(rec: &Reconstruction) -> Value {
    let m = &rec.measures;
    json!({
        "params": rec.params,
        "summary": {
            "wrapped": rec.wrap.as_ref().is_some_and(|w| w.used),
            "Q_total": m.paper.Q_total,
            "K_total": m.paper.K_total,
            "E_total": m.paper.E_total,
            "quasi_conformal_mean": m.distortion.quasi_conformal.mean,
            "angles_below_30_share": m.angles.below_30_share,
            "mean_abs_dev_from_60_deg": m.angles.mean_abs_dev_from_60_deg,
            "fit_two_sided_mean_rel": m.fit.two_sided_mean_rel,
            "closed": m.topology.closed,
            "genus": m.topology.genus,
            "self_intersecting_pairs": m.topology.self_intersecting_pairs,
            "fit_far_area_share": m.fit.surface_to_cloud.far_area_share,
            "cloud_genus": m.cloud_topology.genus,
            "warnings": m.warnings,
            "conformal_map": m.conformal_map.as_ref().map(|c| c.summary()),
        },
    })
}

/// The export view of intermediate weights (a snapshot or a morph frame): the dome's
/// triangles and sphere map, no per-vertex measures.
pub fn snapshot_mesh<'a>(
    dome: &'a Dome,
    weights: &'a [glam::DVec3],
    extras: Value,
) -> ExportMesh<'a> {
    ExportMesh {
        positions: weights,
        triangles: &dome.triangles,
        sphere: &dome.positions,
        log_m: &[],
        qc: &[],
        sphere_conformal: &[],
        qc_conformal: &[],
        distance: &[],
        extras,
    }
}

/// The export view of a reconstruction (original coordinates, sphere map, per-vertex values).
///
/// The job's mesh: the dome itself, or its remeshed surface (whose vertices have no log M:
/// that is the dome's, in [`export_dome`]).
pub fn export_mesh<'a>(rec: &'a Reconstruction, extras: Value) -> ExportMesh<'a> {
    ExportMesh {
        positions: &rec.mesh.positions,
        triangles: &rec.mesh.triangles,
        sphere: &rec.mesh.sphere,
        log_m: if rec.remesh.is_none() {
            &rec.log_m
        } else {
            &[]
        },
        qc: &rec.measures.distortion.per_vertex_qc,
        sphere_conformal: rec.conformal.as_ref().map_or(&[], |c| &c.sphere),
        qc_conformal: rec
            .measures
            .conformal_map
            .as_ref()
            .map_or(&[], |c| &c.per_vertex_qc),
        distance: &rec.measures.per_vertex_distance,
        extras,
    }
}

/// The histogram panel of both sphere maps' quasi-conformal distortion (per vertex: the mean
/// `s1/s2` of its triangles), side by side in each bin: the dome map (`_QC`, grey) and the
/// mesh's own conformal map (`_QC_CONFORMAL`, blue, when it was computed).
fn qc_histograms(s: &mut String, m: &crate::engine::reconstruct::Measures) {
    const BINS: usize = 20;
    const TOP: f64 = 2.0;
    let (x0, y0, pw, ph) = (50.0, 420.0, 520.0, 130.0);
    let histogram = |qc: &[f64]| -> Vec<f64> {
        let mut h = [0.0; BINS];
        for &q in qc.iter().filter(|q| q.is_finite()) {
            let i = (((q - 1.0) / (TOP - 1.0) * BINS as f64).max(0.0) as usize).min(BINS - 1);
            h[i] += 1.0;
        }
        let total = qc.len().max(1) as f64;
        h.iter().map(|c| c / total).collect()
    };
    let dome = histogram(&m.distortion.per_vertex_qc);
    let conformal = m
        .conformal_map
        .as_ref()
        .map(|c| histogram(&c.per_vertex_qc));
    let peak = dome
        .iter()
        .chain(conformal.iter().flatten())
        .fold(1e-12f64, |a, &b| a.max(b));
    let _ = writeln!(
        s,
        r#"<text x="{x0}" y="{}" font-weight="bold">Quasi-conformal distortion s1/s2 per vertex: dome map (grey), conformal map (blue)</text>"#,
        y0 - 8.0
    );
    let _ = writeln!(
        s,
        r##"<rect x="{x0}" y="{y0}" width="{pw}" height="{ph}" fill="none" stroke="#888"/>"##
    );
    let bw = pw / BINS as f64;
    for (series, (h, fill)) in [(Some(&dome), "#999999"), (conformal.as_ref(), "#1f77b4")]
        .into_iter()
        .filter_map(|(h, f)| h.map(|h| (h, f)))
        .enumerate()
    {
        for (i, &frac) in h.iter().enumerate() {
            let bh = ph * frac / peak;
            let lo = 1.0 + (TOP - 1.0) * i as f64 / BINS as f64;
            let _ = writeln!(
                s,
                r#"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="{fill}"><title>{lo:.2}{}: {frac:.4}</title></rect>"#,
                x0 + i as f64 * bw + 1.0 + series as f64 * (bw - 2.0) / 2.0,
                y0 + ph - bh,
                ((bw - 2.0) / 2.0).max(0.5),
                bh,
                if i + 1 == BINS {
                    " and above".to_string()
                } else {
                    format!("–{:.2}", lo + (TOP - 1.0) / BINS as f64)
                }
            );
        }
    }
    for k in 0..=4 {
        let v = 1.0 + (TOP - 1.0) * k as f64 / 4.0;
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{}" text-anchor="middle">{v:.2}</text>"#,
            x0 + pw * k as f64 / 4.0,
            y0 + ph + 16.0
        );
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// An SVG figure: the mesh-angle histogram (the paper's Fig. 12) with the 60° ideal marked,
/// and panels with the distortion and fit summaries.
pub fn report_svg(title: &str, rec: &Reconstruction) -> String {
    let m = &rec.measures;
    let (w, h) = (900.0, 600.0);
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">
<rect width="100%" height="100%" fill="white"/>
<text x="20" y="24" font-size="16" font-weight="bold">{}</text>
"#,
        esc(title)
    );
    // Histogram panel.
    let (x0, y0, pw, ph) = (50.0, 50.0, 520.0, 300.0);
    let hist = &m.angles.histogram_5deg;
    let total: u64 = hist.iter().sum::<u64>().max(1);
    let peak = hist.iter().copied().max().unwrap_or(1).max(1) as f64 / total as f64;
    let bw = pw / hist.len() as f64;
    let _ = writeln!(
        s,
        r#"<text x="{x0}" y="{}" font-weight="bold">Mesh angles (5° bins), share of all corners</text>"#,
        y0 - 8.0
    );
    let _ = writeln!(
        s,
        r##"<rect x="{x0}" y="{y0}" width="{pw}" height="{ph}" fill="none" stroke="#888"/>"##
    );
    for (i, &c) in hist.iter().enumerate() {
        let frac = c as f64 / total as f64;
        let bh = ph * frac / peak;
        let fill = if i < 6 { "#d62728" } else { "#1f77b4" };
        let _ = writeln!(
            s,
            r#"<rect x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" fill="{fill}"><title>{}–{}°: {:.4}</title></rect>"#,
            x0 + i as f64 * bw + 0.5,
            y0 + ph - bh,
            (bw - 1.0).max(0.5),
            bh,
            i * 5,
            i * 5 + 5,
            frac
        );
    }
    for deg in (0..=180).step_by(30) {
        let x = x0 + pw * deg as f64 / 180.0;
        let _ = writeln!(
            s,
            r#"<text x="{x:.1}" y="{}" text-anchor="middle">{deg}°</text>"#,
            y0 + ph + 16.0
        );
    }
    let x60 = x0 + pw / 3.0;
    let _ = writeln!(
        s,
        r##"<line x1="{x60:.1}" y1="{y0}" x2="{x60:.1}" y2="{}" stroke="#2ca02c" stroke-dasharray="4 3"/>"##,
        y0 + ph
    );
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="end">peak share {:.3}</text>"#,
        x0 + pw - 6.0,
        y0 + 16.0,
        peak
    );
    qc_histograms(&mut s, m);
    // Summary panels.
    let d = &m.distortion.quasi_conformal;
    let a = &m.angles;
    let f = &m.fit;
    let t = &m.topology;
    // (text, bold); an empty text is a small gap.
    let lines: Vec<(String, bool)> = vec![
        ("Paper measures (normalized units)".into(), true),
        (
            format!(
                "Q_total {:.6}  K_total {:.6}",
                m.paper.Q_total, m.paper.K_total
            ),
            false,
        ),
        (format!("E_total {:.6e}", m.paper.E_total), false),
        (String::new(), false),
        ("Quasi-conformal distortion s1/s2".into(), true),
        (
            format!(
                "dome map: mean {:.3}  p50 {:.3}  p95 {:.3}  max {:.3}",
                d.mean, d.p50, d.p95, d.max
            ),
            false,
        ),
        (
            match &m.conformal_map {
                Some(c) => format!(
                    "conformal map: mean {:.3}  p95 {:.3}  flipped {}",
                    c.quasi_conformal.mean, c.quasi_conformal.p95, c.flipped_triangles
                ),
                None => "conformal map: not computed".into(),
            },
            false,
        ),
        (
            format!(
                "angles < 30°: {:.2}%   min {:.1}°",
                100.0 * a.below_30_share,
                a.min_deg
            ),
            false,
        ),
        (
            format!("mean |θ − 60°|: {:.2}°", a.mean_abs_dev_from_60_deg),
            false,
        ),
        (String::new(), false),
        ("Fit (relative to bbox diagonal)".into(), true),
        (
            format!(
                "cloud→mesh mean {:.4}%  max {:.3}%",
                100.0 * f.cloud_to_mesh.mean_rel,
                100.0 * f.cloud_to_mesh.max_rel
            ),
            false,
        ),
        (
            format!(
                "mesh→cloud mean {:.4}%  max {:.3}%",
                100.0 * f.mesh_to_cloud.mean_rel,
                100.0 * f.mesh_to_cloud.max_rel
            ),
            false,
        ),
        (
            format!("two-sided mean {:.4}%", 100.0 * f.two_sided_mean_rel),
            false,
        ),
        (
            format!(
                "surface→cloud p99 {:.3}%  far area {:.2}%",
                100.0 * f.surface_to_cloud.p99_rel,
                100.0 * f.surface_to_cloud.far_area_share
            ),
            false,
        ),
        (String::new(), false),
        ("Topology".into(), true),
        (
            format!(
                "V {}  F {}  χ {}  closed {}",
                t.vertices, t.faces, t.euler_characteristic, t.closed
            ),
            false,
        ),
        (
            format!(
                "self-intersecting pairs {}  folded edges {}",
                t.self_intersecting_pairs, t.folded_edges
            ),
            false,
        ),
        (
            format!(
                "cloud genus (estimate) {}",
                m.cloud_topology
                    .genus
                    .map_or("–".to_string(), |g| g.to_string())
            ),
            false,
        ),
        (
            if m.warnings.is_empty() {
                "warnings: none".to_string()
            } else {
                let codes: Vec<&str> = m.warnings.iter().map(|w| w.code.as_str()).collect();
                format!("warnings: {}", codes.join(", "))
            },
            !m.warnings.is_empty(),
        ),
    ];
    let (tx, mut ty) = (600.0, 60.0);
    for (text, bold) in lines {
        if text.is_empty() {
            ty += 8.0;
            continue;
        }
        let weight = if bold { r#" font-weight="bold""# } else { "" };
        let _ = writeln!(
            s,
            r#"<text x="{tx}" y="{ty}"{weight}>{}</text>"#,
            esc(&text)
        );
        ty += 18.0;
    }
    s.push_str("</svg>\n");
    s
}

/// The trained dome of a remeshed job (`dome.glb`): vertex `i` is neuron `i`, its sphere point
/// `n_i` and its log M; the same connectivity for every job at one frequency.
pub fn export_dome<'a>(rec: &'a Reconstruction, extras: Value) -> ExportMesh<'a> {
    ExportMesh {
        log_m: &rec.log_m,
        ..snapshot_mesh(&rec.dome, &rec.vertices, extras)
    }
}
