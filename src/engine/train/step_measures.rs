//! The paper's conformality measures of one adaptation step (paper §3, eqs. 17–21; SPEC §5).
//!
//! For a relative input `x' = x − w_c` and a relative synapse `v = w − w_c`, with
//! `d = ‖x' − v‖²` (normalized units), `h = exp(−d / 2σ²)`, `h' = −h / 2σ²`:
//!
//! - `λ1 = 1 − αh` (multiplicity n − 1), `λ2 = λ1 − 2αh'd` (multiplicity 1), `n = 2`;
//! - `Q = sqrt(λ2/λ1)`;
//! - `K = (λ2² + (n−1)λ1²)^(n/2) / (n^(n/2) λ2 λ1^(n−1))`;
//! - `E = (λ2² + (n−1)λ1²)^(n/2) − n^(n/2) λ2 λ1^(n−1)`.
//!
//! With n = 2 these reduce to `K = (λ2² + λ1²) / (2 λ1 λ2)` and `E = (λ2 − λ1)²`, and
//! `ln K = ln(1 + (λ2 − λ1)² / (2 λ1 λ2))`, which [`StepMeasures::ln_k`] evaluates without
//! the cancellation of `ln` near 1 (K − 1 is of order α², about 1e-6 in training).

use glam::DVec3;

/// Q, K, E of one (x', v) pair, and ln K computed stably.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMeasures {
    pub q: f64,
    pub k: f64,
    pub e: f64,
    pub ln_k: f64,
}

/// The two eigenvalues `(λ1, λ2)` of the update's Jacobian (eq. 17) for `d = ‖x' − v‖²`.
#[inline]
pub fn eigenvalues(d: f64, alpha: f64, sigma: f64) -> (f64, f64) {
    let two_s2 = 2.0 * sigma * sigma;
    let h = (-d / two_s2).exp();
    let h_prime = -h / two_s2;
    let l1 = 1.0 - alpha * h;
    let l2 = l1 - 2.0 * alpha * h_prime * d;
    (l1, l2)
}

/// The measures for relative input `x_rel` and relative synapse `v` (both `· − w_c`).
#[inline]
pub fn step_measures(x_rel: DVec3, v: DVec3, alpha: f64, sigma: f64) -> StepMeasures {
    let d = (x_rel - v).length_squared();
    let (l1, l2) = eigenvalues(d, alpha, sigma);
    // n = 2: (n−1) = 1, n^(n/2) = 2, (·)^(n/2) = (·)^1.
    let sum_sq = l2 * l2 + l1 * l1;
    let q = (l2 / l1).sqrt();
    let k = sum_sq / (2.0 * l2 * l1);
    let delta = l2 - l1; // = −2αh'd ≥ 0, computed directly to keep its precision
    let e = delta * delta;
    let ln_k = (delta * delta / (2.0 * l1 * l2)).ln_1p();
    StepMeasures { q, k, e, ln_k }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_with_the_input_on_the_synapse_is_conformal() {
        // d = 0 ⇒ λ1 = λ2 = 1 − α ⇒ Q = K = 1, E = 0.
        let m = step_measures(
            DVec3::new(0.3, 0.1, 0.0),
            DVec3::new(0.3, 0.1, 0.0),
            0.5,
            0.2,
        );
        assert_eq!(m.q, 1.0);
        assert_eq!(m.k, 1.0);
        assert_eq!(m.e, 0.0);
        assert_eq!(m.ln_k, 0.0);
    }

    #[test]
    fn measures_match_values_worked_out_by_hand() {
        // α = 1/2, σ = 1/√2 (2σ² = 1), d = ln 2 ⇒ h = 1/2, h' = −1/2,
        // λ1 = 1 − 1/4 = 0.75, λ2 = 0.75 + 2·(1/2)·(1/2)·ln 2 = 0.75 + 0.5 ln 2 = 1.0965735902799727,
        // Q = sqrt(λ2 / 0.75) = 1.2091724940525637,
        // K = (λ2² + 0.5625) / (2 · 0.75 · λ2) = 1.0730233730134389,
        // E = (λ2 − λ1)² = (0.5 ln 2)² = 0.12011325347955035
        // (decimals from an independent Python evaluation of the same closed forms).
        let d: f64 = 2f64.ln();
        let x_rel = DVec3::new(d.sqrt(), 0.0, 0.0);
        let m = step_measures(x_rel, DVec3::ZERO, 0.5, 1.0 / 2f64.sqrt());
        let l2: f64 = 1.0965735902799727;
        assert!((m.q - 1.2091724940525637).abs() < 1e-12, "Q = {}", m.q);
        let k_hand = (l2 * l2 + 0.5625) / (2.0 * 0.75 * l2);
        assert!((m.k - k_hand).abs() < 1e-12);
        assert!((m.k - 1.0730233730134389).abs() < 1e-12, "K = {}", m.k);
        assert!((m.e - 0.12011325347955035).abs() < 1e-12, "E = {}", m.e);
        assert!((m.ln_k - m.k.ln()).abs() < 1e-12);
    }

    #[test]
    fn paper_identities_hold_q_and_k_at_least_one_e_nonnegative() {
        for &(d, a, s) in &[
            (0.01f64, 0.01, 0.3),
            (1.0, 0.001, 0.1),
            (4.0, 0.9, 0.05),
            (1e-8, 0.01, 0.01),
        ] {
            let x_rel = DVec3::new(d.sqrt(), 0.0, 0.0);
            let m = step_measures(x_rel, DVec3::ZERO, a, s);
            assert!(m.q >= 1.0 && m.k >= 1.0 && m.e >= 0.0);
            // General-n formula evaluated literally for n = 2 agrees with the reduced one.
            let (l1, l2) = eigenvalues(d, a, s);
            let n = 2.0f64;
            let k_lit = (l2 * l2 + (n - 1.0) * l1 * l1).powf(n / 2.0)
                / (n.powf(n / 2.0) * l2 * l1.powf(n - 1.0));
            let e_lit = (l2 * l2 + (n - 1.0) * l1 * l1).powf(n / 2.0)
                - n.powf(n / 2.0) * l2 * l1.powf(n - 1.0);
            assert!((m.k - k_lit).abs() < 1e-12);
            assert!((m.e - e_lit).abs() < 1e-12);
        }
    }
}
