//! Range queries on the fixed neuron positions `n_i` (unit sphere): which neurons may lie
//! within the cap `n·r ≥ cos d_max` around a reference vector `r`. The update step (SPEC §3.5)
//! visits only those, and it wants them as a few *contiguous* index ranges, so that its loop
//! runs over plain arrays and vectorizes.
//!
//! Hence the index also fixes a **slot order** for the neurons (training stores its arrays in
//! that order; [`SphereBands::order`] maps slots back to dome indices):
//! - the sphere is cut into latitude bands of equal polar-angle height, about two dome
//!   spacings each; slots run band by band from the north pole;
//! - inside a band, slots run by longitude `φ = atan2(y, x)` (ties by dome index), and a
//!   table of equal longitude buckets (about two per member) gives the first slot of each.
//!
//! A cap meets each band in a longitude interval (or the whole band, when the cap holds the
//! band's pole side), so a query yields at most two slot ranges per band. The interval is a
//! *conservative* bound computed from the band's extreme `z` and `ρ = √(x² + y²)` with generous
//! margins (1e-9): the ranges always contain every
//! neuron with `n·r ≥ cos d_max` as the update computes it, plus a few outside the cap. The
//! caller applies the exact test itself, so the set of updated neurons is the same as a full
//! scan's (the property test below checks the superset property against brute force).
//!
//! Ranges come out sorted, disjoint, and rounded out to whole blocks of [`LANES`] slots (the
//! layout is padded to a multiple of it), so the update can work on full vectors.

use std::f64::consts::{PI, TAU};

use glam::DVec3;

/// Slots per block: the update processes whole blocks (8 doubles: one AVX-512 vector, two
/// AVX2 vectors).
pub const LANES: usize = 8;

/// Longitude buckets per band member (rounded up to a power of two per band).
const BUCKETS_PER_MEMBER: usize = 2;
/// Resolution of the table that bounds `acos` from above (see [`SphereBands::ranges`]).
const ACOS_STEPS: usize = 1024;
/// Band height in dome spacings.
const BAND_HEIGHT: f64 = 2.0;
/// Slack on every bound: far above the rounding errors involved (~1e-15), far below the
/// dome's spacing.
const MARGIN: f64 = 1e-9;

#[derive(Debug, Clone, Copy)]
struct Band {
    /// Slots `start..end`.
    start: u32,
    end: u32,
    /// Longitude buckets: `bucket_starts[first_bucket..=first_bucket + buckets]`.
    first_bucket: u32,
    buckets: u32,
    zmin: f64,
    zmax: f64,
    rho_min: f64,
    rho_max: f64,
}

/// The banded slot order and its range queries; see the module documentation.
#[derive(Debug, Clone)]
pub struct SphereBands {
    order: Vec<u32>,
    slot_of: Vec<u32>,
    bands: Vec<Band>,
    /// `buckets + 1` slot numbers per band: the first slot of each longitude bucket.
    bucket_starts: Vec<u32>,
    /// `acos_upper[k] ≥ 2 asin(k / ACOS_STEPS)`.
    acos_upper: Vec<f64>,
    padded: usize,
}

/// The bucket of longitude `phi` among `n` (monotone in `phi`, clamped to `0..n`).
#[inline]
fn bucket_of(phi: f64, n: u32) -> usize {
    // The saturating cast truncates, which is the floor for the non-negative values that
    // matter and 0 below (no libm call: the baseline target has no rounding instruction).
    let k = (phi + std::f64::consts::PI) * (n as f64 / std::f64::consts::TAU);
    (k as usize).min(n as usize - 1)
}

