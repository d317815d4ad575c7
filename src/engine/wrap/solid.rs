//! The solid a cloud bounds, on a lattice: every lattice point within `radius` of an input
//! point is *near*; the *outside* is everything the lattice's border reaches through points
//! that are not near (6-connected flood fill); the solid is the rest. Concavities, the gaps
//! between limbs and the space under a belly are reached by the flood and so are outside,
//! which is what a shrinking sphere cannot see; gaps narrower than `2 · radius` close, as do
//! cavities the flood cannot reach.
//!
//! Inputs: points in normalized coordinates (SPEC §2). Output: a [`Solid`] whose
//! `inside[i]` is indexed by [`Lattice::index`]. Deterministic; no allocation beyond the
//! lattice itself (`dims` product bytes). The sample spacing comes from
//! [`crate::engine::cloud::topology::sample_spacing`].

use std::collections::VecDeque;

use glam::DVec3;

/// A regular lattice of points `origin + h · (i, j, k)`, `0 ≤ i < dims[0]` etc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lattice {
    pub origin: DVec3,
    pub h: f64,
    pub dims: [usize; 3],
}

impl Lattice {
    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }

    #[inline]
    pub fn coords(&self, idx: usize) -> [usize; 3] {
        let i = idx % self.dims[0];
        let j = (idx / self.dims[0]) % self.dims[1];
        [i, j, idx / (self.dims[0] * self.dims[1])]
    }

    #[inline]
    pub fn point(&self, idx: usize) -> DVec3 {
        let [i, j, k] = self.coords(idx);
        self.origin + DVec3::new(i as f64, j as f64, k as f64) * self.h
    }

    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The lattice and which of its points lie in the solid.
#[derive(Debug, Clone)]
pub struct Solid {
    pub lattice: Lattice,
    pub inside: Vec<bool>,
    /// Optional scalar field behind `inside` (`inside[i] ⇔ field[i] > 0`): the boundary
    /// then crosses each lattice edge where the field, linear along it, is zero.
    pub field: Option<Vec<f64>>,
}

impl Solid {
    /// Morphological closing's second half: keeps the lattice points farther than `depth`
    /// from the outside (exact Euclidean distance transform), so the boundary moves from the
    /// near shell's outer face back toward the samples. The field is `distance − depth`.
    pub fn eroded(&self, depth: f64) -> Solid {
        let l = self.lattice;
        let d = distance_to_outside(self);
        let field: Vec<f64> = d.iter().map(|&d| d - depth).collect();
        Solid {
            lattice: l,
            inside: field.iter().map(|&f| f > 0.0).collect(),
            field: Some(field),
        }
    }
}

/// For every lattice point, the Euclidean distance (in the lattice's units) to the nearest
/// lattice point outside the solid (0 outside): Felzenszwalb and Huttenlocher's separable
/// lower-envelope transform, one axis at a time.
pub fn distance_to_outside(s: &Solid) -> Vec<f64> {
    let l = s.lattice;
    let [nx, ny, nz] = l.dims;
    const BIG: f64 = 1e30;
    let mut g: Vec<f64> = s
        .inside
        .iter()
        .map(|&i| if i { BIG } else { 0.0 })
        .collect();
    let mut line = Vec::new();
    let mut out = Vec::new();
    // Axis 0, 1, 2 in turn: squared distances along each line.
    for axis in 0..3 {
        let (n, stride) = match axis {
            0 => (nx, 1),
            1 => (ny, nx),
            _ => (nz, nx * ny),
        };
        for start in 0..l.len() {
            let c = l.coords(start);
            if c[axis] != 0 {
                continue;
            }
            line.clear();
            line.extend((0..n).map(|k| g[start + k * stride]));
            envelope_1d(&line, &mut out);
            for k in 0..n {
                g[start + k * stride] = out[k];
            }
        }
    }
    g.iter().map(|&d2| d2.sqrt() * l.h).collect()
}

/// `out[q] = min_p (f[p] + (q − p)²)` (squared distance transform of one line).
fn envelope_1d(f: &[f64], out: &mut Vec<f64>) {
    let n = f.len();
    out.clear();
    out.resize(n, 0.0);
    let mut v = vec![0usize; n];
    let mut z = vec![0.0f64; n + 1];
    let mut k = 0usize;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q - p) as f64);
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0 and the new parabola dominates from the start.
                v[0] = q;
                z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    let mut k = 0usize;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let d = q as f64 - p as f64;
        *o = f[p] + d * d;
    }
}

#[cfg(test)]
impl Solid {
    /// A test solid: the lattice of `dims` points over `[−1.5, 1.5]` along x (same spacing on
    /// every axis), inside where `f` holds.
    pub(crate) fn from_fn(dims: [usize; 3], f: impl Fn(DVec3) -> bool) -> Solid {
        let lattice = Lattice {
            origin: DVec3::splat(-1.5),
            h: 3.0 / (dims[0] - 1) as f64,
            dims,
        };
        let inside = (0..lattice.len()).map(|i| f(lattice.point(i))).collect();
        Solid {
            lattice,
            inside,
            field: None,
        }
    }
}

