//! Point location in a spherical triangulation: for a unit vector `q`, the triangle
//! `(u_a, u_b, u_c)` of a mesh mapped onto the sphere that the ray from the origin through `q`
//! crosses, with gnomonic barycentric coordinates `λ ∝ (q·(u_b×u_c), q·(u_c×u_a), q·(u_a×u_b))`.
//! Pulling a point back through the map is then `Σ λ x` over the triangle's 3D positions.
//!
//! An R*-tree over each triangle's bounding box, grown to hold the spherical cap above the
//! chord triangle, gives the candidates; if numerical gaps leave no triangle containing `q`,
//! the candidate with the least negative coordinate wins (then the nearest vertex).

use glam::DVec3;
use rayon::prelude::*;
use rstar::{RTree, RTreeObject, AABB};

use crate::engine::dome::Dome;

struct Cap {
    tri: u32,
    lo: [f64; 3],
    hi: [f64; 3],
}

impl RTreeObject for Cap {
    type Envelope = AABB<[f64; 3]>;
    fn envelope(&self) -> Self::Envelope {
        AABB::from_corners(self.lo, self.hi)
    }
}

pub struct SphereLocator<'a> {
    u: &'a [DVec3],
    triangles: &'a [[u32; 3]],
    tree: RTree<Cap>,
    vertices: RTree<rstar::primitives::GeomWithData<[f64; 3], u32>>,
}

impl<'a> SphereLocator<'a> {
    /// `u`: unit vectors, one per vertex; `triangles` wound counter-clockwise seen from outside.
    pub fn new(u: &'a [DVec3], triangles: &'a [[u32; 3]]) -> SphereLocator<'a> {
        let caps = triangles
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let [a, b, c] = t.map(|v| u[v as usize]);
                let mut lo = a.min(b).min(c);
                let mut hi = a.max(b).max(c);
                // The cap rises above the chord plane by at most 1 − cos of its angular
                // radius; a little more for safety.
                let m = (a + b + c).normalize_or_zero();
                let cos = m.dot(a).min(m.dot(b)).min(m.dot(c)).clamp(-1.0, 1.0);
                let bulge = (1.0 - cos) * 1.5 + 1e-9;
                lo -= DVec3::splat(bulge);
                hi += DVec3::splat(bulge);
                Cap {
                    tri: i as u32,
                    lo: lo.to_array(),
                    hi: hi.to_array(),
                }
            })
            .collect();
        let vertices = RTree::bulk_load(
            u.iter()
                .enumerate()
                .map(|(i, p)| rstar::primitives::GeomWithData::new(p.to_array(), i as u32))
                .collect(),
        );
        SphereLocator {
            u,
            triangles,
            tree: RTree::bulk_load(caps),
            vertices,
        }
    }

    /// The triangle the ray through `q` crosses and the barycentric coordinates there.
    pub fn locate(&self, q: DVec3) -> (u32, [f64; 3]) {
        let mut best: Option<(f64, u32, [f64; 3])> = None;
        for cap in self
            .tree
            .locate_in_envelope_intersecting(&AABB::from_point(q.to_array()))
        {
            let [a, b, c] = self.triangles[cap.tri as usize].map(|v| self.u[v as usize]);
            if (a + b + c).dot(q) <= 0.0 {
                continue;
            }
            let l = [q.dot(b.cross(c)), q.dot(c.cross(a)), q.dot(a.cross(b))];
            let sum = l[0] + l[1] + l[2];
            if !(sum > 0.0) {
                continue;
            }
            let l = l.map(|x| x / sum);
            let worst = l[0].min(l[1]).min(l[2]);
            if best.is_none_or(|(w, t, _)| worst > w || (worst == w && cap.tri < t)) {
                best = Some((worst, cap.tri, l));
            }
        }
        match best {
            Some((w, t, l)) if w > -1e-3 => {
                let l = l.map(|x| x.max(0.0));
                let s = l[0] + l[1] + l[2];
                (t, l.map(|x| x / s))
            }
            _ => {
                let v = self
                    .vertices
                    .nearest_neighbor(&q.to_array())
                    .map_or(0, |n| n.data);
                // A triangle of the nearest vertex, with all weight on it.
                let t = self
                    .triangles
                    .iter()
                    .position(|t| t.contains(&v))
                    .unwrap_or(0) as u32;
                let tri = self.triangles[t as usize];
                (t, tri.map(|x| if x == v { 1.0 } else { 0.0 }))
            }
        }
    }

    /// `Σ λ x` for the triangle the ray through `q` crosses.
    pub fn pull_back(&self, q: DVec3, positions: &[DVec3]) -> DVec3 {
        let (t, l) = self.locate(q);
        let tri = self.triangles[t as usize];
        (0..3).map(|k| positions[tri[k] as usize] * l[k]).sum()
    }

    /// [`carry`] with this locator (built over the coarse dome), for callers that carry
    /// several sets of values through the same dome.
    pub fn carry(&self, values: &[DVec3], fine: &Dome) -> Vec<DVec3> {
        fine.positions
            .par_iter()
            .map(|&q| self.pull_back(q, values))
            .collect()
    }
}

/// A finer dome's points carried through values at a coarser dome's vertices: each fine point
/// takes the coarse triangle it lies in and the values at its corners, weighted by its gnomonic
/// barycentric coordinates there. Coarse vertices that the fine dome shares keep their values.
pub fn carry(coarse: &Dome, values: &[DVec3], fine: &Dome) -> Vec<DVec3> {
    SphereLocator::new(&coarse.positions, &coarse.triangles).carry(values, fine)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::dome::Dome;

    #[test]
    fn locating_dome_vertices_of_a_finer_dome_recovers_the_sphere() {
        let coarse = Dome::new(6);
        let loc = SphereLocator::new(&coarse.positions, &coarse.triangles);
        for q in Dome::new(13).positions {
            let (t, l) = loc.locate(q);
            assert!(l.iter().all(|&x| x >= 0.0));
            let tri = coarse.triangles[t as usize];
            // Gnomonic coordinates reproduce the direction exactly.
            let p: DVec3 = (0..3)
                .map(|k| coarse.positions[tri[k] as usize] * l[k])
                .sum();
            assert!(p.normalize().distance(q) < 1e-12, "{q} -> {p}");
        }
    }
}
