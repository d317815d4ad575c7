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
//!    give them few vertices. A spherical SOM on the sphere itself (the online CSSM of
//!    [`train`], with `φ` of `M0`'s vertices as its inputs, whose density there is the area
//!    `φ` squeezes into each cap) moves the dome's points toward those caps;
//! 5. pull-back: neuron `i` starts at `φ⁻¹(ω_i)` on `M0` ([`sphere_locate`]).
//!
//! All in normalized coordinates; deterministic (the SOM's own seeded order, ordered
//! reductions elsewhere).

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::cloud_topology;
use super::dome::Dome;
use super::isosurface::{self, SurfaceMesh};
use super::solid;
use super::sphere_flow;
use super::sphere_locate::SphereLocator;
use super::train::{self, Checkpoint, Mapping, Method, TrainParams};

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
    /// Epochs of the equalizing SOM on the sphere (0 = pull the uniform dome back as it is).
    pub equalize_epochs: u32,
    /// Its learning rate's end points and its starting σ (radians; it ends at 1.5 dome
    /// spacings).
    pub equalize_alpha: (f64, f64),
    pub equalize_sigma: f64,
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
        equalize_epochs: 10,
        equalize_alpha: (0.05, 0.01),
        equalize_sigma: 0.25,
    };
}

/// What the stage found, for reports and the caller's fallback.
#[derive(Debug, Clone, Serialize)]
pub struct WrapInfo {
    pub spacing: f64,
    pub radius: f64,
    pub cell: f64,
    pub lattice: [usize; 3],
    pub surface_vertices: usize,
    pub surface_genus: i64,
    pub flipped: usize,
    pub dome_flipped: usize,
}

/// The starting weights (normalized), or `None` with what was found when the surface is
/// not a sphere or cannot be mapped onto one.
pub fn wrap(
    dome: &Dome,
    points: &[DVec3],
    params: &WrapParams,
    seed: u64,
) -> (Option<Vec<DVec3>>, WrapInfo) {
    let (mesh, mut info) = closed_surface(points, params);
    if mesh.triangles.len() < 8 || info.surface_genus != 0 {
        return (None, info);
    }
    let u = sphere_flow::sphere_map(
        &mesh,
        params.flow_steps as usize,
        params.tau,
        params.roundness,
    );
    info.flipped = sphere_flow::flipped(&u, &mesh.triangles);
    if info.flipped > 0 {
        return (None, info);
    }
    let omega = equalize(dome, &mesh, &u, params, seed);
    let locator = SphereLocator::new(&u, &mesh.triangles);
    info.dome_flipped = sphere_flow::flipped(&omega, &dome.triangles);
    let weights: Vec<DVec3> = omega
        .iter()
        .map(|&q| locator.pull_back(q, &mesh.positions))
        .collect();
    (Some(weights), info)
}

/// Steps 1 and 2: the cloud's closed surface `M0` (largest component) and what was found.
pub fn closed_surface(points: &[DVec3], params: &WrapParams) -> (SurfaceMesh, WrapInfo) {
    // The median nearest-neighbour distance (the shared estimate is twice that).
    let spacing = cloud_topology::sample_spacing(points) / 2.0;
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in points {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let longest = (hi - lo).max_element().max(1e-12);
    let cell = longest / params.max_cells.max(1) as f64;
    let radius = (params.radius_spacings * spacing).max(params.radius_cells * cell);
    let s = solid::solid(points, radius, cell);
    let depth = radius - params.erode_margin * cell;
    let s = if depth > 0.0 { s.eroded(depth) } else { s };
    let mesh = isosurface::boundary(&s);
    let info = WrapInfo {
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
        flipped: 0,
        dome_flipped: 0,
    };
    (mesh, info)
}

/// The dome's points on the sphere after a spherical SOM on `φ(M0)`'s vertices (every vertex
/// of `M0` stands for about the same surface area, the lattice's): unit vectors.
fn equalize(
    dome: &Dome,
    mesh: &SurfaceMesh,
    u: &[DVec3],
    wp: &WrapParams,
    seed: u64,
) -> Vec<DVec3> {
    let epochs = wp.equalize_epochs;
    if epochs == 0 {
        return dome.positions.clone();
    }
    // At most ~16k inputs: the SOM only needs the density, not every vertex.
    let step = (mesh.positions.len() / 16_000).max(1);
    let inputs: Vec<DVec3> = u.iter().step_by(step).copied().collect();
    let spacing = dome.mean_edge_angle();
    let params = TrainParams {
        method: Method::Cssm,
        mapping: Mapping::Conformal,
        epochs,
        alpha: wp.equalize_alpha,
        sigma: (wp.equalize_sigma, (1.5 * spacing).min(wp.equalize_sigma)),
        seed,
        cutoff: 1e-4,
        snapshot_every: 0,
    };
    let start = Checkpoint {
        epoch: 0,
        weights: dome.positions.clone(),
        log_m: vec![0.0; dome.vertex_count()],
    };
    match train::train(
        dome,
        &inputs,
        &params,
        start,
        &AtomicBool::new(false),
        Duration::from_secs(3600),
        &mut |_| {},
    ) {
        Ok(t) => t.weights.iter().map(|w| w.normalize_or_zero()).collect(),
        Err(_) => dome.positions.clone(),
    }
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
        let (weights, info) = wrap(&dome, &points, &WrapParams::DEFAULT, 0);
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
        let (weights, info) = wrap(&Dome::new(6), &points, &WrapParams::DEFAULT, 0);
        assert!(weights.is_none());
        assert_eq!(info.surface_genus, 1);
    }
}
