//! The heat map of the `COLOR_0` vertex colours: Google's Turbo on [`TURBO_RANGE`], in linear
//! RGB, and the quasi-conformal distortion's parameter on it.

/// The quasi-conformal distortion that gets the top (red) colour of the `COLOR_0` heat map;
/// `t = clamp(log(qc) / log(QC_COLOR_SATURATION), 0, 1)`.
pub const QC_COLOR_SATURATION: f64 = 2.0;

/// The part of the Turbo colormap that [`heat_color`] spans (t = 0 maps to the first number).
pub const TURBO_RANGE: (f64, f64) = (0.08, 0.90);

/// Colormap for `t` in 0..1, blue (0) through cyan, green, yellow to red (1): Google's Turbo
/// (A. Mikhailov 2019, polynomial approximation by R. Du), restricted to its part
/// [`TURBO_RANGE`] so that the ends are clearly blue and red (the full map starts near black
/// and ends in dark brown), then converted from sRGB to **linear** RGB (what glTF's `COLOR_0`
/// holds). Values outside 0..1 are clamped, NaN counts as 0. Every channel is in [0, 1].
pub fn heat_color(t: f64) -> [f32; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let x = TURBO_RANGE.0 + (TURBO_RANGE.1 - TURBO_RANGE.0) * t;
    let (x2, x3) = (x * x, x * x * x);
    let (x4, x5) = (x2 * x2, x2 * x3);
    let poly = |c: [f64; 6]| c[0] + c[1] * x + c[2] * x2 + c[3] * x3 + c[4] * x4 + c[5] * x5;
    let srgb = [
        poly([
            0.13572138,
            4.61539260,
            -42.66032258,
            132.13108234,
            -152.94239396,
            59.28637943,
        ]),
        poly([
            0.09140261,
            2.19418839,
            4.84296658,
            -14.18503333,
            4.27729857,
            2.82956604,
        ]),
        poly([
            0.10667330,
            12.64194608,
            -60.58204836,
            110.36276771,
            -89.90310912,
            27.34824973,
        ]),
    ];
    srgb.map(|c| srgb_to_linear(c.clamp(0.0, 1.0)) as f32)
}

fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The heat-map parameter of a quasi-conformal distortion: `clamp(log(qc)/log(2), 0, 1)`
/// (0 for NaN or `qc <= 1`).
pub fn qc_heat_t(qc: f64) -> f64 {
    if qc.is_nan() || qc <= 1.0 {
        return 0.0;
    }
    (qc.ln() / QC_COLOR_SATURATION.ln()).clamp(0.0, 1.0)
}

/// `COLOR_0` of a vertex: `heat_color(qc_heat_t(qc))`.
pub fn qc_color(qc: f64) -> [f32; 3] {
    heat_color(qc_heat_t(qc))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heat_color_goes_blue_to_red_in_range() {
        let lo = heat_color(0.0);
        let hi = heat_color(1.0);
        assert!(lo[2] > lo[0] && lo[2] > lo[1], "blue at 0: {lo:?}");
        assert!(hi[0] > hi[1] && hi[0] > hi[2], "red at 1: {hi:?}");
        let mid = heat_color(0.5);
        assert!(mid[1] > mid[2], "greenish in the middle: {mid:?}");
        for k in 0..=1000 {
            for c in heat_color(k as f64 / 1000.0) {
                assert!((0.0..=1.0).contains(&c));
            }
        }
        assert_eq!(heat_color(f64::NAN), heat_color(0.0));
        assert_eq!(heat_color(-3.0), heat_color(0.0));
        assert_eq!(heat_color(7.0), heat_color(1.0));
        assert_eq!(qc_heat_t(1.0), 0.0);
        assert!((qc_heat_t(2f64.sqrt()) - 0.5).abs() < 1e-12);
        assert_eq!(qc_heat_t(2.0), 1.0);
        assert_eq!(qc_heat_t(50.0), 1.0);
        assert_eq!(qc_heat_t(f64::NAN), 0.0);
        assert_eq!(qc_heat_t(0.0), 0.0);
    }
}
