//! The Markdown of the experiments report: tables of runs, the comparison with the paper's
//! published values, and the small formatting helpers.

use std::fmt::Write as _;

use super::lab::Lab;
use super::surface::Side;
use crate::engine::train::Method;
use crate::engine::Params;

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

pub(super) fn pct(x: f64) -> String {
    if x.is_finite() {
        format!("{:.4}", 100.0 * x)
    } else {
        "–".into()
    }
}

pub(super) fn side(s: Option<Side>) -> String {
    match s {
        Some(s) if s.count > 0 => format!("{} / {}", pct(s.mean_rel), pct(s.max_rel)),
        _ => "–".into(),
    }
}

pub(super) fn table(headers: &[&str], rows: &[Vec<String>]) -> String {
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

pub(super) fn schedule(p: &Params) -> (String, String) {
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

pub(super) fn method(p: &Params) -> &'static str {
    match p.train.method {
        Method::Cssm => "CSSM",
        Method::Ssom => "SSOM",
    }
}

/// The main table: the paper's measures and this project's quality and fit figures.
pub(super) fn runs_table(lab: &Lab, runs: &[usize]) -> String {
    let headers = [
        "run",
        "method",
        "f (V)",
        "epochs",
        "α",
        "σ",
        "refine stage",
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

pub(super) fn paper_comparison(lab: &Lab, table_no: usize, ours: &[usize]) -> String {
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
pub(super) fn one_plus(v: f64) -> String {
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

pub(super) fn img(alt: &str, path: &str) -> String {
    format!("![{alt}]({path})\n")
}

/// `lower`/`higher`/`equal` of a against b: generated wording for the comparisons.
pub(super) fn cmp_word(a: f64, b: f64) -> &'static str {
    if a < b {
        "lower"
    } else if a > b {
        "higher"
    } else {
        "equal"
    }
}
