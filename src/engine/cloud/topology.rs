//! The topology of the object a cloud was sampled from, estimated from the cloud alone
//! (independently of any mesh): how many handles (through-holes) it has.
//!
//! A sphere can be deformed onto a surface of genus 0 only; on a part with a through-hole the
//! map must span a membrane across the hole. This estimate lets the report say so.
//!
//! # Method
//!
//! 1. **Sample spacing** `s`: twice the median distance from a point to its nearest other
//!    point (for points spread uniformly over a surface with `1/s²` points per unit area the
//!    median nearest-neighbour distance is `√(ln 2 / π) s ≈ 0.47 s`).
//! 2. **Voxels** of side `h = 2 s` (coarser if the grid would exceed [`MAX_CELLS`] per axis).
//!    A voxel is occupied when it holds a point and its 3×3×3 neighbourhood holds at least
//!    [`MIN_NEIGHBOURHOOD_POINTS`] points (an isolated outlier is dropped; a surface sample's
//!    neighbourhood holds dozens), then the occupied set is dilated by one voxel, which
//!    joins neighbouring samples into a connected shell.
//! 3. **Closing small scan holes**: the shell is dilated by [`CLOSING_VOXELS`] more voxels
//!    (a cube), everything not reachable from the grid's border through empty voxels
//!    (6-connected) is filled in (the object's inside), and the filled solid is eroded back
//!    by the same cube. Holes in the scan narrower than about `2 × (CLOSING_VOXELS + 1)`
//!    voxels close; an open scan's remaining big hole leaves a cup, which is still genus 0.
//! 4. **Genus**: the solid is a union of closed unit cubes; its Euler characteristic is
//!    `χ = V − E + F − C` over its distinct vertices, edges, faces and cubes. It has no
//!    cavities (they were filled), so each of its `b0` components (26-connected) is a
//!    handlebody with `χ = 1 − g`, and the total genus is `b0 − χ`.
//!
//! # Limits
//!
//! - A through-hole narrower than the closing (about `6 h = 12 s`, some 3% of the diagonal at
//!   50k points) is closed and not seen; two parts of the object closer than that (an arm
//!   resting against the body, a tail touching a leg) are bridged and count as a handle.
//! - An open scan with two or more holes wider than the closing (a tube) counts as genus ≥ 1,
//!   as a tube really is; one big hole (the bunny's base) is fine.
//! - The estimate needs a roughly uniform sampling; where the density drops far below the
//!   median the shell may tear and count a spurious hole (a cup, genus 0) or handle.

use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::engine::cloud::point_tree::PointTree;

/// Voxel side in units of the sample spacing.
pub const VOXEL_SPACINGS: f64 = 2.0;
/// Largest grid extent, in voxels, along the cloud's longest side.
pub const MAX_CELLS: usize = 200;
/// Smallest grid extent along the longest side (so that sparse clouds still get a grid).
pub const MIN_CELLS: usize = 16;
/// A voxel counts only when its 3×3×3 neighbourhood holds at least this many points.
pub const MIN_NEIGHBOURHOOD_POINTS: u32 = 4;
/// Dilation (then erosion) in voxels that closes small scan holes.
pub const CLOSING_VOXELS: usize = 2;
/// At most this many points are used to estimate the spacing (evenly strided).
const SPACING_SAMPLE: usize = 5_000;

/// What the estimate found (the report's `cloud_topology` block).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CloudTopology {
    /// The estimated genus (number of handles) of the sampled object, `None` when the cloud
    /// is too degenerate (flat, a single point) to build a grid.
    pub genus: Option<u32>,
    /// Connected components of the voxel solid (26-connected).
    pub components: usize,
    /// Euler characteristic of the voxel solid.
    pub euler_characteristic: i64,
    /// The sample spacing `s` (cloud units).
    pub sample_spacing: f64,
    /// The voxel side `h` (cloud units).
    pub voxel_size: f64,
    /// The grid's size in voxels.
    pub grid: [usize; 3],
    pub method: &'static str,
}

