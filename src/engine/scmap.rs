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
//!   `B(a, b)` comes from a Lanczos Γ (relative error ~1e-15).
//! * **Inverse.** `g_s⁻¹(z)` is found by damped Newton in `σ` (derivative `dB/dσ = u·t^(a-1)(1-t)^(b-1)`,
//!   the integrand), started from the local power law of the vertex whose expansion variable is
//!   smallest at the guess (`g ≈ u^a/(aB)` near `P0`, `1-g ≈ (1-u)^b/(bB)` near `P1`,
//!   `w3-g ≈ e^{iπ(1-b)} u^(-c)/(cB)` near `P2`), with backtracking and clamping to the strip.
//!   Then `z' = g_e(u)`.
//! * **Accuracy.** Series are summed to ~1e-16 relative; Newton stops at a residual below 1e-11
//!   (of the triangle's size) and takes one more step, so the image is accurate to ~1e-12 of the
//!   triangle's size in the interior (tests check 1e-8 against an independent quadrature
//!   reference, 1e-9 identity on equilateral triangles, conformality to 1e-6).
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
    /// `e^z - 1`, accurate for small `z`.
    fn exp_m1(self) -> C {
        let (s, co) = self.im.sin_cos();
        let sh = (0.5 * self.im).sin();
        // e^x cos y - 1 = expm1(x) cos y - 2 sin²(y/2)
        c(self.re.exp_m1() * co - 2.0 * sh * sh, self.re.exp() * s)
    }
    /// Principal logarithm (`Im ∈ (-π, π]`, signed zero respected).
    fn ln(self) -> C {
        c(self.norm().ln(), self.im.atan2(self.re))
    }
    /// Principal power `z^p`.
    fn powf(self, p: f64) -> C {
        self.ln().scale(p).exp()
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
        c(self.re * o.re - self.im * o.im, self.re * o.im + self.im * o.re)
    }
}
impl Div for C {
    type Output = C;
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

/// Γ(x) for x > 0 (Lanczos, g = 7, n = 9; relative error ~1e-15), via Γ(x) = Γ(x+1)/x below 1/2.
fn gamma(x: f64) -> f64 {
    const G: f64 = 7.0;
    const P: [f64; 9] = [
        0.999_999_999_999_809_93,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_13,
        -176.615_029_162_140_59,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_571_6e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        return gamma(x + 1.0) / x;
    }
    let x = x - 1.0;
    let mut acc = P[0];
    for (i, p) in P.iter().enumerate().skip(1) {
        acc += p / (x + i as f64);
    }
    let t = x + G + 0.5;
    (2.0 * PI).sqrt() * t.powf(x + 0.5) * (-t).exp() * acc
}

/// Complete beta function B(a, b) = Γ(a)Γ(b)/Γ(a+b).
fn beta(a: f64, b: f64) -> f64 {
    gamma(a) * gamma(b) / gamma(a + b)
}

/// `S(p, q; x) = Σ_{n≥0} (p)_n xⁿ / (n! (q+n))` for `|x| < 1` and `0 < p ≤ 1`, `q > 0`
/// (consecutive terms then shrink by at least `|x|`).
fn kummer_series(p: f64, q: f64, x: C) -> C {
    let mut term = C::ONE; // (p)_n xⁿ / n!
    let mut sum = c(1.0 / q, 0.0);
    let mut n = 0.0;
    while n < 400.0 {
        term = term * x.scale((p + n) / (n + 1.0));
        n += 1.0;
        let t = term.scale(1.0 / (q + n));
        sum = sum + t;
        if t.norm_sqr() <= 1e-31 * sum.norm_sqr() {
            break;
        }
    }
    sum
}

/// `u₀ = e^{iπ/3}`: the point where all six Kummer variables have modulus 1.
const U0: C = c(0.5, 0.866_025_403_784_438_6);
/// Threshold on the Kummer variable above which the Taylor patch about `u₀` is used.
const RHO: f64 = 0.7;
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
    /// Normalized image of ∞: `w3 = (sin πb / sin πc) e^{iπa}`.
    w3: C,
    /// `B(a,b)·w3`.
    v_inf: C,
    /// `e^{iπ(1-b)}`: phase of `(1-u)^(b-1)` relative to `u^(b-1)(1-1/u)^(b-1)`.
    phase: C,
    /// Taylor-patch data: `q0 = (a-1) - (a+b-2)u₀`, `q1 = 1 + c`, `f(u₀) = e^{iπ(a-b)/3}`.
    q0: C,
    q1: f64,
    f_u0: C,
}

