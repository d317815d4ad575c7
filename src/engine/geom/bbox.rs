//! Axis-aligned bounding boxes of point sets.

use glam::DVec3;

/// Corners `(min, max)` of the axis-aligned bounding box (infinite for no points).
pub fn bbox(points: &[DVec3]) -> (DVec3, DVec3) {
    points.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(l, h), &p| (l.min(p), h.max(p)),
    )
}

/// Length of the diagonal of the axis-aligned bounding box.
pub fn bbox_diagonal(points: &[DVec3]) -> f64 {
    let (lo, hi) = bbox(points);
    (hi - lo).length()
}
