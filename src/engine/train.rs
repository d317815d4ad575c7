//! Online training of the CSSM and the SSOM baseline (SPEC §3; paper §2.2, eqs. 3–6).
//!
//! One step for input `x` at time `t`:
//! 1. `α(t) = α0 (α1/α0)^(t/T)`, `σ(t) = σ0 (σ1/σ0)^(t/T)`;
//! 2. winner `c = argmin ‖w_i − x‖` (exact, [`WinnerIndex`]);
//! 3. reference vector `r`: CSSM maps the projection of `x` conformally from the winner's fan
//!    triangle onto the equilateral triangle and forms `r = normalize(Σ b·n)`; when no fan
//!    triangle contains the projection, or for the SSOM, `r = n_c`;
//! 4. `w_i ← w_i + α h_i (x − w_i)`, `h_i = exp(−d(r, n_i)² / 2σ²)`, skipping `h_i < cutoff`.
//!
//! Determinism: epoch `e` visits the points in an order drawn from a ChaCha8 stream seeded by
//! `(seed, e)` alone, so a run resumed from an epoch-boundary [`Checkpoint`] is bit-identical
//! to an uninterrupted one. Nothing here reads the clock except for progress reports.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use glam::DVec3;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::conformality::step_measures;
use super::dome::Dome;
use super::fan;
use super::scmap::conformal_barycentric;
use super::sphere_index::SphereIndex;
use super::winner::WinnerIndex;

/// Which learning rule forms the reference vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Conformal spherical SOM (the paper's method).
    #[default]
    Cssm,
    /// Plain spherical SOM (the paper's baseline): `r = n_c`.
    Ssom,
}

/// How the CSSM maps the projection from the fan triangle to the equilateral triangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mapping {
    /// The Schwarz–Christoffel map (SPEC §4).
    #[default]
    Conformal,
    /// Ablation: the same barycentric coordinates in both triangles.
    Barycentric,
}

/// Parameters of the online SOM stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainParams {
    pub method: Method,
    pub mapping: Mapping,
    pub epochs: u32,
    /// `(α0, α1)`: learning rate at the start and the end.
    pub alpha: (f64, f64),
    /// `(σ0, σ1)`: neighbourhood width in radians at the start and the end.
    pub sigma: (f64, f64),
    pub seed: u64,
    /// Neurons with `h_i` below this are skipped; 0 visits every neuron.
    pub cutoff: f64,
    /// Emit a snapshot every this many epochs (0 = never).
    pub snapshot_every: u32,
}

impl TrainParams {
    /// `α(t)` and `σ(t)` at fraction `t/T` of the run.
    #[inline]
    pub fn schedule(&self, frac: f64) -> (f64, f64) {
        let (a0, a1) = self.alpha;
        let (s0, s1) = self.sigma;
        (a0 * (a1 / a0).powf(frac), s0 * (s1 / s0).powf(frac))
    }
}

/// The state at an epoch boundary: enough to resume bit-identically.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// Epochs completed.
    pub epoch: u32,
    /// Weights in normalized coordinates.
    pub weights: Vec<DVec3>,
    /// Running `log M_i`.
    pub log_m: Vec<f64>,
}

/// A progress report; `mean_winner_distance` is in normalized units (multiply by the
/// normalization scale for the cloud's units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Progress {
    pub epoch: u32,
    pub epochs: u32,
    /// Fraction of all training steps done, 0..=1.
    pub fraction: f64,
    pub alpha: f64,
    pub sigma: f64,
    pub mean_winner_distance: f64,
    pub elapsed_s: f64,
}

