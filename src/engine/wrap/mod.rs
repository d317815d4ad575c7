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
//!    give them few vertices. [`equalize`] places the dome
//!    coarse to fine so that its triangles have about equal areas on `M0`;
//! 5. pull-back: neuron `i` starts at `φ⁻¹(ω_i)` on `M0`
//!    ([`dome::locate`](crate::engine::dome::locate)).
//!
//! All in normalized coordinates; deterministic (no seeded step, ordered reductions).

pub mod equalize;
pub mod isosurface;
pub mod solid;
pub mod sphere_flow;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::engine::cloud::topology as cloud_topology;
use crate::engine::dome::Dome;
use crate::engine::geom::bbox::bbox;
use crate::engine::geom::mesh::flipped;
use equalize::{equal_area_images, EqualizeParams, SurfaceMap};
use isosurface::SurfaceMesh;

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
    /// Equal-area relaxation ([`equalize`]): iterations at each level (0 = pull the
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
    /// ... unless its mean width (twice its volume over its area) is at least this many
    /// cells: a shell grown around one layer of samples is about 2 cells wide whatever the
    /// lattice (its faces lie about a cell either side of the samples: igea-50k-hole 2.1),
    /// a real thin wall is that plus its own width (a vase whose wall is 1.8 cells: 3.7, its
    /// thickest part 2.1 cells). 0 = thickness alone decides.
    #[serde(default)]
    pub min_mean_width_cells: f64,
    /// When the surface at `max_cells` has a handle (two parts closer than the near radius,
    /// such as fingers, may have been bridged), try finer lattices, each a third finer, up to
    /// this many cells (0 = decline at once). The near radius shrinks with the cell until it
    /// reaches `radius_spacings` sample spacings; no finer lattice is tried after that, nor
    /// after one whose surface has more handles or a thin solid (the near radius no longer
    /// closes the gaps between samples, and the shell tore). A real handle keeps its genus, and
    /// the stage declines with the first lattice's surface (the
    /// cloud's own estimate, [`cloud_topology`](crate::engine::cloud::topology), is no arbiter: its closing bridges gaps of
    /// about 12 sample spacings, wider than the lattice's on a dense cloud, narrower on a
    /// sparse one).
    #[serde(default)]
    pub handle_retry_cells: u32,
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
        min_mean_width_cells: 3.0,
        handle_retry_cells: 171,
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
    /// The solid's mean width in cells, twice its volume over its boundary's area (see
    /// [`WrapParams::min_mean_width_cells`]; absent in older reports).
    #[serde(default)]
    pub mean_width_cells: f64,
    pub flipped: usize,
    pub dome_flipped: usize,
    /// Finer lattices tried because the surface had a handle (see
    /// [`WrapParams::handle_retry_cells`]); `lattice` and `cell` are those of the surface
    /// wrapped, or where none was genus 0, of the first.
    #[serde(default)]
    pub handle_retries: u32,
}

/// The starting weights (normalized), or `None` with what was found when the surface is
/// not a sphere or cannot be mapped onto one.
pub fn wrap(dome: &Dome, points: &[DVec3], params: &WrapParams) -> (Option<Vec<DVec3>>, WrapInfo) {
    let (mesh, mut info) = closed_surface_without_bridges(points, params);
    if mesh.triangles.len() < 8 || info.surface_genus != 0 || info.is_shell(params) {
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
    info.flipped = flipped(&u, &mesh.triangles);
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
    info.dome_flipped = flipped(&omega, &dome.triangles);
    let weights: Vec<DVec3> = omega
        .iter()
        .map(|&q| map.locator.pull_back(q, &mesh.positions))
        .collect();
    (Some(weights), info)
}

impl WrapInfo {
    /// Whether the solid is the scan's own shell (a hole in the scan let the flood inside):
    /// thinner than [`WrapParams::min_thickness_cells`] and narrower on average than
    /// [`WrapParams::min_mean_width_cells`].
    pub fn is_shell(&self, params: &WrapParams) -> bool {
        let wall = params.min_mean_width_cells > 0.0
            && self.mean_width_cells >= params.min_mean_width_cells;
        self.thickness_cells < params.min_thickness_cells && !wall
    }
}

/// Twice the volume a closed surface bounds over its area (a slab's width; 0 when empty).
fn mean_width(mesh: &SurfaceMesh) -> f64 {
    let (mut volume, mut area) = (0.0, 0.0);
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
        volume += a.dot(b.cross(c)) / 6.0;
        area += (b - a).cross(c - a).length() / 2.0;
    }
    if area > 0.0 {
        2.0 * volume.abs() / area
    } else {
        0.0
    }
}

