//! A conformal map of a finished genus-0 mesh onto the unit sphere (issue 10), computed from
//! the mesh itself, beside the dome map (`_SPHERE`, neuron `i` ↔ `n_i`).
//!
//! 1. **Puncture and flatten.** A conformal map of a sphere-like surface to the plane, sending
//!    one point `P` to infinity, is harmonic with a simple pole at `P` (Angenent, Haker,
//!    Tannenbaum and Kikinis 1999). With linear finite elements it is one sparse solve:
//!    `L z = b`, `L` the cotangent Laplacian (the stiffness matrix: positive semi-definite,
//!    constants in its kernel), `b` the pole's dipole, non-zero at the three corners of the
//!    triangle `T` that holds `P` (`b_i = ∇φ_i · (e₁ − i e₂)`, `φ_i` the hat functions, `e₁, e₂`
//!    an orthonormal frame of `T`). `T` is the mesh's largest well-shaped triangle. One vertex
//!    is pinned (the kernel), and `L` without it is factorized once by faer's sparse Cholesky
//!    (AMD ordering); the two right-hand sides share the factor.
//! 2. **Inverse stereographic projection** onto the unit sphere, `P` at the north pole.
//! 3. **Orientation:** if most triangles come out clockwise the plane was mirrored, and the
//!    imaginary part is negated.
//! 4. **MIPS descent** ([`minimize_mips`]): the linear map is conformal only in the limit of
//!    fine meshes (mean `s1/s2` 1.07 on a unit dome of frequency 16, 1.11 on the default
//!    Igea mesh); a fold-free descent on the conformal distortion itself brings it to 1.00 and
//!    1.04. Where the linear map folds (cotangent weights turn negative on poor triangles),
//!    the descent starts from the reference instead (the dome map, fold-free by
//!    construction).
//! 5. **Möbius normalization** (canonical up to a rotation): the Möbius transformation of the
//!    sphere that puts the centroid of the sphere points, each weighted by its vertex's share of
//!    the mesh's area, at the origin (Baden, Crane and Kazhdan 2018's centering, by fixed-point
//!    iterations of the ball's hyperbolic translations).
//! 6. **Rotation:** the rotation that best aligns the map with a reference (the dome map, so
//!    that the conformal maps of two meshes of the same frequency are comparable), by the
//!    polar decomposition of the weighted cross-covariance.
//!
//! Measured (default job, f = 16): mean `s1/s2` Igea 1.036 (p95 1.11), Spot 1.13, horse
//! 1.21, armadillo 1.19, no triangle turned over; 0.2–1.6 s, 0.5–2.5% of the job.

use glam::{DMat3, DVec3};
use serde::Serialize;

use crate::engine::geom::mesh::{flipped, vertex_areas};
use crate::engine::measure::{self, Summary};

/// The sphere points (unit vectors, one per vertex) and how they were made.
#[derive(Debug, Clone)]
pub struct ConformalMap {
    pub sphere: Vec<DVec3>,
    /// Where the descent started: `"linear"` (the dipole map) or `"dome"` (the reference,
    /// when the linear map folded).
    pub start: &'static str,
}

/// What the report says of the map.
#[derive(Debug, Clone, Serialize)]
pub struct ConformalReport {
    pub method: &'static str,
    /// `"linear"`: the descent started from the dipole map; `"dome"`: from the dome map,
    /// because the dipole map folded.
    pub start: &'static str,
    /// `s1/s2` per triangle, mesh → sphere chord triangle (1 = conformal).
    pub quasi_conformal: Summary,
    /// `|θ_mesh − θ_sphere|` per corner, degrees.
    pub angle_distortion_deg: Summary,
    /// `ln` of each triangle's share of the mesh's area over its share of the sphere's.
    pub log_area_ratio: Summary,
    /// Triangles wound clockwise on the sphere (0 for a bijective map).
    pub flipped_triangles: usize,
    pub time_s: f64,
    /// Mean `s1/s2` of the triangles around each vertex (`_QC_CONFORMAL`).
    #[serde(skip)]
    pub per_vertex_qc: Vec<f64>,
}

