//! Hand-written SVG charts: overlaid histograms, grouped bars, lines.
//!
//! What a caller may rely on:
//! - the output is valid, self-contained XML (no external fonts, CSS or scripts), 640 × 400 px,
//!   on a white background rect, so it reads the same in GitHub's light and dark modes;
//! - linear axis ticks sit at 1, 2 or 5 × 10^k, log axis ticks at powers of ten;
//! - every coordinate is rounded to 0.1 px; the same input gives the same bytes;
//! - non-finite values (and, on a log axis, values ≤ 0) are skipped, never drawn as 0;
//! - the data marks carry a class: `bar` (one `rect` per drawn bar), `series` (one histogram
//!   outline `path` per series), `line` (one `path` per line series), `marker` (dashed lines).

use std::fmt::{self, Write as _};

/// One data series of a chart.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    pub label: &'a str,
    pub values: &'a [f64],
}

/// Series colours, in order (Tableau 10, distinguishable on white).
pub const PALETTE: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
];

const W: f64 = 640.0;
const H: f64 = 400.0;
const LEFT: f64 = 68.0;
const RIGHT: f64 = 20.0;
const BOTTOM: f64 = 58.0;

/// Overlaid histograms (step outlines with a light fill, one colour per series, legend), x axis
/// with ticks and `x_label`, y axis as a share of the series (%), title. Bins: `bins` equal bins
/// over [lo, hi]; values outside are counted in the first/last bin, NaN is not counted. A dashed
/// vertical marker at each x in `markers` that lies in [lo, hi] (e.g. 60° and 30°).
pub fn histogram_svg(
    title: &str,
    x_label: &str,
    series: &[Series],
    lo: f64,
    hi: f64,
    bins: usize,
    markers: &[f64],
) -> String {
    let bins = bins.max(1);
    let ok = lo.is_finite() && hi.is_finite() && hi > lo;
    let (lo, hi) = if ok { (lo, hi) } else { (0.0, 1.0) };
    let shares: Vec<Vec<f64>> = series
        .iter()
        .map(|s| {
            let mut counts = vec![0u64; bins];
            for &v in s.values.iter().filter(|v| !v.is_nan()) {
                let b = ((v - lo) / (hi - lo) * bins as f64).floor();
                counts[b.clamp(0.0, (bins - 1) as f64) as usize] += 1;
            }
            let n = counts.iter().sum::<u64>().max(1) as f64;
            counts.iter().map(|&c| 100.0 * c as f64 / n).collect()
        })
        .collect();
    let peak = shares.iter().flatten().fold(0.0f64, |a, &b| a.max(b));
    let mut c = Chart::new(title, series);
    let x = Axis::exact(lo, hi, c.x0, c.x1, 8);
    let y = Axis::linear(0.0, if peak > 0.0 { peak } else { 100.0 }, c.y1, c.y0, 6);
    c.axes(&x, &y, x_label, "share of values (%)");
    let base = y.map(0.0).unwrap_or(c.y1);
    for (i, sh) in shares.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let mut d = format!("M{} {}", P(c.x0), P(base));
        for (b, &share) in sh.iter().enumerate() {
            let xb = x.map(lo + (hi - lo) * (b + 1) as f64 / bins as f64);
            let _ = write!(
                d,
                "V{}H{}",
                P(y.map(share).unwrap_or(base)),
                P(xb.unwrap_or(c.x1))
            );
        }
        let _ = writeln!(
            c.s,
            r#"<path class="series" d="{d}V{}Z" fill="{colour}" fill-opacity="0.12" stroke="{colour}" stroke-width="1.5"><title>{}</title></path>"#,
            P(base),
            esc(series[i].label)
        );
    }
    for &m in markers.iter().filter(|&&m| m >= lo && m <= hi) {
        let xm = x.map(m).unwrap_or(c.x0);
        c.line(
            xm,
            c.y0,
            xm,
            c.y1,
            r##" class="marker" stroke="#444" stroke-dasharray="5 4""##,
        );
        c.text(
            xm + 3.0,
            c.y0 + 10.0,
            r##" font-size="10" fill="#444""##,
            &fmt_short(m),
        );
    }
    c.finish()
}

