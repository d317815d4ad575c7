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
//!
//! # Files
//!
//! * `complex.rs`: the tiny complex type.
//! * `special.rs`: `1/Γ`, the beta function and the Kummer series.
//! * `half_plane.rs`: the Schwarz–Christoffel map of one triangle in the strip variable.
//! * this file: the triangle map onto the equilateral triangle (the public API).

mod complex;
mod half_plane;
#[cfg(test)]
mod reference;
mod special;

use complex::{c, c_real};
use glam::{DVec2, DVec3};
use half_plane::{equilateral, Patch, ScHalfPlane};
use std::f64::consts::PI;

/// Smallest interior angle (in units of π) for which the conformal map is used; below it the
/// affine barycentric map is returned.
pub const MIN_ANGLE: f64 = 1e-7;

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
    use super::reference::reference_map;
    use super::special::beta;
    use super::*;
    use proptest::prelude::*;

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
