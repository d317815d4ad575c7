//! Placement of the dome on a closed genus-0 surface `M0` that has a bijective sphere map
//! `φ: M0 → S²` (the wrapping stage's conformal map), with about equal areas per triangle.
//!
//! The conformal map shrinks every protrusion exponentially: on a horse, `M0`'s triangles on
//! the lower legs get 10⁻¹¹ of their share of the sphere. The dome pulled back through `φ` as
//! it is leaves the limbs with no vertices, and a local relaxation cannot carry hundreds of
//! them down a leg (it spreads like diffusion). So the dome is placed coarse to fine, at
//! frequencies `⌈f / 2^j⌉`:
//!
//! 1. every triangle of `M0` belongs to the dome triangle its image's centroid falls in; a
//!    dome triangle's *mass* is the area of `M0` it holds (not its chord area: a limb with
//!    too few vertices has thin chord triangles, and equalizing chord areas empties it);
//! 2. at the coarsest level (a few dozen vertices) each vertex moves on the sphere to balance
//!    the masses across its edges: toward the heavier triangle of each edge, by half the
//!    excess over the mass that moving the edge a unit sweeps (`∫ ρ` along it, `ρ` the
//!    density of `M0`'s area per sphere area). Steps shrink by themselves where `ρ` is high,
//!    so vertices enter the limbs' caps without overshooting them;
//! 3. at the finer levels each vertex moves halfway (on the sphere) to the point of its
//!    fan's part of `M0` nearest that part's 3D centroid: Lloyd's relaxation on `M0` itself,
//!    which gives vertices of uniform density on `M0` (moving toward the centroid within the
//!    tangent plane instead loses the limbs: where a leg leaves a belly, the leg lies along
//!    the belly's normal);
//! 4. a move that would turn a dome triangle over on the sphere is undone, so the images stay
//!    an embedded triangulation and their pull-back a valid one of `M0`;
//! 5. each finer dome starts from the coarser one's map (its points located in the coarser
//!    dome and carried by that triangle's images, piecewise gnomonic).
//!
//! Deterministic: Jacobi updates and fixed-order sums.
//!
//! Measured at f = 16 with the wrapping schedule (`Params::wrapped`), against the previous
//! equalizer (a spherical SOM on `φ(M0)`): max distance to the ground truth horse 18.6% →
//! 5.0% of the diagonal, armadillo 7.5% → 5.8%, spot 2.8% → 1.6%, Igea unchanged (0.76%);
//! but with 30 iterations per level the triangles on limbed shapes were poor (a third of
//! the angles below 30° on the horse). The relaxation trades angles for reach at every
//! iteration, on the body as well as on the limbs, so the wrapping stage now takes 3 per
//! level ([`WrapParams::DEFAULT`](crate::engine::wrap::WrapParams::DEFAULT)). Still work in progress
//! (issue 9).

use glam::DVec3;
use rayon::prelude::*;

use crate::engine::dome::locate::SphereLocator;
use crate::engine::dome::Dome;
use crate::engine::wrap::isosurface::SurfaceMesh;

/// `φ` of a surface and its inverse by point location.
pub struct SurfaceMap<'a> {
    pub mesh: &'a SurfaceMesh,
    /// `φ` of each vertex of the mesh (unit vectors).
    pub u: &'a [DVec3],
    pub locator: SphereLocator<'a>,
}

impl<'a> SurfaceMap<'a> {
    pub fn new(mesh: &'a SurfaceMesh, u: &'a [DVec3]) -> SurfaceMap<'a> {
        SurfaceMap {
            mesh,
            u,
            locator: SphereLocator::new(u, &mesh.triangles),
        }
    }

    /// `φ⁻¹(y)`.
    pub fn pull_back(&self, y: DVec3) -> DVec3 {
        self.locator.pull_back(y, &self.mesh.positions)
    }
}