/// A boolean voxel grid, x fastest.
#[derive(Clone)]
struct Grid {
    n: [usize; 3],
    v: Vec<bool>,
}

impl Grid {
    fn new(n: [usize; 3]) -> Grid {
        Grid {
            n,
            v: vec![false; n[0] * n[1] * n[2]],
        }
    }
    fn idx(&self, x: usize, y: usize, z: usize) -> usize {
        (z * self.n[1] + y) * self.n[0] + x
    }
    /// Occupancy at signed coordinates; outside the grid is empty.
    fn at(&self, x: i64, y: i64, z: i64) -> bool {
        if x < 0 || y < 0 || z < 0 {
            return false;
        }
        let (x, y, z) = (x as usize, y as usize, z as usize);
        x < self.n[0] && y < self.n[1] && z < self.n[2] && self.v[self.idx(x, y, z)]
    }
    fn stride(&self, axis: usize) -> usize {
        [1, self.n[0], self.n[0] * self.n[1]][axis]
    }

    /// Max (`dilate`) or min (erode) filter with a cube of half-width `r`, one axis at a time;
    /// outside the grid counts as empty.
    fn cube_filter(&self, r: usize, dilate: bool) -> Grid {
        let n = self.n;
        let mut cur = self.v.clone();
        let mut prefix = vec![0usize; n.iter().max().copied().unwrap_or(0) + 1];
        for axis in 0..3 {
            let (len, st) = (n[axis], self.stride(axis));
            let (a_axis, b_axis) = match axis {
                0 => (1, 2),
                1 => (0, 2),
                _ => (0, 1),
            };
            let mut next = vec![false; cur.len()];
            for b in 0..n[b_axis] {
                for a in 0..n[a_axis] {
                    // The line along `axis` through (a, b).
                    let start = a * self.stride(a_axis) + b * self.stride(b_axis);
                    for i in 0..len {
                        prefix[i + 1] = prefix[i] + cur[start + i * st] as usize;
                    }
                    for i in 0..len {
                        let lo = i.saturating_sub(r);
                        let hi = (i + r + 1).min(len);
                        let count = prefix[hi] - prefix[lo];
                        next[start + i * st] = if dilate {
                            count > 0
                        } else {
                            // Cells beyond the border are empty, so a window that leaves the
                            // grid is never full.
                            i >= r && i + r < len && count == hi - lo
                        };
                    }
                }
            }
            cur = next;
        }
        Grid { n, v: cur }
    }

    /// Cells reachable from the border through empty cells (6-connected).
    fn exterior(&self) -> Vec<bool> {
        let n = self.n;
        let mut seen = vec![false; self.v.len()];
        let mut stack = Vec::new();
        for z in 0..n[2] {
            for y in 0..n[1] {
                for x in 0..n[0] {
                    let border = x == 0
                        || y == 0
                        || z == 0
                        || x + 1 == n[0]
                        || y + 1 == n[1]
                        || z + 1 == n[2];
                    let i = self.idx(x, y, z);
                    if border && !self.v[i] && !seen[i] {
                        seen[i] = true;
                        stack.push([x, y, z]);
                    }
                }
            }
        }
        while let Some([x, y, z]) = stack.pop() {
            let c = [x as i64, y as i64, z as i64];
            for axis in 0..3 {
                for d in [-1i64, 1] {
                    let mut q = c;
                    q[axis] += d;
                    if q.iter().zip(&n).any(|(&v, &m)| v < 0 || v >= m as i64) {
                        continue;
                    }
                    let i = self.idx(q[0] as usize, q[1] as usize, q[2] as usize);
                    if !self.v[i] && !seen[i] {
                        seen[i] = true;
                        stack.push([q[0] as usize, q[1] as usize, q[2] as usize]);
                    }
                }
            }
        }
        seen
    }

