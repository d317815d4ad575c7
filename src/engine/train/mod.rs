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

pub mod coarse;
pub mod fan;
pub mod fastmath;
pub mod scmap;
pub mod sphere_bands;
pub mod step_measures;
pub mod winner;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use glam::DVec3;
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::engine::cloud::normalize::Points;
use crate::engine::dome::Dome;
use crate::engine::train::scmap::conformal_barycentric;
use crate::engine::train::sphere_bands::{SphereBands, LANES};
use crate::engine::train::step_measures::step_measures;
use crate::engine::train::winner::{Weights, WinnerIndex};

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
    /// Each epoch visits at most `steps_per_neuron · V` points (the tail of its shuffled
    /// order, [`epoch_visits`]; [`epoch_steps`]), so an epoch's cost follows the dome, not the cloud; 0 visits
    /// every point (the paper). Not serialized when 0, so stored params keep their shape.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub steps_per_neuron: u32,
}

fn is_zero(x: &u32) -> bool {
    *x == 0
}

/// The steps of one epoch: every point, or at most `steps_per_neuron · neurons` of them.
pub fn epoch_steps(points: usize, neurons: usize, steps_per_neuron: u32) -> usize {
    match steps_per_neuron {
        0 => points,
        k => points.min((k as usize).saturating_mul(neurons)),
    }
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
    epoch_visits(n, seed, epoch, n)
}

/// The `steps` points visited in epoch `epoch`: the last `steps` entries of
/// [`epoch_order`]`(n, seed, epoch)`, in the same order. Fisher–Yates fixes the permutation
/// from its end, so only those `steps` draws are made: an epoch's cost follows `steps`, and
/// with `steps ≥ n` it is the whole permutation, bit for bit.
pub fn epoch_visits(n: usize, seed: u64, epoch: u32, steps: usize) -> Vec<u32> {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..12].copy_from_slice(&epoch.to_le_bytes());
    key[12..16].copy_from_slice(b"cssm");
    let mut rng = ChaCha8Rng::from_seed(key);
    let mut order: Vec<u32> = (0..n as u32).collect();
    let first = n.saturating_sub(steps).max(1);
    for i in (first..n).rev() {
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
    order.drain(..n.saturating_sub(steps));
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

/// One block of [`LANES`] neuron slots in structure-of-arrays form: the fixed positions `n`,
/// the weights `w` and the winner index's positions at its last rebuild `p` (for the drift
/// bound), each as `[x, y, z]` lanes. Blocks are what the update loop vectorizes over.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct Block {
    n: [[f64; LANES]; 3],
    w: [[f64; LANES]; 3],
    p: [[f64; LANES]; 3],
}

/// The neurons in the slot order of [`SphereBands`] (latitude bands, then longitude), so that
/// a neighbourhood is a few contiguous block ranges. Slots past `len` pad the last block:
/// their positions are NaN, so the update's cap test never selects them.
struct Net<'a> {
    blocks: Vec<Block>,
    /// Slot → dome index.
    order: &'a [u32],
    len: usize,
}

