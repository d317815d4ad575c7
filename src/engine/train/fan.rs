//! Choosing the winner's fan triangle for an input `x` (SPEC §3.4 and §5).
//!
//! For each triangle `s = (w_c, w_j, w_k)` of the winner's fan, `x` is projected orthogonally
//! onto the plane of `s`; among the triangles whose projection `z` lies inside (all barycentric
//! coordinates ≥ 0) the one with the smallest `‖x − z‖` wins. When none contains the
//! projection, [`FanChoice::inside`] is false and the triangle nearest to `x` (point-to-triangle
//! distance) is returned instead, which is what the paper's measures need.

use glam::DVec3;

use crate::engine::dome::Dome;
use crate::engine::geom::triangle::{closest_point_on_triangle, project_barycentric};
use crate::engine::train::winner::Weights;

/// The chosen triangle `(c, j, k)` in fan order, with the barycentric coordinates
/// `(λ_c, λ_j, λ_k)` of the projection of `x` onto its plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FanChoice {
    pub tri: [u32; 3],
    pub bary: [f64; 3],
    /// Whether the projection lies inside the triangle (the CSSM case of SPEC §3.4).
    pub inside: bool,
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
