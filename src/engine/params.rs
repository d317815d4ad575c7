//! What a job asks of the engine: [`Params`] (every stage's parameters), the named
//! [`Preset`]s, the [`Overrides`] a CLI invocation or a request makes to a preset, and
//! [`validate`], the one check both the CLI and the service run before queueing work.

use serde::{Deserialize, Serialize};

use crate::engine::dome;
use crate::engine::refine::RefineParams;
use crate::engine::remesh::RemeshParams;
use crate::engine::train::coarse::CoarseStage;
use crate::engine::train::{Mapping, Method, TrainError, TrainParams};
use crate::engine::wrap::WrapParams;

/// Everything a reconstruction job asks for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Params {
    pub frequency: u32,
    pub train: TrainParams,
    pub refine: RefineParams,
    /// The wrapping stage ([`wrap`](crate::engine::wrap)) that starts the dome on the surface; `None` starts from
    /// the sphere (the paper, and jobs stored before the stage existed). Not serialized when
    /// absent, so jobs' `params` stay as `openapi.yaml` documents them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wrap: Option<WrapParams>,
    /// Compute the mesh's own conformal sphere map after the mesh is final
    /// ([`conformal_map`](crate::engine::conformal_map)). Not serialized when on (the default),
    /// so jobs' stored `params` keep their shape.
    #[serde(default = "yes", skip_serializing_if = "is_yes")]
    pub conformal_map: bool,
    /// Coarse to fine ([`coarse`](crate::engine::train::coarse)): the schedule's first epochs on a coarser
    /// dome, when training starts from the sphere. Not serialized when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coarse: Option<CoarseStage>,
    /// The remeshing stage ([`remesh`](crate::engine::remesh)): the refined dome remeshed with
    /// free connectivity, its sphere map carried along. `None` keeps the dome as the mesh
    /// (the paper presets; jobs stored before the stage existed). Not serialized when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remesh: Option<RemeshParams>,
}

fn yes() -> bool {
    true
}

fn is_yes(b: &bool) -> bool {
    *b
}

/// The default schedule's step budget over the whole run: 320 points per neuron, so an epoch
/// of the 80-epoch default visits at most 4 points per neuron (10,248 at f = 16, 40,968 at
/// f = 32) and a cloud of a million points costs about what a 50k cloud does. A job with
/// fewer epochs takes more steps in each ([`default_steps_per_neuron`]): 20 at 16 epochs, as
/// the default had at every length before the coarse-to-fine stage came in. With that stage,
/// 4 per epoch at 80 epochs gave the same fit, angles and distances to the true surfaces of
/// igea, spot, horse and armadillo as 20 (issue 9), in a fifth of the fine epochs' time.
pub const DEFAULT_RUN_STEPS_PER_NEURON: u32 = 320;

/// The default's budget per epoch for a run of `epochs` epochs.
pub fn default_steps_per_neuron(epochs: u32) -> u32 {
    DEFAULT_RUN_STEPS_PER_NEURON.div_ceil(epochs.max(1))
}

/// Named parameter sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The paper's Venus run exactly: f = 16, 80 epochs, α 0.01→0.001, σ 0.3→0.1, no refine stage.
    Paper,
    /// The project's default (see README "Default schedule").
    Default,
}

impl Params {
    pub fn preset(p: Preset) -> Params {
        let paper_train = TrainParams {
            method: Method::Cssm,
            mapping: Mapping::Conformal,
            epochs: 80,
            alpha: (0.01, 0.001),
            sigma: (0.3, 0.1),
            seed: 0,
            cutoff: 1e-6,
            snapshot_every: 0,
            steps_per_neuron: 0,
        };
        match p {
            Preset::Paper => Params {
                frequency: 16,
                train: paper_train,
                refine: RefineParams::OFF,
                wrap: None,
                conformal_map: true,
                coarse: None,
                remesh: None,
            },
            // The wrapping stage, then the refine stage; where the stage declines, the
            // sphere schedule ([`Params::sphere`]).
            Preset::Default => Params::wrapped(16),
        }
    }
}