/// Grouped vertical bar chart: one group per category, one bar per series
/// (`series[i].values[j]` = value of series i in category j; missing or undrawable values leave
/// a gap), value labels on the bars, optional log scale for y (`log_y`), title, y label.
pub fn bar_chart_svg(
    title: &str,
    y_label: &str,
    categories: &[&str],
    series: &[Series],
    log_y: bool,
) -> String {
    let mut c = Chart::new(title, series);
    let gw = (c.x1 - c.x0) / categories.len().max(1) as f64;
    let bw = 0.8 * gw / series.len().max(1) as f64;
    // Category labels are slanted (30°) when one would not fit under its group; the plot then
    // gives up height for them.
    let longest = categories
        .iter()
        .map(|s| text_width(s, 11.0))
        .fold(0.0, f64::max);
    let slant = longest > gw - 4.0;
    if slant {
        c.y1 = H - (24.0 + 0.5 * longest).clamp(BOTTOM, 150.0);
    }
    let values = series
        .iter()
        .flat_map(|s| s.values.iter().take(categories.len()));
    let y = Axis::for_values(values.copied(), c.y1, c.y0, log_y, true);
    c.axes(&Axis::none(), &y, "", y_label);
    for (j, cat) in categories.iter().enumerate() {
        let (cx, ty) = (c.x0 + gw * (j as f64 + 0.5), c.y1 + 16.0);
        let attrs = match slant {
            true => format!(r#" text-anchor="end"{}"#, rotate(-30.0, cx, ty)),
            false => r#" text-anchor="middle""#.into(),
        };
        c.text(cx, ty, &attrs, cat);
    }
    let base = if log_y {
        c.y1
    } else {
        y.map(0.0).unwrap_or(c.y1)
    };
    for (i, s) in series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        for (j, &v) in s.values.iter().enumerate().take(categories.len()) {
            let Some(top) = y.map(v) else { continue };
            let bx = c.x0 + gw * (j as f64 + 0.1) + bw * i as f64;
            let label = fmt_short(v);
            let _ = write!(
                c.s,
                r#"<rect class="bar" x="{}" y="{}" width="{}" height="{}" fill="{colour}"><title>{}: {}</title></rect>"#,
                P(bx + 0.5),
                P(top.min(base)),
                P((bw - 1.0).max(0.5)),
                P((top - base).abs()),
                esc(s.label),
                esc(&label)
            );
            // Above a positive bar, below a negative one; vertical when wider than the bar.
            let (lx, up) = (bx + bw / 2.0, v >= 0.0 || log_y);
            if text_width(&label, 10.0) > bw + 2.0 {
                let (ly, anchor) = if up {
                    (top - 3.0, "start")
                } else {
                    (top + 3.0, "end")
                };
                let turn = rotate(-90.0, lx, ly);
                let attrs = format!(
                    r#" font-size="10" text-anchor="{anchor}" dominant-baseline="central"{turn}"#
                );
                c.text(lx, ly, &attrs, &label);
            } else {
                let ly = if up { top - 3.0 } else { top + 12.0 };
                c.text(lx, ly, r#" font-size="10" text-anchor="middle""#, &label);
            }
        }
    }
    c.finish()
}

/// Line chart of several series against a shared x (e.g. fit per epoch), legend, axes. Point
/// `k` of a series is `(x[k], values[k])`; a non-finite point breaks the line; with at most 30
/// points each point also gets a dot.
pub fn line_chart_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    x: &[f64],
    series: &[Series],
    log_y: bool,
) -> String {
    let mut c = Chart::new(title, series);
    let xa = Axis::for_values(x.iter().copied(), c.x0, c.x1, false, false);
    let values = series.iter().flat_map(|s| s.values.iter().take(x.len()));
    let ya = Axis::for_values(values.copied(), c.y1, c.y0, log_y, false);
    c.axes(&xa, &ya, x_label, y_label);
    for (i, s) in series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let points: Vec<Option<(f64, f64)>> = x
            .iter()
            .zip(s.values)
            .map(|(&xv, &yv)| Some((xa.map(xv)?, ya.map(yv)?)))
            .collect();
        let (mut d, mut pen_down) = (String::new(), false);
        for p in &points {
            if let Some((px, py)) = p {
                let _ = write!(
                    d,
                    "{}{} {}",
                    if pen_down { "L" } else { "M" },
                    P(*px),
                    P(*py)
                );
            }
            pen_down = p.is_some();
        }
        let _ = writeln!(
            c.s,
            r#"<path class="line" d="{d}" fill="none" stroke="{colour}" stroke-width="1.8" stroke-linejoin="round"><title>{}</title></path>"#,
            esc(s.label)
        );
        for (px, py) in points.iter().flatten().filter(|_| points.len() <= 30) {
            let _ = writeln!(
                c.s,
                r#"<circle cx="{}" cy="{}" r="2.5" fill="{colour}"/>"#,
                P(*px),
                P(*py)
            );
        }
    }
    c.finish()
}

