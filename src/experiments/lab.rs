//! The lab of `cssm experiments`: each run (reconstruction, wall time, fit to the ground truth,
//! snapshots), the run sizes (full or quick), and the figures made of the runs (renderings,
//! histograms, charts), with every written `.glb` checked by the Khronos glTF Validator.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use glam::DVec3;

use super::document::{git_commit, load_average};
use super::surface::{self, GroundTruthFit, Side};
use super::{ExperimentsArgs, DIST_RANGE, QC_RANGE};
use crate::engine::measure::triangle_angles;
use crate::engine::{self, Event, Params, Reconstruction, Start};
use crate::figures::chart::{self, Series};
use crate::figures::render::{self, View};
use crate::io::read::{self, MeshData};

/// One reconstruction and what was measured of it.
pub(super) struct Run {
    pub(super) id: String,
    pub(super) label: String,
    pub(super) cloud: String,
    pub(super) points: usize,
    pub(super) params: Params,
    pub(super) rec: Reconstruction,
    pub(super) wall_s: f64,
    pub(super) gt: Option<GroundTruthFit>,
    pub(super) snapshots: Vec<(u32, Vec<DVec3>)>,
}

impl Run {
    pub(super) fn fit_cloud(&self) -> Side {
        let f = &self.rec.measures.fit;
        Side {
            count: 1,
            mean_rel: f.two_sided_mean_rel,
            max_rel: f.cloud_to_mesh.max_rel.max(f.mesh_to_cloud.max_rel),
        }
    }
}

/// The sizes of a run, full or quick.
pub(super) struct Scale {
    pub(super) quick: bool,
}

impl Scale {
    pub(super) fn params(&self, mut p: Params) -> Params {
        if self.quick {
            p.frequency = p.frequency.div_ceil(4).max(3);
            p.train.epochs = p.train.epochs.div_ceil(10).max(4);
            if p.train.snapshot_every > 0 {
                p.train.snapshot_every = 1;
            }
            p.refine.iterations = p.refine.iterations.min(4);
            p.refit_to_size();
        }
        p
    }
    pub(super) fn cloud(&self, points: Vec<DVec3>) -> Vec<DVec3> {
        if self.quick {
            surface::subsample(&points, 3000)
        } else {
            points
        }
    }
    pub(super) fn gt_stride(&self) -> usize {
        if self.quick {
            25
        } else {
            1
        }
    }
}

type ValidatorResult = Result<(u64, u64), String>;

pub(super) struct Lab {
    pub(super) data: PathBuf,
    pub(super) figures: PathBuf,
    pub(super) scale: Scale,
    pub(super) runs: Vec<Run>,
    gts: BTreeMap<&'static str, MeshData>,
    /// Each `.glb` written and the validator's (errors, warnings), or why it could not run.
    pub(super) validator: Vec<(String, ValidatorResult)>,
    /// The load average when the runs began and ended.
    pub(super) load: (Option<f64>, Option<f64>),
    /// The commit the runs were made with (read when they began).
    pub(super) commit: String,
}

impl Lab {
    pub(super) fn new(args: &ExperimentsArgs) -> Result<Lab> {
        let figures = args.out.join("figures");
        std::fs::create_dir_all(&figures)
            .with_context(|| format!("cannot create {}", figures.display()))?;
        Ok(Lab {
            data: args.data.clone(),
            figures,
            scale: Scale { quick: args.quick },
            runs: Vec::new(),
            gts: BTreeMap::new(),
            validator: Vec::new(),
            load: (load_average(), None),
            commit: git_commit(),
        })
    }

    pub(super) fn read_points(&self, name: &str) -> Result<Vec<DVec3>> {
        let path = self.data.join(name);
        let (cloud, _) = read::read_cloud_path(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        Ok(cloud.points)
    }

    pub(super) fn cloud(&self, name: &str) -> Result<Vec<DVec3>> {
        Ok(self.scale.cloud(self.read_points(name)?))
    }

    pub(super) fn ground_truth(&mut self, name: &'static str) -> Result<&MeshData> {
        if !self.gts.contains_key(name) {
            let path = self.data.join(name);
            let bytes =
                std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
            let mesh = read::read_mesh(&bytes, None)
                .with_context(|| format!("cannot read the mesh {}", path.display()))?;
            self.gts.insert(name, mesh);
        }
        Ok(&self.gts[name])
    }

    /// Runs one reconstruction (parameters already scaled), measures it against `gt`, and
    /// keeps it; returns its index in `runs`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn run(
        &mut self,
        id: &str,
        label: &str,
        cloud_name: &str,
        cloud: &[DVec3],
        gt: Option<&'static str>,
        params: Params,
        start: Start,
    ) -> Result<usize> {
        let t = Instant::now();
        let mut snapshots = Vec::new();
        let rec = engine::reconstruct(
            cloud,
            &params,
            start,
            &AtomicBool::new(false),
            Duration::from_secs(3600),
            &mut |ev| {
                if let Event::Snapshot { epoch, weights } = ev {
                    snapshots.push((epoch, weights))
                }
            },
        )
        .with_context(|| format!("run {id}"))?;
        let wall_s = t.elapsed().as_secs_f64();
        let stride = self.scale.gt_stride();
        let gt = match gt {
            Some(name) => {
                let mesh = self.ground_truth(name)?;
                Some(GroundTruthFit::measure(
                    &rec.mesh.positions,
                    &rec.mesh.triangles,
                    mesh,
                    stride,
                ))
            }
            None => None,
        };
        eprintln!(
            "  {id}: {wall_s:.1} s, fit {:.4}%",
            100.0 * rec.measures.fit.two_sided_mean_rel
        );
        self.runs.push(Run {
            id: id.to_string(),
            label: label.to_string(),
            cloud: cloud_name.to_string(),
            points: cloud.len(),
            params,
            rec,
            wall_s,
            gt,
            snapshots,
        });
        Ok(self.runs.len() - 1)
    }

