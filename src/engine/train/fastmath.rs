//! Branch-free `acos` and `exp` for the training update (SPEC §3.5), written so that LLVM can
//! vectorize a loop that calls them: no table look-ups, no calls, every case computed and then
//! selected. glibc's scalar `acos` and `exp` were about a third of the training time, and a
//! call inside the loop also keeps the loop itself from being vectorized.
//!
//! Accuracy (checked against `std` by the tests below over the whole domain, including
//! subnormal results, ±0, ±1, NaN and overflow): both stay within **2 ulp** of `std`, and
//! within 1 ulp on almost all inputs; the largest differences the tests find are recorded
//! next to each test. Results are *not* bit-identical to `std`, so training with these kernels
//! differs from training with `std` by floating-point evaluation differences of the same
//! formulas, never by a different formula.
//!
//! Every fused multiply-add is written as [`f64::mul_add`], so the result is the same whether
//! the caller is compiled for AVX-512, AVX2 + FMA, or neither (then `mul_add` is libm's
//! correctly rounded `fma`, slower but bit-identical): a build gives the same training result
//! on every x86-64 machine. The coefficients are Chebyshev fits made with mpmath (60 digits)
//! and rounded to `f64`; their approximation error is far below the final rounding.

/// `π/2` split into a double and the double nearest to the remainder (Cody–Waite style).
const PIO2_HI: f64 = std::f64::consts::FRAC_PI_2;
const PIO2_LO: f64 = 6.123_233_995_736_766e-17;

/// `g(z) = (asin √z − √z) / (z √z)` on `0 ≤ z ≤ 1/4`, highest degree first (degree 12; the
/// fit's error is 2e-17, which `z ≤ 1/4` shrinks further in `asin s = s + s z g(z)`).
const ASIN_G: [f64; 13] = [
    0.028_757_851_367_421_566,
    -0.014_851_887_071_247_204,
    0.017_400_879_442_694_02,
    0.005_457_506_718_640_358,
    0.010_322_814_350_185_78,
    0.011_479_177_415_184_906,
    0.013_971_212_973_552_933,
    0.017_352_392_720_869_973,
    0.022_372_172_942_149_89,
    0.030_381_944_138_531_247,
    0.044_642_857_146_355_43,
    0.074_999_999_999_984_33,
    0.166_666_666_666_666_69,
];

/// `g(r) = (eʳ − 1 − r) / r²` on `|r| ≤ ln 2 / 2`, highest degree first (degree 10, fit error
/// 3e-18).
const EXP_G: [f64; 11] = [
    2.091_467_937_658_393_5e-9,
    2.510_520_637_395_701e-8,
    2.755_727_366_134_863_7e-7,
    2.755_725_542_574_643_5e-6,
    2.480_158_732_553_336_3e-5,
    1.984_126_987_480_049_3e-4,
    1.388_888_888_888_375_2e-3,
    8.333_333_333_326_141e-3,
    4.166_666_666_666_667e-2,
    0.166_666_666_666_666_7,
    0.5,
];

/// `ln 2` as a 32-bit head (so `q · LN2_HI` is exact for `|q| < 2²¹`) and a tail.
const LN2_HI: f64 = 0.693_147_180_369_123_8;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
const LOG2E: f64 = std::f64::consts::LOG2_E;
/// `1.5 · 2⁵²`: adding it rounds a double of magnitude < 2⁵¹ to an integer held in the low
/// mantissa bits, which avoids float-to-int conversions (AVX2 has none for 64-bit lanes).
const SHIFT: f64 = 6_755_399_441_055_744.0;

/// Polynomial with coefficients `c` (highest degree first) at `x`, by Estrin's scheme in
/// pairs: shorter dependency chains than Horner, so several lanes' worth overlap.
#[inline(always)]
fn estrin<const N: usize>(c: &[f64; N], x: f64) -> f64 {
    // Pair up from the constant term: p_k(x) = c[N-1-2k] + x · c[N-2-2k].
    let x2 = x * x;
    let mut pairs = [0.0; 8];
    let m = N.div_ceil(2);
    for (k, p) in pairs.iter_mut().enumerate().take(m) {
        let lo = c[N - 1 - 2 * k];
        *p = if N >= 2 * k + 2 {
            c[N - 2 - 2 * k].mul_add(x, lo)
        } else {
            lo
        };
    }
    // Combine pairs with x², x⁴, x⁸ as a binary tree.
    let mut len = m;
    let mut xp = x2;
    while len > 1 {
        let half = len.div_ceil(2);
        for k in 0..half {
            pairs[k] = if 2 * k + 1 < len {
                pairs[2 * k + 1].mul_add(xp, pairs[2 * k])
            } else {
                pairs[2 * k]
            };
        }
        len = half;
        xp *= xp;
    }
    pairs[0]
}

