//! Conformal map of a triangle onto the equilateral triangle, vertex to vertex (SPEC §4).
//!
//! # The math
//!
//! A triangle `s` with interior angles `π·(a, b, c)` (`a + b + c = 1`) at its vertices
//! `(P0, P1, P2)` is the image of the closed **upper half plane** under the Schwarz–Christoffel
//! map with prevertices `0 → P0`, `1 → P1`, `∞ → P2`:
//!
//! ```text
//! g(u) = B(u; a, b) / B(a, b),   B(u; a, b) = ∫_0^u t^(a-1) (1-t)^(b-1) dt,
//! ```
//!
//! the normalized incomplete beta function. `g` sends `0, 1, ∞` to `0, 1, w3` where
//! `w3 = (sin πb / sin πc)·e^{iπa}`, i.e. to the triangle placed with `P0 = 0`, `P1 = 1`.
//! The map of the module is `z' = g_e(g_s⁻¹(z))`, where `g_e` is the same map with
//! `a = b = c = 1/3` (its image is the equilateral triangle `0, 1, e^{iπ/3}`).
//!
//! * **Variable.** Everything is computed in the logarithmic variable `σ = ln u`, which maps the
//!   half plane onto the strip `0 ≤ Im σ ≤ π`. Powers `u^a = e^{aσ}` are then exact on both real
//!   half-lines (no branch trouble on the edges), and needle vertices at `u = 0` or `u = ∞`
//!   (tiny `a` or `c`, where `u` itself would under- or overflow: `|u| ~ r^(1/a)`) stay well
//!   scaled. The vertices are relabelled cyclically so that the *largest* angle sits at
//!   prevertex 1 (so `b ≥ 1/3` and the remaining small exponents live at `0` and `∞`); the
//!   equilateral target is invariant under that relabelling, so the output barycentric
//!   coordinates are just rotated back.
//! * **Evaluating `B(u; a, b)` in closed form.** With `S(p, q; x) = Σ_n (p)_n x^n / (n! (q+n))`
//!   (a `₂F₁` in disguise: `S(p,q;x) = ₂F₁(q, p; q+1; x)/q`), the six Kummer variables give
//!   ```text
//!   u:          B = u^a S(1-b, a; u)
//!   u/(u-1):    B = u^a (1-u)^(-a) S(a+b, a; u/(u-1))                  (Pfaff)
//!   1-u:        B = B(a,b) - (1-u)^b S(1-a, b; 1-u)
//!   (u-1)/u:    B = B(a,b) - (1-u)^b u^(-b) S(a+b, b; (u-1)/u)
//!   1/u:        B = V∞ - e^{iπ(1-b)} u^(-c) S(1-b, c; 1/u)
//!   1/(1-u):    B = V∞ - e^{iπ(1-b)} u^(-c) (1-1/u)^(-c) S(1-a, c; 1/(1-u))
//!   ```
//!   (`V∞ = B(a,b)·w3`, principal branches throughout). The one with the smallest `|x|` is used;
//!   when all six exceed `ρ = 0.7` the point lies within 0.54 of `e^{iπ/3}` (where all six have
//!   modulus 1) and a Taylor series about `u₀ = e^{iπ/3}` is used instead; its coefficients follow
//!   from the integrand's ODE `t(1-t) f' = ((a-1)(1-t) - (b-1)t) f` by a three-term recurrence,
//!   and its constant `B(u₀)` is found once per triangle from the `u`-series at `0.6·u₀`.
//!   `B(a, b) = Γ(a)Γ(b)/Γ(a+b)` comes from the Taylor polynomial of the entire function `1/Γ`
//!   (all three arguments lie in `(0, 1)`; relative error ~3e-16, no transcendental calls).
//! * **Derivatives for free.** Each Kummer form is `P·S(p, q; x)` (plus a constant), and
//!   `dB/dσ = P·T·R` with `T = Σ (p)_n xⁿ/n! = (1-x)^(-p)` summed alongside `S` and `R` rational
//!   in `u`; the log-derivative `a + (1-b)u/(1-u)` is rational. One evaluation gives everything
//!   a Halley step needs.
//! * **Inverse.** `g_s⁻¹(z)` is found by damped Halley iteration in `σ` (derivative
//!   `dB/dσ = u·t^(a-1)(1-t)^(b-1)`, the integrand), started from the local power law of the
//!   vertex whose expansion variable is smallest at the guess (`g ≈ u^a/(aB)` near `P0`,
//!   `1-g ≈ (1-u)^b/(bB)` near `P1`, `w3-g ≈ e^{iπ(1-b)} u^(-c)/(cB)` near `P2`; the three
//!   moduli need only real logarithms, the complex guess is formed for the chosen vertex), with
//!   backtracking and clamping to the strip. Iterates after the first are evaluated, when close
//!   enough, by continuing the previous one with the Taylor series of `B` about it (the
//!   integrand's ODE gives its coefficients; no powers, no Kummer series). Then `z' = g_e(u)`.
//! * **Accuracy.** Series stop at terms below ~3e-14 of their sum; Halley stops at a residual
//!   below 1e-5 (of the triangle's size) and takes one more step (cubic convergence), so the
//!   image is accurate to ~1e-12 of the triangle's size in the interior (tests check 1e-8
//!   against an independent quadrature reference, 1e-9 identity on equilateral triangles,
//!   conformality to 1e-6).
//! * **Always inside.** The output barycentric coordinates are clamped to `≥ 0` and renormalized;
//!   vertices map exactly to vertices, and points on an edge map onto that edge exactly (the
//!   coordinate that is zero in the input is zero in the output).
//! * **Degenerate fallback.** If the triangle is degenerate (zero/collinear/non-finite vertices,
//!   or an angle below `MIN_ANGLE·π` = 1e-7·π), or if the numerics ever produce a non-finite value,
//!   the affine barycentric map is used (the same barycentric coordinates in `s'`). Triangles with
//!   angles down to 1e-7·π use the conformal map; deep inside a needle the conformal image is
//!   exponentially close to the needle's vertex, which is what the map returns.

use glam::{DVec2, DVec3};
use std::f64::consts::PI;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Smallest interior angle (in units of π) for which the conformal map is used; below it the
/// affine barycentric map is returned.
pub const MIN_ANGLE: f64 = 1e-7;

// ---------------------------------------------------------------------------------------------
// A tiny complex type.
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq)]
struct C {
    re: f64,
    im: f64,
}

const fn c(re: f64, im: f64) -> C {
    C { re, im }
}

impl C {
    const ZERO: C = c(0.0, 0.0);
    const ONE: C = c(1.0, 0.0);
    fn norm_sqr(self) -> f64 {
        self.re * self.re + self.im * self.im
    }
    /// `|z|` (the slow reference's; the map itself compares squared moduli).
    #[cfg(test)]
    fn norm(self) -> f64 {
        self.re.hypot(self.im)
    }
    fn scale(self, k: f64) -> C {
        c(self.re * k, self.im * k)
    }
    fn exp(self) -> C {
        let e = self.re.exp();
        let (s, co) = self.im.sin_cos();
        c(e * co, e * s)
    }
    /// Principal logarithm (`Im ∈ (-π, π]`, signed zero respected).
    fn ln(self) -> C {
        c(ln_abs(self), self.im.atan2(self.re))
    }
    /// Principal power `z^p` (the slow reference's, with `ln|z|` through `hypot` as it always was).
    #[cfg(test)]
    fn powf(self, p: f64) -> C {
        c(self.norm().ln(), self.im.atan2(self.re)).scale(p).exp()
    }
    fn recip(self) -> C {
        let d = self.norm_sqr();
        c(self.re / d, -self.im / d)
    }
    fn is_finite(self) -> bool {
        self.re.is_finite() && self.im.is_finite()
    }
    /// `e^{iθ}`
    fn cis(theta: f64) -> C {
        let (s, co) = theta.sin_cos();
        c(co, s)
    }
}

