//! Exact winner search over moving weights (SPEC §3.3): `c = argmin_i ‖w_i − x‖`, ties broken
//! by the lowest index, always the same answer as [`brute_force_winner`].
//!
//! The weights move a little at every training step, so a static spatial index would go stale
//! and a dynamic one (remove + insert for every moved weight) costs more than the search. This
//! index is a uniform grid over the weights as they were at the last rebuild (`p_i`), plus a
//! bound `δ ≥ max_i ‖w_i − p_i‖` on how far any weight has drifted since. For a query `x`:
//!
//! 1. take the nearest current weight `w_g` among those bucketed in the cells around `x`;
//! 2. the true winner `c` satisfies `‖p_c − x‖ ≤ ‖w_c − x‖ + δ ≤ ‖w_g − x‖ + δ =: R`, so every
//!    cell meeting the ball of radius `R` around `x` is scanned with the *current* weights.
//!
//! Step 2 is exact whatever step 1 finds; step 1 only keeps `R` small. The grid is rebuilt
//! when `δ` exceeds half a cell. This is the CSSM's own hot path, which is why it is written
//! here rather than taken from a general spatial-index crate (none tracks drift bounds).

use glam::DVec3;

/// Read access to weights that an index does not own: a plain slice, or training's own
/// permuted block layout ([`crate::engine::train`]). `tie_key` is the number that breaks ties
/// (lowest wins); for a permuted layout it is the weight's index in the caller's order, so
/// the winner is the same as the brute-force search in that order.
pub trait Weights {
    fn count(&self) -> usize;
    fn get(&self, i: usize) -> DVec3;
    #[inline]
    fn tie_key(&self, i: usize) -> u32 {
        i as u32
    }
}

impl Weights for [DVec3] {
    #[inline]
    fn count(&self) -> usize {
        self.len()
    }
    #[inline]
    fn get(&self, i: usize) -> DVec3 {
        self[i]
    }
}

/// The exact reference: lowest index among the nearest weights.
pub fn brute_force_winner(weights: &[DVec3], x: DVec3) -> usize {
    let mut best = (f64::INFINITY, 0usize);
    for (i, w) in weights.iter().enumerate() {
        let d2 = (*w - x).length_squared();
        if d2 < best.0 {
            best = (d2, i);
        }
    }
    best.1
}

/// [`brute_force_winner`] over any [`Weights`]: smallest `(‖w_i − x‖², tie_key(i))`.
pub fn brute_force_winner_in<W: Weights + ?Sized>(weights: &W, x: DVec3) -> usize {
    let mut best = (f64::INFINITY, u32::MAX, 0usize);
    for i in 0..weights.count() {
        let d2 = (weights.get(i) - x).length_squared();
        let key = weights.tie_key(i);
        if d2 < best.0 || (d2 == best.0 && key < best.1) {
            best = (d2, key, i);
        }
    }
    best.2
}

