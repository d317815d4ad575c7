//! The paper's measures (SPEC §5.1): `Q_total`, `K_total` and `E_total` of a trained map,
//! in normalized units at the schedule's final α and σ.

use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::engine::cloud::normalize::Points;
use crate::engine::dome::Dome;
use crate::engine::train::fan;
use crate::engine::train::step_measures::step_measures;
use crate::engine::train::winner::WinnerIndex;

/// The paper's totals (means over all points and both relative synapses).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[allow(non_snake_case)]
pub struct PaperMeasures {
    pub Q_total: f64,
    pub K_total: f64,
    pub E_total: f64,
    /// α and σ the measures were evaluated with (the final ones of training).
    pub alpha: f64,
    pub sigma: f64,
    /// Share of points whose projection fell inside none of the winner's fan triangles.
    pub outside_fan_share: f64,
    pub units: &'static str,
}

/// Points per block of [`paper_measures`]: its per-point terms are held one block at a time.
const MEASURE_BLOCK: usize = 1 << 16;

/// `Q_total`, `K_total`, `E_total` for normalized points (a slice, or a cloud normalized as it
/// is read, [`crate::engine::cloud::normalize::NormalizedCloud`]) and weights.
pub fn paper_measures<P: Points + ?Sized>(
    dome: &Dome,
    weights: &[DVec3],
    points: &P,
    alpha: f64,
    sigma: f64,
) -> PaperMeasures {
    let index = WinnerIndex::new(weights);
    // Per-point terms in parallel, block by block, summed in point order: a parallel float
    // reduction would add in an order that depends on scheduling, and the totals must be
    // bit-reproducible (and are the same for every block size).
    let mut sums = (0.0, 0.0, 0.0, 0u64);
    let mut terms: Vec<(f64, f64, f64, u64)> = Vec::new();
    for start in (0..points.len()).step_by(MEASURE_BLOCK) {
        let end = (start + MEASURE_BLOCK).min(points.len());
        (start..end)
            .into_par_iter()
            .map(|i| {
                let x = points.point(i);
                let c = index.winner(weights, x);
                let ch = fan::choose(dome, weights, c, x);
                let wc = weights[c];
                let xr = x - wc;
                let m1 = step_measures(xr, weights[ch.tri[1] as usize] - wc, alpha, sigma);
                let m2 = step_measures(xr, weights[ch.tri[2] as usize] - wc, alpha, sigma);
                (m1.q + m2.q, m1.k + m2.k, m1.e + m2.e, (!ch.inside) as u64)
            })
            .collect_into_vec(&mut terms);
        sums = terms
            .iter()
            .fold(sums, |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2, a.3 + b.3));
    }
    let (q, k, e, outside) = sums;
    let n = (2 * points.len()).max(1) as f64;
    PaperMeasures {
        Q_total: q / n,
        K_total: k / n,
        E_total: e / n,
        alpha,
        sigma,
        outside_fan_share: outside as f64 / points.len().max(1) as f64,
        units: "normalized (centroid at 0, farthest point at radius 1)",
    }
}
