//! The engine's one entry point: cloud + parameters → mesh, sphere map and measures.
//!
//! The data path is a straight line: normalize the cloud (SPEC §2) → build the dome (§1) →
//! the wrapping stage places it on the cloud's surface ([`crate::engine::wrap`], the default
//! preset; from the sphere where it declines or a preset has none) → online training (§3,
//! with its coarse-to-fine epochs where the schedule has them) → the refine stage
//! ([`crate::engine::refine`]) → map the weights back to the cloud's coordinates → measures
//! (§5) → the mesh's own conformal sphere map ([`crate::engine::conformal_map`]) → warnings.
//! Progress, snapshots and epoch-boundary checkpoints reach the caller through one callback;
//! a cancel flag stops the run between steps.

use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use glam::DVec3;
use serde::Serialize;

use crate::engine::cloud::normalize::{Normalization, NormalizedCloud};
use crate::engine::cloud::topology::{self as cloud_topology, CloudTopology};
use crate::engine::conformal_map::{self, ConformalMap, ConformalReport};
use crate::engine::dome::Dome;
use crate::engine::measure::{self, Angles, Distortion, Fit, PaperMeasures, Topology};
use crate::engine::params::validate;
pub use crate::engine::params::{Overrides, Params, Preset, ReconstructError};
use crate::engine::refine;
use crate::engine::remesh::{self, RemeshReport};
use crate::engine::train::coarse;
use crate::engine::train::{self, Checkpoint, Progress, TrainError};
use crate::engine::warnings::{self, Warning};
use crate::engine::wrap::{self, WrapInfo};

/// Where the weights start.
#[derive(Debug, Clone)]
pub enum Start {
    /// `w_i(0) = n_i`.
    Sphere,
    /// Another run's weights in *original* coordinates (morphing, SPEC §3.6).
    Weights(Vec<DVec3>),
    /// A checkpoint of this same job (normalized, as training emitted it).
    Resume(Checkpoint),
}

/// What the engine reports while it runs.
pub enum Event<'a> {
    Stage(Stage),
    /// `mean_winner_distance` in the cloud's units.
    Progress(Progress),
    /// Snapshot mesh vertices in the cloud's original coordinates.
    Snapshot {
        epoch: u32,
        weights: Vec<DVec3>,
    },
    Checkpoint(&'a Checkpoint),
    /// After each iteration of the refine stage.
    Refine {
        iteration: u32,
        iterations: u32,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// The wrapping stage ([`wrap`]), where the job's schedule has it.
    Wrapping,
    /// Online training, with its coarse-to-fine epochs where the schedule has them.
    Training,
    /// The refine stage ([`refine`]).
    Refining,
    /// The remeshing stage ([`remesh`]), where the job's schedule has it.
    Remeshing,
    /// The measures, the mesh's own conformal sphere map and the warnings.
    Measuring,
}

#[derive(Debug, Clone, Serialize)]
pub struct Measures {
    pub paper: PaperMeasures,
    pub distortion: Distortion,
    pub angles: Angles,
    pub fit: Fit,
    pub topology: Topology,
    /// The cloud's own topology, estimated without the mesh.
    pub cloud_topology: CloudTopology,
    /// The mesh's own conformal sphere map (`None` when the job turned it off or the map
    /// could not be made).
    pub conformal_map: Option<ConformalReport>,
    /// What the result did not capture ([`warnings::detect`]); empty when nothing is amiss.
    pub warnings: Vec<Warning>,
    /// Each vertex's distance to its nearest input point (the fit's mesh → cloud side), in
    /// the cloud's units: the meshes' `_DISTANCE` attribute.
    #[serde(skip)]
    pub per_vertex_distance: Vec<f64>,
}

#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct Timing {
    /// The wrapping stage (0 where it did not run).
    pub wrap_s: f64,
    /// Training, the coarse-to-fine epochs included.
    pub train_s: f64,
    pub refine_s: f64,
    /// The remeshing stage (0 where it did not run).
    pub remesh_s: f64,
    /// The measures, the conformal sphere map and the warnings.
    pub measures_s: f64,
    /// The whole run, normalization included.
    pub total_s: f64,
    pub steps: u64,
}