/// `⌊v⌋` as an integer (saturating), without the libm call that `f64::floor` becomes on the
/// baseline x86-64 target: truncate, then step down where truncation went up.
#[inline]
fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    if (t as f64) > v {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Grid index over moving weights; see the module documentation for the invariant.
#[derive(Debug, Clone)]
pub struct WinnerIndex {
    origin: DVec3,
    cell: f64,
    inv_cell: f64,
    dims: [usize; 3],
    /// CSR layout: items of cell `k` are `items[starts[k]..starts[k + 1]]`, in index order.
    starts: Vec<u32>,
    items: Vec<u32>,
    /// Weights at the last rebuild (`p_i`).
    built: Vec<DVec3>,
    /// `δ²`: the largest squared drift of any weight since the last rebuild.
    drift2: f64,
    rebuilds: u64,
}

impl WinnerIndex {
    pub fn new(weights: &[DVec3]) -> WinnerIndex {
        WinnerIndex::new_in(weights)
    }

    /// [`WinnerIndex::new`] over any [`Weights`].
    pub fn new_in<W: Weights + ?Sized>(weights: &W) -> WinnerIndex {
        let mut idx = WinnerIndex {
            origin: DVec3::ZERO,
            cell: 1.0,
            inv_cell: 1.0,
            dims: [1, 1, 1],
            starts: Vec::new(),
            items: Vec::new(),
            built: Vec::new(),
            drift2: 0.0,
            rebuilds: 0,
        };
        idx.rebuild_in(weights);
        idx
    }

    /// How many times the grid was rebuilt (for benchmarks).
    pub fn rebuilds(&self) -> u64 {
        self.rebuilds
    }

    /// Rebuckets all weights; afterwards `p_i = w_i` and `δ = 0`.
    pub fn rebuild(&mut self, weights: &[DVec3]) {
        self.rebuild_in(weights)
    }

    /// [`WinnerIndex::rebuild`] over any [`Weights`].
    pub fn rebuild_in<W: Weights + ?Sized>(&mut self, weights: &W) {
        self.rebuilds += 1;
        let len = weights.count();
        let n = len.max(1);
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for i in 0..len {
            let w = weights.get(i);
            lo = lo.min(w);
            hi = hi.max(w);
        }
        if !lo.is_finite() || !hi.is_finite() {
            lo = DVec3::ZERO;
            hi = DVec3::ONE;
        }
        let ext = (hi - lo).max(DVec3::splat(1e-12));
        // About two weights per cell for points spread over a surface: cells ~ n / 2 in total,
        // but never more than 2^18 cells.
        let target_cells = (n as f64 / 2.0).clamp(1.0, 262_144.0);
        let vol = ext.x * ext.y * ext.z;
        let area = ext.x * ext.y + ext.y * ext.z + ext.z * ext.x;
        // Surface-like data: choose the cell so that the bounding box's surface holds target_cells.
        let mut cell = (area / target_cells).sqrt().max((vol / 262_144.0).cbrt());
        cell = cell.max(ext.max_element() / 256.0).max(1e-12);
        let dims = [0, 1, 2].map(|k| ((ext[k] / cell).floor() as usize + 1).min(512));
        self.origin = lo;
        self.cell = cell;
        self.inv_cell = 1.0 / cell;
        self.dims = dims;
        let ncells = dims[0] * dims[1] * dims[2];
        let mut counts = vec![0u32; ncells + 1];
        let keys: Vec<usize> = (0..len).map(|i| self.cell_key(weights.get(i))).collect();
        for &k in &keys {
            counts[k + 1] += 1;
        }
        for k in 0..ncells {
            counts[k + 1] += counts[k];
        }
        let mut fill = counts.clone();
        self.items.clear();
        self.items.resize(len, 0);
        for (i, &k) in keys.iter().enumerate() {
            self.items[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        self.starts = counts;
        self.built.clear();
        self.built.extend((0..len).map(|i| weights.get(i)));
        self.drift2 = 0.0;
    }

    #[inline]
    fn coord(&self, p: DVec3) -> [i64; 3] {
        let q = (p - self.origin) * self.inv_cell;
        [q.x, q.y, q.z].map(|v| if v.is_finite() { floor_i64(v) } else { 0 })
    }

    #[inline]
    fn clamp_coord(&self, c: [i64; 3]) -> [usize; 3] {
        [0, 1, 2].map(|k| c[k].clamp(0, self.dims[k] as i64 - 1) as usize)
    }

    #[inline]
    fn cell_key(&self, p: DVec3) -> usize {
        let c = self.clamp_coord(self.coord(p));
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// Records that weight `i` now sits at `w`. Call it for every weight that moved; it keeps
    /// the drift bound and rebuilds when the grid has gone too stale.
    #[inline]
    pub fn moved(&mut self, i: usize, w: DVec3) {
        let d2 = (w - self.built[i]).length_squared();
        if d2 > self.drift2 {
            self.drift2 = d2;
        }
    }

    /// Records a squared drift computed by the caller (`‖w_i − p_i‖²` for a weight that
    /// moved, with `p_i` from [`WinnerIndex::built`]): the same bookkeeping as
    /// [`WinnerIndex::moved`], for callers that evaluate many drifts at once.
    #[inline]
    pub fn note_drift2(&mut self, d2: f64) {
        if d2 > self.drift2 {
            self.drift2 = d2;
        }
    }

    /// The weights as they were at the last rebuild (`p_i`), in the index's order.
    pub fn built(&self) -> &[DVec3] {
        &self.built
    }

    /// Rebuilds if the drift bound exceeds half a cell; call once per step after the updates.
    #[inline]
    pub fn maintain(&mut self, weights: &[DVec3]) {
        self.maintain_in(weights);
    }

    /// [`WinnerIndex::maintain`] over any [`Weights`]; returns whether it rebuilt.
    #[inline]
    pub fn maintain_in<W: Weights + ?Sized>(&mut self, weights: &W) -> bool {
        let stale = self.drift2 > 0.25 * self.cell * self.cell;
        if stale {
            self.rebuild_in(weights);
        }
        stale
    }

    /// Scans the cells in the box `lo..=hi`, keeping the (distance², tie key) minimum as
    /// `(distance², index, tie key)`.
    #[inline]
    fn scan<W: Weights + ?Sized>(
        &self,
        weights: &W,
        x: DVec3,
        lo: [usize; 3],
        hi: [usize; 3],
        best: &mut (f64, u32, u32),
    ) {
        for cz in lo[2]..=hi[2] {
            for cy in lo[1]..=hi[1] {
                let row = (cz * self.dims[1] + cy) * self.dims[0];
                let (s, e) = (
                    self.starts[row + lo[0]] as usize,
                    self.starts[row + hi[0] + 1] as usize,
                );
                for &i in &self.items[s..e] {
                    let d2 = (weights.get(i as usize) - x).length_squared();
                    if d2 < best.0 || (d2 == best.0 && weights.tie_key(i as usize) < best.2) {
                        *best = (d2, i, weights.tie_key(i as usize));
                    }
                }
            }
        }
    }

    /// The exact winner for `x` given the current weights.
    pub fn winner(&self, weights: &[DVec3], x: DVec3) -> usize {
        self.winner_in(weights, x)
    }

    /// [`WinnerIndex::winner`] over any [`Weights`]: the index `i` with the smallest
    /// `(‖w_i − x‖², tie_key(i))`.
    pub fn winner_in<W: Weights + ?Sized>(&self, weights: &W, x: DVec3) -> usize {
        debug_assert_eq!(weights.count(), self.built.len());
        let c = self.clamp_coord(self.coord(x));
        // Step 1: a first guess from the nearest non-empty neighbourhood of x's cell.
        let mut guess = (f64::INFINITY, u32::MAX, u32::MAX);
        let max_r = self.dims.iter().copied().max().unwrap_or(1);
        let (mut lo1, mut hi1) = ([0; 3], [0; 3]);
        for r in 1..=max_r {
            lo1 = [0, 1, 2].map(|k| c[k].saturating_sub(r));
            hi1 = [0, 1, 2].map(|k| (c[k] + r).min(self.dims[k] - 1));
            self.scan(weights, x, lo1, hi1, &mut guess);
            if guess.1 != u32::MAX {
                break;
            }
        }
        if guess.1 == u32::MAX {
            return brute_force_winner_in(weights, x);
        }
        // Step 2: every p_i within R = ‖w_g − x‖ + δ, scanned with the current weights.
        let radius = guess.0.sqrt() + self.drift2.sqrt();
        let lo = self.clamp_coord(self.coord(x - DVec3::splat(radius)));
        let hi = self.clamp_coord(self.coord(x + DVec3::splat(radius)));
        // If those cells were all scanned in step 1, the winner is among what it saw and its
        // minimum is already exact.
        if (0..3).all(|k| lo[k] >= lo1[k] && hi[k] <= hi1[k]) {
            return guess.1 as usize;
        }
        let mut best = (f64::INFINITY, u32::MAX, u32::MAX);
        self.scan(weights, x, lo, hi, &mut best);
        best.1 as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};

    fn sphere_points(n: usize, seed: u64) -> Vec<DVec3> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                DVec3::new(
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                )
                .normalize_or_zero()
            })
            .collect()
    }

    #[test]
    fn winner_matches_brute_force_while_weights_drift() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut w = sphere_points(2562, 1);
        let mut idx = WinnerIndex::new(&w);
        for step in 0..20_000 {
            let x = DVec3::new(
                rng.gen_range(-1.5..1.5),
                rng.gen_range(-1.5..1.5),
                rng.gen_range(-1.5..1.5),
            );
            assert_eq!(idx.winner(&w, x), brute_force_winner(&w, x), "step {step}");
            // Drift a random subset of weights towards x, as a SOM update does.
            for _ in 0..50 {
                let i = rng.gen_range(0..w.len());
                let step = (x - w[i]) * rng.gen_range(0.0..0.2);
                w[i] += step;
                idx.moved(i, w[i]);
            }
            idx.maintain(&w);
        }
        assert!(
            idx.rebuilds() > 1,
            "the drift bound should have forced rebuilds"
        );
    }

    #[test]
    fn floor_matches_std() {
        for v in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999999,
            -2.000001,
            1e15 + 0.5,
            -1e15 - 0.5,
            3e18,
            -3e18,
            1e300,
            -1e300,
        ] {
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
        }
    }

    #[test]
    fn ties_go_to_the_lowest_index() {
        let w = vec![DVec3::X, DVec3::NEG_X, DVec3::X, DVec3::Y];
        let idx = WinnerIndex::new(&w);
        assert_eq!(idx.winner(&w, DVec3::new(2.0, 0.0, 0.0)), 0);
        assert_eq!(
            idx.winner(&w, DVec3::ZERO),
            brute_force_winner(&w, DVec3::ZERO)
        );
        assert_eq!(brute_force_winner(&w, DVec3::ZERO), 0);
    }

    #[test]
    fn queries_far_outside_the_grid_still_find_the_winner() {
        let w = sphere_points(500, 3);
        let idx = WinnerIndex::new(&w);
        for x in [DVec3::splat(1e6), DVec3::new(-50.0, 3.0, 0.0), DVec3::ZERO] {
            assert_eq!(idx.winner(&w, x), brute_force_winner(&w, x));
        }
    }

    proptest! {
        #[test]
        fn winner_equals_brute_force_on_random_clouds(
            pts in prop::collection::vec((-10.0f64..10.0, -10.0f64..10.0, -10.0f64..10.0), 1..300),
            qs in prop::collection::vec((-20.0f64..20.0, -20.0f64..20.0, -20.0f64..20.0), 1..50),
        ) {
            let w: Vec<DVec3> = pts.iter().map(|&(a, b, c)| DVec3::new(a, b, c)).collect();
            let idx = WinnerIndex::new(&w);
            for &(a, b, c) in &qs {
                let x = DVec3::new(a, b, c);
                prop_assert_eq!(idx.winner(&w, x), brute_force_winner(&w, x));
            }
        }
    }
}
