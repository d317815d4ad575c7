//! What makes a cloud reconstructable.

use super::*;

/// Checks that a cloud can be reconstructed: every coordinate finite, at least 4 distinct points,
/// not all on one line, not all in one plane. The line/plane tolerance is
/// [`DEGENERACY_TOLERANCE`] (1e-9) times the bounding-box diagonal; the line is the one through the
/// first point and the point farthest from it, the plane also passes through the point farthest
/// from that line. O(n), no allocation.
pub fn validate_cloud(points: &[DVec3]) -> Result<(), ReadError> {
    let Some(&p0) = points.first() else {
        return Err(ReadError::TooFewDistinctPoints { distinct: 0 });
    };
    // One pass: finiteness, bounding box, farthest point from p0 (plain loops: memory-bound).
    let (mut lo, mut hi) = (p0, p0);
    let (mut p1, mut best) = (p0, -1.0);
    for (i, p) in points.iter().enumerate() {
        if !p.is_finite() {
            return Err(ReadError::NonFinite { index: i, at: None });
        }
        lo = lo.min(*p);
        hi = hi.max(*p);
        let d = p.distance_squared(p0);
        if d > best {
            (p1, best) = (*p, d);
        }
    }
    let mut distinct: [DVec3; 4] = [DVec3::ZERO; 4];
    let mut nd = 0usize;
    for p in points {
        if !distinct[..nd].contains(p) {
            distinct[nd] = *p;
            nd += 1;
            if nd == 4 {
                break;
            }
        }
    }
    if nd < 4 {
        return Err(ReadError::TooFewDistinctPoints { distinct: nd });
    }
    let tol = DEGENERACY_TOLERANCE * (hi - lo).length();
    let u = (p1 - p0).normalize_or_zero();
    let (mut p2, mut best) = (p0, -1.0);
    for p in points {
        let d = (*p - p0).cross(u).length_squared();
        if d > best {
            (p2, best) = (*p, d);
        }
    }
    if best.sqrt() <= tol {
        return Err(ReadError::Collinear);
    }
    let n = (p1 - p0).cross(p2 - p0).normalize_or_zero();
    let mut plane_max = 0.0f64;
    for p in points {
        plane_max = plane_max.max((*p - p0).dot(n).abs());
    }
    if plane_max <= tol {
        return Err(ReadError::Coplanar);
    }
    Ok(())
}