impl Add for C {
    type Output = C;
    fn add(self, o: C) -> C {
        c(self.re + o.re, self.im + o.im)
    }
}
impl Sub for C {
    type Output = C;
    fn sub(self, o: C) -> C {
        c(self.re - o.re, self.im - o.im)
    }
}
impl Mul for C {
    type Output = C;
    fn mul(self, o: C) -> C {
        c(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
}
impl Div for C {
    type Output = C;
    // a / b = a · (1/b): one reciprocal, then a product.
    #[allow(clippy::suspicious_arithmetic_impl)]
    fn div(self, o: C) -> C {
        self * o.recip()
    }
}
impl Neg for C {
    type Output = C;
    fn neg(self) -> C {
        c(-self.re, -self.im)
    }
}
impl Mul<f64> for C {
    type Output = C;
    fn mul(self, k: f64) -> C {
        self.scale(k)
    }
}

// ---------------------------------------------------------------------------------------------
// Special functions.
// ---------------------------------------------------------------------------------------------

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
fn beta(a: f64, b: f64) -> f64 {
    rgamma(a + b) / (rgamma(a) * rgamma(b))
}

/// `1/n` for `n < RECIP_LEN` (index 0 unused): keeps divisions out of the series recurrences.
const RECIP_LEN: usize = 404;
static RECIP: [f64; RECIP_LEN] = {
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
const SERIES_TOL2: f64 = 1e-27;

/// `S(p, q; x) = Σ_{n≥0} (p)_n xⁿ / (n! (q+n))` and `T(p; x) = Σ_{n≥0} (p)_n xⁿ / n! = (1-x)^(-p)`
/// for `|x| < 1`, `0 < p ≤ 1`, `q > 0` (consecutive terms then shrink by at least `|x|`).
/// `T` comes almost free and gives the derivative of the incomplete beta function.
///
/// Even and odd terms run as two independent recurrences in `x²` (halving the latency chain).
#[inline]
fn kummer_series(p: f64, q: f64, x: C) -> (C, C) {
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

/// `u₀ = e^{iπ/3}`: the point where all six Kummer variables have modulus 1.
const U0: C = c(0.5, 0.866_025_403_784_438_6);
/// Threshold on the Kummer variable above which the Taylor patch about `u₀` is used.
const RHO: f64 = 0.7;
/// `ln ρ`.
const LN_RHO: f64 = -0.356_674_943_938_732_4;
/// Anchor of the patch constant: `σ₁ = ln(0.6·u₀)`.
const ANCHOR_SIGMA: C = c(-0.510_825_623_765_990_7, PI / 3.0);

// ---------------------------------------------------------------------------------------------
// The Schwarz–Christoffel map of one triangle, in the strip variable σ = ln u.
// ---------------------------------------------------------------------------------------------

/// `B(u; a, b)` data for the triangle with angles `π(a, b, c)` at prevertices `0, 1, ∞`.
#[derive(Clone, Copy, Debug)]
struct ScHalfPlane {
    a: f64,
    b: f64,
    c: f64,
    /// B(a, b): the image of prevertex 1 (before normalization).
    beta: f64,
    inv_beta: f64,
    /// `ln(a B)`, `ln(b B)`, `ln(c B)`: the vertex power laws of the initial guess.
    ln_ab: f64,
    ln_bb: f64,
    ln_cb: f64,
    /// Normalized image of ∞: `w3 = (sin πb / sin πc) e^{iπa}`.
    w3: C,
    /// `B(a,b)·w3`.
    v_inf: C,
    /// `e^{iπ(1-b)}`: phase of `(1-u)^(b-1)` relative to `u^(b-1)(1-1/u)^(b-1)`.
    phase: C,
    /// Taylor-patch data: `q0 = (a-1) - (a+b-2)u₀`, `q1 = 1 + c` (and [`Patch`]).
    q0: C,
    q1: f64,
}

/// Per-triangle constants of the Taylor patch about `u₀`, computed on first use (many calls
/// never enter the patch): `B(u₀)` and `f(u₀) = e^{iπ(a-b)/3}`.
#[derive(Clone, Copy, Debug)]
struct Patch {
    b0: C,
    f_u0: C,
}

/// `B`, `dB/dσ` and the log-derivative `(d²B/dσ²)/(dB/dσ) = a + (1-b)·u/(1-u)` at one point:
/// everything one Halley step needs, from one evaluation.
#[derive(Clone, Copy, Debug)]
struct Eval {
    b: C,
    d: C,
    l: C,
    /// `u = e^σ` and `1 - u` (accurate near `u = 1`): the centre of a [`ScHalfPlane::local_eval`].
    u: C,
    om: C,
}

impl ScHalfPlane {
    fn new(a: f64, b: f64, c: f64) -> Self {
        let beta = beta(a, b);
        let (sa, ca) = (PI * a).sin_cos();
        let (sb, cb) = (PI * b).sin_cos();
        let w3 = C { re: ca, im: sa }.scale(sb / (PI * c).sin());
        ScHalfPlane {
            a,
            b,
            c,
            beta,
            inv_beta: 1.0 / beta,
            ln_ab: (a * beta).ln(),
            ln_bb: (b * beta).ln(),
            ln_cb: (c * beta).ln(),
            w3,
            v_inf: w3.scale(beta),
            phase: C { re: -cb, im: sb },
            q0: c_real(a - 1.0) - U0.scale(a + b - 2.0),
            q1: 1.0 + c,
        }
    }

    /// Taylor series of `B(u₀+h) - B(u₀) = Σ_{n≥0} c_n h^{n+1}/(n+1)`, `|h| ≲ 0.6`, and of the
    /// integrand `f(u₀+h) = Σ c_n hⁿ`.
    fn patch_series(&self, f_u0: C, h: C) -> (C, C) {
        let sqrt3 = 3f64.sqrt();
        let mut c_prev = C::ZERO; // c_{n-1}
        let mut c_cur = f_u0; // c_n
        let mut hp = h; // h^{n+1}
        let mut sum = c_cur * hp;
        let mut f = c_cur;
        let mut small = 0;
        let mut n = 0usize;
        while n + 2 < RECIP_LEN {
            let nf = n as f64;
            // c_{n+1} = [(q0 + i√3 n) c_n + (q1 + n - 1) c_{n-1}] / (n+1)
            let next = ((self.q0 + c(0.0, sqrt3 * nf)) * c_cur + c_prev.scale(self.q1 + nf - 1.0))
                .scale(RECIP[n + 1]);
            c_prev = c_cur;
            c_cur = next;
            n += 1;
            f = f + c_cur * hp;
            hp = hp * h;
            let t = (c_cur * hp).scale(RECIP[n + 1]);
            sum = sum + t;
            if t.norm_sqr() <= SERIES_TOL2 * sum.norm_sqr() {
                small += 1;
                if small >= 2 {
                    break;
                }
            } else {
                small = 0;
            }
        }
        (sum, f)
    }

    /// `B(u; a, b)` (unnormalized) with its σ-derivatives at `u = e^σ` (`0 ≤ Im σ ≤ π`).
    /// `anchor` caches `B(u₀)`.
    ///
    /// Each Kummer form `B = P·S(p, q; x)` (plus a constant) has `dB/dσ = P·T(p; x)·R` with a
    /// rational `R` in `u`, so the derivative costs no extra power.
    fn eval(&self, sigma: C, anchor: &mut Option<Patch>) -> Eval {
        let (a, b, cc) = (self.a, self.b, self.c);
        let (sn, cs) = sigma.im.sin_cos();
        if sigma.re <= LN_RHO {
            // |u| ≤ ρ (so 1 - u has no cancellation); compare with the Pfaff variable u/(u-1).
            let e = sigma.re.exp();
            let u = c(e * cs, e * sn);
            let om = c(1.0 - u.re, -u.im);
            let l = c_real(a) + (u / om).scale(1.0 - b);
            // |u/(u-1)| = |u|/|1-u| beats |u| iff |1-u| > 1.
            if om.norm_sqr() <= 1.0 {
                let pre = sigma.scale(a).exp();
                let (s, t) = kummer_series(1.0 - b, a, u);
                return Eval {
                    b: pre * s,
                    d: pre * t,
                    l,
                    u,
                    om,
                };
            }
            let pre = (sigma - om.ln()).scale(a).exp(); // u^a (1-u)^(-a)
            let (s, t) = kummer_series(a + b, a, -u / om);
            return Eval {
                b: pre * s,
                d: pre * t / om,
                l,
                u,
                om,
            };
        }
        if sigma.re >= -LN_RHO {
            // |1/u| ≤ ρ; compare with 1/(1-u).
            let e = (-sigma.re).exp();
            let v = c(e * cs, -(e * sn)); // 1/u
            let omv = c(1.0 - v.re, -v.im); // 1 - 1/u;  u/(1-u) = -1/(1-1/u)
            let u = v.recip();
            let om = c(1.0 - u.re, -u.im);
            let l = c_real(a) - omv.recip().scale(1.0 - b);
            let pre0 = self.phase * sigma.scale(-cc).exp();
            // |1/(1-u)| = |1/u|/|1-1/u| beats |1/u| iff |1-1/u| > 1.
            if omv.norm_sqr() <= 1.0 {
                let (s, t) = kummer_series(1.0 - b, cc, v);
                return Eval {
                    b: self.v_inf - pre0 * s,
                    d: pre0 * t,
                    l,
                    u,
                    om,
                };
            }
            // 1/(1-u) = -(1/u)/(1-1/u)
            let pre = self.phase * (sigma + omv.ln()).scale(-cc).exp();
            let (s, t) = kummer_series(1.0 - a, cc, -v / omv);
            return Eval {
                b: self.v_inf - pre * s,
                d: pre * t / omv,
                l,
                u,
                om,
            };
        }
        // Moderate |u|: pick the smallest of the six Kummer variables.
        let e = sigma.re.exp();
        let u = c(e * cs, e * sn);
        let mut om = c(1.0 - u.re, -u.im);
        if om.norm_sqr() < 0.25 {
            // u near 1 (so |Im σ| < 0.53 and cos > 0): 1 - e^σ without cancellation, from
            // e^x cos y - 1 = expm1(x) cos y - sin²y/(1 + cos y).
            om = c(sn * sn / (1.0 + cs) - sigma.re.exp_m1() * cs, -u.im);
        }
        let l = c_real(a) + (u / om).scale(1.0 - b);
        let r0 = u.norm_sqr();
        let r1 = om.norm_sqr();
        let cands = [r0, r0 / r1, r1, r1 / r0, 1.0 / r0, 1.0 / r1]; // squared moduli
        let mut best = 0;
        for k in 1..6 {
            if cands[k] < cands[best] {
                best = k;
            }
        }
        if cands[best] > RHO * RHO {
            let p = match anchor {
                Some(p) => *p,
                None => {
                    let f_u0 = C::cis(PI * (self.a - self.b) / 3.0);
                    let b0 = self.eval(ANCHOR_SIGMA, &mut None).b
                        - self.patch_series(f_u0, ANCHOR_SIGMA.exp() - U0).0;
                    let p = Patch { b0, f_u0 };
                    *anchor = Some(p);
                    p
                }
            };
            let (s, f) = self.patch_series(p.f_u0, u - U0);
            return Eval {
                b: p.b0 + s,
                d: u * f,
                l,
                u,
                om,
            };
        }
        match best {
            0 => {
                let pre = sigma.scale(a).exp();
                let (s, t) = kummer_series(1.0 - b, a, u);
                Eval {
                    b: pre * s,
                    d: pre * t,
                    l,
                    u,
                    om,
                }
            }
            1 => {
                let pre = (sigma - om.ln()).scale(a).exp();
                let (s, t) = kummer_series(a + b, a, -u / om);
                Eval {
                    b: pre * s,
                    d: pre * t / om,
                    l,
                    u,
                    om,
                }
            }
            2 => {
                let pre = om.ln().scale(b).exp(); // (1-u)^b
                let (s, t) = kummer_series(1.0 - a, b, om);
                Eval {
                    b: c_real(self.beta) - pre * s,
                    d: pre * t * u / om,
                    l,
                    u,
                    om,
                }
            }
            3 => {
                let pre = (om.ln() - sigma).scale(b).exp(); // (1-u)^b u^(-b)
                let (s, t) = kummer_series(a + b, b, -om / u);
                Eval {
                    b: c_real(self.beta) - pre * s,
                    d: pre * t / om,
                    l,
                    u,
                    om,
                }
            }
            4 => {
                let pre0 = self.phase * sigma.scale(-cc).exp();
                let (s, t) = kummer_series(1.0 - b, cc, u.recip());
                Eval {
                    b: self.v_inf - pre0 * s,
                    d: pre0 * t,
                    l,
                    u,
                    om,
                }
            }
            _ => {
                let v = u.recip();
                let omv = c(1.0 - v.re, -v.im);
                let pre = self.phase * (sigma + omv.ln()).scale(-cc).exp();
                let (s, t) = kummer_series(1.0 - a, cc, om.recip());
                Eval {
                    b: self.v_inf - pre * s,
                    d: pre * t / omv,
                    l,
                    u,
                    om,
                }
            }
        }
    }

    /// `eval` at `σ` by continuing a previous evaluation `ctr` (a nearby Newton iterate) with
    /// the Taylor series of `B` about `u_c`: the integrand's ODE
    /// `u(1-u) f' = ((a-1) + (1+c)u) f` gives the coefficients by a three-term recurrence, and
    /// `B(u_c)`, `f(u_c) = (dB/dσ)/u_c` are known. `None` when `u = e^σ` is not within a quarter
    /// of the convergence radius `min(|u_c|, |1-u_c|)` (or `u_c` is extreme): use `eval` then.
    fn local_eval(&self, ctr: &Eval, sigma: C) -> Option<Eval> {
        let (uc, omc) = (ctr.u, ctr.om);
        let r2 = uc.norm_sqr().min(omc.norm_sqr());
        let moderate = r2 > 1e-100 && uc.norm_sqr() < 1e100; // false for NaN too
        if !moderate {
            return None;
        }
        let u = sigma.exp();
        let h = u - uc;
        let h2 = h.norm_sqr();
        let near = h2 <= 0.0625 * r2; // |h| ≤ R/4: terms shrink by 4 at least
        if !near {
            return None;
        }
        let om = omc - h;
        // d_n = c_n hⁿ:  d_{n+1} = [(Q - n P1) h/P0 · d_n + (β + n - 1) h²/P0 · d_{n-1}] / (n+1),
        // P0 = u_c(1-u_c), P1 = 1 - 2u_c, Q = (a-1) + β u_c, β = 1 + c.
        let beta = 1.0 + self.c;
        let hp = h / (uc * omc);
        let a0 = (c_real(self.a - 1.0) + uc.scale(beta)) * hp;
        let a1 = (omc - uc) * hp;
        let h2p = h * hp;
        let mut d_prev = C::ZERO;
        let mut d = ctr.d / uc; // f(u_c)
        let mut f = d;
        let mut sum = d; // Σ d_n/(n+1)
        let mut n = 0usize;
        let mut small = 0;
        while n + 2 < RECIP_LEN {
            let nf = n as f64;
            let next = ((a0 - a1.scale(nf)) * d + (h2p * d_prev).scale(beta + nf - 1.0))
                .scale(RECIP[n + 1]);
            d_prev = d;
            d = next;
            n += 1;
            f = f + d;
            let t = d.scale(RECIP[n + 1]);
            sum = sum + t;
            if t.norm_sqr() <= SERIES_TOL2 * sum.norm_sqr() {
                small += 1;
                if small >= 2 {
                    break;
                }
            } else {
                small = 0;
            }
        }
        Some(Eval {
            b: ctr.b + sum * h,
            d: u * f,
            l: c_real(self.a) + (u / om).scale(1.0 - self.b),
            u,
            om,
        })
    }

    /// Normalized map `g(e^σ)` (image triangle `0, 1, w3`).
    fn g(&self, sigma: C, anchor: &mut Option<Patch>) -> C {
        self.eval(sigma, anchor).b.scale(self.inv_beta)
    }

    /// Initial guess for `g⁻¹(z)` from the power law of the vertex whose expansion variable is
    /// smallest there (`g ≈ u^a/(aB)` near `P0`, `1-g ≈ (1-u)^b/(bB)` near `P1`,
    /// `w3-g ≈ e^{iπ(1-b)} u^(-c)/(cB)` near `P2`). The three moduli need only real logarithms;
    /// the complex guess is formed for the chosen vertex only.
    fn initial_guess(&self, z: C) -> C {
        let (a, b, cc) = (self.a, self.b, self.c);
        let one_minus_z = c(1.0 - z.re, -z.im);
        let w3z = self.w3 - z;
        let l0 = ln_abs(z);
        let l1 = ln_abs(one_minus_z);
        let l2 = ln_abs(w3z);
        let m0 = (l0 + self.ln_ab) / a; // ln|u| at the P0 guess
        let m1 = (l1 + self.ln_bb) / b; // ln|1-u| at the P1 guess
        let m2 = (l2 + self.ln_cb) / cc; // ln|1/u| at the P2 guess
        let s = if m0 <= m1 && m0 <= m2 {
            c(m0, z.im.atan2(z.re) / a)
        } else if m2 <= m1 {
            // u^(-c) ≈ (w3 - z) c B / e^{iπ(1-b)}
            let q = w3z * c(self.phase.re, -self.phase.im);
            c(-m2, -q.im.atan2(q.re) / cc)
        } else {
            let w = c(m1, one_minus_z.im.atan2(one_minus_z.re) / b).exp(); // 1-u
            c(1.0 - w.re, -w.im).ln()
        };
        clamp_strip(s)
    }

    /// `g⁻¹(z)` in the strip variable, by damped Halley iteration (Newton with the
    /// second-derivative correction; cubic convergence, so a residual of 1e-5 of the
    /// triangle's size is followed by one last step without re-evaluating `g`).
    fn inverse(&self, z: C, anchor: &mut Option<Patch>) -> C {
        let mut s = self.initial_guess(z);
        let mut ev = self.eval(s, anchor);
        let mut r = ev.b.scale(self.inv_beta) - z;
        let done = 1e-10 * (1.0 + self.w3.norm_sqr());
        for _ in 0..60 {
            let dg = ev.d.scale(self.inv_beta);
            let newton = r / dg;
            // newton / (1 - newton·L/2), written as one division that runs beside Newton's.
            let halley = r / (dg - (r * ev.l).scale(0.5));
            let ok = newton.is_finite() && halley.is_finite();
            let step = if ok && halley.norm_sqr() <= 4.0 * newton.norm_sqr() {
                halley
            } else {
                newton
            };
            if !step.is_finite() {
                break;
            }
            if r.norm_sqr() < done {
                s = clamp_strip(s - step);
                break;
            }
            let mut t = 1.0;
            loop {
                let s_new = clamp_strip(s - step.scale(t));
                let ev_new = match self.local_eval(&ev, s_new) {
                    Some(e) => e,
                    None => self.eval(s_new, anchor),
                };
                let r_new = ev_new.b.scale(self.inv_beta) - z;
                if r_new.norm_sqr() < r.norm_sqr() || t < 1e-4 {
                    s = s_new;
                    r = r_new;
                    ev = ev_new;
                    break;
                }
                t *= 0.5;
            }
        }
        s
    }
}

fn c_real(x: f64) -> C {
    c(x, 0.0)
}

/// `ln|z|`, from `|z|²` where that neither under- nor overflows.
fn ln_abs(z: C) -> f64 {
    let n2 = z.norm_sqr();
    if n2 > 1e-300 && n2 < 1e300 {
        0.5 * n2.ln()
    } else {
        z.re.hypot(z.im).ln()
    }
}

/// Clamp into the closed strip `0 ≤ Im σ ≤ π` (the closed upper half plane in `u = e^σ`).
fn clamp_strip(s: C) -> C {
    c(s.re, s.im.clamp(0.0, PI))
}

/// The equilateral map `g_e` (all angles π/3), computed once.
fn equilateral() -> &'static (ScHalfPlane, Patch) {
    static EQ: std::sync::OnceLock<(ScHalfPlane, Patch)> = std::sync::OnceLock::new();
    EQ.get_or_init(|| {
        let e = ScHalfPlane::new(1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0);
        // By the 3-fold symmetry u ↦ 1/(1-u), u₀ maps to the centroid; f(u₀) = e^0.
        let centroid = c(0.5, 3f64.sqrt() / 6.0);
        let patch = Patch {
            b0: centroid.scale(e.beta),
            f_u0: C::ONE,
        };
        (e, patch)
    })
}

// ---------------------------------------------------------------------------------------------
// Public API.
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug)]
enum Kind {
    /// Conformal map; `shift` is the cyclic relabelling: label `j` is input vertex `(j + shift) % 3`.
    Conformal {
        sc: ScHalfPlane,
        shift: usize,
        anchor: Option<Patch>,
    },
    /// Degenerate triangle: affine barycentric map.
    Affine,
}

/// Precomputed conformal map of one triangle onto the equilateral triangle `s'` with vertices
/// `0, 1, e^{iπ/3}` (`p0 → 0`, `p1 → 1`, `p2 → e^{iπ/3}`).
///
/// A clockwise triangle is reflected first (the map is defined through barycentric
/// coordinates, so it is then orientation reversing). Points outside the triangle are first
/// projected onto it by clamping their barycentric coordinates. Degenerate input uses the
/// affine map (see the module docs).
#[derive(Clone, Debug)]
pub struct ScTriangleMap {
    p0: DVec2,
    e1: DVec2,
    e2: DVec2,
    inv_det: f64,
    kind: Kind,
}

/// Interior angles in units of π from the two edge vectors at each vertex.
/// `cross = |AB×AC|` (twice the area, the same at every vertex), `dot_*` the dot products of
/// the two edge vectors leaving each vertex.
fn angles_from(cross: f64, dot_a: f64, dot_b: f64, dot_c: f64) -> [f64; 3] {
    [
        cross.atan2(dot_a) / PI,
        cross.atan2(dot_b) / PI,
        cross.atan2(dot_c) / PI,
    ]
}

fn build_kind(ang: [f64; 3]) -> Kind {
    let ok = ang.iter().all(|x| x.is_finite() && *x >= MIN_ANGLE);
    if !ok {
        return Kind::Affine;
    }
    // Largest angle to label 1: label j = input vertex (j + shift) % 3.
    let big = if ang[0] >= ang[1] && ang[0] >= ang[2] {
        0
    } else if ang[1] >= ang[2] {
        1
    } else {
        2
    };
    let shift = (big + 2) % 3;
    let sum = ang[0] + ang[1] + ang[2];
    conformal_kind(shift, ang[shift] / sum, ang[(shift + 2) % 3] / sum)
}

/// The conformal map with the largest angle at label 1 (`shift`: label `j` is input vertex
/// `(j + shift) % 3`), given the angles `a`, `c` (units of π) at labels 0 and 2; affine when
/// either is below [`MIN_ANGLE`] or not finite, or when they leave no room for the largest.
fn conformal_kind(shift: usize, a: f64, cc: f64) -> Kind {
    let b = 1.0 - a - cc;
    let ok = a.is_finite() && cc.is_finite() && a >= MIN_ANGLE && cc >= MIN_ANGLE && b >= MIN_ANGLE;
    if !ok {
        return Kind::Affine;
    }
    Kind::Conformal {
        sc: ScHalfPlane::new(a, b, cc),
        shift,
        anchor: None,
    }
}

fn sanitize(bary: [f64; 3]) -> [f64; 3] {
    let mut l = bary.map(|x| if x.is_finite() && x > 0.0 { x } else { 0.0 });
    let s = l[0] + l[1] + l[2];
    if s > 0.0 && s.is_finite() {
        for x in &mut l {
            *x /= s;
        }
        l
    } else {
        [1.0 / 3.0; 3]
    }
}

fn map_bary(kind: &mut Kind, bary: [f64; 3]) -> [f64; 3] {
    let l = sanitize(bary);
    let Kind::Conformal { sc, shift, anchor } = kind else {
        return l;
    };
    let shift = *shift;
    // Relabelled coordinates.
    let m = [l[shift], l[(shift + 1) % 3], l[(shift + 2) % 3]];
    if m.contains(&1.0) {
        return l; // a vertex maps to its vertex
    }
    let z = c_real(m[1]) + sc.w3.scale(m[2]);
    let sigma = sc.inverse(z, anchor);
    let (eq, eq_anchor) = equilateral();
    let mut a2 = Some(*eq_anchor);
    let w = eq.g(sigma, &mut a2);
    // Barycentric coordinates of w in (0, 1, e^{iπ/3}).
    let l2 = w.im * (2.0 / 3f64.sqrt());
    let l1 = w.re - 0.5 * l2;
    let mut out_m = [1.0 - l1 - l2, l1, l2];
    // Edges onto edges exactly.
    for j in 0..3 {
        if m[j] == 0.0 {
            out_m[j] = 0.0;
        }
    }
    let out_m = sanitize(out_m);
    if !out_m.iter().all(|x| x.is_finite()) || !w.is_finite() {
        return l;
    }
    let mut out = [0.0; 3];
    for j in 0..3 {
        out[(j + shift) % 3] = out_m[j];
    }
    out
}

impl ScTriangleMap {
    /// Precompute the map of the triangle `(p0, p1, p2)` (any orientation).
    pub fn new(p0: DVec2, p1: DVec2, p2: DVec2) -> Self {
        let e1 = p1 - p0;
        let e2 = p2 - p0;
        let det = e1.perp_dot(e2);
        let cross = det.abs();
        let ang = angles_from(
            cross,
            e1.dot(e2),
            (p0 - p1).dot(p2 - p1),
            (p0 - p2).dot(p1 - p2),
        );
        let mut kind = build_kind(ang);
        if let Kind::Conformal { sc, anchor, .. } = &mut kind {
            // Eagerly compute the patch constant so that `map` can take `&self`.
            let _ = sc.eval(c(0.0, PI / 3.0), anchor);
        }
        ScTriangleMap {
            p0,
            e1,
            e2,
            inv_det: if det != 0.0 { 1.0 / det } else { 0.0 },
            kind,
        }
    }

