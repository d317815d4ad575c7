//! The Schwarz–Christoffel map of the upper half plane onto one triangle, in the strip
//! variable `σ = ln u`: `ScHalfPlane` (evaluation by the six Kummer forms or the Taylor patch
//! about `u₀ = e^{iπ/3}`, local continuation, the inverse by damped Halley iteration), and the
//! equilateral map `g_e`.

use super::complex::{c, c_real, ln_abs, C};
use super::special::{beta, kummer_series, RECIP, RECIP_LEN, SERIES_TOL2};
use std::f64::consts::PI;

/// `u₀ = e^{iπ/3}`: the point where all six Kummer variables have modulus 1.
const U0: C = c(0.5, 0.866_025_403_784_438_6);
/// Threshold on the Kummer variable above which the Taylor patch about `u₀` is used.
const RHO: f64 = 0.7;
/// `ln ρ`.
const LN_RHO: f64 = -0.356_674_943_938_732_4;
/// Anchor of the patch constant: `σ₁ = ln(0.6·u₀)`.
const ANCHOR_SIGMA: C = c(-0.510_825_623_765_990_7, PI / 3.0);

/// `B(u; a, b)` data for the triangle with angles `π(a, b, c)` at prevertices `0, 1, ∞`.
#[derive(Clone, Copy, Debug)]
pub(super) struct ScHalfPlane {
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
    pub(super) w3: C,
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
pub(super) struct Patch {
    b0: C,
    f_u0: C,
}

/// `B`, `dB/dσ` and the log-derivative `(d²B/dσ²)/(dB/dσ) = a + (1-b)·u/(1-u)` at one point:
/// everything one Halley step needs, from one evaluation.
#[derive(Clone, Copy, Debug)]
pub(super) struct Eval {
    b: C,
    d: C,
    l: C,
    /// `u = e^σ` and `1 - u` (accurate near `u = 1`): the centre of a [`ScHalfPlane::local_eval`].
    u: C,
    om: C,
}

impl ScHalfPlane {
    pub(super) fn new(a: f64, b: f64, c: f64) -> Self {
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
    pub(super) fn eval(&self, sigma: C, anchor: &mut Option<Patch>) -> Eval {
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
    pub(super) fn g(&self, sigma: C, anchor: &mut Option<Patch>) -> C {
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
    pub(super) fn inverse(&self, z: C, anchor: &mut Option<Patch>) -> C {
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

/// Clamp into the closed strip `0 ≤ Im σ ≤ π` (the closed upper half plane in `u = e^σ`).
fn clamp_strip(s: C) -> C {
    c(s.re, s.im.clamp(0.0, PI))
}

/// The equilateral map `g_e` (all angles π/3), computed once.
pub(super) fn equilateral() -> &'static (ScHalfPlane, Patch) {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
