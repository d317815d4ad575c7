//! One triangle in space: projection onto its plane, the closest point to a query, its angles.

use glam::DVec3;

/// Barycentric coordinates of the projection of `x` onto the plane of `(a, b, c)` and the
/// squared distance from `x` to that plane; `None` for a degenerate triangle.
#[inline]
pub fn project_barycentric(a: DVec3, b: DVec3, c: DVec3, x: DVec3) -> Option<([f64; 3], f64)> {
    let (e0, e1, p) = (b - a, c - a, x - a);
    let (d00, d01, d11) = (e0.dot(e0), e0.dot(e1), e1.dot(e1));
    let denom = d00 * d11 - d01 * d01;
    if !(denom > 1e-30 * (d00 * d11).max(f64::MIN_POSITIVE)) {
        return None;
    }
    let (d20, d21) = (p.dot(e0), p.dot(e1));
    let lb = (d11 * d20 - d01 * d21) / denom;
    let lc = (d00 * d21 - d01 * d20) / denom;
    let la = 1.0 - lb - lc;
    let n = e0.cross(e1);
    let h = p.dot(n);
    let dist2 = h * h / n.length_squared();
    Some(([la, lb, lc], dist2))
}

/// Closest point on triangle `(a, b, c)` to `x` (Ericson, Real-Time Collision Detection §5.1.5).
#[inline]
pub fn closest_point_on_triangle(a: DVec3, b: DVec3, c: DVec3, p: DVec3) -> DVec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return a + ab * v;
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return a + ac * w;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + (c - b) * w;
    }
    let denom = va + vb + vc;
    if !(denom.abs() > 0.0) {
        return a;
    }
    let (v, w) = (vb / denom, vc / denom);
    a + ab * v + ac * w
}

/// The three interior angles (radians) of a triangle; zeros when degenerate.
pub fn triangle_angles(a: DVec3, b: DVec3, c: DVec3) -> [f64; 3] {
    let corner = |p: DVec3, q: DVec3, r: DVec3| {
        let (u, v) = (q - p, r - p);
        v.cross(u).length().atan2(u.dot(v))
    };
    [corner(a, b, c), corner(b, c, a), corner(c, a, b)]
}