pub const METHOD: &str = "cotangent dipole (Angenent et al. 1999), inverse stereographic \
                          projection, MIPS descent, Möbius area centering, rotation onto the \
                          dome map";

/// The conformal map of a closed, consistently wound (CCW seen from outside) mesh, rotated
/// onto `reference` (one unit vector per vertex; empty for none). `None` when the mesh is
/// degenerate or the system cannot be factorized.
pub fn conformal_sphere_map(
    positions: &[DVec3],
    triangles: &[[u32; 3]],
    reference: &[DVec3],
) -> Option<ConformalMap> {
    let n = positions.len();
    if n < 4 || triangles.len() < 4 {
        return None;
    }
    let pole = pole_triangle(positions, triangles)?;
    let (u, v) = dipole_plane(positions, triangles, pole)?;
    let mut sphere: Vec<DVec3> = u
        .iter()
        .zip(&v)
        .map(|(&x, &y)| inverse_stereographic(x, y))
        .collect();
    if flipped(&sphere, triangles) * 2 > triangles.len() {
        for p in sphere.iter_mut() {
            p.y = -p.y;
        }
    }
    let weights = vertex_areas(positions, triangles);
    let mut start = "linear";
    // The linear map may fold where the mesh's triangles are poor (obtuse angles make
    // cotangent weights negative); the descent below needs a fold-free start, and the
    // reference (the dome map) is one.
    if flipped(&sphere, triangles) > 0 && reference.len() == n && flipped(reference, triangles) == 0
    {
        sphere = reference.to_vec();
        start = "dome";
    }
    mobius_center(&mut sphere, &weights);
    minimize_mips(positions, triangles, &mut sphere, MIPS_ITERATIONS);
    mobius_center(&mut sphere, &weights);
    if reference.len() == n {
        let r = best_rotation(&sphere, reference, &weights);
        for p in sphere.iter_mut() {
            *p = (r * *p).normalize();
        }
    }
    Some(ConformalMap { sphere, start })
}

/// Iterations of [`minimize_mips`] at most (it stops earlier once an iteration lowers the
/// energy by less than [`MIPS_TOLERANCE`] of itself).
pub const MIPS_ITERATIONS: u32 = 100;
pub const MIPS_TOLERANCE: f64 = 1e-5;