/// The frame every chart shares: size, title, legend, plot area (`x0..x1` × `y0..y1`, y down).
struct Chart {
    s: String,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
}

impl Chart {
    fn new(title: &str, series: &[Series]) -> Chart {
        let mut c = Chart {
            s: String::new(),
            x0: LEFT,
            x1: W - RIGHT,
            y0: 40.0,
            y1: H - BOTTOM,
        };
        let _ = writeln!(
            c.s,
            r##"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="Helvetica, Arial, sans-serif" font-size="11" fill="#222">
<rect width="100%" height="100%" fill="white"/>"##
        );
        c.text(LEFT, 22.0, r#" font-size="15" font-weight="bold""#, title);
        // Legend: entries in rows under the title, wrapped at the right edge.
        let (mut lx, mut ly) = (LEFT, 40.0);
        let labelled = series.iter().any(|s| !s.label.is_empty());
        for (i, se) in series.iter().enumerate().filter(|_| labelled) {
            let w = 36.0 + text_width(se.label, 11.0);
            if lx + w > W - RIGHT && lx > LEFT {
                (lx, ly) = (LEFT, ly + 16.0);
            }
            let colour = PALETTE[i % PALETTE.len()];
            let _ = write!(
                c.s,
                r#"<rect x="{}" y="{}" width="14" height="10" fill="{colour}"/>"#,
                P(lx),
                P(ly - 9.0)
            );
            c.text(lx + 19.0, ly, "", se.label);
            lx += w;
        }
        if labelled {
            c.y0 = ly + 14.0;
        }
        c
    }

    /// `<text>` at (x, y) with extra attributes (each with a leading space), content escaped.
    fn text(&mut self, x: f64, y: f64, attrs: &str, content: &str) {
        let _ = writeln!(
            self.s,
            r#"<text x="{}" y="{}"{attrs}>{}</text>"#,
            P(x),
            P(y),
            esc(content)
        );
    }

    fn line(&mut self, x1: f64, y1: f64, x2: f64, y2: f64, attrs: &str) {
        let _ = write!(
            self.s,
            r#"<line x1="{}" y1="{}" x2="{}" y2="{}"{attrs}/>"#,
            P(x1),
            P(y1),
            P(x2),
            P(y2)
        );
    }

    /// Grid, axis lines, ticks and axis labels (an `Axis::none()` draws no ticks).
    fn axes(&mut self, x: &Axis, y: &Axis, x_label: &str, y_label: &str) {
        for &t in &y.ticks {
            let Some(py) = y.map(t) else { continue };
            self.line(self.x0, py, self.x1, py, r##" stroke="#e4e4e4""##);
            self.text(
                self.x0 - 6.0,
                py + 4.0,
                r#" text-anchor="end""#,
                &y.label(t),
            );
        }
        for &t in &x.ticks {
            let Some(px) = x.map(t) else { continue };
            self.line(px, self.y1, px, self.y1 + 5.0, r##" stroke="#333""##);
            self.text(px, self.y1 + 17.0, r#" text-anchor="middle""#, &x.label(t));
        }
        let (x0, y0, y1, x1) = (P(self.x0), P(self.y0), P(self.y1), P(self.x1));
        let _ = writeln!(
            self.s,
            r##"<path d="M{x0} {y0}V{y1}H{x1}" fill="none" stroke="#333"/>"##
        );
        let (mid_x, mid_y) = ((self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0);
        self.text(
            mid_x,
            self.y1 + 38.0,
            r#" text-anchor="middle" font-size="12""#,
            x_label,
        );
        let attrs = format!(
            r#" text-anchor="middle" font-size="12"{}"#,
            rotate(-90.0, 16.0, mid_y)
        );
        self.text(16.0, mid_y, &attrs, y_label);
    }

    fn finish(mut self) -> String {
        self.s.push_str("</svg>\n");
        self.s
    }
}

/// A ` transform` attribute turning by `deg` about (x, y).
fn rotate(deg: f64, x: f64, y: f64) -> String {
    format!(r#" transform="rotate({} {} {})""#, P(deg), P(x), P(y))
}

/// A value axis mapping data `lo..hi` onto pixels `p0..p1`, with its ticks.
struct Axis {
    lo: f64,
    hi: f64,
    p0: f64,
    p1: f64,
    log: bool,
    step: f64,
    ticks: Vec<f64>,
}

impl Axis {
    fn none() -> Axis {
        Axis {
            lo: 0.0,
            hi: 1.0,
            p0: 0.0,
            p1: 1.0,
            log: false,
            step: 1.0,
            ticks: vec![],
        }
    }

    /// Exactly `lo..hi` (histogram bins), ticks at nice numbers inside it.
    fn exact(lo: f64, hi: f64, p0: f64, p1: f64, target: usize) -> Axis {
        let step = nice_step(hi - lo, target);
        let first = (lo / step - 1e-9).ceil() as i64;
        let last = (hi / step + 1e-9).floor() as i64;
        let ticks = (first..=last).map(|k| k as f64 * step).collect();
        Axis {
            lo,
            hi,
            p0,
            p1,
            log: false,
            step,
            ticks,
        }
    }

    /// `lo..hi` widened outwards to multiples of a nice step.
    fn linear(lo: f64, hi: f64, p0: f64, p1: f64, target: usize) -> Axis {
        let step = nice_step(hi - lo, target);
        let (first, last) = ((lo / step + 1e-9).floor(), (hi / step - 1e-9).ceil());
        let ticks = (first as i64..=last as i64)
            .map(|k| k as f64 * step)
            .collect();
        Axis {
            lo: first * step,
            hi: last * step,
            p0,
            p1,
            log: false,
            step,
            ticks,
        }
    }

    /// Fits the drawable values (finite; positive on a log axis). `bars`: include 0 in a linear
    /// axis and leave headroom for value labels.
    fn for_values(
        values: impl Iterator<Item = f64>,
        p0: f64,
        p1: f64,
        log: bool,
        bars: bool,
    ) -> Axis {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
            (lo, hi) = (lo.min(v), hi.max(v));
        }
        if log {
            if !(hi >= lo) {
                (lo, hi) = (1.0, 10.0);
            }
            let hi = if bars { hi * 10f64.powf(0.15) } else { hi };
            let (k0, k1) = (
                lo.log10().floor(),
                hi.log10().ceil().max(lo.log10().floor() + 1.0),
            );
            let every = ((k1 - k0) / 6.0).ceil().max(1.0) as i64;
            let ticks = (k0 as i64..=k1 as i64)
                .step_by(every as usize)
                .map(|k| 10f64.powi(k as i32))
                .collect();
            return Axis {
                lo: 10f64.powf(k0),
                hi: 10f64.powf(k1),
                p0,
                p1,
                log: true,
                step: 1.0,
                ticks,
            };
        }
        if !(hi >= lo) {
            (lo, hi) = (0.0, 1.0);
        }
        if bars {
            (lo, hi) = (lo.min(0.0), hi.max(0.0));
            let pad = 0.12 * (hi - lo);
            (lo, hi) = (
                if lo < 0.0 { lo - pad } else { lo },
                if hi > 0.0 { hi + pad } else { hi },
            );
        }
        if hi - lo <= 1e-12 * hi.abs().max(lo.abs()).max(1e-300) {
            let pad = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
            (lo, hi) = (lo - pad, hi + pad);
        }
        Axis::linear(lo, hi, p0, p1, 6)
    }

    /// The pixel of value `v`, or None when it cannot be drawn.
    fn map(&self, v: f64) -> Option<f64> {
        let t = if self.log {
            if !(v > 0.0) {
                return None;
            }
            (v.log10() - self.lo.log10()) / (self.hi.log10() - self.lo.log10())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        };
        t.is_finite().then_some(self.p0 + (self.p1 - self.p0) * t)
    }

    fn label(&self, v: f64) -> String {
        if self.log {
            let k = v.log10().round() as i32;
            return if (-4..=5).contains(&k) {
                format!("{:.*}", (-k).max(0) as usize, v)
            } else {
                format!("1e{k}")
            };
        }
        if v.abs() < self.step * 1e-6 {
            return "0".into();
        }
        if self.step >= 1e6 || self.step < 1e-5 {
            return format!("{v:e}");
        }
        format!("{:.*}", (-self.step.log10().floor()).max(0.0) as usize, v)
    }
}

/// The step among 1, 2, 5 × 10^k that cuts `span` into the number of intervals closest to
/// `target`.
fn nice_step(span: f64, target: usize) -> f64 {
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .min_by(|a, b| {
            let off = |s: f64| (span / s / target as f64).ln().abs();
            off(*a).total_cmp(&off(*b))
        })
        .unwrap_or(1.0)
}

/// Three significant digits (plain numbers from 0.001 to 99,999, otherwise exponent notation).
pub fn fmt_value(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.2e}");
    }
    format!("{:.*}", (2.0 - a.log10().floor()).max(0.0) as usize, v)
}

/// [`fmt_value`] without trailing zeros (`30`, `0.5`, `0.04`), as on bars, markers and colour bars.
pub fn fmt_short(v: f64) -> String {
    let s = fmt_value(v);
    if s.contains('.') && !s.contains('e') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A rough text width for layout (average glyph ≈ 0.6 em).
fn text_width(s: &str, font_size: f64) -> f64 {
    0.6 * font_size * s.chars().count() as f64
}

/// Escapes text for XML content and attribute values.
pub(crate) fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // Control characters other than tab/newline are not allowed in XML 1.0.
            c if (c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r') => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// A pixel coordinate rounded to 0.1 px, written without a trailing `.0`.
pub(crate) struct P(pub f64);

impl fmt::Display for P {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        let tenths = if self.0.is_finite() {
            (self.0 * 10.0).round() as i64
        } else {
            0
        };
        let (sign, a) = (if tenths < 0 { "-" } else { "" }, tenths.unsigned_abs());
        match a % 10 {
            0 => write!(f, "{sign}{}", a / 10),
            d => write!(f, "{sign}{}.{d}", a / 10),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(svg: &str) -> roxmltree::Document<'_> {
        let doc = roxmltree::Document::parse(svg).expect("valid XML");
        assert_eq!(doc.root_element().tag_name().name(), "svg");
        doc
    }

    fn count(doc: &roxmltree::Document, class: &str) -> usize {
        doc.descendants()
            .filter(|n| n.attribute("class") == Some(class))
            .count()
    }

    fn texts(doc: &roxmltree::Document) -> Vec<String> {
        doc.descendants()
            .filter(|n| n.has_tag_name("text"))
            .filter_map(|n| n.text())
            .map(String::from)
            .collect()
    }

    #[test]
    fn histogram_has_one_outline_per_series_markers_and_escaped_labels() {
        let a: Vec<f64> = (0..1000)
            .map(|i| 30.0 + 60.0 * (i as f64 / 1000.0))
            .collect();
        let b = [60.0, 61.0, -5.0, 500.0, f64::NAN];
        let series = [
            Series {
                label: "CSSM <ours>",
                values: &a,
            },
            Series {
                label: "SSOM & co",
                values: &b,
            },
        ];
        let svg = histogram_svg(
            "Angles \"Spot\"",
            "angle (°)",
            &series,
            0.0,
            180.0,
            36,
            &[30.0, 60.0, 400.0],
        );
        let doc = parse(&svg);
        assert_eq!(count(&doc, "series"), 2);
        assert_eq!(
            count(&doc, "marker"),
            2,
            "the marker outside [lo, hi] is dropped"
        );
        let t = texts(&doc);
        for want in [
            "30",
            "60",
            "Angles \"Spot\"",
            "angle (°)",
            "CSSM <ours>",
            "SSOM & co",
            "0",
            "180",
            "share of values (%)",
        ] {
            assert!(
                t.iter().any(|s| s == want),
                "missing label {want:?} in {t:?}"
            );
        }
        // Series b: 4 counted values (NaN skipped): -5 in the first bin, 500 in the last, 60
        // and 61 in bin 12, so heights 25%, 25%, 50%, and 36 steps.
        let d = doc
            .descendants()
            .filter(|n| n.attribute("class") == Some("series"))
            .nth(1)
            .unwrap()
            .attribute("d")
            .unwrap();
        assert_eq!(d.matches('H').count(), 36);
        let v: Vec<f64> = d
            .split('V')
            .skip(1)
            .map(|p| p.split(['H', 'Z']).next().unwrap().parse().unwrap())
            .collect();
        let (base, h) = (v[36], |k: usize| v[36] - v[k]);
        assert!(
            h(0) > 1.0 && (h(0) - h(35)).abs() < 0.11 && (h(12) - 2.0 * h(0)).abs() < 0.11,
            "{v:?}"
        );
        assert!((1..12).chain(13..35).all(|k| v[k] == base), "{v:?}");
        assert!(svg.len() < 8000, "{} bytes", svg.len());
    }

    #[test]
    fn bar_chart_draws_one_bar_per_drawable_value_with_value_labels() {
        let cats = ["spot", "igea", "bunny"];
        let (a, b) = ([0.5, 2.0, 40.0], [0.0, f64::NAN, 3.0]);
        let series = [
            Series {
                label: "CSSM",
                values: &a,
            },
            Series {
                label: "SSOM",
                values: &b,
            },
        ];
        let lin = parse(&bar_chart_svg("Fit", "fit (%)", &cats, &series, false))
            .descendants()
            .filter(|n| n.attribute("class") == Some("bar"))
            .count();
        assert_eq!(lin, 5, "NaN leaves a gap");
        let svg = bar_chart_svg("Fit", "fit (%)", &cats, &series, true);
        let doc = parse(&svg);
        assert_eq!(count(&doc, "bar"), 4, "log axis: 0 and NaN leave gaps");
        let t = texts(&doc);
        for want in [
            "spot", "igea", "bunny", "0.5", "40", "3", "1", "10", "100", "fit (%)",
        ] {
            assert!(
                t.iter().any(|s| s == want),
                "missing label {want:?} in {t:?}"
            );
        }
    }

    #[test]
    fn line_chart_breaks_at_non_finite_points_and_survives_empty_input() {
        let x = [1.0, 2.0, 3.0, 4.0];
        let a = [1.0, 0.5, f64::NAN, 0.2];
        let svg = line_chart_svg(
            "Fit per epoch",
            "epoch",
            "fit",
            &x,
            &[Series {
                label: "spot",
                values: &a,
            }],
            true,
        );
        let doc = parse(&svg);
        let d = doc
            .descendants()
            .find(|n| n.attribute("class") == Some("line"))
            .unwrap()
            .attribute("d")
            .unwrap();
        assert_eq!((d.matches('M').count(), d.matches('L').count()), (2, 1));
        assert_eq!(
            doc.descendants()
                .filter(|n| n.has_tag_name("circle"))
                .count(),
            3
        );
        parse(&line_chart_svg("", "", "", &[], &[], false));
        parse(&bar_chart_svg("", "", &[], &[], true));
        parse(&histogram_svg("", "", &[], f64::NAN, 0.0, 0, &[]));
    }

    #[test]
    fn ticks_are_nice_numbers_and_coordinates_are_rounded() {
        assert_eq!(
            Axis::exact(0.0, 180.0, 0.0, 1.0, 8).ticks,
            (0..=9).map(|k| 20.0 * k as f64).collect::<Vec<_>>()
        );
        let a = Axis::linear(0.013, 0.87, 0.0, 1.0, 6);
        assert_eq!(
            (a.lo, a.step, a.label(a.ticks[2])),
            (0.0, 0.2, "0.4".to_string())
        );
        assert_eq!(
            [
                P(12.345).to_string(),
                P(-0.04).to_string(),
                P(-3.06).to_string(),
                P(7.0).to_string()
            ],
            ["12.3", "0", "-3.1", "7"]
        );
        assert_eq!(
            [fmt_value(12.3456), fmt_value(0.00123), fmt_value(123456.0)],
            ["12.3", "0.00123", "1.23e5"]
        );
    }

    #[test]
    fn same_input_same_bytes() {
        let v: Vec<f64> = (0..500)
            .map(|i| (i as f64 * 0.37).sin() * 90.0 + 60.0)
            .collect();
        let s = [Series {
            label: "a",
            values: &v,
        }];
        assert_eq!(
            histogram_svg("t", "x", &s, 0.0, 180.0, 36, &[60.0]),
            histogram_svg("t", "x", &s, 0.0, 180.0, 36, &[60.0])
        );
    }
}