impl ScHalfPlane {
    fn new(a: f64, b: f64, c: f64) -> Self {
        let beta = beta(a, b);
        let w3 = C::cis(PI * a).scale((PI * b).sin() / (PI * c).sin());
        ScHalfPlane {
            a,
            b,
            c,
            beta,
            inv_beta: 1.0 / beta,
            w3,
            v_inf: w3.scale(beta),
            phase: C::cis(PI * (1.0 - b)),
            q0: c_real(a - 1.0) - U0.scale(a + b - 2.0),
            q1: 1.0 + c,
            f_u0: C::cis(PI * (a - b) / 3.0),
        }
    }

    /// Taylor series `Σ_{n≥0} c_n h^{n+1}/(n+1)` of `B(u₀+h) - B(u₀)`, `|h| ≲ 0.6`.
    fn patch_series(&self, h: C) -> C {
        let sqrt3 = 3f64.sqrt();
        let mut c_prev = C::ZERO; // c_{n-1}
        let mut c_cur = self.f_u0; // c_n
        let mut hp = h; // h^{n+1}
        let mut sum = c_cur * hp;
        let mut small = 0;
        let mut n = 0.0;
        while n < 400.0 {
            // c_{n+1} = [(q0 + i√3 n) c_n + (q1 + n - 1) c_{n-1}] / (n+1)
            let next = ((self.q0 + c(0.0, sqrt3 * n)) * c_cur + c_prev.scale(self.q1 + n - 1.0))
                .scale(1.0 / (n + 1.0));
            c_prev = c_cur;
            c_cur = next;
            n += 1.0;
            hp = hp * h;
            let t = (c_cur * hp).scale(1.0 / (n + 1.0));
            sum = sum + t;
            if t.norm_sqr() <= 1e-31 * sum.norm_sqr() {
                small += 1;
                if small >= 2 {
                    break;
                }
            } else {
                small = 0;
            }
        }
        sum
    }

    /// `B(u; a, b)` at `u = e^σ` (`0 ≤ Im σ ≤ π`), unnormalized. `anchor` caches `B(u₀)`.
    fn incomplete_beta(&self, sigma: C, anchor: &mut Option<C>) -> C {
        let (a, b, cc) = (self.a, self.b, self.c);
        let ln_rho = RHO.ln();
        if sigma.re <= ln_rho {
            // |u| ≤ ρ; compare with the Pfaff variable u/(u-1).
            let u = sigma.exp();
            let one_minus_u = -sigma.exp_m1();
            // |u/(u-1)| = |u|/|1-u| beats |u| iff |1-u| > 1.
            if one_minus_u.norm() <= 1.0 {
                return (sigma.scale(a)).exp() * kummer_series(1.0 - b, a, u);
            }
            return (sigma.scale(a)).exp()
                * one_minus_u.powf(-a)
                * kummer_series(a + b, a, -u / one_minus_u);
        }
        if sigma.re >= -ln_rho {
            // |1/u| ≤ ρ; compare with 1/(1-u).
            let v = (-sigma).exp(); // 1/u
            let one_minus_v = -(-sigma).exp_m1(); // 1 - 1/u
            let pre = self.phase * (sigma.scale(-cc)).exp();
            // |1/(1-u)| = |1/u|/|1-1/u| beats |1/u| iff |1-1/u| > 1.
            if one_minus_v.norm() <= 1.0 {
                return self.v_inf - pre * kummer_series(1.0 - b, cc, v);
            }
            // 1/(1-u) = -(1/u)/(1-1/u)
            return self.v_inf
                - pre * one_minus_v.powf(-cc) * kummer_series(1.0 - a, cc, -v / one_minus_v);
        }
        // Moderate |u|: pick the smallest of the six Kummer variables.
        let u = sigma.exp();
        let one_minus_u = -sigma.exp_m1();
        let r0 = u.norm();
        let r1 = one_minus_u.norm();
        let cands = [r0, r0 / r1, r1, r1 / r0, 1.0 / r0, 1.0 / r1];
        let mut best = 0;
        for k in 1..6 {
            if cands[k] < cands[best] {
                best = k;
            }
        }
        if cands[best] > RHO {
            let b0 = match anchor {
                Some(v) => *v,
                None => {
                    let v = self.incomplete_beta(ANCHOR_SIGMA, &mut None)
                        - self.patch_series(ANCHOR_SIGMA.exp() - U0);
                    *anchor = Some(v);
                    v
                }
            };
            return b0 + self.patch_series(u - U0);
        }
        match best {
            0 => (sigma.scale(a)).exp() * kummer_series(1.0 - b, a, u),
            1 => {
                (sigma.scale(a)).exp()
                    * one_minus_u.powf(-a)
                    * kummer_series(a + b, a, -u / one_minus_u)
            }
            2 => c_real(self.beta) - one_minus_u.powf(b) * kummer_series(1.0 - a, b, one_minus_u),
            3 => {
                c_real(self.beta)
                    - one_minus_u.powf(b)
                        * (sigma.scale(-b)).exp()
                        * kummer_series(a + b, b, -one_minus_u / u)
            }
            4 => {
                self.v_inf
                    - self.phase * (sigma.scale(-cc)).exp() * kummer_series(1.0 - b, cc, u.recip())
            }
            _ => {
                let v = u.recip();
                let one_minus_v = c(1.0 - v.re, -v.im);
                self.v_inf
                    - self.phase
                        * (sigma.scale(-cc)).exp()
                        * one_minus_v.powf(-cc)
                        * kummer_series(1.0 - a, cc, one_minus_u.recip())
            }
        }
    }