/// Lowers the conformal distortion of the map by descent on the area-weighted MIPS energy
/// `Σ A_t (s1/s2 + s2/s1) / 2` (Hormann and Greiner 2000), `s1, s2` the singular values of
/// each mesh triangle's map onto its chord triangle on the sphere: 1 per triangle for a
/// similarity, and infinite for a degenerate image, so a descent that starts fold-free stays
/// fold-free (every step is also checked: no triangle may turn over). The linear map is
/// conformal only in the limit of fine meshes (on a unit dome of frequency 16 its mean
/// `s1/s2` is 1.07, most of it far from the pole); this is where the rest goes.
///
/// Each step: the gradient in each point's tangent plane, preconditioned by a graph
/// Laplacian weighted by each triangle's mesh-to-sphere area ratio (the energy's stiffness),
/// solved with faer's sparse Cholesky; points moved along the sphere; backtracking (Armijo).
pub fn minimize_mips(
    positions: &[DVec3],
    triangles: &[[u32; 3]],
    y: &mut [DVec3],
    iterations: u32,
) {
    use faer::linalg::solvers::Solve;
    use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
    use faer::sparse::{Pair, SparseColMat, SymbolicSparseColMat};
    let n = y.len();
    let total: f64 = triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|k| positions[k as usize]);
            0.5 * (b - a).cross(c - a).length()
        })
        .sum::<f64>()
        .max(1e-300);
    // Per triangle: its share of the mesh's area and its corners' cotangents.
    let fixed: Vec<(f64, [f64; 3])> = triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|k| positions[k as usize]);
            let area = 0.5 * (b - a).cross(c - a).length() / total;
            (area, [cot(a, b, c), cot(b, c, a), cot(c, a, b)])
        })
        .collect();
    let energy = |y: &[DVec3]| -> Option<f64> {
        let mut e = 0.0;
        for (t, (area, cot)) in triangles.iter().zip(&fixed) {
            let p = t.map(|k| y[k as usize]);
            let (x, ay, num) = mips_term(p, cot);
            if !(x.dot(p[0] + p[1] + p[2]) > 0.0) {
                return None;
            }
            e += area * num / (4.0 * ay);
        }
        Some(e)
    };
    let Some(mut e) = energy(y) else {
        return;
    };
    // The preconditioner's pattern is the same at every iteration (each triangle's three
    // edges, lower triangle, then the diagonal): the pattern, the order of its values and the
    // Cholesky analysis (ordering, elimination tree) are made once; each iteration only
    // fills the values in that order and factorizes them.
    let pairs: Vec<Pair<usize, usize>> = triangles
        .iter()
        .flat_map(|t| {
            (0..3).map(move |j| {
                let (r, c) = (t[j] as usize, t[(j + 1) % 3] as usize);
                Pair::new(r.max(c), r.min(c))
            })
        })
        .chain((0..n).map(|i| Pair::new(i, i)))
        .collect();
    let Ok((pattern, order)) = SymbolicSparseColMat::try_new_from_indices(n, n, &pairs) else {
        return;
    };
    let Ok(symbolic) = SymbolicLlt::try_new(pattern.as_ref(), faer::Side::Lower) else {
        return;
    };
    let mut values = Vec::with_capacity(pairs.len());
    for _ in 0..iterations {
        let mut g = vec![DVec3::ZERO; n];
        values.clear();
        let mut diag = vec![0.0; n];
        for (t, (area, cot)) in triangles.iter().zip(&fixed) {
            let p = t.map(|k| y[k as usize]);
            let (x, ay, num) = mips_term(p, cot);
            let xn = x / (2.0 * ay);
            for j in 0..3 {
                let (v, w, u) = (p[j], p[(j + 1) % 3], p[(j + 2) % 3]);
                let dn = (v - u) * (2.0 * cot[(j + 1) % 3]) + (v - w) * (2.0 * cot[(j + 2) % 3]);
                let da = xn.cross(u - w) * 0.5;
                g[t[j] as usize] += (dn / ay - da * (num / (ay * ay))) * (area / 4.0);
            }
            // Stiffness of this triangle's term: its area ratio over the chord area.
            let k = area / ay;
            for j in 0..3 {
                values.push(-k);
                diag[t[j] as usize] += k;
                diag[t[(j + 1) % 3] as usize] += k;
            }
        }
        for (i, gi) in g.iter_mut().enumerate() {
            *gi -= y[i] * gi.dot(y[i]);
        }
        let mean_diag = diag.iter().sum::<f64>() / n as f64;
        values.extend(diag.iter().map(|d| d + 1e-6 * mean_diag));
        let Ok(m) = SparseColMat::<usize, f64>::new_from_argsort(pattern.clone(), &order, &values)
        else {
            return;
        };
        let Ok(llt) = Llt::try_new_with_symbolic(symbolic.clone(), m.as_ref(), faer::Side::Lower)
        else {
            return;
        };
        let mut rhs = faer::Mat::<f64>::from_fn(n, 3, |i, c| -g[i][c]);
        llt.solve_in_place(rhs.as_mut());
        let d: Vec<DVec3> = (0..n)
            .map(|i| {
                let d = DVec3::new(rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)]);
                d - y[i] * d.dot(y[i])
            })
            .collect();
        let slope: f64 = d.iter().zip(&g).map(|(d, g)| d.dot(*g)).sum();
        if !(slope < 0.0) {
            return;
        }
        let mut step = 1.0;
        let mut accepted = false;
        for _ in 0..30 {
            let trial: Vec<DVec3> = y
                .iter()
                .zip(&d)
                .map(|(p, d)| (*p + *d * step).normalize())
                .collect();
            if let Some(et) = energy(&trial) {
                if et <= e + 1e-4 * step * slope {
                    y.copy_from_slice(&trial);
                    let converged = e - et < MIPS_TOLERANCE * e;
                    e = et;
                    accepted = !converged;
                    break;
                }
            }
            step *= 0.5;
        }
        if !accepted {
            return;
        }
    }
}