impl<'a> Net<'a> {
    fn new(bands: &'a SphereBands, positions: &[DVec3], weights: &[DVec3]) -> Net<'a> {
        let order = bands.order();
        let empty = [[0.0; LANES]; 3];
        let mut blocks = vec![
            Block {
                n: [[f64::NAN; LANES]; 3],
                w: empty,
                p: empty
            };
            bands.padded_len() / LANES
        ];
        for (s, &i) in order.iter().enumerate() {
            let (b, l) = (&mut blocks[s / LANES], s % LANES);
            let (n, w) = (positions[i as usize], weights[i as usize]);
            for k in 0..3 {
                b.n[k][l] = n[k];
                b.w[k][l] = w[k];
                b.p[k][l] = w[k];
            }
        }
        Net {
            blocks,
            order,
            len: order.len(),
        }
    }

    #[inline]
    fn position(&self, s: usize) -> DVec3 {
        let (b, l) = (&self.blocks[s / LANES], s % LANES);
        DVec3::new(b.n[0][l], b.n[1][l], b.n[2][l])
    }

    /// After a rebuild of the winner index: `p = w`.
    fn rebuilt(&mut self) {
        for b in &mut self.blocks {
            b.p = b.w;
        }
    }

    /// The weights in the dome's vertex order.
    fn dome_order(&self) -> Vec<DVec3> {
        let mut out = vec![DVec3::ZERO; self.len];
        for (s, &i) in self.order.iter().enumerate() {
            out[i as usize] = self.get(s);
        }
        out
    }
}

impl Weights for Net<'_> {
    #[inline]
    fn count(&self) -> usize {
        self.len
    }
    #[inline]
    fn get(&self, s: usize) -> DVec3 {
        let (b, l) = (&self.blocks[s / LANES], s % LANES);
        DVec3::new(b.w[0][l], b.w[1][l], b.w[2][l])
    }
    /// Ties go to the lowest *dome* index, as in the brute-force search over dome order.
    #[inline]
    fn tie_key(&self, s: usize) -> u32 {
        self.order[s]
    }
}

/// The per-step constants of the update.
#[derive(Debug, Clone, Copy)]
struct Update {
    r: [f64; 3],
    x: [f64; 3],
    alpha: f64,
    inv_two_s2: f64,
    cos_max: f64,
    cutoff: f64,
}

/// The `acos` and `exp` the update uses: [`Fast`] in production; the tests also run [`Std`]
/// to show that the vectorized loop is otherwise bit-identical to the plain one.
/// The `const` parameters say which inputs matter (see [`fastmath::acos_in`] and
/// [`fastmath::exp_in`]); implementations must be exact there and may be anything elsewhere.
trait Kernels {
    fn acos<const D: u8>(x: f64) -> f64;
    fn exp<const SUBNORMAL: bool>(x: f64) -> f64;
}

/// [`fastmath`]: vectorizable, within 2 ulp of `std`.
struct Fast;

impl Kernels for Fast {
    #[inline(always)]
    fn acos<const D: u8>(x: f64) -> f64 {
        fastmath::acos_in::<D>(x)
    }
    #[inline(always)]
    fn exp<const SUBNORMAL: bool>(x: f64) -> f64 {
        fastmath::exp_in::<SUBNORMAL>(x)
    }
}

/// The update of SPEC §3.5 on whole blocks; returns the largest squared drift `‖w_i − p_i‖²`
/// among the updated neurons (0 if none). Branch-free, so LLVM vectorizes the lane loop: a
/// neuron outside the cap or below the cut-off gets its old weight back by a select (adding
/// `α·0` would turn a `−0.0` component into `+0.0`; the select keeps every bit). Each neuron's
/// update depends only on its own lanes, so neither the block ranges nor their order change
/// the result.
///
/// `D` is the [`fastmath::domain`] that holds every cap neuron's `n·r` (`≥ cos_max`), and
/// `SUBNORMAL` whether `h` values below `e^−708` can pass the cut-off; lanes outside the cap
/// may get meaningless `h` from the narrower kernels, and the cap test discards them.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // one lane index into nine arrays
fn update_blocks<K: Kernels, const D: u8, const SUBNORMAL: bool>(
    blocks: &mut [Block],
    u: &Update,
) -> f64 {
    let mut drift = [0.0f64; LANES];
    for b in blocks.iter_mut() {
        for l in 0..LANES {
            // Same operations, in the same order, as `n.dot(r)`, `acos`, `exp(−d d / 2σ²)` and
            // `w += (x − w)(α h)` on `DVec3`s.
            let c = (b.n[0][l] * u.r[0] + b.n[1][l] * u.r[1]) + b.n[2][l] * u.r[2];
            let d = K::acos::<D>(c.clamp(-1.0, 1.0));
            let h = K::exp::<SUBNORMAL>(-d * d * u.inv_two_s2);
            let hit = c >= u.cos_max && h >= u.cutoff;
            let g = u.alpha * h;
            let mut d2 = 0.0;
            for k in 0..3 {
                let w = b.w[k][l];
                let moved = w + (u.x[k] - w) * g;
                let w = if hit { moved } else { w };
                b.w[k][l] = w;
                let e = w - b.p[k][l];
                d2 += e * e;
            }
            drift[l] = if hit && d2 > drift[l] { d2 } else { drift[l] };
        }
    }
    drift
        .into_iter()
        .fold(0.0, |m, d| if d > m { d } else { m })
}