/// The solid of `points` on a lattice of spacing `h`, near points within `radius`.
/// The lattice covers the points' bounding box plus `radius + 2h` on every side, so its
/// border is never near. `h` and `radius` must be positive and finite.
pub fn solid(points: &[DVec3], radius: f64, h: f64) -> Solid {
    let (lo, hi) = if points.is_empty() {
        (DVec3::ZERO, DVec3::ZERO)
    } else {
        crate::engine::geom::bbox::bbox(points)
    };
    let pad = radius + 2.0 * h;
    let origin = lo - DVec3::splat(pad);
    let size = hi - lo + DVec3::splat(2.0 * pad);
    let dims = [size.x, size.y, size.z].map(|s| (s / h).ceil() as usize + 1);
    let lattice = Lattice { origin, h, dims };
    let mut near = vec![false; lattice.len()];
    let r2 = radius * radius;
    for p in points {
        let rel = (*p - origin) / h;
        let r = radius / h;
        let lo = [rel.x - r, rel.y - r, rel.z - r].map(|v| v.ceil().max(0.0) as usize);
        let hi = [rel.x + r, rel.y + r, rel.z + r];
        let hi = [0, 1, 2].map(|a| (hi[a].floor() as usize).min(dims[a] - 1));
        for k in lo[2]..=hi[2] {
            for j in lo[1]..=hi[1] {
                for i in lo[0]..=hi[0] {
                    let q = origin + DVec3::new(i as f64, j as f64, k as f64) * h;
                    if (q - *p).length_squared() <= r2 {
                        near[lattice.index(i, j, k)] = true;
                    }
                }
            }
        }
    }
    // Flood the outside from the lattice's corner (never near, by the padding).
    let mut outside = vec![false; lattice.len()];
    let mut queue = VecDeque::new();
    outside[0] = true;
    queue.push_back(0usize);
    while let Some(idx) = queue.pop_front() {
        let [i, j, k] = lattice.coords(idx);
        let mut visit = |n: usize| {
            if !near[n] && !outside[n] {
                outside[n] = true;
                queue.push_back(n);
            }
        };
        if i > 0 {
            visit(idx - 1);
        }
        if i + 1 < dims[0] {
            visit(idx + 1);
        }
        if j > 0 {
            visit(idx - dims[0]);
        }
        if j + 1 < dims[1] {
            visit(idx + dims[0]);
        }
        if k > 0 {
            visit(idx - dims[0] * dims[1]);
        }
        if k + 1 < dims[2] {
            visit(idx + dims[0] * dims[1]);
        }
    }
    Solid {
        lattice,
        inside: outside.iter().map(|&o| !o).collect(),
        field: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sphere_points(n: usize, radius: f64) -> Vec<DVec3> {
        // Fibonacci sphere: near-uniform, deterministic.
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).sqrt();
                let t = golden * i as f64;
                DVec3::new(r * t.cos(), r * t.sin(), z) * radius
            })
            .collect()
    }

    #[test]
    fn a_sampled_sphere_bounds_its_ball() {
        let pts = sphere_points(4000, 1.0);
        let s = solid(&pts, 0.08, 0.04);
        let l = s.lattice;
        for idx in 0..l.len() {
            let r = l.point(idx).length();
            if r < 0.9 {
                assert!(s.inside[idx], "centre-side point at radius {r} not inside");
            }
            if r > 1.1 {
                assert!(!s.inside[idx], "point at radius {r} inside");
            }
        }
    }

    #[test]
    fn distance_to_outside_matches_brute_force() {
        let lattice = Lattice {
            origin: DVec3::ZERO,
            h: 0.5,
            dims: [9, 7, 6],
        };
        // An irregular solid: a ball and a bar.
        let inside: Vec<bool> = (0..lattice.len())
            .map(|i| {
                let p = lattice.point(i);
                (p - DVec3::new(2.0, 1.5, 1.2)).length() < 1.3 || (p.y - 1.5).abs() < 0.6
            })
            .collect();
        let s = Solid {
            lattice,
            inside: inside.clone(),
            field: None,
        };
        let d = distance_to_outside(&s);
        for i in 0..lattice.len() {
            let brute = (0..lattice.len())
                .filter(|&j| !inside[j])
                .map(|j| lattice.point(i).distance(lattice.point(j)))
                .fold(f64::INFINITY, f64::min);
            let brute = if inside[i] { brute } else { 0.0 };
            assert!((d[i] - brute).abs() < 1e-9, "{i}: {} vs {brute}", d[i]);
        }
    }

    #[test]
    fn the_median_spacing_of_a_fibonacci_sphere_matches_its_density() {
        let n = 10_000;
        let pts = sphere_points(n, 1.0);
        // The median nearest-neighbour distance: half the shared estimate.
        let s = crate::engine::cloud::topology::sample_spacing(&pts) / 2.0;
        // Hexagonal-ish packing: spacing ≈ sqrt(2 · area / (√3 · n)).
        let expect = (2.0 * 4.0 * std::f64::consts::PI / (3f64.sqrt() * n as f64)).sqrt();
        assert!((s / expect - 1.0).abs() < 0.15, "{s} vs {expect}");
    }
}