/// The report block of a map of `positions`.
pub fn report(
    positions: &[DVec3],
    triangles: &[[u32; 3]],
    map: &ConformalMap,
    time_s: f64,
) -> ConformalReport {
    let sphere = &map.sphere;
    let d = measure::distortion(sphere, positions, triangles);
    let angles = measure::angles(sphere, positions, triangles);
    ConformalReport {
        method: METHOD,
        start: map.start,
        quasi_conformal: d.quasi_conformal,
        angle_distortion_deg: angles.angle_distortion_deg,
        log_area_ratio: d.log_area_ratio,
        flipped_triangles: flipped(sphere, triangles),
        time_s,
        per_vertex_qc: d.per_vertex_qc,
    }
}

impl ConformalReport {
    /// The job result's short form (no time: it also goes into the mesh's `extras`, and a
    /// mesh file depends only on its inputs; the time is in `report.json`).
    pub fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "quasi_conformal_mean": self.quasi_conformal.mean,
            "quasi_conformal_p95": self.quasi_conformal.p95,
            "angle_distortion_mean_deg": self.angle_distortion_deg.mean,
            "flipped_triangles": self.flipped_triangles,
        })
    }
}

/// The triangle to puncture: the largest among those with every angle above 40° (the largest
/// of all if none is).
fn pole_triangle(positions: &[DVec3], triangles: &[[u32; 3]]) -> Option<u32> {
    let mut best: Option<(bool, f64, u32)> = None;
    for (i, t) in triangles.iter().enumerate() {
        let [a, b, c] = t.map(|k| positions[k as usize]);
        let area = 0.5 * (b - a).cross(c - a).length();
        if !(area > 0.0) {
            continue;
        }
        let regular = measure::triangle_angles(a, b, c)
            .iter()
            .all(|&x| x > 40f64.to_radians());
        let key = (regular, area, i as u32);
        if best.is_none_or(|(r, ar, _)| (regular, area) > (r, ar)) {
            best = Some(key);
        }
    }
    best.map(|(_, _, i)| i)
}

/// The cotangent of the angle at `p` of triangle `(p, q, r)` (0 if it is degenerate).
fn cot(p: DVec3, q: DVec3, r: DVec3) -> f64 {
    let (u, w) = (q - p, r - p);
    let x = u.cross(w).length();
    if x > 0.0 {
        u.dot(w) / x
    } else {
        0.0
    }
}

/// One triangle's part of the MIPS energy at sphere points `p`: the chord triangle's cross
/// product `x`, its area and `Σ cot θ_i |e_i|²` (θ_i the mesh triangle's angles, `e_i` the
/// chord edges opposite them); the term is `area_share · num / (4 · chord area)`.
fn mips_term(p: [DVec3; 3], cot: &[f64; 3]) -> (DVec3, f64, f64) {
    let x = (p[1] - p[0]).cross(p[2] - p[0]);
    let num: f64 = (0..3)
        .map(|i| cot[i] * (p[(i + 2) % 3] - p[(i + 1) % 3]).length_squared())
        .sum();
    (x, 0.5 * x.length(), num)
}

/// The cotangent Laplacian's off-diagonal weights `(i, j, w_ij)`, `i < j`, summed over the
/// triangles (`w_ij = (cot α + cot β) / 2`).
fn cotangent_weights(positions: &[DVec3], triangles: &[[u32; 3]]) -> Vec<(u32, u32, f64)> {
    let mut out = Vec::with_capacity(triangles.len() * 3);
    for t in triangles {
        for k in 0..3 {
            let (i, j, o) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
            let (pi, pj, po) = (
                positions[i as usize],
                positions[j as usize],
                positions[o as usize],
            );
            out.push((i.min(j), i.max(j), 0.5 * cot(po, pi, pj)));
        }
    }
    out
}

