//! The default schedule's first stage: start the dome *on* the surface, not around it.
//!
//! A sphere shrinking onto a cloud spans webs across every concavity it cannot see into (the
//! gap between an arm and the torso, the space under a horse's belly), and no later stage of
//! an online SOM undoes them. This stage finds the surface's topology first and only then
//! hands the SOM its starting weights:
//!
//! 1. [`solid`]: the solid the cloud bounds, on a lattice (points within a few sample
//!    spacings are near; the outside is flooded from the border, so concavities are outside);
//! 2. [`isosurface`]: its boundary as a closed manifold mesh `M0` (marching tetrahedra,
//!    largest component); if `M0` is not genus 0 the stage declines and the caller falls back
//!    to the sphere;
//! 3. [`sphere_flow`]: `M0` onto the unit sphere by conformalized mean-curvature flow, a
//!    bijection `φ: M0 → S²` (no fold is allowed: the stage declines if one remains);
//! 4. equalization: the conformal map shrinks limbs to small caps, so a uniform dome would
//!    give them few vertices. [`surface_equalize`](super::surface_equalize) places the dome
//!    coarse to fine so that its triangles have about equal areas on `M0`;
//! 5. pull-back: neuron `i` starts at `φ⁻¹(ω_i)` on `M0`
//!    ([`sphere_locate`](super::sphere_locate)).
//!
//! All in normalized coordinates; deterministic (no seeded step, ordered reductions).

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::cloud_topology;
use super::dome::Dome;
use super::isosurface::{self, SurfaceMesh};
use super::solid;
use super::sphere_flow;
use super::surface_equalize::{equal_area_images, EqualizeParams, SurfaceMap};

/// The most points the stage reads (`reconstruct` gives it a seeded sample of a larger
/// cloud): at the default 96 lattice cells along the longest side a closed surface crosses
/// some 10⁵ cells, so 200,000 points still put one within the near radius of every boundary
/// cell, and the stage's copy of them stays under 5 MB whatever the cloud's size.
pub const MAX_POINTS: usize = 200_000;

/// Parameters of the wrapping stage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WrapParams {
    /// Near radius in sample spacings.
    pub radius_spacings: f64,
    /// Near radius at least this many lattice cells (a thinner shell of near lattice points
    /// lets the flood leak between them).
    pub radius_cells: f64,
    /// After the flood, erode the solid back by `radius − erode_margin · cell` (a margin
    /// keeps parts thinner than a cell from breaking off).
    pub erode_margin: f64,
    /// Lattice cells along the cloud's longest side.
    pub max_cells: u32,
    /// Conformalized mean-curvature flow: at most this many steps of size `tau`.
    pub flow_steps: u32,
    pub tau: f64,
    /// Stop the flow once no triangle is flipped and every vertex is within this relative
    /// distance of the unit sphere.
    pub roundness: f64,
    /// Equal-area relaxation ([`surface_equalize`]): iterations at each level (0 = pull the
    /// uniform dome back as it is) and the coarsest level's frequency. Each iteration brings
    /// the limbs more vertices and costs angles everywhere (horse at f = 16, the wrapping
    /// schedule: 3 iterations give 6% of the angles below 30° and the worst distance to the
    /// ground truth 3.5% of the diagonal; 5 give 14% and 3.2%; 30 give 36% and 1.4%).
    pub equalize_iterations: u32,
    pub equalize_coarsest: u32,
    /// Place the dome with equal areas on the flow's state after this many steps (0 = on
    /// `M0` itself): limbs shortened, so they get fewer, longer triangles.
    #[serde(default)]
    pub equalize_flow_step: u32,
    /// With `equalize_flow_step` > 0: that many steps of this size instead (0 = `tau`).
    #[serde(default)]
    pub equalize_flow_tau: f64,
    /// Decline when the solid's thickest part (the largest distance from an inside lattice
    /// point to the outside, after the erosion) is under this many cells: the flood went in
    /// through a hole in the scan, and the "solid" is the scan's own shell, whose boundary
    /// wraps both of its sides (igea-50k-hole: 1.6 cells; the closed clouds of `shared/data`: 13 to 31).
    #[serde(default)]
    pub min_thickness_cells: f64,
}