    /// Connected components of the occupied cells, 26-connected.
    fn components(&self) -> usize {
        let n = self.n;
        let mut seen = vec![false; self.v.len()];
        let mut count = 0;
        let mut stack = Vec::new();
        for start in 0..self.v.len() {
            if !self.v[start] || seen[start] {
                continue;
            }
            count += 1;
            seen[start] = true;
            stack.push(start);
            while let Some(i) = stack.pop() {
                let (x, y, z) = (i % n[0], (i / n[0]) % n[1], i / (n[0] * n[1]));
                for dz in -1i64..=1 {
                    for dy in -1i64..=1 {
                        for dx in -1i64..=1 {
                            let (qx, qy, qz) = (x as i64 + dx, y as i64 + dy, z as i64 + dz);
                            if self.at(qx, qy, qz) {
                                let j = self.idx(qx as usize, qy as usize, qz as usize);
                                if !seen[j] {
                                    seen[j] = true;
                                    stack.push(j);
                                }
                            }
                        }
                    }
                }
            }
        }
        count
    }

    /// Euler characteristic of the union of the occupied closed unit cubes:
    /// `V − E + F − C` over the complex's distinct cells. The grid's outer layer must be
    /// empty (every grid built here has a padding of empty layers).
    fn euler_characteristic(&self) -> i64 {
        let n = self.n;
        if n.iter().any(|&m| m < 3) {
            return 0;
        }
        let (sx, sy, sz) = (1, n[0], n[0] * n[1]);
        let v = &self.v;
        let (mut vertices, mut edges, mut faces, mut cubes) = (0i64, 0i64, 0i64, 0i64);
        // Lattice point (i, j, k) is the corner shared by the cubes (i-1..=i, j-1..=j,
        // k-1..=k); with an empty outer layer only the points 1..n-1 touch occupied cubes, and
        // all their cubes are inside the grid. `c(a, b, d)` is the cube (i-a, j-b, k-d).
        for k in 1..n[2] {
            for j in 1..n[1] {
                for i in 1..n[0] {
                    let base = self.idx(i, j, k);
                    let c = |a: usize, b: usize, d: usize| v[base - a * sx - b * sy - d * sz];
                    let (c000, c100, c010, c110) = (c(0, 0, 0), c(1, 0, 0), c(0, 1, 0), c(1, 1, 0));
                    let (c001, c101, c011, c111) = (c(0, 0, 1), c(1, 0, 1), c(0, 1, 1), c(1, 1, 1));
                    vertices += (c000 | c100 | c010 | c110 | c001 | c101 | c011 | c111) as i64;
                    // The edges from (i, j, k) in +x, +y, +z, each shared by 4 cubes.
                    edges += (c000 | c010 | c001 | c011) as i64;
                    edges += (c000 | c100 | c001 | c101) as i64;
                    edges += (c000 | c100 | c010 | c110) as i64;
                    // The faces with corner (i, j, k) spanning two axes, each shared by 2 cubes.
                    faces += (c000 | c100) as i64; // normal x
                    faces += (c000 | c010) as i64; // normal y
                    faces += (c000 | c001) as i64; // normal z
                    cubes += c000 as i64;
                }
            }
        }
        vertices - edges + faces - cubes
    }
}

/// The sample spacing `s` of a cloud: twice the median nearest-neighbour distance (over an
/// evenly strided subsample of at most 5,000 query points). Zero for fewer than two points.
pub fn sample_spacing(points: &[DVec3]) -> f64 {
    sample_spacing_in(&PointTree::new(points), points)
}

/// [`sample_spacing`] with the points' index already built.
pub(crate) fn sample_spacing_in(tree: &PointTree, points: &[DVec3]) -> f64 {
    if points.len() < 2 {
        return 0.0;
    }
    let stride = points.len().div_ceil(SPACING_SAMPLE).max(1);
    let queries: Vec<DVec3> = points.iter().step_by(stride).copied().collect();
    let mut d: Vec<f64> = queries
        .par_iter()
        .map(|q| {
            // The nearest other point: skip exact duplicates of the query (distance zero).
            let d = tree.nearest_other_distance(*q);
            if d.is_finite() {
                d
            } else {
                0.0
            }
        })
        .collect();
    d.sort_by(f64::total_cmp);
    2.0 * d[d.len() / 2]
}