/// The planar conformal coordinates `(u, v)` of every vertex with the pole in `pole`.
fn dipole_plane(
    positions: &[DVec3],
    triangles: &[[u32; 3]],
    pole: u32,
) -> Option<(Vec<f64>, Vec<f64>)> {
    use faer::linalg::solvers::Solve;
    use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
    use faer::sparse::{SparseColMat, Triplet};
    let n = positions.len();
    let t = triangles[pole as usize];
    let [a, b, c] = t.map(|k| positions[k as usize]);
    let normal = (b - a).cross(c - a);
    let twice_area = normal.length();
    let normal = normal / twice_area;
    let e1 = (b - a).normalize();
    let e2 = normal.cross(e1);
    // ∇φ for each corner: n × (opposite edge, counter-clockwise) / 2A.
    let p = [a, b, c];
    let mut rhs_u = vec![0.0; n];
    let mut rhs_v = vec![0.0; n];
    for k in 0..3 {
        let g = normal.cross(p[(k + 2) % 3] - p[(k + 1) % 3]) / twice_area;
        rhs_u[t[k] as usize] += g.dot(e1);
        rhs_v[t[k] as usize] -= g.dot(e2);
    }
    // Pin the vertex farthest from the pole (its row and column removed; it stays at 0).
    let centre = (a + b + c) / 3.0;
    let pinned = (0..n)
        .max_by(|&i, &j| {
            (positions[i] - centre)
                .length_squared()
                .total_cmp(&(positions[j] - centre).length_squared())
                .then(j.cmp(&i))
        })
        .unwrap_or(0);
    let index = |i: usize| -> Option<usize> {
        match i.cmp(&pinned) {
            std::cmp::Ordering::Less => Some(i),
            std::cmp::Ordering::Equal => None,
            std::cmp::Ordering::Greater => Some(i - 1),
        }
    };
    let count = n - 1;
    let mut diag = vec![0.0; n];
    let mut triplets = Vec::with_capacity(triangles.len() * 3 + n);
    for (i, j, w) in cotangent_weights(positions, triangles) {
        diag[i as usize] += w;
        diag[j as usize] += w;
        if let (Some(r), Some(s)) = (index(i as usize), index(j as usize)) {
            // Lower triangle: row ≥ column.
            triplets.push(Triplet::new(r.max(s), r.min(s), -w));
        }
    }
    // A vertex in no triangle (a mesh file may list one) has an empty row: a trace of the
    // identity keeps the system definite and leaves such a vertex at the origin.
    let mean_diag = diag.iter().sum::<f64>() / n as f64;
    for (i, &d) in diag.iter().enumerate() {
        if let Some(r) = index(i) {
            triplets.push(Triplet::new(r, r, d + 1e-12 * mean_diag));
        }
    }
    let m = SparseColMat::<usize, f64>::try_new_from_triplets(count, count, &triplets).ok()?;
    let symbolic = SymbolicLlt::try_new(m.symbolic(), faer::Side::Lower).ok()?;
    let llt = Llt::try_new_with_symbolic(symbolic, m.as_ref(), faer::Side::Lower).ok()?;
    let mut rhs = faer::Mat::<f64>::zeros(count, 2);
    for i in 0..n {
        if let Some(r) = index(i) {
            rhs[(r, 0)] = rhs_u[i];
            rhs[(r, 1)] = rhs_v[i];
        }
    }
    llt.solve_in_place(rhs.as_mut());
    let mut u = vec![0.0; n];
    let mut v = vec![0.0; n];
    for i in 0..n {
        if let Some(r) = index(i) {
            u[i] = rhs[(r, 0)];
            v[i] = rhs[(r, 1)];
        }
    }
    if !u.iter().chain(&v).all(|x| x.is_finite()) {
        return None;
    }
    // Centre and scale the plane so that the median vertex lands near the equator (the
    // Möbius normalization does the rest; this only keeps the projection well-conditioned).
    let (mu, mv) = (
        u.iter().sum::<f64>() / n as f64,
        v.iter().sum::<f64>() / n as f64,
    );
    let mut r: Vec<f64> = u
        .iter()
        .zip(&v)
        .map(|(x, y)| ((x - mu).powi(2) + (y - mv).powi(2)).sqrt())
        .collect();
    r.sort_by(f64::total_cmp);
    let scale = 1.0 / r[n / 2].max(1e-300);
    Some((
        u.iter().map(|x| (x - mu) * scale).collect(),
        v.iter().map(|y| (y - mv) * scale).collect(),
    ))
}