/// A closed triangle mesh with a point on the unit sphere for every vertex: the job's mesh.
#[derive(Debug, Clone)]
pub struct Surface {
    /// In the cloud's original coordinates.
    pub positions: Vec<DVec3>,
    /// Vertex `i`'s point on the unit sphere; the spherical triangulation is an embedding.
    pub sphere: Vec<DVec3>,
    /// Counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    pub dome: Dome,
    pub normalization: Normalization,
    /// The trained dome's vertices in the cloud's original coordinates (vertex `i` ↔ sphere
    /// point `n_i`): the mesh itself where the remeshing stage did not run.
    pub vertices: Vec<DVec3>,
    /// The job's mesh, which the measures, the conformal map and the warnings are of: the
    /// dome (a copy of `vertices`, `dome.positions`, `dome.triangles`), or its remeshed
    /// surface with free connectivity.
    pub mesh: Surface,
    /// What the remeshing stage did (`None` where it did not run).
    pub remesh: Option<RemeshReport>,
    /// The same in normalized coordinates (what morphing and checkpoints carry).
    pub weights_normalized: Vec<DVec3>,
    pub log_m: Vec<f64>,
    pub measures: Measures,
    pub timing: Timing,
    /// The parameters that ran: the job's, or where the wrapping stage declined, the sphere
    /// schedule it fell back to.
    pub params: Params,
    /// What the wrapping stage found (`None` when it did not run; `used` says whether the
    /// run started from its placement).
    pub wrap: Option<WrapInfo>,
    /// The mesh's own conformal sphere map (report in `measures.conformal_map`).
    pub conformal: Option<ConformalMap>,
}