impl SphereBands {
    pub fn new(positions: &[DVec3]) -> SphereBands {
        let v = positions.len();
        let spacing = (4.0 * std::f64::consts::PI / v.max(1) as f64).sqrt();
        let nb = ((std::f64::consts::PI / (BAND_HEIGHT * spacing)).round() as usize).clamp(1, 1024);
        let band_of = |p: DVec3| {
            ((p.z.clamp(-1.0, 1.0).acos() / std::f64::consts::PI * nb as f64) as usize).min(nb - 1)
        };
        let mut keyed: Vec<(usize, f64, u32)> = positions
            .iter()
            .enumerate()
            .map(|(i, p)| (band_of(*p), p.y.atan2(p.x), i as u32))
            .collect();
        keyed.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
        let order: Vec<u32> = keyed.iter().map(|k| k.2).collect();
        let mut slot_of = vec![0u32; v];
        for (s, &i) in order.iter().enumerate() {
            slot_of[i as usize] = s as u32;
        }
        let mut bands = Vec::new();
        let mut bucket_starts = Vec::new();
        let mut s = 0;
        while s < v {
            let b = keyed[s].0;
            let e = s + keyed[s..].iter().take_while(|k| k.0 == b).count();
            let buckets = ((e - s) * BUCKETS_PER_MEMBER).next_power_of_two().min(4096) as u32;
            let mut band = Band {
                start: s as u32,
                end: e as u32,
                first_bucket: bucket_starts.len() as u32,
                buckets,
                zmin: f64::INFINITY,
                zmax: f64::NEG_INFINITY,
                rho_min: f64::INFINITY,
                rho_max: 0.0,
            };
            for k in &keyed[s..e] {
                let p = positions[k.2 as usize];
                let rho = (p.x * p.x + p.y * p.y).sqrt();
                band.zmin = band.zmin.min(p.z);
                band.zmax = band.zmax.max(p.z);
                band.rho_min = band.rho_min.min(rho);
                band.rho_max = band.rho_max.max(rho);
            }
            let mut slot = s;
            for bucket in 0..=buckets as usize {
                while slot < e && bucket_of(keyed[slot].1, buckets) < bucket {
                    slot += 1;
                }
                bucket_starts.push(slot as u32);
            }
            *bucket_starts.last_mut().expect("just pushed") = e as u32;
            bands.push(band);
            s = e;
        }
        let acos_upper = (0..=ACOS_STEPS)
            .map(|k| 2.0 * (k as f64 / ACOS_STEPS as f64).min(1.0).asin() + MARGIN)
            .collect();
        SphereBands {
            order,
            slot_of,
            bands,
            bucket_starts,
            acos_upper,
            padded: v.div_ceil(LANES) * LANES,
        }
    }

    /// Slot → dome index, for the `V` real slots.
    pub fn order(&self) -> &[u32] {
        &self.order
    }

    /// Dome index → slot.
    pub fn slot_of(&self) -> &[u32] {
        &self.slot_of
    }

    /// Slots in the padded layout (`V` rounded up to whole blocks); the slots past `V` hold
    /// no neuron.
    pub fn padded_len(&self) -> usize {
        self.padded
    }