/// The point of the unit sphere whose stereographic projection from the north pole is `(x, y)`.
pub fn inverse_stereographic(x: f64, y: f64) -> DVec3 {
    let r2 = x * x + y * y;
    DVec3::new(2.0 * x, 2.0 * y, r2 - 1.0) / (r2 + 1.0)
}

/// The Möbius transformation of the unit ball that takes `a` (|a| < 1) to the origin, applied
/// to a point of the unit sphere.
pub fn hyperbolic_translation(a: DVec3, x: DVec3) -> DVec3 {
    let a2 = a.length_squared();
    let d = x - a;
    let num = d * (1.0 - a2) - a * d.length_squared();
    let den = 1.0 - 2.0 * a.dot(x) + a2 * x.length_squared();
    (num / den).normalize()
}

/// Moves the weighted centroid of `points` (on the unit sphere) to the origin by Möbius
/// transformations: at each iteration the translation by the current centroid (halved while
/// it does not bring the centroid closer to the origin).
pub fn mobius_center(points: &mut [DVec3], weights: &[f64]) {
    let total: f64 = weights.iter().sum::<f64>().max(1e-300);
    let centroid = |p: &[DVec3]| -> DVec3 {
        p.iter().zip(weights).map(|(x, w)| *x * *w).sum::<DVec3>() / total
    };
    let mut c = centroid(points);
    for _ in 0..200 {
        if c.length() < 1e-10 {
            break;
        }
        let mut t = 1.0;
        let mut moved = false;
        for _ in 0..30 {
            let a = c * t;
            let trial: Vec<DVec3> = points
                .iter()
                .map(|&x| hyperbolic_translation(a, x))
                .collect();
            let ct = centroid(&trial);
            if ct.length() < c.length() {
                points.copy_from_slice(&trial);
                c = ct;
                moved = true;
                break;
            }
            t *= 0.5;
        }
        if !moved {
            break;
        }
    }
}