/// Runs the whole engine on a cloud in its original coordinates.
pub fn reconstruct(
    cloud: &[DVec3],
    params: &Params,
    start: Start,
    cancel: &AtomicBool,
    progress_interval: Duration,
    on_event: &mut dyn FnMut(Event),
) -> Result<Reconstruction, ReconstructError> {
    validate(params)?;
    let began = Instant::now();
    let normalization = Normalization::of(cloud);
    // The normalized cloud is read through the transform, not copied: a job holds the
    // caller's cloud once (240 MB at ten million points), bit for bit the same points.
    let points = NormalizedCloud::new(cloud, normalization);
    let dome = Dome::new(params.frequency);
    let v = dome.vertex_count();
    let mut wrap_info = None;
    // The wrapping stage's starting weights; when it declines (the cloud's surface is not a
    // sphere, or its map folds), the default schedule runs from the sphere instead: the
    // wrapping schedule's own training is too short to leave the sphere.
    let mut wrapped = None;
    let fallback;
    let params = match (&start, &params.wrap) {
        (Start::Sphere, Some(wp)) => {
            on_event(Event::Stage(Stage::Wrapping));
            // The stage reads a seeded sample of at most `wrap::MAX_POINTS` points (every
            // point of a smaller cloud), so a large cloud is not held twice.
            let sample = refine::fitted_sample(&points, wrap::MAX_POINTS, 1);
            let (w, mut info) = wrap::wrap(&dome, &sample, wp);
            drop(sample);
            info.used = w.is_some();
            wrap_info = Some(info);
            match w {
                Some(w) => {
                    wrapped = Some(w);
                    params
                }
                None => {
                    fallback = Params {
                        conformal_map: params.conformal_map,
                        ..Params::sphere_at(params.frequency)
                    };
                    &fallback
                }
            }
        }
        _ => params,
    };
    // Coarse to fine only from the sphere (validate keeps it apart from the wrapping stage):
    // morphing starts from another mesh on the job's dome, and a checkpoint is on it too.
    let coarse_stage = match start {
        Start::Sphere => params.coarse,
        _ => None,
    };
    let start = match start {
        Start::Sphere => Checkpoint {
            epoch: 0,
            weights: wrapped.unwrap_or_else(|| dome.positions.clone()),
            log_m: vec![0.0; v],
        },
        Start::Weights(w) => Checkpoint {
            epoch: 0,
            weights: normalization.normalize_all(&w),
            log_m: vec![0.0; v],
        },
        Start::Resume(ck) => ck,
    };

    let wrap_s = began.elapsed().as_secs_f64();
    on_event(Event::Stage(Stage::Training));
    let t_train = Instant::now();
    let scale = normalization.scale;
    let mut coarse_steps = 0;
    let start = match coarse_stage {
        Some(stage) => {
            let (ck, steps) = coarse::run(
                &stage,
                &dome,
                &points,
                &params.train,
                cancel,
                progress_interval,
                &mut |ev| match ev {
                    coarse::Event::Progress(mut p) => {
                        p.mean_winner_distance *= scale;
                        on_event(Event::Progress(p));
                    }
                    coarse::Event::Snapshot { epoch, weights } => on_event(Event::Snapshot {
                        epoch,
                        weights: normalization.denormalize_all(weights),
                    }),
                },
            )?;
            coarse_steps = steps;
            ck
        }
        None => start,
    };
    let trained = train::train(
        &dome,
        &points,
        &params.train,
        start,
        cancel,
        progress_interval,
        &mut |ev| match ev {
            train::Event::Progress(mut p) => {
                p.mean_winner_distance *= scale;
                on_event(Event::Progress(p));
            }
            train::Event::Snapshot { epoch, weights } => on_event(Event::Snapshot {
                epoch,
                weights: normalization.denormalize_all(weights),
            }),
            train::Event::EpochEnd(ck) => on_event(Event::Checkpoint(ck)),
        },
    )?;
    let train_s = t_train.elapsed().as_secs_f64();

    let mut weights = trained.weights;
    let t_refine = Instant::now();
    if params.refine.iterations > 0 {
        on_event(Event::Stage(Stage::Refining));
        let iterations = params.refine.iterations;
        let report = |iteration| {
            on_event(Event::Refine {
                iteration,
                iterations,
            })
        };
        if !refine::refine(&dome, &points, &mut weights, &params.refine, cancel, report) {
            return Err(TrainError::Cancelled.into());
        }
    }
    let refine_s = t_refine.elapsed().as_secs_f64();

    let t_remesh = Instant::now();
    let vertices = normalization.denormalize_all(&weights);
    let (mesh, remesh_report) = match &params.remesh {
        Some(rp) if rp.iterations > 0 => {
            on_event(Event::Stage(Stage::Remeshing));
            let target = rp.budget(v);
            let out = remesh::remesh(&dome, &weights, &points, rp, target, cancel)
                .ok_or(TrainError::Cancelled)?;
            let mesh = Surface {
                positions: normalization.denormalize_all(&out.positions),
                sphere: out.sphere,
                triangles: out.triangles,
            };
            (mesh, Some(out.report))
        }
        _ => (
            Surface {
                positions: vertices.clone(),
                sphere: dome.positions.clone(),
                triangles: dome.triangles.clone(),
            },
            None,
        ),
    };
    let remesh_s = t_remesh.elapsed().as_secs_f64();

    on_event(Event::Stage(Stage::Measuring));
    let t_measure = Instant::now();
    let (fit, per_vertex_distance) =
        measure::fit_with_vertex_distances(cloud, &mesh.positions, &mesh.triangles);
    // The fit already found the sample spacing; the genus estimate reuses it.
    let cloud_topology =
        cloud_topology::estimate_with_spacing(cloud, fit.surface_to_cloud.sample_spacing);
    let mut measures = Measures {
        paper: measure::paper_measures(
            &dome,
            &weights,
            &points,
            trained.final_alpha,
            trained.final_sigma,
        ),
        distortion: measure::distortion(&mesh.sphere, &mesh.positions, &mesh.triangles),
        angles: measure::angles(&mesh.sphere, &mesh.positions, &mesh.triangles),
        fit,
        topology: measure::topology(&mesh.positions, &mesh.triangles),
        cloud_topology,
        conformal_map: None,
        warnings: Vec::new(),
        per_vertex_distance,
    };
    let mut conformal = None;
    if params.conformal_map {
        let t = Instant::now();
        if let Some(map) =
            conformal_map::conformal_sphere_map(&mesh.positions, &mesh.triangles, &mesh.sphere)
        {
            measures.conformal_map = Some(conformal_map::report(
                &mesh.positions,
                &mesh.triangles,
                &map,
                t.elapsed().as_secs_f64(),
            ));
            conformal = Some(map);
        }
    }
    measures.warnings =
        warnings::detect(&measures.fit, &measures.topology, &measures.cloud_topology);
    let measures_s = t_measure.elapsed().as_secs_f64();
    Ok(Reconstruction {
        params: params.clone(),
        dome,
        normalization,
        vertices,
        mesh,
        remesh: remesh_report,
        weights_normalized: weights,
        log_m: trained.log_m,
        measures,
        timing: Timing {
            wrap_s,
            train_s,
            refine_s,
            remesh_s,
            measures_s,
            total_s: began.elapsed().as_secs_f64(),
            steps: coarse_steps + trained.steps,
        },
        wrap: wrap_info,
        conformal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On a torus the wrapping stage declines (its surface is not a sphere); the run is then
    /// the default schedule's at the job's frequency, weight for weight, not the wrapping
    /// schedule's one short epoch from the sphere.
    #[test]
    fn a_declined_wrap_runs_the_default_schedule() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let cloud: Vec<DVec3> = (0..20_000)
            .map(|_| {
                let tau = std::f64::consts::TAU;
                let (u, v): (f64, f64) = (rng.gen_range(0.0..tau), rng.gen_range(0.0..tau));
                let r = 0.7 + 0.25 * v.cos();
                DVec3::new(r * u.cos(), r * u.sin(), 0.25 * v.sin())
            })
            .collect();
        let run = |params: &Params| {
            reconstruct(
                &cloud,
                params,
                Start::Sphere,
                &AtomicBool::new(false),
                Duration::from_secs(3600),
                &mut |_| {},
            )
            .unwrap()
        };
        let wrapped = run(&Params::wrapped(6));
        assert_eq!(wrapped.wrap.as_ref().map(|w| w.surface_genus), Some(1));
        let default = run(&Params::sphere_at(6));
        assert_eq!(wrapped.vertices, default.vertices);
    }
}
