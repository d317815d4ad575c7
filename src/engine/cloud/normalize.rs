//! Normalization (SPEC §2): centroid to the origin, farthest point at radius 1.
//!
//! Training runs in normalized coordinates; every exported mesh is mapped back with
//! [`Normalization::denormalize`]. Both directions are exact inverses up to rounding.

use glam::DVec3;
use serde::Serialize;

/// The similarity transform `x ↦ (x − centroid) / scale`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Normalization {
    pub centroid: DVec3,
    /// Distance from the centroid to the farthest point, in the cloud's units.
    pub scale: f64,
}

impl Normalization {
    /// The transform of a cloud. An empty or single-point cloud gets scale 1 (callers validate
    /// clouds before training, so this only keeps the function total).
    pub fn of(points: &[DVec3]) -> Normalization {
        if points.is_empty() {
            return Normalization {
                centroid: DVec3::ZERO,
                scale: 1.0,
            };
        }
        // Kahan-free but order-fixed summation: deterministic for a given input.
        let sum = points.iter().fold(DVec3::ZERO, |a, &p| a + p);
        let centroid = sum / points.len() as f64;
        let r = points
            .iter()
            .map(|&p| (p - centroid).length())
            .fold(0.0, f64::max);
        Normalization {
            centroid,
            scale: if r > 0.0 && r.is_finite() { r } else { 1.0 },
        }
    }

    #[inline]
    pub fn normalize(&self, p: DVec3) -> DVec3 {
        (p - self.centroid) / self.scale
    }

    #[inline]
    pub fn denormalize(&self, p: DVec3) -> DVec3 {
        p * self.scale + self.centroid
    }

    pub fn normalize_all(&self, points: &[DVec3]) -> Vec<DVec3> {
        points.iter().map(|&p| self.normalize(p)).collect()
    }

    pub fn denormalize_all(&self, points: &[DVec3]) -> Vec<DVec3> {
        points.iter().map(|&p| self.denormalize(p)).collect()
    }
}

/// Points by index: a slice of (already normalized) points, or a cloud normalized as it is
/// read ([`NormalizedCloud`]). Training, the refine stage's sample and the paper's measures
/// take either, so a job keeps one copy of a large cloud, not two.
pub trait Points: Sync {
    fn len(&self) -> usize;
    /// Point `i` (`i < len()`).
    fn point(&self, i: usize) -> DVec3;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Points for [DVec3] {
    fn len(&self) -> usize {
        <[DVec3]>::len(self)
    }
    #[inline]
    fn point(&self, i: usize) -> DVec3 {
        self[i]
    }
}

impl Points for Vec<DVec3> {
    fn len(&self) -> usize {
        Vec::len(self)
    }
    #[inline]
    fn point(&self, i: usize) -> DVec3 {
        self[i]
    }
}

impl<const N: usize> Points for [DVec3; N] {
    fn len(&self) -> usize {
        N
    }
    #[inline]
    fn point(&self, i: usize) -> DVec3 {
        self[i]
    }
}

/// A cloud in its original coordinates seen through a [`Normalization`]: point `i` is
/// `normalize(raw[i])`, computed on each access by the same expression as
/// [`Normalization::normalize_all`], so it is bit for bit the point that copy would hold
/// (24 bytes a point not spent: 240 MB at ten million points).
#[derive(Clone, Copy)]
pub struct NormalizedCloud<'a> {
    pub raw: &'a [DVec3],
    pub normalization: Normalization,
}

impl<'a> NormalizedCloud<'a> {
    pub fn new(raw: &'a [DVec3], normalization: Normalization) -> NormalizedCloud<'a> {
        NormalizedCloud { raw, normalization }
    }

    /// The normalized points as a vector (for the stages that want a slice).
    pub fn to_vec(&self) -> Vec<DVec3> {
        self.normalization.normalize_all(self.raw)
    }
}

impl Points for NormalizedCloud<'_> {
    fn len(&self) -> usize {
        self.raw.len()
    }
    #[inline]
    fn point(&self, i: usize) -> DVec3 {
        self.normalization.normalize(self.raw[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_normalized_cloud_reads_the_points_normalize_all_writes_bit_for_bit() {
        let pts: Vec<DVec3> = (0..500)
            .map(|i| {
                let t = i as f64 * 0.37;
                DVec3::new(
                    t.sin() * 3.1 + 7.0,
                    (t * 1.7).cos() * 0.2 - 1e3,
                    t.fract() * 1e-3,
                )
            })
            .collect();
        let t = Normalization::of(&pts);
        let copy = t.normalize_all(&pts);
        let lazy = NormalizedCloud::new(&pts, t);
        assert_eq!(Points::len(&lazy), copy.len());
        for (i, p) in copy.iter().enumerate() {
            assert_eq!(
                lazy.point(i).to_array().map(f64::to_bits),
                p.to_array().map(f64::to_bits)
            );
            assert_eq!(Points::point(&copy, i), *p);
            assert_eq!(Points::point(&copy[..], i), *p);
            assert_eq!(Points::point(&[*p], 0), *p);
        }
        assert_eq!(lazy.to_vec(), copy);
    }

    #[test]
    fn normalized_cloud_has_zero_centroid_and_unit_radius() {
        let pts = vec![
            DVec3::new(10.0, 0.0, 0.0),
            DVec3::new(12.0, 0.0, 0.0),
            DVec3::new(11.0, 3.0, 0.0),
            DVec3::new(11.0, -3.0, 4.0),
        ];
        let t = Normalization::of(&pts);
        let n = t.normalize_all(&pts);
        let c = n.iter().fold(DVec3::ZERO, |a, &p| a + p) / n.len() as f64;
        assert!(c.length() < 1e-12);
        let r = n.iter().map(|p| p.length()).fold(0.0, f64::max);
        assert!((r - 1.0).abs() < 1e-12);
        for (a, b) in pts.iter().zip(t.denormalize_all(&n)) {
            assert!((*a - b).length() < 1e-12);
        }
    }
}
