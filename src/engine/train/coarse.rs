//! Coarse to fine: the first epochs of the schedule on a coarser dome (issue 9, speed).
//!
//! While σ is wide, every step of the online SOM moves most neurons. In the default schedule
//! (σ 0.3 → 0.03) nine tenths of the training's work falls in its first half, where the dome's
//! fine spacing is not yet resolved: the neighbourhood spans many of its triangles. This
//! stage runs those epochs on a dome of lower frequency, with the same α and σ at every
//! fraction of the run, and carries its weights onto the full dome through the coarse
//! triangles ([`SphereLocator::carry`]). The full dome then trains on from that epoch with
//! the rest of the schedule.
//!
//! The coarse stage emits progress (as fractions of the whole run) and snapshots (carried onto
//! the full dome, so that every snapshot has the job's vertex count), but no checkpoints: it
//! takes seconds, and a job cut off during it starts again. The first checkpoint is the full
//! dome's at the end of the stage's last epoch, so a resumed job never needs the coarse dome.
//! `log M` starts again from 0 on the full dome: it is a property of each dome's own cells.

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::engine::cloud::normalize::Points;
use crate::engine::dome::locate::SphereLocator;
use crate::engine::dome::{self, Dome};
use crate::engine::train::{self, Checkpoint, Progress, TrainError, TrainParams};

/// The coarse stage: its dome's frequency and how many of the schedule's first epochs it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CoarseStage {
    pub frequency: u32,
    pub epochs: u32,
}

impl CoarseStage {
    /// The default schedule's stage for a job of frequency `f` and `epochs` epochs: the first
    /// three quarters of the epochs (σ 0.3 → 0.053 in the default schedule) on a dome of half
    /// the frequency, at most 8 (642 neurons); none where the frequency would be below 2 or
    /// the stage would run no epoch.
    pub fn for_job(f: u32, epochs: u32) -> Option<CoarseStage> {
        let stage = CoarseStage {
            frequency: (f / 2).min(MAX_FREQUENCY),
            epochs: epochs * 3 / 4,
        };
        (stage.frequency >= 2 && stage.epochs >= 1).then_some(stage)
    }
}

/// The default stage's coarsest dome is at most this fine: at f = 8 the stage's σ (down to
/// 0.053 rad) still spans a few of its cells, and its 642 neurons make a step cheap.
pub const MAX_FREQUENCY: u32 = 8;

/// A coarse epoch takes this share of a full epoch's steps.
pub const STEP_SHARE: usize = 4;

/// The coarse epochs' learning-rate factor and step budget per neuron: a quarter
/// ([`STEP_SHARE`]) of the steps a full epoch takes, at least one per coarse neuron, with α
/// scaled up by the ratio of the two so that each epoch moves the network as far in all
/// (Σα). With as many steps as a full epoch and α unchanged, the stage cost four times as
/// much and came out the same (issue 9's measurements on igea, spot, horse and armadillo,
/// f = 16 and 32); with fewer steps and α unchanged, the network moved less and was dragged
/// less far into protrusions.
///
/// The full epoch it is measured against is that of a dome twice as fine as the coarse one
/// (the job's own when it is no finer): the stage then trains the same as in a job of that
/// frequency, whatever the job's. At f = 32 a quarter of the job's own epoch gave the 642
/// coarse neurons 16 steps each per epoch, four times an f = 16 job's, for the same result.
fn coarse_budget(points: usize, fine: &Dome, coarse: &Dome, params: &TrainParams) -> (f64, u32) {
    let reference = dome::vertex_count(fine.frequency.min(2 * coarse.frequency));
    let full = train::epoch_steps(points, reference, params.steps_per_neuron);
    let wanted = (full / STEP_SHARE).max(1);
    let per_neuron = wanted.div_ceil(coarse.vertex_count()).max(1) as u32;
    let taken = train::epoch_steps(points, coarse.vertex_count(), per_neuron);
    (full as f64 / taken as f64, per_neuron)
}

/// What the stage tells its caller: progress over the whole run, and snapshots on the full
/// dome (normalized coordinates).
pub enum Event<'a> {
    Progress(Progress),
    Snapshot { epoch: u32, weights: &'a [DVec3] },
}

