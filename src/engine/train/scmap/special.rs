//! Special functions of the map: `1/Γ` by its Taylor polynomial, the complete beta function,
//! and the Kummer series `S(p, q; x)`, `T(p; x)` of the incomplete beta function.

use super::complex::{c, C};

/// Taylor coefficients `c_1..c_26` of the entire function `1/Γ(x) = Σ c_k x^k` about 0
/// (computed with 40-digit arithmetic); 26 terms give a relative error below 3e-16 on `(0, 1]`.
const RGAMMA: [f64; 26] = [
    1.0,
    0.577_215_664_901_532_9,
    -0.655_878_071_520_253_9,
    -0.042_002_635_034_095_24,
    0.166_538_611_382_291_48,
    -0.042_197_734_555_544_33,
    -0.009_621_971_527_876_973,
    0.007_218_943_246_663_1,
    -0.001_165_167_591_859_065_2,
    -0.000_215_241_674_114_950_98,
    0.000_128_050_282_388_116_2,
    -2.013_485_478_078_824e-5,
    -1.250_493_482_142_670_6e-6,
    1.133_027_231_981_696e-6,
    -2.056_338_416_977_607e-7,
    6.116_095_104_481_416e-9,
    5.002_007_644_469_223e-9,
    -1.181_274_570_487_02e-9,
    1.043_426_711_691_100_5e-10,
    7.782_263_439_905_071e-12,
    -3.696_805_618_642_206e-12,
    5.100_370_287_454_476e-13,
    -2.058_326_053_566_506_6e-14,
    -5.348_122_539_423_018e-15,
    1.226_778_628_238_260_8e-15,
    -1.181_259_301_697_458_8e-16,
];

/// `1/Γ(x)` for `0 < x ≤ 2` (polynomial on `(0, 1]`, `1/Γ(x) = 1/((x-1)Γ(x-1))` above). No
/// transcendental calls: this sits on the per-triangle setup path.
fn rgamma(x: f64) -> f64 {
    let (y, k) = if x > 1.0 {
        (x - 1.0, 1.0 / (x - 1.0))
    } else {
        (x, 1.0)
    };
    // Even and odd coefficients in y² as two independent Horner chains (shorter latency).
    let y2 = y * y;
    let (mut even, mut odd) = (0.0, 0.0);
    for pair in RGAMMA.chunks_exact(2).rev() {
        even = even * y2 + pair[0];
        odd = odd * y2 + pair[1];
    }
    (even + odd * y) * y * k
}

/// Complete beta function `B(a, b) = Γ(a)Γ(b)/Γ(a+b)` for `a, b > 0`, `a + b ≤ 2`.
pub(super) fn beta(a: f64, b: f64) -> f64 {
    rgamma(a + b) / (rgamma(a) * rgamma(b))
}

/// `1/n` for `n < RECIP_LEN` (index 0 unused): keeps divisions out of the series recurrences.
pub(super) const RECIP_LEN: usize = 404;
pub(super) static RECIP: [f64; RECIP_LEN] = {
    let mut t = [0.0; RECIP_LEN];
    let mut i = 1;
    while i < RECIP_LEN {
        t[i] = 1.0 / i as f64;
        i += 1;
    }
    t
};

/// Relative truncation tolerance of the series, squared: terms below `SERIES_TOL2^½ ≈ 3e-14`
/// of the sum stop them. The map needs 1e-8 of the triangle's size; the conformality test's
/// finite differences (step 1e-4 of the size) need the evaluation to be smooth to ~1e-11, and
/// series truncation at a tolerance this far below that stays invisible.
pub(super) const SERIES_TOL2: f64 = 1e-27;

/// `S(p, q; x) = Σ_{n≥0} (p)_n xⁿ / (n! (q+n))` and `T(p; x) = Σ_{n≥0} (p)_n xⁿ / n! = (1-x)^(-p)`
/// for `|x| < 1`, `0 < p ≤ 1`, `q > 0` (consecutive terms then shrink by at least `|x|`).
/// `T` comes almost free and gives the derivative of the incomplete beta function.
///
/// Even and odd terms run as two independent recurrences in `x²` (halving the latency chain).
#[inline]
pub(super) fn kummer_series(p: f64, q: f64, x: C) -> (C, C) {
    let x2 = x * x;
    let mut te = C::ONE; // (p)_n xⁿ / n!, n even
    let mut to = x.scale(p); // n + 1
    let mut s = c(1.0 / q, 0.0) + to.scale(1.0 / (q + 1.0));
    let mut t = C::ONE + to;
    let mut n = 0usize;
    let mut k1 = (p + 1.0) * RECIP[2]; // (p+n+1)/(n+2)
    while n + 4 < RECIP_LEN {
        let nf = n as f64;
        let k0 = (p + nf) * RECIP[n + 1];
        let k2 = (p + nf + 2.0) * RECIP[n + 3];
        te = te * x2.scale(k0 * k1);
        to = to * x2.scale(k1 * k2);
        k1 = (p + nf + 3.0) * RECIP[n + 4];
        let ae = te.scale(1.0 / (q + nf + 2.0));
        let ao = to.scale(1.0 / (q + nf + 3.0));
        s = s + ae + ao;
        t = t + te + to;
        n += 2;
        if ao.norm_sqr() <= SERIES_TOL2 * s.norm_sqr() {
            break;
        }
    }
    (s, t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::train::scmap::reference::Reference;

    #[test]
    fn beta_matches_quadrature() {
        for (a, b) in [
            (0.5, 0.25),
            (0.1, 0.45),
            (1e-4, 0.6),
            (0.05, 0.9),
            (0.3, 0.69),
        ] {
            let want = Reference::new(a, b).bn;
            assert!(
                (beta(a, b) / want - 1.0).abs() < 1e-12,
                "B({a}, {b}) = {} vs {want}",
                beta(a, b)
            );
        }
    }
}