/// Which inputs an `acos` variant must handle; the update picks the narrowest that holds
/// every neuron of the cap (`c ≥ cos d_max`) and skips the other cases' arithmetic.
pub mod domain {
    /// The whole of `[-1, 1]`.
    pub const ALL: u8 = 0;
    /// `x ≥ −1/2`.
    pub const ABOVE_MINUS_HALF: u8 = 1;
    /// `x > 1/2`.
    pub const ABOVE_HALF: u8 = 2;
}

/// `acos(x)` for `x` in `[-1, 1]` (NaN outside, like `std`), within 2 ulp of `f64::acos`.
///
/// With `a = |x|`: for `a ≤ 1/2`, `acos x = π/2 − asin x`; for `a > 1/2`,
/// `acos x = 2 asin √((1 − a)/2)` (`x > 0`) or `π − 2 asin √((1 − a)/2)` (`x < 0`). All
/// reduce to `asin s = s + s z g(z)` with `s ≤ 1/2`, `z = s²`; `1 − a` is exact there.
#[inline(always)]
pub fn acos(x: f64) -> f64 {
    acos_in::<{ domain::ALL }>(x)
}

/// [`acos`] for inputs in the [`domain`] `D`: bit for bit the same as [`acos`] there, and
/// unspecified (but no panic) outside it. Narrower domains skip the cases they exclude.
#[inline(always)]
pub fn acos_in<const D: u8>(x: f64) -> f64 {
    if D == domain::ABOVE_HALF {
        // Only the x > 1/2 case below, with a = x.
        let z = (1.0 - x) * 0.5;
        let s = z.sqrt();
        let q = z * estrin(&ASIN_G, z);
        return 2.0 * s.mul_add(q, s);
    }
    let a = x.abs();
    let big = a > 0.5;
    let z = if big { (1.0 - a) * 0.5 } else { a * a };
    let s = z.sqrt();
    let q = z * estrin(&ASIN_G, z);
    // a ≤ 1/2: π/2 − (x + x q), with π/2's tail added before the head.
    let small = PIO2_HI - (x - (-x).mul_add(q, PIO2_LO));
    // x > 1/2: 2 (s + s q).
    let pos = 2.0 * s.mul_add(q, s);
    if D == domain::ABOVE_MINUS_HALF {
        return if big { pos } else { small };
    }
    // x < −1/2: π − 2 (s + s q) = 2 (π/2 − (s + s q)).
    let neg = 2.0 * (PIO2_HI - (s + s.mul_add(q, -PIO2_LO)));
    if !big {
        small
    } else if x > 0.0 {
        pos
    } else {
        neg
    }
}

/// `eˣ` over the whole `f64` domain (overflow to `+∞`, gradual underflow to subnormals and 0,
/// NaN in, NaN out), within 2 ulp of `f64::exp`.
///
/// `x = q ln 2 + r` with `q` an integer and `|r| ≤ ln 2 / 2` (Cody–Waite reduction with a
/// two-part `ln 2`), `eʳ = 1 + (r + r² g(r))`, and `2^q` applied as two factors `2^q1 · 2^q2`
/// (`q1 = ⌊q/2⌋`) so that results in the subnormal range are rounded once, at the last
/// multiplication, and no intermediate over- or underflows.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    exp_in::<true>(x)
}