/// What training tells its caller while it runs.
pub enum Event<'a> {
    /// At least every `progress_interval` and at every epoch end.
    Progress(Progress),
    /// Every `snapshot_every` epochs: the weights in normalized coordinates.
    Snapshot { epoch: u32, weights: &'a [DVec3] },
    /// At every epoch end, for callers that persist checkpoints.
    EpochEnd(&'a Checkpoint),
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TrainError {
    #[error("cancelled")]
    Cancelled,
    #[error("initial weights have {got} vertices, the dome has {want}")]
    InitMismatch { got: usize, want: usize },
    #[error("the cloud is empty")]
    EmptyCloud,
}

/// The outcome of the online stage.
#[derive(Debug, Clone)]
pub struct Trained {
    pub weights: Vec<DVec3>,
    pub log_m: Vec<f64>,
    pub final_alpha: f64,
    pub final_sigma: f64,
    pub steps: u64,
}

/// The permutation of `0..n` visited in epoch `epoch` (Fisher–Yates over a ChaCha8 stream;
/// written out here so the order does not depend on a library's shuffle).
pub fn epoch_order(n: usize, seed: u64, epoch: u32) -> Vec<u32> {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..12].copy_from_slice(&epoch.to_le_bytes());
    key[12..16].copy_from_slice(b"cssm");
    let mut rng = ChaCha8Rng::from_seed(key);
    let mut order: Vec<u32> = (0..n as u32).collect();
    for i in (1..n).rev() {
        // Lemire's unbiased bounded integer.
        let bound = (i + 1) as u64;
        let j = loop {
            let m = (rng.next_u64() as u128) * (bound as u128);
            let low = m as u64;
            if low >= bound.wrapping_neg() % bound {
                break (m >> 64) as usize;
            }
        };
        order.swap(i, j);
    }
    order
}

/// The neighbourhood radius (radians) beyond which `h < cutoff`.
#[inline]
pub fn cutoff_radius(sigma: f64, cutoff: f64) -> f64 {
    if cutoff > 0.0 && cutoff < 1.0 {
        sigma * (-2.0 * cutoff.ln()).sqrt()
    } else {
        std::f64::consts::PI
    }
}

/// Runs the online stage on a normalized cloud.
///
/// `start` is either the initial weights (normalized; the sphere `n_i` when training from
/// scratch, another job's weights when morphing) with epoch 0, or a checkpoint to resume.
/// The cancel flag is polled every 1024 steps.
pub fn train(
    dome: &Dome,
    points: &[DVec3],
    params: &TrainParams,
    start: Checkpoint,
    cancel: &AtomicBool,
    progress_interval: Duration,
    on_event: &mut dyn FnMut(Event),
) -> Result<Trained, TrainError> {
    let v = dome.vertex_count();
    if start.weights.len() != v || start.log_m.len() != v {
        return Err(TrainError::InitMismatch { got: start.weights.len(), want: v });
    }
    if points.is_empty() {
        return Err(TrainError::EmptyCloud);
    }
    let began = Instant::now();
    let n = &dome.positions;
    let sphere = SphereIndex::new(n);
    let Checkpoint { epoch: first_epoch, mut weights, mut log_m } = start;
    let mut index = WinnerIndex::new(&weights);
    let p = points.len() as u64;
    let total = (params.epochs as u64 * p).max(1) as f64;
    let mut last_report = Instant::now();
    let mut steps = 0u64;
    let (mut alpha, mut sigma) = params.schedule(first_epoch as f64 * p as f64 / total);

    for epoch in first_epoch..params.epochs {
        let order = epoch_order(points.len(), params.seed, epoch);
        let mut dist_sum = 0.0;
        for (s, &pi) in order.iter().enumerate() {
            let t = epoch as u64 * p + s as u64;
            (alpha, sigma) = params.schedule(t as f64 / total);
            let x = points[pi as usize];
            let c = index.winner(&weights, x);
            let wc = weights[c];
            dist_sum += (x - wc).length();

            // The fan triangle serves both the reference vector and log M (SPEC §5).
            let choice = fan::choose(dome, &weights, c, x);
            let [_, j, k] = choice.tri.map(|i| i as usize);
            let x_rel = x - wc;
            log_m[j] += step_measures(x_rel, weights[j] - wc, alpha, sigma).ln_k;
            log_m[k] += step_measures(x_rel, weights[k] - wc, alpha, sigma).ln_k;

            let r = match params.method {
                Method::Cssm if choice.inside => {
                    let b = match params.mapping {
                        Mapping::Conformal => conformal_barycentric(wc, weights[j], weights[k], choice.bary),
                        Mapping::Barycentric => choice.bary,
                    };
                    (n[c] * b[0] + n[j] * b[1] + n[k] * b[2]).try_normalize().unwrap_or(n[c])
                }
                _ => n[c],
            };

            let inv_two_s2 = 1.0 / (2.0 * sigma * sigma);
            let cutoff = params.cutoff;
            sphere.for_each_within(n, r, cutoff_radius(sigma, cutoff), |i, cos_d| {
                let d = cos_d.clamp(-1.0, 1.0).acos();
                let h = (-d * d * inv_two_s2).exp();
                if h >= cutoff {
                    let w = &mut weights[i];
                    *w += (x - *w) * (alpha * h);
                    index.moved(i, *w);
                }
            });
            index.maintain(&weights);
            steps += 1;

            if s % 1024 == 1023 {
                if cancel.load(Ordering::Relaxed) {
                    return Err(TrainError::Cancelled);
                }
                if last_report.elapsed() >= progress_interval {
                    last_report = Instant::now();
                    on_event(Event::Progress(Progress {
                        epoch,
                        epochs: params.epochs,
                        fraction: (t + 1) as f64 / total,
                        alpha,
                        sigma,
                        mean_winner_distance: dist_sum / (s + 1) as f64,
                        elapsed_s: began.elapsed().as_secs_f64(),
                    }));
                }
            }
        }
        if cancel.load(Ordering::Relaxed) {
            return Err(TrainError::Cancelled);
        }
        let done = epoch + 1;
        last_report = Instant::now();
        on_event(Event::Progress(Progress {
            epoch: done,
            epochs: params.epochs,
            fraction: (done as u64 * p) as f64 / total,
            alpha,
            sigma,
            mean_winner_distance: dist_sum / p as f64,
            elapsed_s: began.elapsed().as_secs_f64(),
        }));
        if params.snapshot_every > 0 && done % params.snapshot_every == 0 {
            on_event(Event::Snapshot { epoch: done, weights: &weights });
        }
        let ck = Checkpoint { epoch: done, weights, log_m };
        on_event(Event::EpochEnd(&ck));
        Checkpoint { weights, log_m, .. } = ck;
    }
    Ok(Trained { weights, log_m, final_alpha: alpha, final_sigma: sigma, steps })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ellipsoid(n: usize, seed: u64) -> Vec<DVec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let u = |r: &mut ChaCha8Rng| (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
            let d = DVec3::new(u(&mut rng), u(&mut rng), u(&mut rng));
            if d.length_squared() > 1e-6 && d.length_squared() <= 1.0 {
                let s = d.normalize();
                out.push(DVec3::new(s.x, 0.8 * s.y, 0.6 * s.z));
            }
        }
        out
    }

    fn params(method: Method, epochs: u32) -> TrainParams {
        TrainParams {
            method,
            mapping: Mapping::Conformal,
            epochs,
            alpha: (0.05, 0.005),
            sigma: (0.4, 0.1),
            seed: 9,
            cutoff: 1e-6,
            snapshot_every: 0,
        }
    }

    fn fresh(d: &Dome) -> Checkpoint {
        Checkpoint { epoch: 0, weights: d.positions.clone(), log_m: vec![0.0; d.vertex_count()] }
    }

    #[test]
    fn epoch_order_is_a_permutation_that_depends_on_seed_and_epoch() {
        let a = epoch_order(1000, 1, 0);
        let mut s = a.clone();
        s.sort_unstable();
        assert_eq!(s, (0..1000).collect::<Vec<u32>>());
        assert_eq!(a, epoch_order(1000, 1, 0));
        assert_ne!(a, epoch_order(1000, 1, 1));
        assert_ne!(a, epoch_order(1000, 2, 0));
    }

    #[test]
    fn schedule_decays_exponentially_between_its_end_points() {
        let p = params(Method::Cssm, 10);
        let (a0, s0) = p.schedule(0.0);
        let (a1, s1) = p.schedule(1.0);
        let (am, sm) = p.schedule(0.5);
        assert!((a0 - 0.05).abs() < 1e-15 && (a1 - 0.005).abs() < 1e-15);
        assert!((s0 - 0.4).abs() < 1e-15 && (s1 - 0.1).abs() < 1e-15);
        assert!((am - (0.05f64 * 0.005).sqrt()).abs() < 1e-15);
        assert!((sm - 0.2).abs() < 1e-15);
    }

    #[test]
    fn same_seed_gives_bit_identical_weights_and_resume_matches_uninterrupted_run() {
        let dome = Dome::new(4);
        let pts = ellipsoid(2000, 1);
        let pr = params(Method::Cssm, 4);
        let never = AtomicBool::new(false);
        let mut cks = Vec::new();
        let mut on = |ev: Event| {
            if let Event::EpochEnd(c) = ev {
                cks.push(c.clone());
            }
        };
        let a = train(&dome, &pts, &pr, fresh(&dome), &never, Duration::from_secs(60), &mut on).unwrap();
        let b = train(&dome, &pts, &pr, fresh(&dome), &never, Duration::from_secs(60), &mut |_| {}).unwrap();
        assert_eq!(a.weights, b.weights);
        assert_eq!(a.log_m, b.log_m);
        assert_eq!(cks.len(), 4);
        assert_eq!(cks[1].epoch, 2);
        // Resume from the epoch-2 checkpoint: the rest of the run is bit-identical.
        let resumed = train(&dome, &pts, &pr, cks[1].clone(), &never, Duration::from_secs(60), &mut |_| {}).unwrap();
        assert_eq!(resumed.weights, a.weights);
        assert_eq!(resumed.log_m, a.log_m);
        // A different seed gives a different result.
        let mut other = pr.clone();
        other.seed += 1;
        let c = train(&dome, &pts, &other, fresh(&dome), &never, Duration::from_secs(60), &mut |_| {}).unwrap();
        assert_ne!(c.weights, a.weights);
    }

    #[test]
    fn cancel_flag_stops_training_promptly() {
        let dome = Dome::new(8);
        let pts = ellipsoid(5000, 2);
        let cancel = AtomicBool::new(true);
        let r = train(&dome, &pts, &params(Method::Cssm, 50), fresh(&dome), &cancel, Duration::from_secs(1), &mut |_| {});
        assert_eq!(r.unwrap_err(), TrainError::Cancelled);
    }

    #[test]
    fn training_pulls_the_sphere_onto_the_ellipsoid_for_both_methods() {
        let dome = Dome::new(6);
        let pts = ellipsoid(3000, 3);
        for method in [Method::Cssm, Method::Ssom] {
            let t = train(&dome, &pts, &params(method, 6), fresh(&dome), &AtomicBool::new(false), Duration::from_secs(60), &mut |_| {}).unwrap();
            // Every weight should end near the ellipsoid x² + (y/0.8)² + (z/0.6)² = 1.
            let worst = t
                .weights
                .iter()
                .map(|w| (DVec3::new(w.x, w.y / 0.8, w.z / 0.6).length() - 1.0).abs())
                .fold(0.0, f64::max);
            assert!(worst < 0.15, "{method:?}: worst radial error {worst}");
            assert!(t.log_m.iter().all(|m| m.is_finite() && *m >= 0.0));
        }
    }

    #[test]
    fn snapshots_and_progress_arrive_on_schedule() {
        let dome = Dome::new(3);
        let pts = ellipsoid(500, 4);
        let mut pr = params(Method::Cssm, 6);
        pr.snapshot_every = 2;
        let (mut snaps, mut ends, mut progress) = (Vec::new(), 0, 0);
        let mut on = |ev: Event| match ev {
            Event::Snapshot { epoch, weights } => snaps.push((epoch, weights.len())),
            Event::EpochEnd(_) => ends += 1,
            Event::Progress(_) => progress += 1,
        };
        train(&dome, &pts, &pr, fresh(&dome), &AtomicBool::new(false), Duration::from_secs(60), &mut on).unwrap();
        assert_eq!(snaps, vec![(2, 92), (4, 92), (6, 92)]);
        assert_eq!(ends, 6);
        assert!(progress >= 6);
    }
}
