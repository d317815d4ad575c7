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

#[cfg(test)]
mod tests {
    use super::*;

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