    /// Barycentric coordinates of `z` w.r.t. `(p0, p1, p2)` (unclamped).
    pub fn barycentric(&self, z: DVec2) -> [f64; 3] {
        let d = z - self.p0;
        let l1 = d.perp_dot(self.e2) * self.inv_det;
        let l2 = self.e1.perp_dot(d) * self.inv_det;
        [1.0 - l1 - l2, l1, l2]
    }

    /// Map barycentric coordinates in the triangle to barycentric coordinates in `s'`.
    pub fn map_barycentric(&self, bary: [f64; 3]) -> [f64; 3] {
        let mut kind = self.kind;
        map_bary(&mut kind, bary)
    }

    /// Image in the equilateral triangle with vertices 0, 1, e^{iπ/3}.
    pub fn map(&self, z: DVec2) -> DVec2 {
        let l = if self.inv_det == 0.0 {
            [1.0 / 3.0; 3] // no barycentric coordinates for a degenerate triangle
        } else {
            self.barycentric(z)
        };
        let out = self.map_barycentric(l);
        bary_to_equilateral(out)
    }

    /// Whether the conformal map is used (false: degenerate input, affine fallback).
    pub fn is_conformal(&self) -> bool {
        matches!(self.kind, Kind::Conformal { .. })
    }
}

/// Point of `s'` (vertices 0, 1, e^{iπ/3}) with the given barycentric coordinates.
pub fn bary_to_equilateral(l: [f64; 3]) -> DVec2 {
    DVec2::new(l[1] + 0.5 * l[2], l[2] * (3f64.sqrt() / 2.0))
}

/// Hot path for training: triangle `(a, b, c)` in 3D, point by its barycentric coordinates
/// (≥ 0, sum 1; other input is clamped and renormalized). Returns the barycentric coordinates
/// of the conformal image in `s'` (`a → 0`, `b → 1`, `c → e^{iπ/3}`): all ≥ 0, sum 1, finite.
pub fn conformal_barycentric(a: DVec3, b: DVec3, c: DVec3, bary: [f64; 3]) -> [f64; 3] {
    let ab = b - a;
    let ac = c - a;
    let bc = c - b;
    let cross = ab.cross(ac).length();
    let dots = [ab.dot(ac), -ab.dot(bc), ac.dot(bc)];
    // The largest angle is opposite the longest edge; only the other two need an atan2 (the
    // small ones, which keep their relative accuracy), the largest is 1 minus their sum.
    let (l_bc, l_ac, l_ab) = (
        bc.length_squared(),
        ac.length_squared(),
        ab.length_squared(),
    );
    let big = if l_bc >= l_ac && l_bc >= l_ab {
        0
    } else if l_ac >= l_ab {
        1
    } else {
        2
    };
    let shift = (big + 2) % 3;
    let a0 = cross.atan2(dots[shift]) / PI;
    let a2 = cross.atan2(dots[(shift + 2) % 3]) / PI;
    let mut kind = conformal_kind(shift, a0, a2);
    map_bary(&mut kind, bary)
}

/// Throughput of [`conformal_barycentric`] on one thread, in evaluations per second, over `n`
/// random triangles (vertices uniform in a cube, a new triangle per call) and random points.
pub fn bench_throughput(n: usize) -> f64 {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut rnd = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let inputs: Vec<_> = (0..n.max(1))
        .map(|_| {
            let mut v = || DVec3::new(rnd(), rnd(), rnd());
            let (a, b, c) = (v(), v(), v());
            let (x, y) = (rnd(), rnd());
            let (x, y) = if x + y > 1.0 {
                (1.0 - x, 1.0 - y)
            } else {
                (x, y)
            };
            (a, b, c, [1.0 - x - y, x, y])
        })
        .collect();
    let t = std::time::Instant::now();
    let mut acc = 0.0;
    for (a, b, c, l) in &inputs {
        let r = conformal_barycentric(*a, *b, *c, *l);
        acc += r[0];
    }
    let dt = t.elapsed().as_secs_f64();
    std::hint::black_box(acc);
    inputs.len() as f64 / dt
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    // -----------------------------------------------------------------------------------------
    // Independent slow reference. Same half plane, but by quadrature along rays:
    //   |u| ≤ 1:  B(u) = u^a/a ∫_0^1 (1 - u v^{1/a})^{b-1} dv          (t = u v^{1/a})
    //   |u| > 1:  B(u) = V∞ - e^{iπ(1-b)} u^{-c}/c ∫_0^1 (1 - v^{1/c}/u)^{b-1} dv
    // by adaptive Gauss–Legendre, B(a,b) by tanh-sinh; the inverse by integrating the ODE
    // dσ/dt = (z - z_c)/G'(σ) with RK4 from σ_c = iπ/2 (u = i), polished by Newton.
    // -----------------------------------------------------------------------------------------

    fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
        (0..n)
            .map(|i| {
                let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
                let mut dp = 0.0;
                for _ in 0..100 {
                    let (mut p0, mut p1) = (1.0, x);
                    for k in 2..=n {
                        let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                        p0 = p1;
                        p1 = p2;
                    }
                    dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                    let dx = p1 / dp;
                    x -= dx;
                    if dx.abs() < 1e-16 {
                        break;
                    }
                }
                (x, 2.0 / ((1.0 - x * x) * dp * dp))
            })
            .collect()
    }