impl Params {
    /// The default's schedule from the sphere, without the wrapping stage: what the default
    /// preset runs where that stage declines (the cloud's surface is not a closed genus-0
    /// solid, or its map folds) and where a request changes the training schedule
    /// ([`Overrides::resolve`]).
    pub fn sphere() -> Params {
        let paper_train = Params::preset(Preset::Paper).train;
        // The paper's schedule down to a final σ of 0.03 rad (below the dome's spacing,
        // as in the paper's hole, noise and mixed-cloud runs), its first three quarters on
        // a coarser dome (coarse to fine), a step budget per neuron, then the refine stage.
        Params {
            frequency: 16,
            train: TrainParams {
                sigma: (0.3, 0.03),
                steps_per_neuron: default_steps_per_neuron(80),
                ..paper_train
            },
            refine: RefineParams::DEFAULT,
            wrap: None,
            conformal_map: true,
            coarse: CoarseStage::for_job(16, 80),
            remesh: None,
        }
    }

    /// [`Params::sphere`] at frequency `frequency`, its coarse stage and step budget refitted
    /// to that size ([`Params::refit_to_size`]).
    pub fn sphere_at(frequency: u32) -> Params {
        Params {
            frequency,
            ..Params::sphere()
        }
        .refitted()
    }

    /// The default preset at frequency `frequency`: the wrapping stage ([`wrap`](crate::engine::wrap)) puts the
    /// dome on the cloud's own closed surface, then a short, local CSSM that leaves it there
    /// and a shrink-wrapping fit (vertices also pulled along their normals onto the data,
    /// folded edges left in place: relaxing them pulls the limbs' tips in). On limbed shapes
    /// it removes the webs between limbs and reaches most of their length, with better
    /// angles than the sphere schedule (horse at f = 16: the worst distance to the ground
    /// truth 3.5% of the diagonal against 16%, 6% of the angles below 30° against 13%); its
    /// mean distance on the horse is worse (its legs get few vertices) and it leaves a few
    /// dozen folded edges on thin limbs. Where the stage declines (a hole in the scan makes
    /// the lattice solid a shell; genus ≠ 0; a folded map) the job runs [`Params::sphere`].
    pub fn wrapped(frequency: u32) -> Params {
        let mut p = Params::sphere();
        p.frequency = frequency;
        p.wrap = Some(WrapParams::DEFAULT);
        p.coarse = None;
        // One epoch at a vanishing rate: it leaves the placement where it is and gives the
        // paper's measures their log M; 2 points per neuron are enough for that (20 cost the
        // horse at f = 32 a tenth of its job in updates of σ-wide neighbourhoods).
        p.train.epochs = 1;
        p.train.steps_per_neuron = 2;
        p.train.alpha = (1e-6, 1e-6);
        // A sample of 10 points per neuron: at f = 16 the stage takes half the time (horse,
        // spot, armadillo: 1.6 s → 0.9 s) for 0.5–1% more mean distance to the ground truth.
        p.refine = RefineParams {
            iterations: 60,
            smoothing: (0.3, 0.05),
            attract: 0.5,
            points_per_neuron: 10,
            keep_creases: true,
            ..RefineParams::DEFAULT
        };
        p
    }
}

impl Params {
    /// After a change of frequency or epochs, the default preset's derived parts follow the
    /// job's own: its coarse stage ([`CoarseStage::for_job`]; no stage stays no stage) and its
    /// step budget per epoch ([`default_steps_per_neuron`]; no budget, the paper's every
    /// point, stays none). The wrapping schedule has neither: its one epoch's budget is fixed.
    pub fn refit_to_size(&mut self) {
        if self.wrap.is_some() {
            return;
        }
        if self.coarse.is_some() {
            self.coarse = CoarseStage::for_job(self.frequency, self.train.epochs);
        }
        if self.train.steps_per_neuron != 0 {
            self.train.steps_per_neuron = default_steps_per_neuron(self.train.epochs);
        }
    }