    pub(super) fn write(&self, name: &str, bytes: &[u8]) -> Result<String> {
        let path = self.figures.join(name);
        crate::cli::write_atomically(&path, bytes)?;
        Ok(format!("figures/{name}"))
    }

    /// Two orthographic views of a run's mesh, coloured by per-vertex quasi-conformal
    /// distortion (or by `colors` when given).
    pub(super) fn views(
        &self,
        run: &Run,
        views: &[View],
        colors: Option<Vec<[u8; 3]>>,
    ) -> Result<String> {
        let colors = colors.unwrap_or_else(|| {
            render::colormap(
                &run.rec.measures.distortion.per_vertex_qc,
                QC_RANGE.0,
                QC_RANGE.1,
            )
        });
        let png = render::render_views_png(
            &as_arrays(&run.rec.mesh.positions),
            &run.rec.mesh.triangles,
            Some(&colors),
            views,
            300,
            run.params.frequency <= 24,
        );
        self.write(&format!("{}-views.png", run.id), &png)
    }

    pub(super) fn distance_colors(&self, run: &Run) -> Option<Vec<[u8; 3]>> {
        let gt = run.gt.as_ref()?;
        let rel: Vec<f64> = gt.mesh_to_gt.iter().map(|d| d / gt.diagonal).collect();
        Some(render::colormap(&rel, DIST_RANGE.0, DIST_RANGE.1))
    }

    pub(super) fn angle_histogram(
        &self,
        name: &str,
        title: &str,
        runs: &[usize],
    ) -> Result<String> {
        let angles: Vec<Vec<f64>> = runs
            .iter()
            .map(|&i| mesh_angles_deg(&self.runs[i]))
            .collect();
        let series: Vec<Series> = runs
            .iter()
            .zip(&angles)
            .map(|(&i, a)| Series {
                label: &self.runs[i].label,
                values: a,
            })
            .collect();
        let svg = chart::histogram_svg(
            title,
            "mesh angle (degrees)",
            &series,
            0.0,
            120.0,
            48,
            &[30.0, 60.0],
        );
        self.write(name, svg.as_bytes())
    }

    pub(super) fn fit_chart(&self, name: &str, title: &str, runs: &[usize]) -> Result<String> {
        let labels: Vec<&str> = runs.iter().map(|&i| self.runs[i].label.as_str()).collect();
        let cloud: Vec<f64> = runs
            .iter()
            .map(|&i| 100.0 * self.runs[i].fit_cloud().mean_rel)
            .collect();
        let gt: Vec<f64> = runs
            .iter()
            .map(|&i| {
                self.runs[i]
                    .gt
                    .as_ref()
                    .map_or(f64::NAN, |g| 100.0 * g.two_sided().mean_rel)
            })
            .collect();
        let svg = chart::bar_chart_svg(
            title,
            "two-sided mean distance (% of diagonal)",
            &labels,
            &[
                Series {
                    label: "to the cloud",
                    values: &cloud,
                },
                Series {
                    label: "to the ground truth",
                    values: &gt,
                },
            ],
            true,
        );
        self.write(name, svg.as_bytes())
    }

    pub(super) fn distortion_chart(
        &self,
        name: &str,
        title: &str,
        runs: &[usize],
    ) -> Result<String> {
        let labels: Vec<&str> = runs.iter().map(|&i| self.runs[i].label.as_str()).collect();
        let ad: Vec<f64> = runs
            .iter()
            .map(|&i| self.runs[i].rec.measures.angles.angle_distortion_deg.mean)
            .collect();
        let dev: Vec<f64> = runs
            .iter()
            .map(|&i| self.runs[i].rec.measures.angles.mean_abs_dev_from_60_deg)
            .collect();
        let svg = chart::bar_chart_svg(
            title,
            "degrees",
            &labels,
            &[
                Series {
                    label: "angle distortion |θ_mesh − θ_sphere|, mean",
                    values: &ad,
                },
                Series {
                    label: "|θ − 60°|, mean",
                    values: &dev,
                },
            ],
            false,
        );
        self.write(name, svg.as_bytes())
    }

    pub(super) fn validate(&mut self, rel: &str, path: &Path) {
        let r = crate::gltf_validator::validate(path).map(|v| {
            (
                v["numErrors"].as_u64().unwrap_or(u64::MAX),
                v["numWarnings"].as_u64().unwrap_or(0),
            )
        });
        self.validator.push((rel.to_string(), r));
    }
}

pub(super) fn as_arrays(v: &[DVec3]) -> Vec<[f64; 3]> {
    v.iter().map(|p| p.to_array()).collect()
}

/// Every interior angle of the run's mesh, in degrees (computed here from the mesh, not taken
/// from the report's binned histogram).
fn mesh_angles_deg(run: &Run) -> Vec<f64> {
    let v = &run.rec.mesh.positions;
    run.rec
        .mesh
        .triangles
        .iter()
        .flat_map(|t| {
            triangle_angles(v[t[0] as usize], v[t[1] as usize], v[t[2] as usize])
                .map(f64::to_degrees)
        })
        .collect()
}