    struct Reference {
        a: f64,
        b: f64,
        c: f64,
        bn: f64,
        w3: C,
        gl: Vec<(f64, f64)>,
    }

    impl Reference {
        fn new(a: f64, b: f64) -> Self {
            let c = 1.0 - a - b;
            let mut r = Reference {
                a,
                b,
                c,
                bn: 0.0,
                w3: C::ZERO,
                gl: gauss_legendre(16),
            };
            // B(a,b) = 1/a ∫_0^1 (1 - v^{1/a})^{b-1} dv by tanh-sinh (complement kept exact).
            let step = 1.0 / 128.0;
            let mut sum = 0.0;
            let mut k: f64 = -6.0 * 128.0;
            while k <= 6.0 * 128.0 {
                let t = k * step;
                let y = 0.5 * PI * t.sinh();
                let v = 0.5 * (1.0 + y.tanh());
                let om = 0.5 / (y.exp() * y.cosh()); // 1 - v
                let wgt = 0.5 * PI * t.cosh() / (y.cosh() * y.cosh()) * 0.5;
                let one_minus_p = -((-om).ln_1p() / a).exp_m1(); // 1 - v^{1/a}
                let f = one_minus_p.powf(b - 1.0) * wgt;
                if f.is_finite() && v > 0.0 {
                    sum += f;
                }
                k += 1.0;
            }
            r.bn = sum * step / a;
            r.w3 = C::cis(PI * a).scale((PI * b).sin() / (PI * c).sin());
            r
        }
        fn quad(&self, f: &dyn Fn(f64) -> C, lo: f64, hi: f64, depth: u32) -> C {
            let g = |lo: f64, hi: f64| {
                let (m, h) = (0.5 * (lo + hi), 0.5 * (hi - lo));
                let mut s = C::ZERO;
                for &(x, w) in &self.gl {
                    s = s + f(m + h * x).scale(w * h);
                }
                s
            };
            let whole = g(lo, hi);
            let mid = 0.5 * (lo + hi);
            let (l, r) = (g(lo, mid), g(mid, hi));
            if depth > 50 || (l + r - whole).norm() < 1e-16 * (1.0 + whole.norm()) {
                return l + r;
            }
            self.quad(f, lo, mid, depth + 1) + self.quad(f, mid, hi, depth + 1)
        }
        /// Normalized G(σ) = B(e^σ)/B(a,b).
        fn g(&self, s: C) -> C {
            let (a, b, c) = (self.a, self.b, self.c);
            let b_u = if s.re <= 0.0 {
                let f = |v: f64| (C::ONE - (s + c_real(v.ln() / a)).exp()).powf(b - 1.0);
                (s.scale(a)).exp().scale(1.0 / a) * self.quad(&f, 0.0, 1.0, 0)
            } else {
                let f = |v: f64| (C::ONE - (c_real(v.ln() / c) - s).exp()).powf(b - 1.0);
                self.w3.scale(self.bn)
                    - C::cis(PI * (1.0 - b))
                        * (s.scale(-c)).exp().scale(1.0 / c)
                        * self.quad(&f, 0.0, 1.0, 0)
            };
            b_u.scale(1.0 / self.bn)
        }
        /// dG/dσ = u^a (1-u)^{b-1} / B(a,b), written with u = e^σ directly.
        fn dg(&self, s: C) -> C {
            let u = s.exp();
            (s.scale(self.a)).exp()
                * (c(1.0 - u.re, -u.im))
                    .powf(self.b - 1.0)
                    .scale(1.0 / self.bn)
        }
        fn inverse(&self, z: C) -> C {
            let mut s = c(0.0, 0.5 * PI);
            let d = z - self.g(s);
            let n = 400;
            let h = 1.0 / n as f64;
            for _ in 0..n {
                let k1 = d / self.dg(s);
                let k2 = d / self.dg(s + k1.scale(0.5 * h));
                let k3 = d / self.dg(s + k2.scale(0.5 * h));
                let k4 = d / self.dg(s + k3.scale(h));
                s = s + (k1 + k2.scale(2.0) + k3.scale(2.0) + k4).scale(h / 6.0);
            }
            for _ in 0..40 {
                let step = (self.g(s) - z) / self.dg(s);
                s = s - step;
                if step.norm() < 1e-14 * (1.0 + s.norm()) {
                    break;
                }
            }
            s
        }
    }

