//! Range queries on the fixed neuron positions `n_i` (unit sphere): which neurons lie within a
//! great-circle angle `d_max` of a reference vector `r`. Used by the update step to visit only
//! the neurons whose neighbourhood weight is above the cut-off (SPEC §3.5).
//!
//! The positions never move, so a uniform grid over `[-1, 1]³` built once is exact: a query
//! scans the cells meeting the chord-ball `‖n − r‖ ≤ 2 sin(d_max / 2)` and keeps those with
//! `n·r ≥ cos d_max`, the same test the brute-force filter makes.

use glam::DVec3;

#[derive(Debug, Clone)]
pub struct SphereIndex {
    dims: usize,
    cell: f64,
    starts: Vec<u32>,
    items: Vec<u32>,
    len: usize,
}

impl SphereIndex {
    pub fn new(positions: &[DVec3]) -> SphereIndex {
        // About one neuron per cell on the sphere's surface: surface area 4π over cells of
        // side h, with dims = 2 / h cells along an axis.
        let n = positions.len().max(1) as f64;
        let dims = ((n / (4.0 * std::f64::consts::PI)).sqrt() * 2.0).ceil().clamp(1.0, 128.0) as usize;
        let cell = 2.0 / dims as f64;
        let key = |p: DVec3| -> usize {
            let c = ((p + DVec3::ONE) / cell).floor();
            let k = [c.x, c.y, c.z].map(|v| (v.max(0.0) as usize).min(dims - 1));
            (k[2] * dims + k[1]) * dims + k[0]
        };
        let ncells = dims * dims * dims;
        let mut starts = vec![0u32; ncells + 1];
        let keys: Vec<usize> = positions.iter().map(|&p| key(p)).collect();
        for &k in &keys {
            starts[k + 1] += 1;
        }
        for k in 0..ncells {
            starts[k + 1] += starts[k];
        }
        let mut fill = starts.clone();
        let mut items = vec![0u32; positions.len()];
        for (i, &k) in keys.iter().enumerate() {
            items[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        SphereIndex { dims, cell, starts, items, len: positions.len() }
    }

    /// Calls `visit(i, n_i·r)` for every neuron with `n_i·r ≥ cos d_max` (each exactly once;
    /// the order is fixed for a given index and query box, but callers must not rely on it).
    #[inline]
    pub fn for_each_within(&self, positions: &[DVec3], r: DVec3, d_max: f64, mut visit: impl FnMut(usize, f64)) {
        let cos_max = d_max.min(std::f64::consts::PI).cos();
        if d_max >= std::f64::consts::PI || self.dims <= 2 {
            for (i, n) in positions.iter().enumerate().take(self.len) {
                let c = n.dot(r);
                if c >= cos_max {
                    visit(i, c);
                }
            }
            return;
        }
        let chord = 2.0 * (0.5 * d_max).sin() + 1e-12;
        let lo = ((r - DVec3::splat(chord) + DVec3::ONE) / self.cell).floor();
        let hi = ((r + DVec3::splat(chord) + DVec3::ONE) / self.cell).floor();
        let clamp = |v: f64| (v.max(0.0) as usize).min(self.dims - 1);
        let (x0, x1) = (clamp(lo.x), clamp(hi.x));
        for cz in clamp(lo.z)..=clamp(hi.z) {
            for cy in clamp(lo.y)..=clamp(hi.y) {
                let row = (cz * self.dims + cy) * self.dims;
                let (s, e) = (self.starts[row + x0] as usize, self.starts[row + x1 + 1] as usize);
                for &i in &self.items[s..e] {
                    let c = positions[i as usize].dot(r);
                    if c >= cos_max {
                        visit(i as usize, c);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::dome::Dome;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn range_query_finds_exactly_the_neurons_a_full_scan_finds(
            f in 1u32..20, rx in -1.0f64..1.0, ry in -1.0f64..1.0, rz in -1.0f64..1.0, d in 0.0f64..3.5,
        ) {
            let dome = Dome::new(f);
            let idx = SphereIndex::new(&dome.positions);
            let r = DVec3::new(rx, ry, rz).try_normalize().unwrap_or(DVec3::Z);
            let mut got = Vec::new();
            idx.for_each_within(&dome.positions, r, d, |i, _| got.push(i));
            got.sort_unstable();
            let cos_max = d.min(std::f64::consts::PI).cos();
            let want: Vec<usize> = (0..dome.positions.len()).filter(|&i| dome.positions[i].dot(r) >= cos_max).collect();
            prop_assert_eq!(got, want);
        }
    }
}