/// Runs the coarse stage on normalized points; returns the full dome's starting checkpoint
/// (epoch `stage.epochs`) and the steps taken.
pub fn run<P: Points + ?Sized>(
    stage: &CoarseStage,
    fine: &Dome,
    points: &P,
    params: &TrainParams,
    cancel: &AtomicBool,
    progress_interval: Duration,
    on_event: &mut dyn FnMut(Event),
) -> Result<(Checkpoint, u64), TrainError> {
    let coarse = Dome::new(stage.frequency);
    let locator = SphereLocator::new(&coarse.positions, &coarse.triangles);
    let split = stage.epochs as f64 / params.epochs as f64;
    let (alpha_mid, sigma_mid) = params.schedule(split);
    // α(t) = α0 (α1/α0)^t on [0, split] is α0 (α_mid/α0)^(t/split): the same curve, scaled
    // up by as much as the coarse epochs take fewer steps (`coarse_budget`).
    let (alpha_scale, steps_per_neuron) = coarse_budget(points.len(), fine, &coarse, params);
    let cparams = TrainParams {
        epochs: stage.epochs,
        alpha: (params.alpha.0 * alpha_scale, alpha_mid * alpha_scale),
        sigma: (params.sigma.0, sigma_mid),
        steps_per_neuron,
        ..params.clone()
    };
    let start = Checkpoint {
        epoch: 0,
        weights: coarse.positions.clone(),
        log_m: vec![0.0; coarse.vertex_count()],
    };
    let trained = train::train(
        &coarse,
        points,
        &cparams,
        start,
        cancel,
        progress_interval,
        &mut |ev| match ev {
            train::Event::Progress(mut p) => {
                p.epochs = params.epochs;
                p.fraction *= split;
                on_event(Event::Progress(p));
            }
            train::Event::Snapshot { epoch, weights } => {
                let carried = locator.carry(weights, fine);
                on_event(Event::Snapshot {
                    epoch,
                    weights: &carried,
                });
            }
            train::Event::EpochEnd(_) => {}
        },
    )?;
    let weights = locator.carry(&trained.weights, fine);
    Ok((
        Checkpoint {
            epoch: stage.epochs,
            weights,
            log_m: vec![0.0; fine.vertex_count()],
        },
        trained.steps,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_stage_takes_three_quarters_at_half_the_frequency_capped_and_skips_small_jobs() {
        let stage = |frequency, epochs| Some(CoarseStage { frequency, epochs });
        assert_eq!(CoarseStage::for_job(16, 80), stage(8, 60));
        assert_eq!(CoarseStage::for_job(32, 80), stage(8, 60));
        assert_eq!(CoarseStage::for_job(10, 20), stage(5, 15));
        assert_eq!(CoarseStage::for_job(5, 3), stage(2, 2));
        assert_eq!(CoarseStage::for_job(4, 2), stage(2, 1));
        assert_eq!(CoarseStage::for_job(3, 80), None);
        assert_eq!(CoarseStage::for_job(16, 1), None);
    }

    #[test]
    fn coarse_epochs_take_a_quarter_of_the_steps_with_alpha_raised_to_keep_the_sum() {
        let params = |spn| TrainParams {
            steps_per_neuron: spn,
            ..crate::engine::Params::sphere().train
        };
        let (f16, f8, f2) = (Dome::new(16), Dome::new(8), Dome::new(2));
        // 2562 and 642 vertices. Budget 4 per neuron: 10,248 steps a full epoch, a quarter is
        // 2,562, so 4 per coarse neuron (2,568 steps) and α × 10248/2568.
        let (scale, spn) = coarse_budget(50_000, &f16, &f8, &params(4));
        assert_eq!(spn, 4);
        assert!((scale - 10_248.0 / 2_568.0).abs() < 1e-12);
        // Every point each epoch (spn 0): 50,000 steps, a quarter is 12,500: 20 per neuron
        // (12,840 steps).
        let (scale, spn) = coarse_budget(50_000, &f16, &f8, &params(0));
        assert_eq!(spn, 20);
        assert!((scale - 50_000.0 / 12_840.0).abs() < 1e-12);
        // A finer job's coarse stage trains as an f = 16 job's does.
        let f32 = Dome::new(32);
        assert_eq!(
            coarse_budget(50_000, &f32, &f8, &params(4)),
            coarse_budget(50_000, &f16, &f8, &params(4))
        );
        // A cloud smaller than the coarse budget is visited whole in both: α unchanged.
        let (scale, spn) = coarse_budget(30, &f16, &f2, &params(4));
        assert_eq!((scale, spn), (1.0, 1));
    }

    #[test]
    fn carrying_a_coarse_dome_onto_a_finer_one_keeps_shared_vertices_and_stays_inside() {
        // Weights: the coarse dome on an ellipsoid. Fine vertices that are coarse vertices
        // keep their weights exactly; every other lies in the convex hull of its coarse
        // triangle's corners (non-negative coordinates summing to about 1).
        let coarse = Dome::new(4);
        let fine = Dome::new(8);
        let w: Vec<DVec3> = coarse
            .positions
            .iter()
            .map(|p| DVec3::new(2.0 * p.x, p.y, 0.5 * p.z))
            .collect();
        let carried = crate::engine::dome::locate::carry(&coarse, &w, &fine);
        assert_eq!(carried.len(), fine.vertex_count());
        let mut shared = 0;
        for (q, c) in fine.positions.iter().zip(&carried) {
            if let Some(i) = coarse
                .positions
                .iter()
                .position(|p| (*p - *q).length() < 1e-12)
            {
                assert!((*c - w[i]).length() < 1e-9, "shared vertex moved");
                shared += 1;
            }
            // On the ellipsoid x²/4 + y² + 4z² = 1 the chords lie inside: the value is ≤ 1.
            let e = c.x * c.x / 4.0 + c.y * c.y + 4.0 * c.z * c.z;
            assert!(
                e <= 1.0 + 1e-9 && e > 0.5,
                "carried point off the hull: {e}"
            );
        }
        assert_eq!(shared, coarse.vertex_count());
    }
}
