//! A tiny complex type for the Schwarz–Christoffel map: `C` with the arithmetic, `exp`,
//! principal `ln`, `cis`, and the helpers `c`, `c_real` and `ln_abs`.

use std::ops::{Add, Div, Mul, Neg, Sub};

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct C {
    pub(super) re: f64,
    pub(super) im: f64,
}

pub(super) const fn c(re: f64, im: f64) -> C {
    C { re, im }
}

impl C {
    pub(super) const ZERO: C = c(0.0, 0.0);
    pub(super) const ONE: C = c(1.0, 0.0);
    pub(super) fn norm_sqr(self) -> f64 {
        self.re * self.re + self.im * self.im
    }
    /// `|z|` (the slow reference's; the map itself compares squared moduli).
    #[cfg(test)]
    pub(super) fn norm(self) -> f64 {
        self.re.hypot(self.im)
    }
    pub(super) fn scale(self, k: f64) -> C {
        c(self.re * k, self.im * k)
    }
    pub(super) fn exp(self) -> C {
        let e = self.re.exp();
        let (s, co) = self.im.sin_cos();
        c(e * co, e * s)
    }
    /// Principal logarithm (`Im ∈ (-π, π]`, signed zero respected).
    pub(super) fn ln(self) -> C {
        c(ln_abs(self), self.im.atan2(self.re))
    }
    /// Principal power `z^p` (the slow reference's, with `ln|z|` through `hypot` as it always was).
    #[cfg(test)]
    pub(super) fn powf(self, p: f64) -> C {
        c(self.norm().ln(), self.im.atan2(self.re)).scale(p).exp()
    }
    pub(super) fn recip(self) -> C {
        let d = self.norm_sqr();
        c(self.re / d, -self.im / d)
    }
    pub(super) fn is_finite(self) -> bool {
        self.re.is_finite() && self.im.is_finite()
    }
    /// `e^{iθ}`
    pub(super) fn cis(theta: f64) -> C {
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

pub(super) fn c_real(x: f64) -> C {
    c(x, 0.0)
}

/// `ln|z|`, from `|z|²` where that neither under- nor overflows.
pub(super) fn ln_abs(z: C) -> f64 {
    let n2 = z.norm_sqr();
    if n2 > 1e-300 && n2 < 1e300 {
        0.5 * n2.ln()
    } else {
        z.re.hypot(z.im).ln()
    }
}