/// The rotation `R` minimizing `Σ w |R x_i − y_i|²` (the orthogonal polar factor of
/// `Σ w y xᵀ`, by Newton's iteration `X ← (X + X⁻ᵀ) / 2`; identity if it is singular or a
/// reflection).
pub fn best_rotation(x: &[DVec3], y: &[DVec3], weights: &[f64]) -> DMat3 {
    let mut m = DMat3::ZERO;
    for ((a, b), w) in x.iter().zip(y).zip(weights) {
        m += DMat3::from_cols(*a * b.x, *a * b.y, *a * b.z).transpose() * *w;
    }
    if !(m.determinant()
        > 1e-12
            * m.to_cols_array()
                .iter()
                .map(|v| v.abs())
                .sum::<f64>()
                .powi(3))
    {
        return DMat3::IDENTITY;
    }
    let mut r = m;
    for _ in 0..60 {
        let next = (r + r.inverse().transpose()) * 0.5;
        let change = (next - r)
            .to_cols_array()
            .iter()
            .map(|v| v.abs())
            .sum::<f64>();
        r = next;
        if change < 1e-14 {
            break;
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::dome::Dome;

    fn qc_mean(positions: &[DVec3], triangles: &[[u32; 3]], sphere: &[DVec3]) -> f64 {
        measure::distortion(sphere, positions, triangles)
            .quasi_conformal
            .mean
    }

    #[test]
    fn the_map_of_a_dome_onto_itself_is_a_rotation_close_to_the_identity() {
        let d = Dome::new(16);
        let m = conformal_sphere_map(&d.positions, &d.triangles, &d.positions).unwrap();
        assert_eq!(flipped(&m.sphere, &d.triangles), 0);
        let worst = m
            .sphere
            .iter()
            .zip(&d.positions)
            .map(|(a, b)| a.distance(*b))
            .fold(0.0, f64::max);
        // The identity is the energy's minimum (every triangle a similarity of itself), and
        // the canonical map is unique up to the rotation that the reference removes; the
        // descent stops short of it by its tolerance (the linear map alone is 0.03 away).
        assert!(worst < 0.005, "worst {worst}");
        let qc = qc_mean(&d.positions, &d.triangles, &m.sphere);
        assert!(qc < 1.005, "{qc}");
    }

    #[test]
    fn a_mobius_moved_sphere_comes_back_to_the_same_canonical_map() {
        let d = Dome::new(8);
        let w = vec![1.0; d.positions.len()];
        let a = DVec3::new(0.3, -0.2, 0.4);
        let mut moved: Vec<DVec3> = d
            .positions
            .iter()
            .map(|&x| hyperbolic_translation(a, x))
            .collect();
        mobius_center(&mut moved, &w);
        let r = best_rotation(&moved, &d.positions, &w);
        let worst = moved
            .iter()
            .zip(&d.positions)
            .map(|(p, q)| (r * *p).distance(*q))
            .fold(0.0, f64::max);
        // The dome is centred already, and centering is unique up to a rotation.
        assert!(worst < 1e-3, "worst {worst}");
    }

    #[test]
    fn an_ellipsoid_map_matches_its_analytic_conformal_map() {
        // A prolate spheroid (axis 2 along z): its conformal map to the sphere keeps the
        // longitude and sends the parametric latitude β to the sphere's latitude φ with
        // d(ln tan(φ/2 + π/4)) = (a_z cos β / r(β)) dβ / cos β … integrated numerically below
        // (isothermal coordinates of a surface of revolution: dψ = ds / ρ, ρ the radius).
        let d = Dome::new(20);
        let az = 2.0;
        let pos: Vec<DVec3> = d
            .positions
            .iter()
            .map(|p| DVec3::new(p.x, p.y, p.z * az))
            .collect();
        let m = conformal_sphere_map(&pos, &d.triangles, &d.positions).unwrap();
        assert_eq!(flipped(&m.sphere, &d.triangles), 0);
        // Independent reference: isothermal coordinate ψ(β) = ∫ sqrt(sin²β + az² cos²β) / cos β dβ
        // from the equator; the sphere's latitude is φ = 2 atan(e^ψ) − π/2 (Mercator).
        let psi = |beta: f64| {
            let steps = 2000;
            let h = beta / steps as f64;
            (0..steps)
                .map(|k| {
                    let b = (k as f64 + 0.5) * h;
                    (b.sin().powi(2) + az * az * b.cos().powi(2)).sqrt() / b.cos() * h
                })
                .sum::<f64>()
        };
        // The map is canonical up to a rotation, and the spheroid's is symmetric: compare
        // latitudes of vertices away from the poles, after aligning the axis (the Möbius
        // centering of a symmetric shape leaves the equator in place).
        let mut worst: f64 = 0.0;
        for (p, s) in d.positions.iter().zip(&m.sphere) {
            let beta = p.z.clamp(-1.0, 1.0).asin();
            if beta.abs() > 1.2 {
                continue;
            }
            let want = 2.0 * psi(beta.abs()).exp().atan() - std::f64::consts::FRAC_PI_2;
            let got = s.z.clamp(-1.0, 1.0).asin().abs();
            worst = worst.max((want - got).abs());
        }
        assert!(worst < 0.005, "worst latitude error {worst} rad");
        // The sphere map of a spheroid is not an isometry: the test is not passed by a map
        // that merely keeps the dome's positions (the reference).
        let kept: f64 = d
            .positions
            .iter()
            .filter(|p| p.z.abs() < 0.93)
            .map(|p| {
                let beta = p.z.asin().abs();
                let want = 2.0 * psi(beta).exp().atan() - std::f64::consts::FRAC_PI_2;
                (want - beta).abs()
            })
            .fold(0.0, f64::max);
        assert!(kept > 0.1, "{kept}");
    }
}