impl WrapParams {
    pub const DEFAULT: WrapParams = WrapParams {
        radius_spacings: 3.0,
        radius_cells: 2.0,
        erode_margin: 0.75,
        max_cells: 96,
        flow_steps: 40,
        tau: 0.5,
        roundness: 0.5,
        equalize_iterations: 3,
        equalize_coarsest: 2,
        equalize_flow_step: 0,
        equalize_flow_tau: 0.0,
        min_thickness_cells: 3.0,
    };
}

/// What the stage found, for reports and the caller's fallback.
#[derive(Debug, Clone, Serialize)]
pub struct WrapInfo {
    /// Whether the job started from the stage's placement (set by the caller: `false` when
    /// the stage declined and the job ran the sphere schedule instead).
    pub used: bool,
    pub spacing: f64,
    pub radius: f64,
    pub cell: f64,
    pub lattice: [usize; 3],
    pub surface_vertices: usize,
    pub surface_genus: i64,
    /// The solid's thickest part in lattice cells (see [`WrapParams::min_thickness_cells`]).
    pub thickness_cells: f64,
    pub flipped: usize,
    pub dome_flipped: usize,
}

/// The starting weights (normalized), or `None` with what was found when the surface is
/// not a sphere or cannot be mapped onto one.
pub fn wrap(dome: &Dome, points: &[DVec3], params: &WrapParams) -> (Option<Vec<DVec3>>, WrapInfo) {
    let (mesh, mut info) = closed_surface(points, params);
    if mesh.triangles.len() < 8
        || info.surface_genus != 0
        || info.thickness_cells < params.min_thickness_cells
    {
        return (None, info);
    }
    // The state to place the dome on: a step of the flow itself, or of a separate flow with
    // its own step size (`equalize_flow_tau`).
    let k = params.equalize_flow_step as usize;
    let own_tau = k > 0 && params.equalize_flow_tau > 0.0;
    let (u, flowed) = sphere_flow::sphere_map_keeping(
        &mesh,
        params.flow_steps as usize,
        params.tau,
        params.roundness,
        if own_tau { 0 } else { k },
    );
    info.flipped = sphere_flow::flipped(&u, &mesh.triangles);
    if info.flipped > 0 {
        return (None, info);
    }
    let flowed = if own_tau {
        sphere_flow::sphere_map_keeping(&mesh, k, params.equalize_flow_tau, 0.0, k).1
    } else {
        flowed
    };
    let shortened = flowed.map(|positions| SurfaceMesh {
        positions,
        triangles: mesh.triangles.clone(),
    });
    let placed_on = shortened.as_ref().unwrap_or(&mesh);
    let map = SurfaceMap::new(placed_on, &u);
    let omega = equal_area_images(
        dome,
        &map,
        &EqualizeParams {
            iterations: params.equalize_iterations,
            coarsest: params.equalize_coarsest,
        },
    );
    info.dome_flipped = sphere_flow::flipped(&omega, &dome.triangles);
    let weights: Vec<DVec3> = omega
        .iter()
        .map(|&q| map.locator.pull_back(q, &mesh.positions))
        .collect();
    (Some(weights), info)
}