/// Iterations at each level and the coarsest frequency.
#[derive(Debug, Clone, Copy)]
pub struct EqualizeParams {
    pub iterations: u32,
    pub coarsest: u32,
}

/// The frequencies visited, coarsest first, ending at `f`: `⌈f / 2^j⌉`.
pub fn levels(f: u32, coarsest: u32) -> Vec<u32> {
    let mut out = vec![f];
    let mut g = f;
    while g > coarsest.max(1) {
        g = g.div_ceil(2);
        out.push(g);
    }
    out.reverse();
    out.dedup();
    out
}

/// The images `y_i` of `dome`'s vertices (unit vectors): `φ⁻¹(y_i)` is where vertex `i`
/// starts on `M0`.
pub fn equal_area_images(dome: &Dome, map: &SurfaceMap, params: &EqualizeParams) -> Vec<DVec3> {
    let parts = Parts::new(map);
    let mut coarse: Option<(Dome, Vec<DVec3>)> = None;
    for f in levels(dome.frequency, params.coarsest) {
        if f == dome.frequency {
            break;
        }
        let level = Dome::new(f);
        let y = place(&level, coarse.as_ref(), map, &parts, params.iterations);
        coarse = Some((level, y));
    }
    place(dome, coarse.as_ref(), map, &parts, params.iterations)
}

/// One level: the dome's images, starting from the coarser level's map (or the dome's own
/// points at the coarsest), after `iterations` of relaxation.
fn place(
    level: &Dome,
    coarse: Option<&(Dome, Vec<DVec3>)>,
    map: &SurfaceMap,
    parts: &Parts,
    iterations: u32,
) -> Vec<DVec3> {
    let (mut y, step) = match coarse {
        None => (level.positions.clone(), Step::Balance),
        Some((c, cy)) => (carry(c, cy, level), Step::Lloyd),
    };
    for _ in 0..iterations {
        relax(level, map, parts, &mut y, step);
    }
    y
}

/// `M0`'s triangles as pieces of mass: the centroid of the image (unit vector), the area on
/// `M0`, the 3D centroid, and `ρ`, the area on `M0` per area on the sphere.
struct Parts {
    image: Vec<DVec3>,
    area: Vec<f64>,
    centroid: Vec<DVec3>,
    rho: Vec<f64>,
}

impl Parts {
    fn new(map: &SurfaceMap) -> Parts {
        let mesh = map.mesh;
        let rows: Vec<(DVec3, f64, DVec3, f64)> = mesh
            .triangles
            .par_iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
                let [ua, ub, uc] = t.map(|i| map.u[i as usize]);
                let area = 0.5 * (b - a).cross(c - a).length();
                let sphere = (0.5 * (ub - ua).cross(uc - ua).length()).max(1e-300);
                (
                    (ua + ub + uc).normalize_or_zero(),
                    area,
                    (a + b + c) / 3.0,
                    area / sphere,
                )
            })
            .collect();
        Parts {
            image: rows.iter().map(|r| r.0).collect(),
            area: rows.iter().map(|r| r.1).collect(),
            centroid: rows.iter().map(|r| r.2).collect(),
            rho: rows.iter().map(|r| r.3).collect(),
        }
    }
}

/// Which part of `M0` each dome triangle holds.
struct Assignment {
    mass: Vec<f64>,
    moment: Vec<DVec3>,
    /// `members[start[t]..start[t + 1]]`: the `M0` triangles of dome triangle `t`, ascending.
    start: Vec<u32>,
    members: Vec<u32>,
}