/// [`exp`], or with `SUBNORMAL = false` a variant for callers that only need results of at
/// least `e^−708` (> 2⁻¹⁰²²): bit for bit [`exp`] for `−708 ≤ x ≤ 709`, `e^−708` for
/// smaller `x` (NaN stays NaN), and one power-of-two factor instead of two.
#[inline(always)]
pub fn exp_in<const SUBNORMAL: bool>(x: f64) -> f64 {
    // Beyond these, the result is +∞ or 0 anyway; clamping keeps q within the range below.
    let x = if SUBNORMAL {
        x.clamp(-1000.0, 710.0)
    } else {
        x.clamp(-708.0, 709.0)
    };
    let kd = x.mul_add(LOG2E, SHIFT);
    let qf = kd - SHIFT;
    let r = (-qf).mul_add(LN2_HI, x);
    let r = (-qf).mul_add(LN2_LO, r);
    let er = 1.0 + (r * r).mul_add(estrin(&EXP_G, r), r);
    // b = q + 2048 ≥ 0 (q ≥ −1443 after the clamp), so only logical shifts are needed.
    let b = kd.to_bits().wrapping_sub(SHIFT.to_bits() - 2048);
    if !SUBNORMAL {
        // 2^q directly: −1022 ≤ q ≤ 1023 here, and er · 2^q is exact as in the split form.
        return er * f64::from_bits(b.wrapping_sub(2048 - 1023) << 52);
    }
    let e1 = (b >> 1).wrapping_sub(1); // q1 + 1023
    let e2 = b.wrapping_sub(b >> 1).wrapping_sub(1); // q2 + 1023 with q2 = q − q1
    er * f64::from_bits(e1 << 52) * f64::from_bits(e2 << 52)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Distance in units in the last place, counting representable doubles between a and b.
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b || (a.is_nan() && b.is_nan()) {
            return 0;
        }
        if a.is_nan() || b.is_nan() {
            return u64::MAX;
        }
        let key = |x: f64| {
            let i = x.to_bits() as i64;
            if i < 0 {
                i64::MIN - i
            } else {
                i
            }
        };
        key(a).abs_diff(key(b))
    }

    /// Deterministic xorshift stream for the dense sweeps.
    fn stream(seed: u64) -> impl FnMut() -> u64 {
        let mut s = seed | 1;
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        }
    }

    fn max_ulps(
        xs: impl Iterator<Item = f64>,
        f: impl Fn(f64) -> f64,
        g: impl Fn(f64) -> f64,
    ) -> (u64, f64) {
        let mut worst = (0, 0.0);
        for x in xs {
            let u = ulps(f(x), g(x));
            if u > worst.0 {
                worst = (u, x);
            }
        }
        worst
    }

    #[test]
    fn acos_special_values() {
        assert_eq!(acos(1.0), 0.0);
        assert_eq!(acos(-1.0), std::f64::consts::PI);
        assert_eq!(acos(0.0), std::f64::consts::FRAC_PI_2);
        assert_eq!(acos(-0.0), std::f64::consts::FRAC_PI_2);
        assert!(acos(f64::NAN).is_nan());
        assert!(acos(1.0 + f64::EPSILON).is_nan());
        assert!(acos(-1.0 - f64::EPSILON).is_nan());
        assert!(acos(f64::INFINITY).is_nan());
    }

    /// Dense sweep over [-1, 1]: uniform, near ±1 and near 0 (log-uniform), near ±1/2 (the
    /// branch switch), plus the doubles right next to ±1. Measured maximum: 1 ulp.
    #[test]
    fn acos_is_within_2_ulp_of_std_everywhere() {
        let mut rnd = stream(0x5eed);
        let unit = |u: u64| (u >> 11) as f64 / (1u64 << 53) as f64;
        let mut xs = Vec::new();
        for _ in 0..2_000_000 {
            let u = unit(rnd());
            let sign = if rnd() & 1 == 0 { 1.0 } else { -1.0 };
            xs.push(sign * u);
            let tiny = 2f64.powf(-60.0 * unit(rnd()));
            xs.push(sign * (1.0 - tiny));
            xs.push(sign * tiny);
            xs.push(sign * (0.5 + (unit(rnd()) - 0.5) * 1e-6));
        }
        let mut one = 1.0f64;
        for _ in 0..1000 {
            one = f64::from_bits(one.to_bits() - 1);
            xs.push(one);
            xs.push(-one);
        }
        let (worst, at) = max_ulps(xs.into_iter(), acos, f64::acos);
        assert!(worst <= 2, "acos differs from std by {worst} ulp at {at:e}");
    }

    #[test]
    fn narrow_variants_agree_at_their_edges() {
        for x in [
            -0.5,
            -0.5 + f64::EPSILON,
            0.5,
            0.5 + f64::EPSILON / 2.0,
            1.0,
            0.0,
            -0.0,
        ] {
            if x >= -0.5 {
                assert_eq!(
                    acos_in::<{ domain::ABOVE_MINUS_HALF }>(x).to_bits(),
                    acos(x).to_bits(),
                    "{x}"
                );
            }
            if x > 0.5 {
                assert_eq!(
                    acos_in::<{ domain::ABOVE_HALF }>(x).to_bits(),
                    acos(x).to_bits(),
                    "{x}"
                );
            }
        }
        for x in [-708.0, -707.9, 0.0, -0.0, 709.0, 1e-300, -1e-300] {
            assert_eq!(exp_in::<false>(x).to_bits(), exp(x).to_bits(), "{x}");
        }
        assert!(exp_in::<false>(f64::NAN).is_nan());
        assert_eq!(exp_in::<false>(f64::NEG_INFINITY), exp(-708.0));
    }

    #[test]
    fn exp_special_values() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(-746.0), 0.0);
        assert_eq!(exp(-1e300), 0.0);
        assert_eq!(exp(f64::INFINITY), f64::INFINITY);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert_eq!(exp(1e300), f64::INFINITY);
        assert!(exp(f64::NAN).is_nan());
        assert!(ulps(exp(709.78), 709.78f64.exp()) <= 1);
        // The smallest subnormal, 2⁻¹⁰⁷⁴, is e^−744.44; the result rounds to it or 0 like std.
        for x in [
            -744.0, -744.4, -744.44, -744.5, -745.0, -745.13, -745.14, -745.2,
        ] {
            assert!(ulps(exp(x), f64::exp(x)) <= 1, "exp({x})");
        }
    }

    /// Dense sweep over the whole finite range that does not saturate, over the training's
    /// range `[−14, 0]` (h ≥ 1e-6), near 0, and over the subnormal results. Measured
    /// maximum: 1 ulp.
    #[test]
    fn exp_is_within_2_ulp_of_std_everywhere() {
        let mut rnd = stream(0xe4b);
        let unit = |u: u64| (u >> 11) as f64 / (1u64 << 53) as f64;
        let mut xs = Vec::new();
        for _ in 0..2_000_000 {
            xs.push(-746.0 + 1456.0 * unit(rnd()));
            xs.push(-14.0 * unit(rnd()));
            let sign = if rnd() & 1 == 0 { 1.0 } else { -1.0 };
            xs.push(sign * 2f64.powf(-80.0 * unit(rnd())));
            xs.push(-708.0 - 38.0 * unit(rnd()));
        }
        let (worst, at) = max_ulps(xs.into_iter(), exp, f64::exp);
        assert!(worst <= 2, "exp differs from std by {worst} ulp at {at:e}");
    }

    proptest! {
        #[test]
        fn narrow_acos_variants_equal_the_general_one_on_their_domains(x in -1.0f64..=1.0) {
            if x >= -0.5 {
                prop_assert_eq!(acos_in::<{ domain::ABOVE_MINUS_HALF }>(x).to_bits(), acos(x).to_bits());
            }
            if x > 0.5 {
                prop_assert_eq!(acos_in::<{ domain::ABOVE_HALF }>(x).to_bits(), acos(x).to_bits());
            }
        }

        #[test]
        fn normal_range_exp_equals_the_general_one(x in -720.0f64..=709.0) {
            let want = if x >= -708.0 { exp(x) } else { exp(-708.0) };
            prop_assert_eq!(exp_in::<false>(x).to_bits(), want.to_bits());
        }

        #[test]
        fn acos_matches_std_on_any_double(bits in any::<u64>()) {
            let x = f64::from_bits(bits);
            prop_assert!(ulps(acos(x), x.acos()) <= 2, "x = {x:e}");
        }

        #[test]
        fn exp_matches_std_on_any_double(bits in any::<u64>()) {
            let x = f64::from_bits(bits);
            prop_assert!(ulps(exp(x), x.exp()) <= 2, "x = {x:e}");
        }

        #[test]
        fn acos_matches_std_on_the_unit_interval(x in -1.0f64..=1.0) {
            prop_assert!(ulps(acos(x), x.acos()) <= 2, "x = {x:e}");
        }

        #[test]
        fn exp_matches_std_where_training_uses_it(x in -800.0f64..=0.0) {
            prop_assert!(ulps(exp(x), x.exp()) <= 2, "x = {x:e}");
        }
    }
}