    /// `dB/dσ = u^a (1-u)^(b-1)` and the log-derivative `(d²B/dσ²)/(dB/dσ) = a + (1-b)·u/(1-u)`.
    fn d_incomplete_beta(&self, sigma: C) -> (C, C) {
        if sigma.re <= 0.0 {
            let one_minus_u = -sigma.exp_m1();
            let u = sigma.exp();
            let d = (sigma.scale(self.a)).exp() * one_minus_u.powf(self.b - 1.0);
            (d, c_real(self.a) + (u / one_minus_u).scale(1.0 - self.b))
        } else {
            let one_minus_v = -(-sigma).exp_m1(); // 1 - 1/u;  u/(1-u) = -1/(1-1/u)
            let d = self.phase * (sigma.scale(-self.c)).exp() * one_minus_v.powf(self.b - 1.0);
            (d, c_real(self.a) - one_minus_v.recip().scale(1.0 - self.b))
        }
    }

    /// Normalized map `g(e^σ)` (image triangle `0, 1, w3`).
    fn g(&self, sigma: C, anchor: &mut Option<C>) -> C {
        #[cfg(test)]
        EVALS.with(|e| e.set(e.get() + 1));
        self.incomplete_beta(sigma, anchor).scale(self.inv_beta)
    }

    /// Initial guess for `g⁻¹(z)` from the power law of the vertex whose expansion is best.
    fn initial_guess(&self, z: C) -> C {
        let (a, b, cc) = (self.a, self.b, self.c);
        // P0: g ≈ u^a/(a B)
        let s0 = (z.ln() + c_real((a * self.beta).ln())).scale(1.0 / a);
        let m0 = s0.re; // ln|u|
        // P2: w3 - g ≈ e^{iπ(1-b)} u^(-c)/(c B)
        let s2 = -(((self.w3 - z) / self.phase).ln() + c_real((cc * self.beta).ln())).scale(1.0 / cc);
        let m2 = -s2.re; // ln|1/u|
        // P1: 1 - g ≈ (1-u)^b/(b B)
        let one_minus_z = c(1.0 - z.re, -z.im);
        let w = (one_minus_z.ln() + c_real((b * self.beta).ln())).scale(1.0 / b).exp(); // 1-u
        let m1 = w.norm().ln();
        let s = if m0 <= m1 && m0 <= m2 {
            s0
        } else if m2 <= m1 {
            s2
        } else {
            c(1.0 - w.re, -w.im).ln()
        };
        clamp_strip(s)
    }