impl Assignment {
    fn new(dome: &Dome, y: &[DVec3], parts: &Parts) -> Assignment {
        let loc = SphereLocator::new(y, &dome.triangles);
        let owner: Vec<u32> = parts.image.par_iter().map(|&q| loc.locate(q).0).collect();
        let nt = dome.triangles.len();
        let (mut mass, mut moment) = (vec![0.0f64; nt], vec![DVec3::ZERO; nt]);
        let mut start = vec![0u32; nt + 1];
        for (j, &t) in owner.iter().enumerate() {
            mass[t as usize] += parts.area[j];
            moment[t as usize] += parts.centroid[j] * parts.area[j];
            start[t as usize + 1] += 1;
        }
        for t in 0..nt {
            start[t + 1] += start[t];
        }
        let mut fill = start.clone();
        let mut members = vec![0u32; owner.len()];
        for (j, &t) in owner.iter().enumerate() {
            members[fill[t as usize] as usize] = j as u32;
            fill[t as usize] += 1;
        }
        Assignment {
            mass,
            moment,
            start,
            members,
        }
    }

    fn members(&self, t: u32) -> &[u32] {
        &self.members[self.start[t as usize] as usize..self.start[t as usize + 1] as usize]
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    Balance,
    Lloyd,
}

/// One Jacobi iteration of `step` on every vertex, then undoing flips.
fn relax(dome: &Dome, map: &SurfaceMap, parts: &Parts, y: &mut [DVec3], step: Step) {
    let asg = Assignment::new(dome, y, parts);
    let old = y.to_vec();
    let moved: Vec<DVec3> = (0..y.len())
        .into_par_iter()
        .map(|v| {
            let q = match step {
                Step::Balance => balance(dome, map, parts, &asg, &old, v),
                Step::Lloyd => lloyd(dome, parts, &asg, &old, v),
            };
            match q.try_normalize() {
                Some(q) => q,
                None => old[v],
            }
        })
        .collect();
    y.copy_from_slice(&moved);
    // A few rounds: undoing one vertex can expose another's flip.
    for _ in 0..8 {
        let bad: Vec<usize> = dome
            .triangles
            .iter()
            .filter(|t| !upright(y, **t))
            .flat_map(|t| t.map(|i| i as usize))
            .collect();
        if bad.is_empty() {
            break;
        }
        for v in bad {
            y[v] = old[v];
        }
    }
}

/// Vertex `v` moved to balance the masses across its edges (unnormalized).
fn balance(
    dome: &Dome,
    map: &SurfaceMap,
    parts: &Parts,
    asg: &Assignment,
    y: &[DVec3],
    v: usize,
) -> DVec3 {
    let (ring, fan) = (&dome.ring[v], &dome.fans[v]);
    let n = ring.len();
    let yv = y[v];
    let rho = |q: DVec3| parts.rho[map.locator.locate(q).0 as usize];
    let (mut delta, mut shortest) = (DVec3::ZERO, f64::INFINITY);
    for k in 0..n {
        // Edge (v, a) between fan triangles k (then ring[k + 1]) and k − 1 (ring[k − 1]).
        let a = y[ring[k] as usize];
        let (right, left) = (fan[k] as usize, fan[(k + n - 1) % n] as usize);
        let len = (a - yv).length();
        shortest = shortest.min(len);
        let sweep = (0..SAMPLES)
            .map(|i| rho((yv + (a - yv) * ((i as f64 + 0.5) / SAMPLES as f64)).normalize()))
            .sum::<f64>()
            / SAMPLES as f64
            * len;
        if !(sweep > 0.0) {
            continue;
        }
        let (heavy, light, far) = if asg.mass[right] >= asg.mass[left] {
            (right, left, ring[(k + 1) % n])
        } else {
            (left, right, ring[(k + n - 1) % n])
        };
        let mut dir = yv.cross(a - yv).normalize_or_zero();
        if dir.dot(y[far as usize] - yv) < 0.0 {
            dir = -dir;
        }
        delta += dir * ((asg.mass[heavy] - asg.mass[light]) / (2.0 * sweep));
    }
    yv + (delta * DAMPING).clamp_length_max(0.25 * shortest)
}

/// Vertex `v` moved halfway to the point of its fan's part of `M0` nearest that part's
/// centroid (unnormalized).
fn lloyd(dome: &Dome, parts: &Parts, asg: &Assignment, y: &[DVec3], v: usize) -> DVec3 {
    let (mut num, mut den) = (DVec3::ZERO, 0.0);
    for &t in &dome.fans[v] {
        num += asg.moment[t as usize];
        den += asg.mass[t as usize];
    }
    if !(den > 0.0) {
        return y[v];
    }
    let c = num / den;
    let mut best = (f64::INFINITY, y[v]);
    for &t in &dome.fans[v] {
        for &j in asg.members(t) {
            let d = (parts.centroid[j as usize] - c).length_squared();
            if d < best.0 {
                best = (d, parts.image[j as usize]);
            }
        }
    }
    y[v] + (best.1 - y[v]) * 0.5
}

/// Points along an edge where `ρ` is sampled.
const SAMPLES: usize = 5;
/// Each vertex balances up to six edges at once; a full step on each would overshoot.
const DAMPING: f64 = 0.3;

/// The finer dome's points carried through the coarser dome's map (piecewise gnomonic).
fn carry(coarse: &Dome, images: &[DVec3], fine: &Dome) -> Vec<DVec3> {
    crate::engine::dome::locate::carry(coarse, images, fine)
        .into_iter()
        .map(DVec3::normalize)
        .collect()
}

/// Whether the dome triangle turns the right way round on the sphere.
fn upright(y: &[DVec3], t: [u32; 3]) -> bool {
    let [a, b, c] = t.map(|i| y[i as usize]);
    (b - a).cross(c - a).dot(a + b + c) > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_halve_down_to_the_coarsest() {
        assert_eq!(levels(16, 2), vec![2, 4, 8, 16]);
        assert_eq!(levels(13, 2), vec![2, 4, 7, 13]);
        assert_eq!(levels(2, 2), vec![2]);
        assert_eq!(levels(1, 2), vec![1]);
    }

    /// The dome's triangles' areas on `mesh` after pulling `y` back: their spread
    /// (standard deviation over mean).
    fn area_spread(dome: &Dome, map: &SurfaceMap, y: &[DVec3]) -> f64 {
        let p: Vec<DVec3> = y.iter().map(|&q| map.pull_back(q)).collect();
        let a: Vec<f64> = dome
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| p[i as usize]);
                0.5 * (b - a).cross(c - a).length()
            })
            .collect();
        let mean = a.iter().sum::<f64>() / a.len() as f64;
        (a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / a.len() as f64).sqrt() / mean
    }

    /// A fine dome stretched into a long ellipsoid, mapped back to the sphere by the
    /// stretch's inverse (a bijection far from equal-area: the ends get too little of the
    /// sphere): the placed dome's triangles have much more even areas than the dome pulled
    /// back as it is, and none is turned over on the sphere.
    #[test]
    fn areas_even_out_on_an_elongated_ellipsoid() {
        let fine = Dome::new(40);
        // Stretch along x, then squeeze the middle so the ends are thin protrusions.
        let positions: Vec<DVec3> = fine
            .positions
            .iter()
            .map(|p| {
                let r = 0.35 + 0.65 * (1.0 - p.x * p.x);
                DVec3::new(4.0 * p.x, r * p.y, r * p.z)
            })
            .collect();
        let mesh = SurfaceMesh {
            positions,
            triangles: fine.triangles.clone(),
        };
        let u = fine.positions.clone();
        let map = SurfaceMap::new(&mesh, &u);
        let dome = Dome::new(8);
        let before = area_spread(&dome, &map, &dome.positions);
        let y = equal_area_images(
            &dome,
            &map,
            &EqualizeParams {
                iterations: 30,
                coarsest: 2,
            },
        );
        let after = area_spread(&dome, &map, &y);
        assert!(after < 0.5 * before, "area spread {before} -> {after}");
        assert!(dome.triangles.iter().all(|t| upright(&y, *t)));
    }
}
