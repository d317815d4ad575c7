//! Independent slow reference for the tests (test builds only). Same half plane, but by
//! quadrature along rays:
//!
//! ```text
//!   |u| ≤ 1:  B(u) = u^a/a ∫_0^1 (1 - u v^{1/a})^{b-1} dv          (t = u v^{1/a})
//!   |u| > 1:  B(u) = V∞ - e^{iπ(1-b)} u^{-c}/c ∫_0^1 (1 - v^{1/c}/u)^{b-1} dv
//! ```
//!
//! by adaptive Gauss–Legendre, `B(a,b)` by tanh-sinh; the inverse by integrating the ODE
//! `dσ/dt = (z - z_c)/G'(σ)` with RK4 from `σ_c = iπ/2` (`u = i`), polished by Newton.

use super::complex::{c, c_real, C};
use super::{angles_from, bary_to_equilateral};
use glam::DVec2;
use std::f64::consts::PI;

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

pub(super) struct Reference {
    a: f64,
    b: f64,
    c: f64,
    pub(super) bn: f64,
    w3: C,
    gl: Vec<(f64, f64)>,
}

impl Reference {
    pub(super) fn new(a: f64, b: f64) -> Self {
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
pub(super) fn reference_map(p: [DVec2; 3], l: [f64; 3]) -> DVec2 {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::train::scmap::special::beta;

    #[test]
    fn reference_matches_known_values() {
        // B(1/2,1/2) = π; the equilateral map sends u = e^{iπ/3} to the centroid.
        assert!((Reference::new(0.5, 0.5 - 1e-300).bn - PI).abs() < 1e-12);
        let re = Reference::new(1.0 / 3.0, 1.0 / 3.0);
        let g = re.g(c(0.0, PI / 3.0));
        assert!((g - c(0.5, 3f64.sqrt() / 6.0)).norm() < 1e-12, "{g:?}");
        assert!((re.bn - beta(1.0 / 3.0, 1.0 / 3.0)).abs() < 1e-12);
    }
}
