//! The measures stage (SPEC §5): quality measures of a finished mesh and its sphere map.
//!
//! - [`paper`]: the paper's `Q_total`, `K_total`, `E_total` (normalized units, final α, σ);
//! - [`distortion`]: per-triangle quasi-conformal distortion `s1/s2` of the linear map from the
//!   network triangle to the mesh triangle, the log area ratio, and the mesh's angles, their
//!   histogram in 5° bins and their distortion against the dome;
//! - [`fit`]: point-to-surface distances both ways, and the worst region: the mesh surface's
//!   distance to the data, the share of its area far off;
//! - [`topology`]: V, E, F, Euler characteristic, closedness, self-intersections, folds.
//!
//! All inputs are plain slices, so the measures apply to any closed triangle mesh with a
//! vertex-to-sphere correspondence, not only to this engine's output. The geometric queries
//! they rest on (triangle trees, intersections, bounding boxes) are in [`crate::engine::geom`].

use serde::Serialize;

pub mod distortion;
pub mod fit;
pub mod paper;
pub mod topology;

pub use crate::engine::geom::triangle::triangle_angles;
pub use distortion::{
    angles, distortion, triangle_singular_values, Angles, Distortion, DEGENERATE_QC,
};
pub use fit::{
    fit, fit_with_vertex_distances, nearest_point_distances, surface_fit, DistanceSummary, Fit,
    FitSide, SurfaceFit, SurfaceToCloud, FAR_DISTANCE_REL, FAR_SPACINGS, SURFACE_SAMPLES,
};
pub use paper::{paper_measures, PaperMeasures};
pub use topology::{topology, Topology};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Summary {
    pub mean: f64,
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

impl Summary {
    /// Summary of finite values (non-finite ones are dropped); zeros for an empty sample.
    pub fn of(values: &[f64]) -> Summary {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return Summary::default();
        }
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Summary {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            p50: rank(0.5),
            p95: rank(0.95),
            max: v[v.len() - 1],
        }
    }
}

#[cfg(test)]
mod tests;