    /// Appends to `out` the block ranges `[b0, b1)` (slots `b0·LANES..b1·LANES`) that contain
    /// every neuron with `n·r ≥ cos_max`; sorted and disjoint. `r` must be a unit vector.
    pub fn ranges(&self, r: DVec3, cos_max: f64, out: &mut Vec<(u32, u32)>) {
        out.clear();
        let lanes = LANES as u32;
        let mut push = |a: u32, b: u32| {
            if a < b {
                let (a, b) = (a / lanes, b.div_ceil(lanes));
                match out.last_mut() {
                    Some(last) if last.1 >= a => last.1 = last.1.max(b),
                    _ => out.push((a, b)),
                }
            }
        };
        if cos_max <= -1.0 {
            push(0, self.padded as u32);
            return;
        }
        let c = cos_max - MARGIN;
        let rho_r = (r.x * r.x + r.y * r.y).sqrt();
        let phi_r = r.y.atan2(r.x);
        for band in &self.bands {
            // n·r = ρ ρ_r cos Δφ + z r_z, so a member needs ρ ρ_r cos Δφ ≥ c − z r_z ≥ n_min.
            let zr_max = (band.zmin * r.z).max(band.zmax * r.z);
            if band.rho_max * rho_r + zr_max < c {
                continue;
            }
            let n_min = c - zr_max;
            // A lower bound on cos Δφ for members; −∞ when the band reaches the pole side.
            let t = if n_min <= 0.0 {
                let den = band.rho_min * rho_r;
                if den > 0.0 {
                    n_min / den
                } else {
                    f64::NEG_INFINITY
                }
            } else {
                (n_min / (band.rho_max * rho_r)).min(1.0)
            };
            if t <= -1.0 {
                push(band.start, band.end);
                continue;
            }
            // Δφ ≤ acos t = 2 asin √((1 − t)/2), bounded from above by the table.
            let s = ((1.0 - t) * 0.5).max(0.0).sqrt();
            // Truncation + 1 is at least the ceiling (an upper bound is all that is needed).
            let k = ((s * ACOS_STEPS as f64 + MARGIN) as usize + 1).min(ACOS_STEPS);
            let half = self.acos_upper[k] + MARGIN;
            if half >= std::f64::consts::PI {
                push(band.start, band.end);
                continue;
            }
            let starts = &self.bucket_starts
                [band.first_bucket as usize..=(band.first_bucket + band.buckets) as usize];
            let slots = |a: f64, b: f64| {
                (
                    starts[bucket_of(a, band.buckets)],
                    starts[bucket_of(b, band.buckets) + 1],
                )
            };
            // [φ_r − half, φ_r + half], split where it wraps past ±π.
            let (lo, hi) = (phi_r - half, phi_r + half);
            if lo < -PI {
                let (a, b) = slots(-PI, hi);
                push(a, b);
                let (a, b) = slots(lo + TAU - MARGIN, PI);
                push(a, b);
            } else if hi > PI {
                let (a, b) = slots(-PI, hi - TAU + MARGIN);
                push(a, b);
                let (a, b) = slots(lo, PI);
                push(a, b);
            } else {
                let (a, b) = slots(lo, hi);
                push(a, b);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::dome::Dome;
    use proptest::prelude::*;

    #[test]
    fn slot_order_is_a_permutation_and_bands_tile_it() {
        for f in [1, 2, 5, 16] {
            let dome = Dome::new(f);
            let idx = SphereBands::new(&dome.positions);
            let mut o = idx.order().to_vec();
            o.sort_unstable();
            assert_eq!(o, (0..dome.vertex_count() as u32).collect::<Vec<_>>());
            for (s, &i) in idx.order().iter().enumerate() {
                assert_eq!(idx.slot_of()[i as usize] as usize, s);
            }
            assert_eq!(idx.bands.first().unwrap().start, 0);
            assert_eq!(idx.bands.last().unwrap().end as usize, dome.vertex_count());
            assert!(idx.bands.windows(2).all(|w| w[0].end == w[1].start));
            assert_eq!(idx.padded_len() % LANES, 0);
        }
    }

    proptest! {
        #[test]
        fn ranges_cover_exactly_the_neurons_a_full_scan_finds(
            f in 1u32..24, rx in -1.0f64..1.0, ry in -1.0f64..1.0, rz in -1.0f64..1.0, d in 0.0f64..3.5,
            pole in 0u32..4,
        ) {
            let dome = Dome::new(f);
            let idx = SphereBands::new(&dome.positions);
            // Also aim exactly at the poles and along the seams φ = ±π, 0.
            let r = match pole {
                1 => DVec3::new(0.0, 0.0, rz.signum()),
                2 => DVec3::new(-rx.abs(), 0.0, rz).normalize(),
                _ => DVec3::new(rx, ry, rz).try_normalize().unwrap_or(DVec3::Z),
            };
            let cos_max = d.min(std::f64::consts::PI).cos();
            let mut ranges = Vec::new();
            idx.ranges(r, cos_max, &mut ranges);
            prop_assert!(ranges.windows(2).all(|w| w[0].1 < w[1].0), "sorted and disjoint: {:?}", ranges);
            prop_assert!(ranges.iter().all(|&(a, b)| a < b && b as usize * LANES <= idx.padded_len()));
            let mut got: Vec<usize> = ranges
                .iter()
                .flat_map(|&(a, b)| a as usize * LANES..b as usize * LANES)
                .filter(|&s| s < dome.vertex_count())
                .map(|s| idx.order()[s] as usize)
                .filter(|&i| dome.positions[i].dot(r) >= cos_max)
                .collect();
            got.sort_unstable();
            let want: Vec<usize> = (0..dome.vertex_count()).filter(|&i| dome.positions[i].dot(r) >= cos_max).collect();
            prop_assert_eq!(got, want);
        }
    }
}