    /// Reference image of barycentric point `l` of the (counterclockwise) triangle `p` in s'.
    fn reference_map(p: [DVec2; 3], l: [f64; 3]) -> DVec2 {
        let e1 = p[1] - p[0];
        let e2 = p[2] - p[0];
        let ang = angles_from(
            e1.perp_dot(e2).abs(),
            e1.dot(e2),
            (p[0] - p[1]).dot(p[2] - p[1]),
            (p[0] - p[2]).dot(p[1] - p[2]),
        );
        // The strip variable cannot resolve u ≈ 1 for a sharp vertex at prevertex 1, so relabel
        // cyclically (the equilateral target is symmetric) to put the largest angle there.
        let k = (0..3).max_by(|&i, &j| ang[i].total_cmp(&ang[j])).unwrap();
        let sh = (k + 2) % 3; // label j = vertex (j + sh) % 3
        let rs = Reference::new(ang[sh], ang[(sh + 1) % 3]);
        let re = Reference::new(1.0 / 3.0, 1.0 / 3.0);
        // Normalized position: P0 = 0, P1 = 1, P2 = w3.
        let z = c_real(l[(sh + 1) % 3]) + rs.w3.scale(l[(sh + 2) % 3]);
        let w = re.g(rs.inverse(z));
        let m2 = w.im * 2.0 / 3f64.sqrt();
        let m = [1.0 - w.re - 0.5 * m2, w.re - 0.5 * m2, m2];
        let mut out = [0.0; 3];
        for j in 0..3 {
            out[(j + sh) % 3] = m[j];
        }
        bary_to_equilateral(out)
    }