    /// `g⁻¹(z)` in the strip variable, by damped Halley iteration (Newton with the
    /// second-derivative correction; cubic convergence, so a residual of 1e-5 of the
    /// triangle's size is followed by one last step without re-evaluating `g`).
    fn inverse(&self, z: C, anchor: &mut Option<C>) -> C {
        let mut s = self.initial_guess(z);
        let mut r = self.g(s, anchor) - z;
        for _ in 0..60 {
            let (d, log_d) = self.d_incomplete_beta(s);
            let newton = r / d.scale(self.inv_beta);
            let halley = newton / (C::ONE - (newton * log_d).scale(0.5));
            let step = if halley.is_finite() && halley.norm() <= 2.0 * newton.norm() {
                halley
            } else {
                newton
            };
            if !step.is_finite() {
                break;
            }
            if r.norm_sqr() < 1e-10 * (1.0 + self.w3.norm_sqr()) {
                s = clamp_strip(s - step);
                break;
            }
            let mut t = 1.0;
            loop {
                let s_new = clamp_strip(s - step.scale(t));
                let r_new = self.g(s_new, anchor) - z;
                if r_new.norm_sqr() < r.norm_sqr() || t < 1e-4 {
                    s = s_new;
                    r = r_new;
                    break;
                }
                t *= 0.5;
            }
        }
        s
    }
}

#[cfg(test)]
thread_local!(static EVALS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) });

fn c_real(x: f64) -> C {
    c(x, 0.0)
}

/// Clamp into the closed strip `0 ≤ Im σ ≤ π` (the closed upper half plane in `u = e^σ`).
fn clamp_strip(s: C) -> C {
    c(s.re, s.im.clamp(0.0, PI))
}

/// The equilateral map `g_e` (all angles π/3), computed once.
fn equilateral() -> &'static (ScHalfPlane, C) {
    static EQ: std::sync::OnceLock<(ScHalfPlane, C)> = std::sync::OnceLock::new();
    EQ.get_or_init(|| {
        let e = ScHalfPlane::new(1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0);
        // By the 3-fold symmetry u ↦ 1/(1-u), u₀ maps to the centroid.
        let centroid = c(0.5, 3f64.sqrt() / 6.0);
        (e, centroid.scale(e.beta))
    })
}

// ---------------------------------------------------------------------------------------------
// Public API.
// ---------------------------------------------------------------------------------------------