type UpdateFn = fn(&mut [Block], &Update) -> f64;

/// [`update_blocks`] for each `acos` domain (index [`fastmath::domain`]) and subnormal need
/// (index 0: no, 1: yes).
type UpdateTable = [[UpdateFn; 2]; 3];

/// Instantiates [`update_blocks`] for every domain and subnormal choice under one set of
/// target features (`$unsafe` is empty for the portable build).
macro_rules! update_table {
    ($name:ident, $($feature:literal)?) => {
        $(#[target_feature(enable = $feature)])?
        fn $name<K: Kernels, const D: u8, const SUBNORMAL: bool>(blocks: &mut [Block], u: &Update) -> f64 {
            update_blocks::<K, D, SUBNORMAL>(blocks, u)
        }
    };
}

#[cfg(target_arch = "x86_64")]
update_table!(update_avx512, "avx512f,avx2,fma");
#[cfg(target_arch = "x86_64")]
update_table!(update_avx2, "avx2,fma");
update_table!(update_portable,);

macro_rules! table {
    ($f:ident, $k:ty, $wrap:ident) => {
        [
            [
                $wrap!($f::<$k, { fastmath::domain::ALL }, false>),
                $wrap!($f::<$k, { fastmath::domain::ALL }, true>),
            ],
            [
                $wrap!($f::<$k, { fastmath::domain::ABOVE_MINUS_HALF }, false>),
                $wrap!($f::<$k, { fastmath::domain::ABOVE_MINUS_HALF }, true>),
            ],
            [
                $wrap!($f::<$k, { fastmath::domain::ABOVE_HALF }, false>),
                $wrap!($f::<$k, { fastmath::domain::ABOVE_HALF }, true>),
            ],
        ]
    };
}

macro_rules! safe {
    ($f:expr) => {
        $f as UpdateFn
    };
}

#[cfg(target_arch = "x86_64")]
macro_rules! checked {
    // SAFETY: only used after the CPU was found to have the function's target features.
    ($f:expr) => {
        (|b: &mut [Block], u: &Update| unsafe { $f(b, u) }) as UpdateFn
    };
}

/// Which instruction set the update runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Simd {
    Portable,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Simd {
    /// The best this CPU has; `CSSM_SIMD=avx2|portable` forces a lesser one, for comparisons.
    fn detect() -> Simd {
        let forced = std::env::var("CSSM_SIMD").ok();
        #[cfg(target_arch = "x86_64")]
        {
            let fma = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
            match forced.as_deref() {
                Some("portable") => {}
                Some("avx2") if fma => return Simd::Avx2,
                _ if fma && is_x86_feature_detected!("avx512f") => return Simd::Avx512,
                _ if fma => return Simd::Avx2,
                _ => {}
            }
        }
        let _ = forced;
        Simd::Portable
    }

    /// The update variants for this instruction set. All give bit-identical results (the
    /// kernels use explicit `mul_add`), so the choice changes speed only.
    fn table<K: Kernels>(self) -> UpdateTable {
        match self {
            Simd::Portable => table!(update_portable, K, safe),
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => table!(update_avx2, K, checked),
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => table!(update_avx512, K, checked),
        }
    }
}

/// The narrowest `acos` domain that holds every `c ≥ cos_max`, and whether `h` may need to
/// be subnormal to pass the cut-off.
#[inline]
fn pick(table: &UpdateTable, cos_max: f64, cutoff: f64) -> UpdateFn {
    let d = if cos_max > 0.5 {
        fastmath::domain::ABOVE_HALF
    } else if cos_max >= -0.5 {
        fastmath::domain::ABOVE_MINUS_HALF
    } else {
        fastmath::domain::ALL
    };
    // exp_in::<false> is exact down to e^−708 and returns e^−708 ≈ 3e-308 below it.
    table[d as usize][usize::from(cutoff < 1e-300)]
}

/// Runs the online stage on a normalized cloud (a slice, or a [`crate::engine::cloud::normalize::NormalizedCloud`]).
///
/// `start` is either the initial weights (normalized; the sphere `n_i` when training from
/// scratch, another job's weights when morphing) with epoch 0, or a checkpoint to resume.
/// The cancel flag is polled every 1024 steps.
pub fn train<P: Points + ?Sized>(
    dome: &Dome,
    points: &P,
    params: &TrainParams,
    start: Checkpoint,
    cancel: &AtomicBool,
    progress_interval: Duration,
    on_event: &mut dyn FnMut(Event),
) -> Result<Trained, TrainError> {
    train_with::<Fast>(
        dome,
        points,
        params,
        start,
        cancel,
        progress_interval,
        on_event,
    )
}

fn train_with<K: Kernels>(
    dome: &Dome,
    points: &(impl Points + ?Sized),
    params: &TrainParams,
    start: Checkpoint,
    cancel: &AtomicBool,
    progress_interval: Duration,
    on_event: &mut dyn FnMut(Event),
) -> Result<Trained, TrainError> {
    let v = dome.vertex_count();
    if start.weights.len() != v || start.log_m.len() != v {
        return Err(TrainError::InitMismatch {
            got: start.weights.len(),
            want: v,
        });
    }
    if points.is_empty() {
        return Err(TrainError::EmptyCloud);
    }
    let began = Instant::now();
    let bands = SphereBands::new(&dome.positions);
    let (order, slot_of) = (bands.order(), bands.slot_of());
    // The winners' rings in slot numbers, in the dome's fan order (CSR).
    let mut ring_start = Vec::with_capacity(v + 1);
    let mut rings = Vec::with_capacity(6 * v);
    ring_start.push(0u32);
    for &i in order {
        rings.extend(dome.ring[i as usize].iter().map(|&j| slot_of[j as usize]));
        ring_start.push(rings.len() as u32);
    }
    let Checkpoint {
        epoch: first_epoch,
        weights,
        mut log_m,
    } = start;
    let mut net = Net::new(&bands, &dome.positions, &weights);
    drop(weights);
    let mut index = WinnerIndex::new_in(&net);
    let updates = Simd::detect().table::<K>();
    // cutoff_radius(σ) = σ · √(−2 ln cutoff), with the square root taken once.
    let radius_factor =
        (params.cutoff > 0.0 && params.cutoff < 1.0).then(|| (-2.0 * params.cutoff.ln()).sqrt());
    let mut ranges = Vec::new();
    let p = epoch_steps(points.len(), v, params.steps_per_neuron) as u64;
    let total = (params.epochs as u64 * p).max(1) as f64;
    let mut last_report = Instant::now();
    let mut steps = 0u64;
    let (mut alpha, mut sigma) = params.schedule(first_epoch as f64 * p as f64 / total);

    for epoch in first_epoch..params.epochs {
        let order = epoch_visits(points.len(), params.seed, epoch, p as usize);
        let mut dist_sum = 0.0;
        for (s, &pi) in order.iter().enumerate() {
            let t = epoch as u64 * p + s as u64;
            (alpha, sigma) = params.schedule(t as f64 / total);
            let x = points.point(pi as usize);
            let c = index.winner_in(&net, x);
            let wc = net.get(c);
            dist_sum += (x - wc).length();

            // The fan triangle serves both the reference vector and log M (SPEC §5).
            let ring = &rings[ring_start[c] as usize..ring_start[c + 1] as usize];
            let choice = fan::choose_in(ring, c, &net, x);
            let [_, j, k] = choice.tri.map(|i| i as usize);
            let x_rel = x - wc;
            let (wj, wk) = (net.get(j), net.get(k));
            log_m[net.order[j] as usize] += step_measures(x_rel, wj - wc, alpha, sigma).ln_k;
            log_m[net.order[k] as usize] += step_measures(x_rel, wk - wc, alpha, sigma).ln_k;

            let nc = net.position(c);
            let r = match params.method {
                Method::Cssm if choice.inside => {
                    let b = match params.mapping {
                        Mapping::Conformal => conformal_barycentric(wc, wj, wk, choice.bary),
                        Mapping::Barycentric => choice.bary,
                    };
                    (nc * b[0] + net.position(j) * b[1] + net.position(k) * b[2])
                        .try_normalize()
                        .unwrap_or(nc)
                }
                _ => nc,
            };

            let u = Update {
                r: r.to_array(),
                x: x.to_array(),
                alpha,
                inv_two_s2: 1.0 / (2.0 * sigma * sigma),
                cos_max: radius_factor
                    .map_or(std::f64::consts::PI, |k| sigma * k)
                    .min(std::f64::consts::PI)
                    .cos(),
                cutoff: params.cutoff,
            };
            bands.ranges(r, u.cos_max, &mut ranges);
            let update = pick(&updates, u.cos_max, u.cutoff);
            // One thread: splitting large neighbourhoods over two with rayon::join was tried and
            // made the epoch up to twice as slow on the shared two-core machine (the join
            // waits whenever the other thread is descheduled).
            let drift2 = ranges.iter().fold(0.0f64, |m, &(b0, b1)| {
                m.max(update(&mut net.blocks[b0 as usize..b1 as usize], &u))
            });
            index.note_drift2(drift2);
            if index.maintain_in(&net) {
                net.rebuilt();
            }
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
        let weights = net.dome_order();
        if params.snapshot_every > 0 && done % params.snapshot_every == 0 {
            on_event(Event::Snapshot {
                epoch: done,
                weights: &weights,
            });
        }
        let ck = Checkpoint {
            epoch: done,
            weights,
            log_m,
        };
        on_event(Event::EpochEnd(&ck));
        log_m = ck.log_m;
    }
    Ok(Trained {
        weights: net.dome_order(),
        log_m,
        final_alpha: alpha,
        final_sigma: sigma,
        steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ellipsoid(n: usize, seed: u64) -> Vec<DVec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let u =
                |r: &mut ChaCha8Rng| (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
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
            steps_per_neuron: 0,
        }
    }

    fn fresh(d: &Dome) -> Checkpoint {
        Checkpoint {
            epoch: 0,
            weights: d.positions.clone(),
            log_m: vec![0.0; d.vertex_count()],
        }
    }

    /// `std`'s `acos` and `exp`: with these, [`train_with`] must equal [`reference_train`] bit
    /// for bit.
    struct Std;

    impl Kernels for Std {
        fn acos<const D: u8>(x: f64) -> f64 {
            x.acos()
        }
        fn exp<const SUBNORMAL: bool>(x: f64) -> f64 {
            x.exp()
        }
    }

    /// SPEC §3 in the plainest form: weights in dome order, brute-force winner, every neuron
    /// tested against the cap, `std` math. (The same loop as the crate's first version, with
    /// its grid indexes replaced by the brute-force searches they are tested against.)
    fn reference_train(
        dome: &Dome,
        points: &[DVec3],
        params: &TrainParams,
        start: Checkpoint,
    ) -> (Vec<DVec3>, Vec<f64>) {
        let n = &dome.positions;
        let Checkpoint {
            epoch: first_epoch,
            mut weights,
            mut log_m,
        } = start;
        let n_points = points.len();
        let p = match params.steps_per_neuron {
            0 => n_points,
            k => n_points.min(k as usize * n.len()),
        } as u64;
        let total = (params.epochs as u64 * p).max(1) as f64;
        for epoch in first_epoch..params.epochs {
            let order = reference_order(n_points, params.seed, epoch);
            for (s, &pi) in order[n_points - p as usize..].iter().enumerate() {
                let t = epoch as u64 * p + s as u64;
                let (alpha, sigma) = params.schedule(t as f64 / total);
                let x = points[pi as usize];
                let c = crate::engine::train::winner::brute_force_winner(&weights, x);
                let wc = weights[c];
                let choice = fan::choose(dome, &weights, c, x);
                let [_, j, k] = choice.tri.map(|i| i as usize);
                let x_rel = x - wc;
                log_m[j] += step_measures(x_rel, weights[j] - wc, alpha, sigma).ln_k;
                log_m[k] += step_measures(x_rel, weights[k] - wc, alpha, sigma).ln_k;
                let r = match params.method {
                    Method::Cssm if choice.inside => {
                        let b = match params.mapping {
                            Mapping::Conformal => {
                                conformal_barycentric(wc, weights[j], weights[k], choice.bary)
                            }
                            Mapping::Barycentric => choice.bary,
                        };
                        (n[c] * b[0] + n[j] * b[1] + n[k] * b[2])
                            .try_normalize()
                            .unwrap_or(n[c])
                    }
                    _ => n[c],
                };
                let inv_two_s2 = 1.0 / (2.0 * sigma * sigma);
                let cos_max = cutoff_radius(sigma, params.cutoff)
                    .min(std::f64::consts::PI)
                    .cos();
                for i in 0..n.len() {
                    let cos_d = n[i].dot(r);
                    if cos_d >= cos_max {
                        let d = cos_d.clamp(-1.0, 1.0).acos();
                        let h = (-d * d * inv_two_s2).exp();
                        if h >= params.cutoff {
                            let w = &mut weights[i];
                            *w += (x - *w) * (alpha * h);
                        }
                    }
                }
            }
        }
        (weights, log_m)
    }

    fn run<K: Kernels>(dome: &Dome, pts: &[DVec3], pr: &TrainParams, start: Checkpoint) -> Trained {
        train_with::<K>(
            dome,
            pts,
            pr,
            start,
            &AtomicBool::new(false),
            Duration::from_secs(60),
            &mut |_| {},
        )
        .unwrap()
    }

    /// The block layout, band ranges, selects and winner index change nothing but speed.
    #[test]
    fn vectorized_loop_with_std_math_is_bit_identical_to_the_reference() {
        let dome = Dome::new(5);
        let pts = ellipsoid(1500, 11);
        let mut cases = Vec::new();
        for (method, mapping) in [
            (Method::Cssm, Mapping::Conformal),
            (Method::Cssm, Mapping::Barycentric),
            (Method::Ssom, Mapping::Conformal),
        ] {
            let mut pr = params(method, 3);
            pr.mapping = mapping;
            cases.push(pr);
        }
        let mut wide = params(Method::Cssm, 2);
        wide.cutoff = 0.0;
        wide.sigma = (1.5, 0.02);
        cases.push(wide);
        let mut narrow = params(Method::Cssm, 2);
        narrow.cutoff = 1e-3;
        narrow.sigma = (0.2, 0.01);
        cases.push(narrow);
        // A step budget below the cloud (2 · 252 of 1500 points per epoch).
        let mut budget = params(Method::Cssm, 3);
        budget.steps_per_neuron = 2;
        cases.push(budget);
        for pr in &cases {
            let (rw, rm) = reference_train(&dome, &pts, pr, fresh(&dome));
            let got = run::<Std>(&dome, &pts, pr, fresh(&dome));
            assert!(got.weights == rw && got.log_m == rm, "{pr:?}");
            assert!(got
                .weights
                .iter()
                .zip(&rw)
                .all(|(a, b)| a.to_array().map(f64::to_bits) == b.to_array().map(f64::to_bits)));
            // Morphing start and resuming mid-run go through the same conversions.
            let morph = Checkpoint {
                epoch: 1,
                weights: rw.iter().map(|w| *w * 0.9).collect(),
                log_m: rm.clone(),
            };
            let (mw, mm) = reference_train(&dome, &pts, pr, morph.clone());
            let got = run::<Std>(&dome, &pts, pr, morph);
            assert!(got.weights == mw && got.log_m == mm, "resumed {pr:?}");
        }
    }

    /// With the fast kernels the result moves only by their few-ulp differences, amplified a
    /// little by the training's own dynamics (a winner may flip on a near tie).
    #[test]
    fn fast_math_stays_close_to_the_reference() {
        let dome = Dome::new(6);
        let pts = ellipsoid(2000, 12);
        let pr = params(Method::Cssm, 3);
        let (rw, _) = reference_train(&dome, &pts, &pr, fresh(&dome));
        let got = run::<Fast>(&dome, &pts, &pr, fresh(&dome));
        let worst = got
            .weights
            .iter()
            .zip(&rw)
            .map(|(a, b)| (*a - *b).length())
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "largest weight difference {worst}");
    }

    /// Every instruction-set variant of the update gives the same bits.
    #[test]
    fn update_variants_are_bit_identical() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut u01 = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let mut blocks = Vec::new();
        for _ in 0..64 {
            let mut b = Block {
                n: [[0.0; LANES]; 3],
                w: [[0.0; LANES]; 3],
                p: [[0.0; LANES]; 3],
            };
            for l in 0..LANES {
                let n = DVec3::new(u01() - 0.5, u01() - 0.5, u01() - 0.5).normalize();
                for k in 0..3 {
                    b.n[k][l] = n[k];
                    b.w[k][l] = n[k] * (0.5 + u01());
                    b.p[k][l] = b.w[k][l] + (u01() - 0.5) * 1e-3;
                }
            }
            blocks.push(b);
        }
        blocks[3].n[0][2] = f64::NAN;
        blocks[4].w[1][5] = -0.0;
        let bits = |bs: &[Block]| {
            bs.iter()
                .flat_map(|b| {
                    b.w.iter()
                        .flatten()
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>()
                })
                .collect::<Vec<_>>()
        };
        let mut simds = vec![Simd::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                simds.push(Simd::Avx2);
                if is_x86_feature_detected!("avx512f") {
                    simds.push(Simd::Avx512);
                }
            }
        }
        let general = Simd::Portable.table::<Fast>()[fastmath::domain::ALL as usize][1];
        let mut outside = 0;
        for cos_max in [-0.9, -0.5, -0.2, 0.5, 0.5000001, 0.7, 0.99] {
            for cutoff in [1e-6, 1e-300, 0.0] {
                let u = Update {
                    r: DVec3::new(0.3, -0.5, 0.8).normalize().to_array(),
                    x: [0.2, -0.4, 0.7],
                    alpha: 0.3,
                    inv_two_s2: 1.0 / (2.0 * 0.6 * 0.6),
                    cos_max,
                    cutoff,
                };
                let mut want = blocks.clone();
                let d_want = general(&mut want, &u);
                assert!(d_want > 0.0);
                // A −0.0 outside the cap stays −0.0; the NaN slot's weight is untouched.
                let (n, r) = (
                    DVec3::new(blocks[4].n[0][5], blocks[4].n[1][5], blocks[4].n[2][5]),
                    DVec3::from_array(u.r),
                );
                if n.dot(r) < cos_max {
                    outside += 1;
                    assert_eq!(want[4].w[1][5].to_bits(), (-0.0f64).to_bits());
                }
                assert_eq!(
                    want[3].w.map(|k| k[2].to_bits()),
                    blocks[3].w.map(|k| k[2].to_bits())
                );
                for &simd in &simds {
                    let mut got = blocks.clone();
                    let d = pick(&simd.table::<Fast>(), cos_max, cutoff)(&mut got, &u);
                    assert_eq!(d.to_bits(), d_want.to_bits(), "{simd:?} {cos_max} {cutoff}");
                    assert_eq!(bits(&got), bits(&want), "{simd:?} {cos_max} {cutoff}");
                }
                // std math: close, not identical.
                let mut got = blocks.clone();
                let d = pick(&Simd::Portable.table::<Std>(), cos_max, cutoff)(&mut got, &u);
                assert!((d - d_want).abs() <= 1e-12 * d_want);
            }
        }
        assert!(outside > 0);
    }

    /// The whole Fisher–Yates shuffle, as the crate first wrote it.
    fn reference_order(n: usize, seed: u64, epoch: u32) -> Vec<u32> {
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..12].copy_from_slice(&epoch.to_le_bytes());
        key[12..16].copy_from_slice(b"cssm");
        let mut rng = ChaCha8Rng::from_seed(key);
        let mut order: Vec<u32> = (0..n as u32).collect();
        for i in (1..n).rev() {
            let bound = (i + 1) as u64;
            let j = loop {
                let m = (rng.next_u64() as u128) * (bound as u128);
                if (m as u64) >= bound.wrapping_neg() % bound {
                    break (m >> 64) as usize;
                }
            };
            order.swap(i, j);
        }
        order
    }

    #[test]
    fn an_epochs_visits_are_the_tail_of_the_whole_shuffle() {
        for (n, seed, epoch) in [(0, 0, 0), (1, 3, 0), (2, 1, 5), (1000, 1, 0), (4097, 9, 3)] {
            let whole = reference_order(n, seed, epoch);
            assert_eq!(epoch_order(n, seed, epoch), whole);
            for steps in [0, 1, 2, n / 3, n.saturating_sub(1), n, n + 7] {
                let tail = &whole[n - steps.min(n)..];
                assert_eq!(
                    epoch_visits(n, seed, epoch, steps),
                    tail,
                    "n {n} steps {steps}"
                );
            }
        }
        assert_eq!(epoch_steps(50_000, 2562, 0), 50_000);
        assert_eq!(epoch_steps(50_000, 2562, 20), 50_000);
        assert_eq!(epoch_steps(1_000_000, 2562, 20), 51_240);
        assert_eq!(epoch_steps(10, 2562, u32::MAX), 10);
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
        let a = train(
            &dome,
            &pts,
            &pr,
            fresh(&dome),
            &never,
            Duration::from_secs(60),
            &mut on,
        )
        .unwrap();
        let b = train(
            &dome,
            &pts,
            &pr,
            fresh(&dome),
            &never,
            Duration::from_secs(60),
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(a.weights, b.weights);
        assert_eq!(a.log_m, b.log_m);
        assert_eq!(cks.len(), 4);
        assert_eq!(cks[1].epoch, 2);
        // Resume from the epoch-2 checkpoint: the rest of the run is bit-identical.
        let resumed = train(
            &dome,
            &pts,
            &pr,
            cks[1].clone(),
            &never,
            Duration::from_secs(60),
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(resumed.weights, a.weights);
        assert_eq!(resumed.log_m, a.log_m);
        // A different seed gives a different result.
        let mut other = pr.clone();
        other.seed += 1;
        let c = train(
            &dome,
            &pts,
            &other,
            fresh(&dome),
            &never,
            Duration::from_secs(60),
            &mut |_| {},
        )
        .unwrap();
        assert_ne!(c.weights, a.weights);
    }

    #[test]
    fn cancel_flag_stops_training_promptly() {
        let dome = Dome::new(8);
        let pts = ellipsoid(5000, 2);
        let cancel = AtomicBool::new(true);
        let r = train(
            &dome,
            &pts,
            &params(Method::Cssm, 50),
            fresh(&dome),
            &cancel,
            Duration::from_secs(1),
            &mut |_| {},
        );
        assert_eq!(r.unwrap_err(), TrainError::Cancelled);
    }

    #[test]
    fn training_pulls_the_sphere_onto_the_ellipsoid_for_both_methods() {
        let dome = Dome::new(6);
        let pts = ellipsoid(3000, 3);
        for method in [Method::Cssm, Method::Ssom] {
            let t = train(
                &dome,
                &pts,
                &params(method, 6),
                fresh(&dome),
                &AtomicBool::new(false),
                Duration::from_secs(60),
                &mut |_| {},
            )
            .unwrap();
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
        train(
            &dome,
            &pts,
            &pr,
            fresh(&dome),
            &AtomicBool::new(false),
            Duration::from_secs(60),
            &mut on,
        )
        .unwrap();
        assert_eq!(snaps, vec![(2, 92), (4, 92), (6, 92)]);
        assert_eq!(ends, 6);
        assert!(progress >= 6);
    }
}