/// Steps 1 and 2: the cloud's closed surface `M0` (largest component) and what was found.
pub fn closed_surface(points: &[DVec3], params: &WrapParams) -> (SurfaceMesh, WrapInfo) {
    // The median nearest-neighbour distance (the shared estimate is twice that).
    let spacing = cloud_topology::sample_spacing(points) / 2.0;
    let (lo, hi) = super::measures::bbox(points);
    let longest = (hi - lo).max_element().max(1e-12);
    let cell = longest / params.max_cells.max(1) as f64;
    let radius = (params.radius_spacings * spacing).max(params.radius_cells * cell);
    let s = solid::solid(points, radius, cell);
    let depth = radius - params.erode_margin * cell;
    let s = if depth > 0.0 { s.eroded(depth) } else { s };
    let thickness = match &s.field {
        Some(f) => f.iter().copied().fold(0.0, f64::max),
        None => solid::distance_to_outside(&s)
            .into_iter()
            .fold(0.0, f64::max),
    };
    let mesh = isosurface::boundary(&s);
    let info = WrapInfo {
        used: false,
        spacing,
        radius,
        cell,
        lattice: s.lattice.dims,
        surface_vertices: mesh.positions.len(),
        surface_genus: if mesh.triangles.is_empty() {
            -1
        } else {
            mesh.genus()
        },
        thickness_cells: thickness / cell,
        flipped: 0,
        dome_flipped: 0,
    };
    (mesh, info)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Signed distance to a dumbbell: two balls joined by a thin bar (a shape a shrinking
    /// sphere webs: the membrane spans from ball to ball around the bar).
    fn dumbbell(p: DVec3) -> f64 {
        let a = (p - DVec3::new(-0.55, 0.0, 0.0)).length() - 0.35;
        let b = (p - DVec3::new(0.55, 0.0, 0.0)).length() - 0.35;
        let x = p.x.clamp(-0.55, 0.55);
        let bar = (p - DVec3::new(x, 0.0, 0.0)).length() - 0.08;
        a.min(b).min(bar)
    }

    fn surface_samples(n: usize) -> Vec<DVec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let mut p = DVec3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-0.5..0.5),
                rng.gen_range(-0.5..0.5),
            );
            // Newton steps onto the zero set along the numerical gradient.
            for _ in 0..20 {
                let e = 1e-6;
                let g = DVec3::new(
                    dumbbell(p + DVec3::X * e) - dumbbell(p - DVec3::X * e),
                    dumbbell(p + DVec3::Y * e) - dumbbell(p - DVec3::Y * e),
                    dumbbell(p + DVec3::Z * e) - dumbbell(p - DVec3::Z * e),
                ) / (2.0 * e);
                p -= g.normalize_or_zero() * dumbbell(p);
            }
            if dumbbell(p).abs() < 1e-9 {
                out.push(p);
            }
        }
        out
    }

    #[test]
    fn the_dome_starts_on_a_dumbbell_surface_without_a_web() {
        let points = surface_samples(20_000);
        let dome = Dome::new(8);
        let (weights, info) = wrap(&dome, &points, &WrapParams::DEFAULT);
        assert_eq!(info.surface_genus, 0, "{info:?}");
        let weights = weights.expect("a genus-0 surface is wrapped");
        // Every neuron lies near the surface: a web around the bar would leave neurons
        // ~0.25 from it (the balls' radius minus the bar's).
        let worst = weights
            .iter()
            .map(|w| dumbbell(*w).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 2.0 * info.cell,
            "worst |sdf| {worst}, cell {}",
            info.cell
        );
        // And the bar is reached: some neurons sit on it, halfway between the balls.
        assert!(
            weights
                .iter()
                .any(|w| w.x.abs() < 0.1 && w.y.hypot(w.z) < 0.15),
            "no neuron on the bar"
        );
    }

    #[test]
    fn a_torus_is_declined() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let points: Vec<DVec3> = (0..20_000)
            .map(|_| {
                let tau = std::f64::consts::TAU;
                let (u, v): (f64, f64) = (rng.gen_range(0.0..tau), rng.gen_range(0.0..tau));
                let r = 0.7 + 0.25 * v.cos();
                DVec3::new(r * u.cos(), r * u.sin(), 0.25 * v.sin())
            })
            .collect();
        let (weights, info) = wrap(&Dome::new(6), &points, &WrapParams::DEFAULT);
        assert!(weights.is_none());
        assert_eq!(info.surface_genus, 1);
    }
}