#[derive(Clone, Copy, Debug)]
enum Kind {
    /// Conformal map; `shift` is the cyclic relabelling: label `j` is input vertex `(j + shift) % 3`.
    Conformal { sc: ScHalfPlane, shift: usize, anchor: Option<C> },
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
    let a = ang[shift];
    let cc = ang[(shift + 2) % 3];
    let sum = ang[0] + ang[1] + ang[2];
    let (a, cc) = (a / sum, cc / sum);
    let b = 1.0 - a - cc;
    Kind::Conformal { sc: ScHalfPlane::new(a, b, cc), shift, anchor: None }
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
    if m.iter().any(|&x| x == 1.0) {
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
            let _ = sc.incomplete_beta(c(0.0, PI / 3.0), anchor);
        }
        ScTriangleMap { p0, e1, e2, inv_det: if det != 0.0 { 1.0 / det } else { 0.0 }, kind }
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
    let ang = angles_from(cross, ab.dot(ac), -ab.dot(bc), ac.dot(bc));
    let mut kind = build_kind(ang);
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
            let (x, y) = if x + y > 1.0 { (1.0 - x, 1.0 - y) } else { (x, y) };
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
            let mut r = Reference { a, b, c, bn: 0.0, w3: C::ZERO, gl: gauss_legendre(16) };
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
                    - C::cis(PI * (1.0 - b)) * (s.scale(-c)).exp().scale(1.0 / c) * self.quad(&f, 0.0, 1.0, 0)
            };
            b_u.scale(1.0 / self.bn)
        }
        /// dG/dσ = u^a (1-u)^{b-1} / B(a,b), written with u = e^σ directly.
        fn dg(&self, s: C) -> C {
            let u = s.exp();
            (s.scale(self.a)).exp() * (c(1.0 - u.re, -u.im)).powf(self.b - 1.0).scale(1.0 / self.bn)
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

    fn tri_from_angles(a0: f64, a1: f64) -> [DVec2; 3] {
        // P0 = 0, P1 = 1, P2 by the law of sines.
        let a2 = 1.0 - a0 - a1;
        let r = (PI * a1).sin() / (PI * a2).sin();
        [DVec2::ZERO, DVec2::X, DVec2::new(r * (PI * a0).cos(), r * (PI * a0).sin())]
    }

    fn size(p: [DVec2; 3]) -> f64 {
        p[0].distance(p[1]).max(p[1].distance(p[2])).max(p[2].distance(p[0]))
    }

    #[test]
    fn sc_map_is_identity_on_equilateral_triangle() {
        let h = 3f64.sqrt() / 2.0;
        let m = ScTriangleMap::new(DVec2::ZERO, DVec2::X, DVec2::new(0.5, h));
        let mut worst: f64 = 0.0;
        for i in 0..=20 {
            for j in 0..=(20 - i) {
                let l = [1.0 - (i + j) as f64 / 20.0, i as f64 / 20.0, j as f64 / 20.0];
                let l = sanitize(l);
                let z = DVec2::new(l[1] + 0.5 * l[2], h * l[2]);
                worst = worst.max(m.map(z).distance(z));
            }
        }
        assert!(worst < 1e-9, "worst {worst}");
        // Also any placement in 3D.
        let (a, b, cc) = (DVec3::new(1.0, 2.0, 3.0), DVec3::new(1.0, 4.0, 3.0), DVec3::new(1.0, 3.0, 3.0 + 3f64.sqrt()));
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
        for (a0, a1) in [(0.2, 0.5), (0.1, 0.3), (0.45, 0.1), (0.08, 0.84), (0.3, 0.3)] {
            let p = tri_from_angles(a0, a1);
            let m = ScTriangleMap::new(p[0], p[1], p[2]);
            for l in [[0.2, 0.3, 0.5], [0.001, 0.001, 0.998], [0.998, 0.001, 0.001], [0.001, 0.998, 0.001], [0.5, 0.499, 0.001], [1.0 / 3.0; 3]] {
                let z = p[0] * l[0] + p[1] * l[1] + p[2] * l[2];
                let got = m.map(z);
                let want = reference_map(p, l);
                eprintln!("angles ({a0},{a1}) l={l:?}: |err| = {:.2e}", got.distance(want));
                assert!(got.distance(want) < 1e-8, "angles ({a0},{a1}) l={l:?}: {got} vs {want}");
            }
        }
    }

    /// Random triangle with all angles ≥ min (units of π), random placement/orientation.
    fn arb_triangle(min: f64) -> impl Strategy<Value = [DVec2; 3]> {
        (min..(1.0 - 2.0 * min), 0.0..1.0f64, -10.0..10.0f64, -10.0..10.0f64, 0.0..(2.0 * PI), 0.01..100.0f64, any::<bool>())
            .prop_map(move |(a0, t, x, y, rot, scale, flip)| {
                let a1 = min + t * (1.0 - a0 - 2.0 * min);
                let p = tri_from_angles(a0, a1);
                let (s, co) = rot.sin_cos();
                let p = p.map(|v| {
                    let v = if flip { DVec2::new(v.x, -v.y) } else { v };
                    DVec2::new(x, y) + scale * DVec2::new(co * v.x - s * v.y, s * v.x + co * v.y)
                });
                p
            })
    }

    fn arb_bary(min: f64) -> impl Strategy<Value = [f64; 3]> {
        (0.0..1.0f64, 0.0..1.0f64).prop_map(move |(x, y)| {
            let (x, y) = if x + y > 1.0 { (1.0 - x, 1.0 - y) } else { (x, y) };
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

    #[test]
    fn needle_interior_maps_near_the_sharp_vertex() {
        let p = tri_from_angles(1e-4, 0.5);
        let r = conformal_barycentric(p[0].extend(0.0), p[1].extend(0.0), p[2].extend(0.0), [0.5, 0.25, 0.25]);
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
        let (zp, zq) = (p[0] * l[0] + p[1] * l[1] + p[2] * l[2], q[0] * l[0] + q[1] * l[1] + q[2] * l[2]);
        assert!(ccw.map(zp).distance(cw.map(zq)) < 1e-14);
    }

    #[test]
    #[ignore]
    fn bench_conformal_barycentric() {
        println!("conformal_barycentric: {:.0} evaluations/s", bench_throughput(1_000_000));
        EVALS.with(|e| e.set(0));
        let n = 100_000;
        bench_throughput(n);
        println!("g evaluations per call: {}", EVALS.with(|e| e.get()) as f64 / n as f64);
        let t = std::time::Instant::now();
        let mut acc = 0.0;
        for i in 0..n { acc += beta(0.1 + 0.3 * (i as f64 / n as f64), 0.4); }
        println!("beta: {:?} per call {acc}", t.elapsed() / n as u32);
    }
}
