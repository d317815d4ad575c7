//! Choosing the winner's fan triangle for an input `x` (SPEC §3.4 and §5).
//!
//! For each triangle `s = (w_c, w_j, w_k)` of the winner's fan, `x` is projected orthogonally
//! onto the plane of `s`; among the triangles whose projection `z` lies inside (all barycentric
//! coordinates ≥ 0) the one with the smallest `‖x − z‖` wins. When none contains the
//! projection, [`FanChoice::inside`] is false and the triangle nearest to `x` (point-to-triangle
//! distance) is returned instead, which is what the paper's measures need.

use glam::DVec3;

use super::dome::Dome;
use super::winner::Weights;

/// The chosen triangle `(c, j, k)` in fan order, with the barycentric coordinates
/// `(λ_c, λ_j, λ_k)` of the projection of `x` onto its plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FanChoice {
    pub tri: [u32; 3],
    pub bary: [f64; 3],
    /// Whether the projection lies inside the triangle (the CSSM case of SPEC §3.4).
    pub inside: bool,
}

/// Barycentric coordinates of the projection of `x` onto the plane of `(a, b, c)` and the
/// squared distance from `x` to that plane; `None` for a degenerate triangle.
#[inline]
pub fn project_barycentric(a: DVec3, b: DVec3, c: DVec3, x: DVec3) -> Option<([f64; 3], f64)> {
    let (e0, e1, p) = (b - a, c - a, x - a);
    let (d00, d01, d11) = (e0.dot(e0), e0.dot(e1), e1.dot(e1));
    let denom = d00 * d11 - d01 * d01;
    if !(denom > 1e-30 * (d00 * d11).max(f64::MIN_POSITIVE)) {
        return None;
    }
    let (d20, d21) = (p.dot(e0), p.dot(e1));
    let lb = (d11 * d20 - d01 * d21) / denom;
    let lc = (d00 * d21 - d01 * d20) / denom;
    let la = 1.0 - lb - lc;
    let n = e0.cross(e1);
    let h = p.dot(n);
    let dist2 = h * h / n.length_squared();
    Some(([la, lb, lc], dist2))
}

/// Closest point on triangle `(a, b, c)` to `x` (Ericson, Real-Time Collision Detection §5.1.5).
#[inline]
pub fn closest_point_on_triangle(a: DVec3, b: DVec3, c: DVec3, p: DVec3) -> DVec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return a + ab * v;
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return a + ac * w;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + (c - b) * w;
    }
    let denom = va + vb + vc;
    if !(denom.abs() > 0.0) {
        return a;
    }
    let (v, w) = (vb / denom, vc / denom);
    a + ab * v + ac * w
}

/// The fan triangle of winner `c` for input `x`; see the module documentation.
pub fn choose(dome: &Dome, weights: &[DVec3], c: usize, x: DVec3) -> FanChoice {
    choose_in(&dome.ring[c], c, weights, x)
}

/// [`choose`] for a winner `c` whose ring of neighbours (in fan order) is `ring`, over any
/// [`Weights`]; the indices in `ring` and in the result are those of `weights`.
#[inline]
pub fn choose_in<W: Weights + ?Sized>(ring: &[u32], c: usize, weights: &W, x: DVec3) -> FanChoice {
    let wc = weights.get(c);
    let mut best_inside: Option<(f64, FanChoice)> = None;
    for k in 0..ring.len() {
        let (j, l) = (ring[k], ring[(k + 1) % ring.len()]);
        let (wj, wl) = (weights.get(j as usize), weights.get(l as usize));
        if let Some((bary, dist2)) = project_barycentric(wc, wj, wl, x) {
            if bary.iter().all(|&b| b >= 0.0) && best_inside.is_none_or(|(d, _)| dist2 < d) {
                best_inside = Some((
                    dist2,
                    FanChoice {
                        tri: [c as u32, j, l],
                        bary,
                        inside: true,
                    },
                ));
            }
        }
    }
    if let Some((_, choice)) = best_inside {
        return choice;
    }
    // Fallback: the fan triangle nearest to x.
    let mut best: Option<(f64, FanChoice)> = None;
    for k in 0..ring.len() {
        let (j, l) = (ring[k], ring[(k + 1) % ring.len()]);
        let (wj, wl) = (weights.get(j as usize), weights.get(l as usize));
        let q = closest_point_on_triangle(wc, wj, wl, x);
        let d2 = (q - x).length_squared();
        if best.is_none_or(|(d, _)| d2 < d) {
            let bary = project_barycentric(wc, wj, wl, q)
                .map(|(b, _)| b)
                .unwrap_or([1.0, 0.0, 0.0]);
            best = Some((
                d2,
                FanChoice {
                    tri: [c as u32, j, l],
                    bary,
                    inside: false,
                },
            ));
        }
    }
    best.map(|(_, c)| c).expect("every dome vertex has a fan")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_inside_a_flat_fan_picks_the_triangle_that_contains_it() {
        let dome = Dome::new(2);
        let w = dome.positions.clone();
        let c = 20;
        let ring = &dome.ring[c];
        // A point just above the centroid of the second fan triangle.
        let (j, l) = (ring[1] as usize, ring[2] as usize);
        let x = (w[c] + w[j] + w[l]) / 3.0 * 1.01;
        let ch = choose(&dome, &w, c, x);
        assert!(ch.inside);
        assert_eq!(ch.tri, [c as u32, j as u32, l as u32]);
        for b in ch.bary {
            assert!((b - 1.0 / 3.0).abs() < 1e-9);
        }
    }

    #[test]
    fn projection_outside_every_fan_triangle_falls_back_to_the_nearest() {
        let dome = Dome::new(3);
        let w = dome.positions.clone();
        let c = 0;
        // Far off to the side, outside all fan triangles' prisms.
        let x = w[c] + (w[dome.ring[c][0] as usize] - w[c]) * 5.0;
        let ch = choose(&dome, &w, c, x);
        assert!(!ch.inside);
        let b = ch.bary;
        assert!((b[0] + b[1] + b[2] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn closest_point_agrees_with_dense_sampling() {
        let (a, b, c) = (
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(1.0, 0.2, 0.0),
            DVec3::new(0.3, 1.0, 0.4),
        );
        for p in [
            DVec3::new(2.0, 2.0, 2.0),
            DVec3::new(-1.0, 0.5, 0.0),
            DVec3::new(0.4, 0.4, -1.0),
            DVec3::new(0.5, -2.0, 0.1),
        ] {
            let q = closest_point_on_triangle(a, b, c, p);
            let mut best = f64::INFINITY;
            let n = 400;
            for i in 0..=n {
                for j in 0..=n - i {
                    let s = a + (b - a) * (i as f64 / n as f64) + (c - a) * (j as f64 / n as f64);
                    best = best.min((s - p).length());
                }
            }
            assert!((q - p).length() <= best + 1e-12);
            assert!((q - p).length() > best - 5e-3);
        }
    }
}