    #[test]
    fn reference_matches_known_values() {
        // B(1/2,1/2) = π; the equilateral map sends u = e^{iπ/3} to the centroid.
        assert!((Reference::new(0.5, 0.5 - 1e-300).bn - PI).abs() < 1e-12);
        let re = Reference::new(1.0 / 3.0, 1.0 / 3.0);
        let g = re.g(c(0.0, PI / 3.0));
        assert!((g - c(0.5, 3f64.sqrt() / 6.0)).norm() < 1e-12, "{g:?}");
        assert!((re.bn - beta(1.0 / 3.0, 1.0 / 3.0)).abs() < 1e-12);
    }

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

    #[test]
    fn eval_derivatives_match_the_integrand_in_every_branch() {
        for (a, b) in [
            (0.2, 0.5),
            (0.1, 0.45),
            (0.05, 0.9),
            (1.0 / 3.0, 1.0 / 3.0),
            (0.3, 0.35),
        ] {
            let sc = ScHalfPlane::new(a, b, 1.0 - a - b);
            let mut anchor = None;
            for re in [-3.0, -0.6, -0.36, -0.2, 0.0, 0.05, 0.3, 0.36, 0.6, 3.0] {
                for im in [0.0, 0.05, 0.4, 1.0, PI / 3.0, 2.0, 3.0, PI] {
                    let s = c(re, im);
                    let e = sc.eval(s, &mut anchor);
                    if re == 0.0 && im == 0.0 {
                        continue; // u = 1, the vertex itself
                    }
                    // dB/dσ = u^a (1-u)^(b-1), principal branches on the upper half plane.
                    let u = s.exp();
                    let want = s.scale(a).exp() * c(1.0 - u.re, -u.im).powf(b - 1.0);
                    assert!(
                        (e.d - want).norm() < 1e-10 * want.norm(),
                        "({a},{b}) σ={s:?}: {:?} vs {want:?}",
                        e.d
                    );
                    let want_l = c_real(a) + (u / c(1.0 - u.re, -u.im)).scale(1.0 - b);
                    assert!(
                        (e.l - want_l).norm() < 1e-10 * (1.0 + want_l.norm()),
                        "({a},{b}) σ={s:?}"
                    );
                    // And B's own derivative, by central differences along the strip.
                    if im > 0.01 && im < PI - 0.01 {
                        let h = 1e-5;
                        let fd = (sc.eval(s + c(h, 0.0), &mut anchor).b
                            - sc.eval(s - c(h, 0.0), &mut anchor).b)
                            .scale(0.5 / h);
                        // (Series truncation at ~3e-14 of |B| shows up divided by h.)
                        let tol = 1e-8 * want.norm() + 1e-13 * e.b.norm() / h;
                        assert!(
                            (fd - want).norm() < tol,
                            "({a},{b}) σ={s:?}: fd {fd:?} vs {want:?}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn local_continuation_agrees_with_full_evaluation() {
        let mut used = 0;
        for (a, b) in [(0.2, 0.5), (0.05, 0.9), (1.0 / 3.0, 1.0 / 3.0), (1e-3, 0.6)] {
            let sc = ScHalfPlane::new(a, b, 1.0 - a - b);
            let mut anchor = None;
            for re in [-5.0, -0.6, -0.2, 0.0, 0.1, 0.4, 2.0] {
                for im in [0.0, 0.1, 1.0, PI / 3.0, 2.5, PI] {
                    let s = c(re, im);
                    let ctr = sc.eval(s, &mut anchor);
                    for ds in [c(0.01, 0.0), c(-0.03, 0.02), c(0.1, -0.1), c(0.0, 0.2)] {
                        let s2 = clamp_strip(s + ds);
                        let Some(got) = sc.local_eval(&ctr, s2) else {
                            continue;
                        };
                        used += 1;
                        let want = sc.eval(s2, &mut anchor);
                        let scale = want.b.norm() + sc.beta;
                        assert!(
                            (got.b - want.b).norm() < 1e-12 * scale,
                            "({a},{b}) σ={s2:?}: {:?} vs {:?}",
                            got.b,
                            want.b
                        );
                        assert!(
                            (got.d - want.d).norm() < 1e-9 * want.d.norm(),
                            "({a},{b}) σ={s2:?}"
                        );
                        assert!(
                            (got.l - want.l).norm() < 1e-9 * (1.0 + want.l.norm()),
                            "({a},{b}) σ={s2:?}"
                        );
                    }
                }
            }
        }
        assert!(used > 300, "{used}");
        eprintln!("local continuations checked: {used}");
    }

    fn tri_from_angles(a0: f64, a1: f64) -> [DVec2; 3] {
        // P0 = 0, P1 = 1, P2 by the law of sines.
        let a2 = 1.0 - a0 - a1;
        let r = (PI * a1).sin() / (PI * a2).sin();
        [
            DVec2::ZERO,
            DVec2::X,
            DVec2::new(r * (PI * a0).cos(), r * (PI * a0).sin()),
        ]
    }

    fn size(p: [DVec2; 3]) -> f64 {
        p[0].distance(p[1])
            .max(p[1].distance(p[2]))
            .max(p[2].distance(p[0]))
    }

    #[test]
    fn sc_map_is_identity_on_equilateral_triangle() {
        let h = 3f64.sqrt() / 2.0;
        let m = ScTriangleMap::new(DVec2::ZERO, DVec2::X, DVec2::new(0.5, h));
        let mut worst: f64 = 0.0;
        for i in 0..=20 {
            for j in 0..=(20 - i) {
                let l = [
                    1.0 - (i + j) as f64 / 20.0,
                    i as f64 / 20.0,
                    j as f64 / 20.0,
                ];
                let l = sanitize(l);
                let z = DVec2::new(l[1] + 0.5 * l[2], h * l[2]);
                worst = worst.max(m.map(z).distance(z));
            }
        }
        assert!(worst < 1e-9, "worst {worst}");
        // Also any placement in 3D.
        let (a, b, cc) = (
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::new(1.0, 4.0, 3.0),
            DVec3::new(1.0, 3.0, 3.0 + 3f64.sqrt()),
        );
        let l = [0.2, 0.3, 0.5];
        let r = conformal_barycentric(a, b, cc, l);
        assert!((0..3).all(|k| (r[k] - l[k]).abs() < 1e-9), "{r:?}");
    }

    #[test]
    fn vertices_map_to_their_vertices() {
        let p = tri_from_angles(0.1, 0.7);
        let (a, b, cc) = (p[0].extend(0.0), p[1].extend(0.0), p[2].extend(0.0));
        for k in 0..3 {
            let mut l = [0.0; 3];
            l[k] = 1.0;
            assert_eq!(conformal_barycentric(a, b, cc, l), l);
            // Nearly at the vertex: the image is close to the vertex.
            let mut l = [1e-9; 3];
            l[k] = 1.0 - 2e-9;
            let r = conformal_barycentric(a, b, cc, l);
            assert!(r[k] > 1.0 - 1e-3, "{r:?}");
        }
    }

    #[test]
    fn sc_map_agrees_with_slow_reference_on_fixed_triangles() {
        for (a0, a1) in [
            (0.2, 0.5),
            (0.1, 0.3),
            (0.45, 0.1),
            (0.08, 0.84),
            (0.3, 0.3),
        ] {
            let p = tri_from_angles(a0, a1);
            let m = ScTriangleMap::new(p[0], p[1], p[2]);
            for l in [
                [0.2, 0.3, 0.5],
                [0.001, 0.001, 0.998],
                [0.998, 0.001, 0.001],
                [0.001, 0.998, 0.001],
                [0.5, 0.499, 0.001],
                [1.0 / 3.0; 3],
            ] {
                let z = p[0] * l[0] + p[1] * l[1] + p[2] * l[2];
                let got = m.map(z);
                let want = reference_map(p, l);
                eprintln!(
                    "angles ({a0},{a1}) l={l:?}: |err| = {:.2e}",
                    got.distance(want)
                );
                assert!(
                    got.distance(want) < 1e-8,
                    "angles ({a0},{a1}) l={l:?}: {got} vs {want}"
                );
            }
        }
    }

    /// Random triangle with all angles ≥ min (units of π), random placement/orientation.
    fn arb_triangle(min: f64) -> impl Strategy<Value = [DVec2; 3]> {
        (
            min..(1.0 - 2.0 * min),
            0.0..1.0f64,
            -10.0..10.0f64,
            -10.0..10.0f64,
            0.0..(2.0 * PI),
            0.01..100.0f64,
            any::<bool>(),
        )
            .prop_map(move |(a0, t, x, y, rot, scale, flip)| {
                let a1 = min + t * (1.0 - a0 - 2.0 * min);
                let p = tri_from_angles(a0, a1);
                let (s, co) = rot.sin_cos();
                p.map(|v| {
                    let v = if flip { DVec2::new(v.x, -v.y) } else { v };
                    DVec2::new(x, y) + scale * DVec2::new(co * v.x - s * v.y, s * v.x + co * v.y)
                })
            })
    }

    fn arb_bary(min: f64) -> impl Strategy<Value = [f64; 3]> {
        (0.0..1.0f64, 0.0..1.0f64).prop_map(move |(x, y)| {
            let (x, y) = if x + y > 1.0 {
                (1.0 - x, 1.0 - y)
            } else {
                (x, y)
            };
            let k = 1.0 - 3.0 * min;
            [min + k * (1.0 - x - y), min + k * x, min + k * y]
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn sc_map_agrees_with_slow_reference(p in arb_triangle(0.1), l in arb_bary(1e-3)) {
            let m = ScTriangleMap::new(p[0], p[1], p[2]);
            let z = p[0] * l[0] + p[1] * l[1] + p[2] * l[2];
            let got = m.map(z);
            // The reference works on the counterclockwise triangle.
            let q = if (p[1] - p[0]).perp_dot(p[2] - p[0]) < 0.0 {
                p.map(|v| DVec2::new(v.x, -v.y))
            } else { p };
            let want = reference_map(q, l);
            prop_assert!(got.distance(want) < 1e-8, "{got} vs {want}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        #[test]
        fn sc_map_is_conformal(p in arb_triangle(0.03), l in arb_bary(0.05)) {
            let m = ScTriangleMap::new(p[0], p[1], p[2]);
            let z = p[0] * l[0] + p[1] * l[1] + p[2] * l[2];
            // Near a sharp vertex the map contracts like |z − v|^(1/(3a)), so the image of a
            // point a tenth of the way from a 0.03π vertex lies ~1e-11 from the image vertex;
            // there the outputs (absolute coordinates, resolution 1e-16) cannot resolve a
            // finite difference. Conformality is measured where the image is resolvable.
            let w = m.map(z);
            let e3 = DVec2::new(0.5, 3f64.sqrt() / 2.0);
            prop_assume!([DVec2::ZERO, DVec2::X, e3].iter().all(|v| (w - *v).length() > 1e-4));
            let h = 1e-4 * size(p);
            // Fourth-order central differences.
            let d = |e: DVec2| {
                (8.0 * (m.map(z + e * h) - m.map(z - e * h)) - (m.map(z + e * 2.0 * h) - m.map(z - e * 2.0 * h)))
                    / (12.0 * h)
            };
            let (jx, jy) = (d(DVec2::X), d(DVec2::Y));
            // Singular values of [jx jy].
            let (a, b, cc, d) = (jx.x, jy.x, jx.y, jy.y);
            let s1 = ((a + d).powi(2) + (cc - b).powi(2)).sqrt();
            let s2 = ((a - d).powi(2) + (cc + b).powi(2)).sqrt();
            let (smax, smin) = ((s1 + s2) / 2.0, (s1 - s2).abs() / 2.0);
            prop_assert!(smin > 0.0 && (smax / smin - 1.0).abs() < 1e-6, "ratio {}", smax / smin);
        }

        #[test]
        fn sc_map_sends_edges_onto_edges(p in arb_triangle(0.01), t in 0.0..1.0f64, k in 0usize..3) {
            let (a, b, cc) = (p[0].extend(0.0), p[1].extend(0.0), p[2].extend(0.0));
            let mut l = [0.0; 3];
            l[(k + 1) % 3] = t;
            l[(k + 2) % 3] = 1.0 - t;
            let r = conformal_barycentric(a, b, cc, l);
            prop_assert_eq!(r[k], 0.0);
            // Monotone along the edge.
            let mut l2 = l;
            let t2 = (t + 1e-3).min(1.0);
            l2[(k + 1) % 3] = t2;
            l2[(k + 2) % 3] = 1.0 - t2;
            let r2 = conformal_barycentric(a, b, cc, l2);
            prop_assert!(r2[(k + 1) % 3] >= r[(k + 1) % 3] - 1e-12);
        }

        #[test]
        fn sc_map_stays_finite_and_inside_on_needles(
            a0 in prop_oneof![Just(1e-4), Just(1e-6), 1e-4..0.02f64, 0.3..0.99f64],
            t in 0.0..1.0f64,
            l in prop_oneof![arb_bary(0.0), arb_bary(1e-3), Just([1.0, 0.0, 0.0]), Just([0.0, 0.5, 0.5]), Just([1e-300, 0.5, 0.5])],
            perm in 0usize..3,
        ) {
            let a1 = (1e-4 + t * (1.0 - a0 - 2e-4)).max(1e-6);
            let p = tri_from_angles(a0, a1);
            let p = [p[perm], p[(perm + 1) % 3], p[(perm + 2) % 3]];
            let r = conformal_barycentric(p[0].extend(1.0), p[1].extend(1.0), p[2].extend(1.0), l);
            prop_assert!(r.iter().all(|x| x.is_finite() && *x >= 0.0), "{r:?}");
            prop_assert!((r[0] + r[1] + r[2] - 1.0).abs() < 1e-12);
        }

        #[test]
        fn sc_map_output_is_barycentric_for_random_3d_triangles(
            v in proptest::array::uniform9(-5.0..5.0f64), l in arb_bary(0.0)
        ) {
            let r = conformal_barycentric(
                DVec3::new(v[0], v[1], v[2]), DVec3::new(v[3], v[4], v[5]), DVec3::new(v[6], v[7], v[8]), l);
            prop_assert!(r.iter().all(|x| x.is_finite() && *x >= 0.0), "{r:?}");
            prop_assert!((r[0] + r[1] + r[2] - 1.0).abs() < 1e-12);
        }
    }

    /// The image of a point, resolvable when it is not within `1e-4` of an image vertex (near
    /// a sharp vertex the map contracts like `|z − v|^(1/(3a))`).
    fn resolvable(r: [f64; 3]) -> bool {
        r.iter().all(|&x| x < 1.0 - 1e-4)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        #[test]
        fn sc_map_sends_every_vertex_to_its_vertex(p in arb_triangle(0.01), k in 0usize..3) {
            let (a, b, cc) = (p[0].extend(0.0), p[1].extend(0.0), p[2].extend(0.0));
            let mut l = [0.0; 3];
            l[k] = 1.0;
            prop_assert_eq!(conformal_barycentric(a, b, cc, l), l);
            // Through the 2D map the vertex's barycentric coordinates carry rounding (~1e-16),
            // which a vertex of angle near π expands like |z − v|^(1/(3a)) ≈ |z − v|^(1/3).
            let m = ScTriangleMap::new(p[0], p[1], p[2]);
            let e3 = DVec2::new(0.5, 3f64.sqrt() / 2.0);
            prop_assert!(m.map(p[k]).distance([DVec2::ZERO, DVec2::X, e3][k]) < 1e-4);
        }

        /// Orientation: a small counter-clockwise triangle of barycentric coordinates maps onto a
        /// counter-clockwise one (whatever the input triangle's own orientation or placement).
        #[test]
        fn sc_map_preserves_orientation(v in proptest::array::uniform9(-5.0..5.0f64), l in arb_bary(0.02)) {
            let (a, b, cc) = (DVec3::new(v[0], v[1], v[2]), DVec3::new(v[3], v[4], v[5]), DVec3::new(v[6], v[7], v[8]));
            let n = (b - a).cross(cc - a).length();
            let longest = (b - a).length().max((cc - a).length()).max((cc - b).length());
            prop_assume!(n > 0.05 * longest * longest);
            let h = 1e-5;
            let l1 = [l[0] - h, l[1] + h, l[2]];
            let l2 = [l[0] - h, l[1], l[2] + h];
            let r = [l, l1, l2].map(|x| conformal_barycentric(a, b, cc, x));
            prop_assume!(r.iter().all(|&x| resolvable(x)));
            let w = r.map(bary_to_equilateral);
            prop_assert!((w[1] - w[0]).perp_dot(w[2] - w[0]) > 0.0, "{:?}", w);
        }

        /// Injective: distinct points have distinct images.
        #[test]
        fn sc_map_is_injective_on_random_pairs(p in arb_triangle(0.05), l1 in arb_bary(1e-3), l2 in arb_bary(1e-3)) {
            let gap = (0..3).map(|k| (l1[k] - l2[k]).abs()).fold(0.0, f64::max);
            prop_assume!(gap > 1e-6);
            let (a, b, cc) = (p[0].extend(0.0), p[1].extend(0.0), p[2].extend(0.0));
            let (r1, r2) = (conformal_barycentric(a, b, cc, l1), conformal_barycentric(a, b, cc, l2));
            prop_assert!(r1 != r2, "{:?} and {:?} both map to {:?}", l1, l2, r1);
        }

        /// The conformal map fixing three vertices is unique, and the equilateral target is
        /// symmetric, so relabelling the input's vertices (a rotation or a reflection) relabels
        /// the image's coordinates the same way.
        #[test]
        fn sc_map_commutes_with_relabelling_the_vertices(p in arb_triangle(0.05), l in arb_bary(1e-3)) {
            let (a, b, cc) = (p[0].extend(0.0), p[1].extend(0.0), p[2].extend(0.0));
            let r = conformal_barycentric(a, b, cc, l);
            let rot = conformal_barycentric(b, cc, a, [l[1], l[2], l[0]]);
            let refl = conformal_barycentric(a, cc, b, [l[0], l[2], l[1]]);
            for k in 0..3 {
                prop_assert!((rot[k] - r[(k + 1) % 3]).abs() < 1e-9, "{:?} vs {:?}", rot, r);
            }
            prop_assert!((refl[0] - r[0]).abs() < 1e-9 && (refl[1] - r[2]).abs() < 1e-9 && (refl[2] - r[1]).abs() < 1e-9, "{:?} vs {:?}", refl, r);
        }
    }

    #[test]
    fn needle_interior_maps_near_the_sharp_vertex() {
        let p = tri_from_angles(1e-4, 0.5);
        let r = conformal_barycentric(
            p[0].extend(0.0),
            p[1].extend(0.0),
            p[2].extend(0.0),
            [0.5, 0.25, 0.25],
        );
        assert!(r[0] > 0.999, "{r:?}");
    }

    #[test]
    fn degenerate_triangles_fall_back_to_affine() {
        let l = [0.2, 0.3, 0.5];
        let a = DVec3::ZERO;
        // Collinear, coincident, non-finite.
        for (b, cc) in [
            (DVec3::X, DVec3::X * 2.0),
            (DVec3::ZERO, DVec3::ZERO),
            (DVec3::X, DVec3::new(f64::NAN, 0.0, 0.0)),
            (DVec3::X, DVec3::new(0.5, 1e-300, 0.0)),
        ] {
            assert_eq!(conformal_barycentric(a, b, cc, l), l);
        }
        let m = ScTriangleMap::new(DVec2::ZERO, DVec2::X, DVec2::X * 3.0);
        assert!(!m.is_conformal());
        assert!(m.map(DVec2::new(0.5, 0.0)).is_finite());
    }

    #[test]
    fn clockwise_input_is_reflected() {
        let p = tri_from_angles(0.2, 0.3);
        let ccw = ScTriangleMap::new(p[0], p[1], p[2]);
        let q = p.map(|v| DVec2::new(v.x, -v.y));
        let cw = ScTriangleMap::new(q[0], q[1], q[2]);
        let l = [0.3, 0.3, 0.4];
        let (zp, zq) = (
            p[0] * l[0] + p[1] * l[1] + p[2] * l[2],
            q[0] * l[0] + q[1] * l[1] + q[2] * l[2],
        );
        assert!(ccw.map(zp).distance(cw.map(zq)) < 1e-14);
    }

    /// Accuracy figures (printed): worst distance to the slow reference (angles ≥ 0.1π and
    /// ≥ 0.03π, barycentric ≥ 1e-3), worst identity error, worst conformality ratio.
    #[test]
    #[ignore]
    fn accuracy_report() {
        use proptest::strategy::ValueTree;
        use proptest::test_runner::TestRunner;
        let mut runner = TestRunner::deterministic();
        for min in [0.1, 0.03] {
            let (mut worst, mut sum, n) = (0.0f64, 0.0, 2000);
            for _ in 0..n {
                let p = arb_triangle(min).new_tree(&mut runner).unwrap().current();
                let l = arb_bary(1e-3).new_tree(&mut runner).unwrap().current();
                let m = ScTriangleMap::new(p[0], p[1], p[2]);
                let z = p[0] * l[0] + p[1] * l[1] + p[2] * l[2];
                let q = if (p[1] - p[0]).perp_dot(p[2] - p[0]) < 0.0 {
                    p.map(|v| DVec2::new(v.x, -v.y))
                } else {
                    p
                };
                let e = m.map(z).distance(reference_map(q, l));
                worst = worst.max(e);
                sum += e;
            }
            println!(
                "angles >= {min}: |map - reference| worst {worst:.2e}, mean {:.2e}",
                sum / n as f64
            );
        }
        let mut worst_ratio = 0.0f64;
        for _ in 0..2000 {
            let p = arb_triangle(0.03).new_tree(&mut runner).unwrap().current();
            let l = arb_bary(0.05).new_tree(&mut runner).unwrap().current();
            let m = ScTriangleMap::new(p[0], p[1], p[2]);
            let z = p[0] * l[0] + p[1] * l[1] + p[2] * l[2];
            // Near a sharp vertex the map contracts like |z − v|^(1/(3a)), so the image of a
            // point a tenth of the way from a 0.03π vertex lies ~1e-11 from the image vertex;
            // there the outputs (absolute coordinates, resolution 1e-16) cannot resolve a
            // finite difference. Conformality is measured where the image is resolvable.
            let w = m.map(z);
            let e3 = DVec2::new(0.5, 3f64.sqrt() / 2.0);
            if ![DVec2::ZERO, DVec2::X, e3]
                .iter()
                .all(|v| (w - *v).length() > 1e-4)
            {
                continue;
            }
            let h = 1e-4 * size(p);
            let d = |e: DVec2| {
                (8.0 * (m.map(z + e * h) - m.map(z - e * h))
                    - (m.map(z + e * 2.0 * h) - m.map(z - e * 2.0 * h)))
                    / (12.0 * h)
            };
            let (jx, jy) = (d(DVec2::X), d(DVec2::Y));
            let (a, b, cc, d) = (jx.x, jy.x, jx.y, jy.y);
            let s1 = ((a + d).powi(2) + (cc - b).powi(2)).sqrt();
            let s2 = ((a - d).powi(2) + (cc + b).powi(2)).sqrt();
            worst_ratio = worst_ratio.max(((s1 + s2) / (s1 - s2).abs() - 1.0).abs());
        }
        println!("conformality: worst |σmax/σmin - 1| {worst_ratio:.2e}");
        let h = 3f64.sqrt() / 2.0;
        let m = ScTriangleMap::new(DVec2::ZERO, DVec2::X, DVec2::new(0.5, h));
        let mut worst: f64 = 0.0;
        for i in 0..=100 {
            for j in 0..=(100 - i) {
                let l = sanitize([
                    1.0 - (i + j) as f64 / 100.0,
                    i as f64 / 100.0,
                    j as f64 / 100.0,
                ]);
                let z = DVec2::new(l[1] + 0.5 * l[2], h * l[2]);
                worst = worst.max(m.map(z).distance(z));
            }
        }
        println!("equilateral identity: worst {worst:.2e}");
    }

    #[test]
    #[ignore]
    fn bench_conformal_barycentric() {
        println!(
            "conformal_barycentric: {:.0} evaluations/s",
            bench_throughput(1_000_000)
        );
        let n = 100_000;
        let t = std::time::Instant::now();
        let mut acc = 0.0;
        for i in 0..n {
            acc += beta(0.1 + 0.3 * (i as f64 / n as f64), 0.4);
        }
        println!("beta: {:?} per call {acc}", t.elapsed() / n as u32);
    }
}