/// Estimates the genus of the object `points` were sampled from (see the module doc).
pub fn estimate(points: &[DVec3]) -> CloudTopology {
    let finite: Vec<DVec3> = points.iter().copied().filter(|p| p.is_finite()).collect();
    let spacing = sample_spacing(&finite);
    estimate_finite(&finite, spacing)
}

/// [`estimate`] for a cloud of finite points whose [`sample_spacing`] the caller already has
/// (the fit measures compute it; the job's measures stage passes it on instead of building
/// a second tree over the cloud).
pub fn estimate_with_spacing(points: &[DVec3], spacing: f64) -> CloudTopology {
    if points.iter().all(|p| p.is_finite()) {
        estimate_finite(points, spacing)
    } else {
        estimate(points)
    }
}

fn estimate_finite(finite: &[DVec3], spacing: f64) -> CloudTopology {
    let (lo, hi) = crate::engine::geom::bbox::bbox(finite);
    let longest = (hi - lo).max_element();
    let method =
        "Euler characteristic of a voxel closing of the cloud (see src/engine/cloud/topology.rs)";
    let none = |spacing: f64| CloudTopology {
        genus: None,
        components: 0,
        euler_characteristic: 0,
        sample_spacing: spacing,
        voxel_size: 0.0,
        grid: [0; 3],
        method,
    };
    if !(longest.is_finite() && longest > 0.0) {
        return none(spacing);
    }
    let h = (VOXEL_SPACINGS * spacing)
        .max(longest / MAX_CELLS as f64)
        .min(longest / MIN_CELLS as f64);
    let pad = CLOSING_VOXELS + 3;
    let n = [0, 1, 2].map(|a| ((hi[a] - lo[a]) / h).floor() as usize + 1 + 2 * pad);
    let origin = lo - DVec3::splat(pad as f64 * h);
    // Points per voxel.
    let mut counts = vec![0u32; n[0] * n[1] * n[2]];
    let cell = |p: DVec3| {
        let c = ((p - origin) / h).floor();
        let c = [0, 1, 2].map(|a| (c[a].max(0.0) as usize).min(n[a] - 1));
        (c[2] * n[1] + c[1]) * n[0] + c[0]
    };
    for &p in finite {
        counts[cell(p)] += 1;
    }
    // Occupied: a point in the voxel and enough in its 3×3×3 neighbourhood.
    let mut occupied = Grid::new(n);
    for z in 1..n[2] - 1 {
        for y in 1..n[1] - 1 {
            for x in 1..n[0] - 1 {
                let i = occupied.idx(x, y, z);
                if counts[i] == 0 {
                    continue;
                }
                let mut around = 0;
                for dz in 0..3 {
                    for dy in 0..3 {
                        let row = occupied.idx(x - 1, y + dy - 1, z + dz - 1);
                        around += counts[row] + counts[row + 1] + counts[row + 2];
                    }
                }
                occupied.v[i] = around >= MIN_NEIGHBOURHOOD_POINTS;
            }
        }
    }
    let shell = occupied.cube_filter(1, true);
    let closed = shell.cube_filter(CLOSING_VOXELS, true);
    let exterior = closed.exterior();
    let filled = Grid {
        n,
        v: exterior.iter().map(|&e| !e).collect(),
    };
    let solid = filled.cube_filter(CLOSING_VOXELS, false);
    let components = solid.components();
    let chi = solid.euler_characteristic();
    CloudTopology {
        genus: Some((components as i64 - chi).max(0) as u32),
        components,
        euler_characteristic: chi,
        sample_spacing: spacing,
        voxel_size: h,
        grid: n,
        method,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn euler_characteristic_of_small_voxel_sets() {
        let mut g = Grid::new([5, 5, 5]);
        assert_eq!(g.euler_characteristic(), 0);
        let centre = g.idx(2, 2, 2);
        g.v[centre] = true;
        assert_eq!(g.euler_characteristic(), 1);
        // A ring of 8 voxels around the centre of a 3×3 slab: a solid torus, χ = 0.
        for (x, y) in [
            (1, 1),
            (2, 1),
            (3, 1),
            (1, 2),
            (3, 2),
            (1, 3),
            (2, 3),
            (3, 3),
        ] {
            let i = g.idx(x, y, 2);
            g.v[i] = true;
        }
        let c = g.idx(2, 2, 2);
        g.v[c] = false;
        assert_eq!(g.euler_characteristic(), 0);
        assert_eq!(g.components(), 1);
        // Two voxels touching at a corner only: one component (26-connected), χ = 1.
        let mut g = Grid::new([4, 4, 4]);
        let (a, b) = (g.idx(1, 1, 1), g.idx(2, 2, 2));
        g.v[a] = true;
        g.v[b] = true;
        assert_eq!(g.components(), 1);
        assert_eq!(g.euler_characteristic(), 1);
        // A hollow 3×3×3 cube: a sphere, χ = 2.
        let mut g = Grid::new([5, 5, 5]);
        for z in 1..4 {
            for y in 1..4 {
                for x in 1..4 {
                    let i = g.idx(x, y, z);
                    g.v[i] = (x, y, z) != (2, 2, 2);
                }
            }
        }
        assert_eq!(g.euler_characteristic(), 2);
    }

    fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
        rand::SeedableRng::seed_from_u64(seed)
    }

    /// `n` points uniform by area on the torus of radii `big`, `small` around the z axis
    /// (rejection on the tube angle, whose area element is `(big + small cos v)`).
    pub(crate) fn torus_cloud(n: usize, big: f64, small: f64, seed: u64) -> Vec<DVec3> {
        use rand::Rng;
        let mut r = rng(seed);
        let tau = std::f64::consts::TAU;
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let (u, v, keep) = (r.gen::<f64>() * tau, r.gen::<f64>() * tau, r.gen::<f64>());
            if keep * (big + small) <= big + small * v.cos() {
                let rho = big + small * v.cos();
                out.push(DVec3::new(rho * u.cos(), rho * u.sin(), small * v.sin()));
            }
        }
        out
    }

    /// `n` points uniform on the unit sphere.
    fn sphere_cloud(n: usize, seed: u64) -> Vec<DVec3> {
        use rand::Rng;
        let mut r = rng(seed);
        (0..n)
            .map(|_| {
                let z = 2.0 * r.gen::<f64>() - 1.0;
                let phi = r.gen::<f64>() * std::f64::consts::TAU;
                let rho = (1.0 - z * z).sqrt();
                DVec3::new(rho * phi.cos(), rho * phi.sin(), z)
            })
            .collect()
    }

    fn genus(points: &[DVec3]) -> Option<u32> {
        estimate(points).genus
    }

    #[test]
    fn a_sphere_is_genus_zero_and_a_torus_genus_one() {
        let s = estimate(&sphere_cloud(20_000, 1));
        assert_eq!(
            (s.genus, s.components, s.euler_characteristic),
            (Some(0), 1, 1),
            "{s:?}"
        );
        // Scale and a shift change nothing.
        let moved: Vec<DVec3> = sphere_cloud(20_000, 1)
            .iter()
            .map(|p| *p * 1e3 + DVec3::new(5e3, -2e3, 7.0))
            .collect();
        assert_eq!(genus(&moved), Some(0));
        let t = estimate(&torus_cloud(30_000, 2.0, 0.7, 2));
        assert_eq!((t.genus, t.components), (Some(1), 1), "{t:?}");
        // A thin ring (hole much wider than the tube) and a fat one (hole 2/3 of the tube).
        assert_eq!(genus(&torus_cloud(30_000, 3.0, 0.4, 3)), Some(1));
        assert_eq!(genus(&torus_cloud(30_000, 1.0, 0.6, 4)), Some(1));
    }

    #[test]
    fn a_double_torus_is_genus_two() {
        // Two overlapping tori side by side; each keeps the part of its surface outside the
        // other's solid, so their union's boundary is one closed surface of genus 2.
        let (big, small, c) = (2.0, 0.7, 1.9);
        let inside = |p: DVec3, cx: f64| {
            let q = p - DVec3::new(cx, 0.0, 0.0);
            ((q.x * q.x + q.y * q.y).sqrt() - big).powi(2) + q.z * q.z < small * small
        };
        let mut cloud = Vec::new();
        for (cx, seed) in [(-c, 5), (c, 6)] {
            for p in torus_cloud(25_000, big, small, seed) {
                let p = p + DVec3::new(cx, 0.0, 0.0);
                if !inside(p, -cx) {
                    cloud.push(p);
                }
            }
        }
        let e = estimate(&cloud);
        assert_eq!((e.genus, e.components), (Some(2), 1), "{e:?}");
        // Two separate tori: two components, genus 1 each.
        let mut apart = torus_cloud(20_000, big, small, 7);
        apart.extend(
            torus_cloud(20_000, big, small, 8)
                .iter()
                .map(|p| *p + DVec3::new(10.0, 0.0, 0.0)),
        );
        let e = estimate(&apart);
        assert_eq!((e.genus, e.components), (Some(2), 2), "{e:?}");
    }

    #[test]
    fn a_sphere_with_a_hole_and_outliers_is_still_genus_zero() {
        // A small scan hole (a cap of 0.15 rad) and a big one (an open bowl).
        for cap in [0.15f64, 1.2] {
            let holed: Vec<DVec3> = sphere_cloud(20_000, 9)
                .into_iter()
                .filter(|p| p.z < cap.cos())
                .collect();
            assert_eq!(genus(&holed), Some(0), "cap {cap}");
        }
        // 1% outliers uniform in the bounding box are dropped or stay separate blobs.
        use rand::Rng;
        let mut r = rng(10);
        let mut noisy = sphere_cloud(20_000, 11);
        noisy.extend((0..200).map(|_| {
            DVec3::new(r.gen::<f64>(), r.gen::<f64>(), r.gen::<f64>()) * 2.0 - DVec3::ONE
        }));
        assert_eq!(genus(&noisy), Some(0));
        // A sphere with two big opposite holes is a tube: genus 1, as the method documents.
        let tube: Vec<DVec3> = sphere_cloud(20_000, 12)
            .into_iter()
            .filter(|p| p.z.abs() < 0.6)
            .collect();
        assert_eq!(genus(&tube), Some(1));
    }

    #[test]
    fn degenerate_clouds_give_no_estimate_or_a_small_one_without_panicking() {
        assert_eq!(genus(&[]), None);
        assert_eq!(genus(&[DVec3::ONE; 5]), None);
        let line: Vec<DVec3> = (0..100).map(|i| DVec3::X * i as f64).collect();
        assert_eq!(genus(&line), Some(0));
        let flat: Vec<DVec3> = (0..400)
            .map(|i| DVec3::new((i % 20) as f64, (i / 20) as f64, 0.0))
            .collect();
        assert_eq!(genus(&flat), Some(0));
    }

    #[test]
    fn closing_a_grid_fills_its_inside() {
        let mut g = Grid::new([7, 7, 7]);
        for z in 1..6 {
            for y in 1..6 {
                for x in 1..6 {
                    let shell = [x, y, z].iter().any(|&c| c == 1 || c == 5);
                    let i = g.idx(x, y, z);
                    g.v[i] = shell;
                }
            }
        }
        let ext = g.exterior();
        assert!(!ext[g.idx(3, 3, 3)]);
        assert!(ext[g.idx(0, 3, 3)]);
        let d = g.cube_filter(1, true);
        assert!(d.v[d.idx(0, 0, 0)]);
        let e = d.cube_filter(1, false);
        assert!(!e.v[e.idx(0, 0, 0)] && e.v[e.idx(1, 1, 1)]);
    }
}