    /// [`Params::refit_to_size`], by value.
    pub fn refitted(mut self) -> Params {
        self.refit_to_size();
        self
    }
}

impl Default for Params {
    fn default() -> Params {
        Params::preset(Preset::Default)
    }
}

/// A preset with some fields replaced: what a CLI invocation or a job request asks for.
/// [`Overrides::resolve`] is the one place that turns such a request into checked [`Params`],
/// so the command line and the service accept exactly the same things.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overrides {
    pub preset: Option<Preset>,
    pub method: Option<Method>,
    pub mapping: Option<Mapping>,
    pub frequency: Option<u32>,
    pub target_vertices: Option<usize>,
    pub epochs: Option<u32>,
    pub alpha: Option<(f64, f64)>,
    pub sigma: Option<(f64, f64)>,
    pub seed: Option<u64>,
    pub cutoff: Option<f64>,
    pub snapshot_every: Option<u32>,
    pub refine_iterations: Option<u32>,
    pub conformal_map: Option<bool>,
    /// `Some(false)` leaves out the preset's coarse stage; `Some(true)` asks for the default
    /// one ([`CoarseStage::for_job`]) on any preset, where the job is large enough for it.
    pub coarse_to_fine: Option<bool>,
    /// `Some(true)` runs the remeshing stage ([`RemeshParams::DEFAULT`]) after the refine
    /// stage, `Some(false)` keeps the dome as the mesh.
    pub remesh: Option<bool>,
}

impl Overrides {
    /// The preset (the default one if none is named) with every given field replaced, validated.
    pub fn resolve(&self) -> Result<Params, ReconstructError> {
        let invalid = |field, message: String| ReconstructError::Invalid { field, message };
        let mut p = match self.preset.unwrap_or(Preset::Default) {
            // The wrapping schedule trains for one epoch at a vanishing rate: a request that
            // sets the training schedule means the sphere's.
            Preset::Default if self.sets_training() => Params::sphere(),
            preset => Params::preset(preset),
        };
        match (self.frequency, self.target_vertices) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "frequency",
                    "give frequency or target_vertices, not both".into(),
                ))
            }
            (Some(f), None) => p.frequency = f,
            (None, Some(n)) => {
                p.frequency = dome::frequency_for_vertices(n).ok_or_else(|| {
                    invalid(
                        "target_vertices",
                        format!(
                            "{n} vertices exceed the largest dome ({} vertices)",
                            dome::vertex_count(dome::MAX_FREQUENCY)
                        ),
                    )
                })?
            }
            (None, None) => {}
        }
        let t = &mut p.train;
        t.method = self.method.unwrap_or(t.method);
        t.mapping = self.mapping.unwrap_or(t.mapping);
        t.epochs = self.epochs.unwrap_or(t.epochs);
        t.alpha = self.alpha.unwrap_or(t.alpha);
        t.sigma = self.sigma.unwrap_or(t.sigma);
        t.seed = self.seed.unwrap_or(t.seed);
        t.cutoff = self.cutoff.unwrap_or(t.cutoff);
        t.snapshot_every = self.snapshot_every.unwrap_or(t.snapshot_every);
        if let Some(iterations) = self.refine_iterations {
            p.refine = RefineParams {
                iterations,
                // The paper's preset has no refine stage: asked for one, it gets the default's.
                ..if p.refine.iterations > 0 {
                    p.refine
                } else {
                    RefineParams::DEFAULT
                }
            };
        }
        p.conformal_map = self.conformal_map.unwrap_or(p.conformal_map);
        match self.remesh {
            Some(false) => p.remesh = None,
            Some(true) => p.remesh = Some(p.remesh.unwrap_or(RemeshParams::DEFAULT)),
            None => {}
        }
        if let (Some(r), Some(n)) = (p.remesh.as_mut(), self.target_vertices) {
            // The remeshed mesh has exactly the vertices asked for; the dome under it the
            // frequency that holds them.
            r.target_vertices = n;
        }
        p.refit_to_size();
        match self.coarse_to_fine {
            Some(false) => p.coarse = None,
            Some(true) => p.coarse = CoarseStage::for_job(p.frequency, p.train.epochs),
            None => {}
        }
        validate(&p)?;
        Ok(p)
    }

    /// Whether the request sets any part of the training schedule (naming the default's own
    /// method, CSSM, or its mapping does not: a form that always sends them keeps the default).
    fn sets_training(&self) -> bool {
        self.method.is_some_and(|m| m != Method::Cssm)
            || self.mapping.is_some_and(|m| m != Mapping::Conformal)
            || self.epochs.is_some()
            || self.alpha.is_some()
            || self.sigma.is_some()
            || self.cutoff.is_some()
            || self.snapshot_every.is_some()
            || self.coarse_to_fine.is_some()
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ReconstructError {
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error("frequency {0} is outside 1..=128")]
    Frequency(u32),
    #[error("invalid parameter {field}: {message}")]
    Invalid {
        field: &'static str,
        message: String,
    },
}