/// [`closed_surface`], on finer lattices while it has a handle (see
/// [`WrapParams::handle_retry_cells`]).
pub fn closed_surface_without_bridges(
    points: &[DVec3],
    params: &WrapParams,
) -> (SurfaceMesh, WrapInfo) {
    let (mesh, mut info) = closed_surface(points, params);
    let mut tried = *params;
    let (mut genus, mut radius) = (info.surface_genus, info.radius);
    let mut retries = 0;
    while genus > 0 {
        // Finer cells stop helping once the near radius is the sample spacings' share.
        let cells = (tried.max_cells * 4).div_ceil(3);
        if cells > params.handle_retry_cells || radius <= params.radius_spacings * info.spacing {
            break;
        }
        tried.max_cells = cells;
        retries += 1;
        let (finer, finer_info) = closed_surface_at(points, info.spacing, &tried);
        if finer_info.surface_genus == 0 && !finer_info.is_shell(params) {
            info = WrapInfo {
                handle_retries: retries,
                ..finer_info
            };
            return (finer, info);
        }
        // More handles, or a thin solid, on the finer lattice: its near radius no longer
        // closes the gaps between samples (the shell tore), and no finer one will part them.
        if finer_info.surface_genus > genus || finer_info.is_shell(params) {
            break;
        }
        (genus, radius) = (finer_info.surface_genus, finer_info.radius);
    }
    info.handle_retries = retries;
    (mesh, info)
}

/// Steps 1 and 2: the cloud's closed surface `M0` (largest component) and what was found.
pub fn closed_surface(points: &[DVec3], params: &WrapParams) -> (SurfaceMesh, WrapInfo) {
    // The median nearest-neighbour distance (the shared estimate is twice that).
    let spacing = cloud_topology::sample_spacing(points) / 2.0;
    closed_surface_at(points, spacing, params)
}

