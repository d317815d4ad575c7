//! TEMPORARY placeholder until the Schwarz–Christoffel map lands (being written in parallel).
pub fn conformal_barycentric(_a: glam::DVec3, _b: glam::DVec3, _c: glam::DVec3, bary: [f64; 3]) -> [f64; 3] {
    bary
}