/// Checks parameter ranges; the service and the CLI call this before queueing work.
pub fn validate(params: &Params) -> Result<(), ReconstructError> {
    let bad = |field, message: &str| {
        Err(ReconstructError::Invalid {
            field,
            message: message.to_string(),
        })
    };
    if !(1..=dome::MAX_FREQUENCY).contains(&params.frequency) {
        return Err(ReconstructError::Frequency(params.frequency));
    }
    let t = &params.train;
    if t.epochs == 0 {
        return bad("epochs", "at least 1 epoch");
    }
    let positive = |x: f64| x.is_finite() && x > 0.0;
    if !(positive(t.alpha.0) && positive(t.alpha.1) && t.alpha.0 < 1.0 && t.alpha.1 < 1.0) {
        return bad("alpha", "both end points must be in (0, 1)");
    }
    // Below 1e-6 rad the neighbourhood's d²/σ² overflows into NaN measures (and no dome has
    // vertices that close: f = 128 spaces them ≈ 0.009 rad apart).
    let sigma_ok = |s: f64| s.is_finite() && (1e-6..=10.0).contains(&s);
    if !(sigma_ok(t.sigma.0) && sigma_ok(t.sigma.1)) {
        return bad("sigma", "both end points must be in [1e-6, 10] radians");
    }
    if !(t.cutoff.is_finite() && (0.0..1.0).contains(&t.cutoff)) {
        return bad("cutoff", "must be in [0, 1)");
    }
    if let Some(c) = &params.coarse {
        if !(c.frequency >= 1 && c.frequency < params.frequency) {
            return bad(
                "coarse",
                "the coarse dome's frequency must be below the job's",
            );
        }
        if !(c.epochs >= 1 && c.epochs < t.epochs) {
            return bad(
                "coarse",
                "the coarse stage must run at least 1 epoch and fewer than all",
            );
        }
        if params.wrap.is_some() {
            return bad("coarse", "the wrapping stage places the full dome itself");
        }
    }
    let r = &params.refine;
    let unit = |x: f64| x.is_finite() && (0.0..=1.0).contains(&x);
    if !(unit(r.step) && unit(r.smoothing.0) && unit(r.smoothing.1) && unit(r.attract)) {
        return bad("refine", "step, smoothing and attract must be in [0, 1]");
    }
    if r.iterations > 1000 {
        return bad("refine_iterations", "at most 1000");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_budget_is_320_steps_per_neuron_over_the_run() {
        assert_eq!(default_steps_per_neuron(80), 4);
        assert_eq!(default_steps_per_neuron(16), 20);
        assert_eq!(default_steps_per_neuron(3), 107);
        assert_eq!(default_steps_per_neuron(1), 320);
        assert_eq!(default_steps_per_neuron(0), 320);
    }

    #[test]
    fn resolving_a_size_refits_the_default_stage_and_budget_and_leaves_the_paper_alone() {
        let default = Overrides {
            frequency: Some(32),
            epochs: Some(20),
            ..Overrides::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(
            default.coarse,
            Some(CoarseStage {
                frequency: 8,
                epochs: 15
            })
        );
        assert_eq!(default.train.steps_per_neuron, 16);
        // Too small for a coarse dome: none, and it does not come back.
        let small = Overrides {
            frequency: Some(3),
            epochs: Some(80),
            ..Overrides::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(small.coarse, None);
        assert_eq!(small.train.steps_per_neuron, 4);
        let paper = Overrides {
            preset: Some(Preset::Paper),
            frequency: Some(32),
            epochs: Some(20),
            ..Overrides::default()
        }
        .resolve()
        .unwrap();
        assert_eq!((paper.coarse, paper.train.steps_per_neuron), (None, 0));
        // The switch: off on the default, on for the paper's schedule.
        let off = Overrides {
            coarse_to_fine: Some(false),
            ..Overrides::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(off.coarse, None);
        assert_eq!(off.train, Params::sphere().train);
        let on = Overrides {
            preset: Some(Preset::Paper),
            coarse_to_fine: Some(true),
            ..Overrides::default()
        }
        .resolve()
        .unwrap();
        assert_eq!(on.coarse, CoarseStage::for_job(16, 80));
        assert_eq!(on.train.steps_per_neuron, 0);
        // The untouched default is the preset itself.
        assert_eq!(
            Overrides::default().resolve().unwrap(),
            Params::preset(Preset::Default)
        );
    }

    #[test]
    fn the_default_wraps_unless_the_request_sets_the_training_schedule() {
        let resolve = |o: Overrides| o.resolve().unwrap();
        // Size, seed, fitting iterations, the conformal map and naming the default's own
        // method and mapping keep the wrapping schedule,
        // its one epoch's fixed budget and its own refine stage.
        let sized = resolve(Overrides {
            frequency: Some(32),
            method: Some(Method::Cssm),
            mapping: Some(Mapping::Conformal),
            seed: Some(7),
            refine_iterations: Some(10),
            conformal_map: Some(false),
            ..Overrides::default()
        });
        let wrapped = Params::wrapped(32);
        assert_eq!(sized.wrap, wrapped.wrap);
        assert_eq!(sized.train.steps_per_neuron, wrapped.train.steps_per_neuron);
        assert_eq!(sized.train.epochs, 1);
        assert_eq!(
            sized.refine,
            RefineParams {
                iterations: 10,
                ..wrapped.refine
            }
        );
        // Any part of the training schedule means the sphere's.
        let cases = [
            Overrides {
                method: Some(Method::Ssom),
                ..Overrides::default()
            },
            Overrides {
                mapping: Some(Mapping::Barycentric),
                ..Overrides::default()
            },
            Overrides {
                epochs: Some(20),
                ..Overrides::default()
            },
            Overrides {
                sigma: Some((0.3, 0.05)),
                ..Overrides::default()
            },
            Overrides {
                snapshot_every: Some(5),
                ..Overrides::default()
            },
            Overrides {
                coarse_to_fine: Some(true),
                ..Overrides::default()
            },
        ];
        for o in cases {
            let p = resolve(o.clone());
            assert_eq!(p.wrap, None, "{o:?}");
            assert_eq!(p.refine, RefineParams::DEFAULT, "{o:?}");
        }
        // The paper's preset never wraps.
        assert_eq!(
            resolve(Overrides {
                preset: Some(Preset::Paper),
                ..Overrides::default()
            })
            .wrap,
            None
        );
    }
}