/// [`closed_surface`] with the cloud's sample spacing already known (it does not change
/// with the lattice).
fn closed_surface_at(
    points: &[DVec3],
    spacing: f64,
    params: &WrapParams,
) -> (SurfaceMesh, WrapInfo) {
    let (lo, hi) = bbox(points);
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
        mean_width_cells: mean_width(&mesh) / cell,
        flipped: 0,
        dome_flipped: 0,
        handle_retries: 0,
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

    /// The largest |sdf| over `points`: how far the farthest lies from the zero set.
    fn worst_off(sdf: fn(DVec3) -> f64, points: &[DVec3]) -> f64 {
        points.iter().map(|p| sdf(*p).abs()).fold(0.0, f64::max)
    }

    /// Signed distance to a capsule from `a` to `b` of radius `r`.
    fn capsule(p: DVec3, a: DVec3, b: DVec3, r: f64) -> f64 {
        let (pa, ba) = (p - a, b - a);
        let h = (pa.dot(ba) / ba.length_squared()).clamp(0.0, 1.0);
        (pa - ba * h).length() - r
    }

    /// Signed distance to a palm with two fingers whose tips lean together: the gap between
    /// them is 0.035 at the tips and wider toward the palm, so the default near radius (0.024:
    /// 2 cells of 1/96 of the height) bridges the tips and closes a loop (a handle the object
    /// does not have), and that of 171 cells (0.014) does not.
    fn two_fingers(p: DVec3) -> f64 {
        let palm = (p * DVec3::new(1.0 / 0.3, 1.0 / 0.2, 1.0 / 0.1)).length() - 1.0;
        let palm = palm * 0.1;
        let fingers = [-1.0, 1.0].map(|s| {
            capsule(
                p,
                DVec3::new(s * 0.16, 0.1, 0.0),
                DVec3::new(s * 0.0825, 0.8, 0.0),
                0.065,
            )
        });
        palm.min(fingers[0]).min(fingers[1])
    }

    /// Signed distance to a vase with a wall 0.02 thick (a tenth of its waist's radius):
    /// the wall around the profile from the axis along the closed foot, out to the belly
    /// and in to the neck, open at the rounded lip.
    fn thin_vase(p: DVec3) -> f64 {
        use glam::DVec2;
        let q = DVec2::new(DVec2::new(p.x, p.z).length(), p.y);
        let profile = [
            (0.0, 0.0),
            (0.25, 0.0),
            (0.35, 0.3),
            (0.2, 0.8),
            (0.25, 1.0),
        ]
        .map(|(r, y)| DVec2::new(r, y));
        // Distance to the profile: to the nearest of its segments, as capsules of radius 0.
        let to_profile = profile
            .windows(2)
            .map(|w| capsule(q.extend(0.0), w[0].extend(0.0), w[1].extend(0.0), 0.0))
            .fold(f64::INFINITY, f64::min);
        to_profile - 0.01
    }

    /// A thin-walled vase is thinner than a shell's 3 cells at the default lattice, yet it
    /// is a solid: its mean width shows the wall, and the stage wraps it (the sphere
    /// schedule would span the mouth). A hole in a scan, by contrast, is declined.
    #[test]
    fn a_thin_walled_vase_is_wrapped_and_a_scan_with_a_hole_is_not() {
        let points = even_samples_of(
            thin_vase,
            0.005,
            DVec3::new(-0.4, -0.05, -0.4),
            DVec3::new(0.4, 1.05, 0.4),
        );
        let dome = Dome::new(8);
        let (weights, info) = wrap(&dome, &points, &WrapParams::DEFAULT);
        assert!(info.thickness_cells < 3.0, "{info:?}");
        assert!(info.mean_width_cells >= 3.0, "{info:?}");
        let weights = weights.expect("the vase is wrapped");
        let worst = worst_off(thin_vase, &weights);
        assert!(worst < 2.0 * info.cell, "worst |sdf| {worst}, {info:?}");
        // Its inside is covered: vertices on the inner face of the wall, below the lip.
        let inner = weights
            .iter()
            .filter(|w| w.y < 0.7 && glam::DVec2::new(w.x, w.z).length() < 0.2)
            .count();
        assert!(inner > 0, "no vertex inside the vase");
        // Deciding by thickness alone declines it.
        let thickness_alone = WrapParams {
            min_mean_width_cells: 0.0,
            ..WrapParams::DEFAULT
        };
        assert!(wrap(&dome, &points, &thickness_alone).0.is_none());
        // One side of a closed surface, open where a cap is cut away (a scan with a hole):
        // the flood goes in and the solid is a shell around the samples.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let scan: Vec<DVec3> = (0..30_000)
            .map(|_| {
                let v = DVec3::new(
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                );
                v.normalize_or_zero() * DVec3::new(1.0, 0.8, 0.6)
            })
            .filter(|v| v.length_squared() > 0.0 && v.z < 0.45)
            .collect();
        let (weights, info) = wrap(&dome, &scan, &WrapParams::DEFAULT);
        assert!(weights.is_none(), "{info:?}");
        assert!(info.mean_width_cells < 3.0, "{info:?}");
    }

    fn fingers_points() -> Vec<DVec3> {
        even_samples_of(
            two_fingers,
            0.01,
            DVec3::new(-0.35, -0.3, -0.15),
            DVec3::new(0.35, 0.9, 0.15),
        )
    }

    /// Points spread evenly over the zero set of `sdf` inside the box `lo`…`hi`: the vertices
    /// of the boundary of the lattice solid `sdf < 0` of cell `h`, moved onto the zero set.
    /// (Projecting random points of a box crowds them onto the convex parts and leaves
    /// creases bare.)
    fn even_samples_of(sdf: fn(DVec3) -> f64, h: f64, lo: DVec3, hi: DVec3) -> Vec<DVec3> {
        let n = ((hi - lo) / h).ceil();
        let lattice = solid::Lattice {
            origin: lo,
            h,
            dims: [n.x as usize + 1, n.y as usize + 1, n.z as usize + 1],
        };
        let field: Vec<f64> = (0..lattice.len()).map(|i| -sdf(lattice.point(i))).collect();
        let s = solid::Solid {
            lattice,
            inside: field.iter().map(|f| *f > 0.0).collect(),
            field: Some(field),
        };
        isosurface::boundary(&s)
            .positions
            .into_iter()
            .map(|p| onto_zero_set(sdf, p))
            .collect()
    }

    fn surface_samples(n: usize) -> Vec<DVec3> {
        samples_of(dumbbell, n, DVec3::new(1.0, 0.5, 0.5))
    }

    /// `n` points on the zero set of `sdf`, drawn in the box of half-sides `half` and moved
    /// onto the surface along the numerical gradient.
    fn samples_of(sdf: fn(DVec3) -> f64, n: usize, half: DVec3) -> Vec<DVec3> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let p = DVec3::new(
                rng.gen_range(-half.x..half.x),
                rng.gen_range(-half.y..half.y),
                rng.gen_range(-half.z..half.z),
            );
            let p = onto_zero_set(sdf, p);
            if sdf(p).abs() < 1e-9 {
                out.push(p);
            }
        }
        out
    }

    /// Newton steps from `p` onto the zero set of `sdf` along its numerical gradient.
    fn onto_zero_set(sdf: fn(DVec3) -> f64, mut p: DVec3) -> DVec3 {
        for _ in 0..20 {
            let e = 1e-6;
            let g = DVec3::new(
                sdf(p + DVec3::X * e) - sdf(p - DVec3::X * e),
                sdf(p + DVec3::Y * e) - sdf(p - DVec3::Y * e),
                sdf(p + DVec3::Z * e) - sdf(p - DVec3::Z * e),
            ) / (2.0 * e);
            p -= g * (sdf(p) / g.length_squared().max(1e-300));
        }
        p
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
        let worst = worst_off(dumbbell, &weights);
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

    /// Two fingers whose tips nearly touch: at the default lattice the near radius bridges
    /// them into a handle; a finer lattice parts them, and its surface is wrapped.
    #[test]
    fn fingers_bridged_at_the_default_lattice_are_parted_on_a_finer_one() {
        let points = fingers_points();
        let (_, first) = closed_surface(&points, &WrapParams::DEFAULT);
        assert_eq!(first.surface_genus, 1, "{first:?}");
        let dome = Dome::new(8);
        let (weights, info) = wrap(&dome, &points, &WrapParams::DEFAULT);
        assert_eq!(info.surface_genus, 0, "{info:?}");
        assert!(info.handle_retries >= 1, "{info:?}");
        let weights = weights.expect("the parted surface is wrapped");
        let worst = worst_off(two_fingers, &weights);
        assert!(worst < 2.0 * info.cell, "worst |sdf| {worst}");
        // Without the retry the stage declines.
        let no_retry = WrapParams {
            handle_retry_cells: 0,
            ..WrapParams::DEFAULT
        };
        assert!(wrap(&dome, &points, &no_retry).0.is_none());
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
        // The hole stays on finer lattices (or their shells tear): the first one's surface
        // is what the stage reports.
        assert!(info.handle_retries >= 1);
    }
}
