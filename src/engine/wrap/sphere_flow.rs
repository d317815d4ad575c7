//! A map from a closed genus-0 mesh onto the unit sphere by conformalized mean-curvature flow
//! (Kazhdan, Solomon and Ben-Chen 2012, "Can mean-curvature flow be modified to be
//! non-singular?"): each step solves `(M_t + τ L_0) x_{t+1} = M_t x_t`, with `L_0` the
//! cotangent stiffness matrix of the *initial* mesh (so the flow cannot pinch) and `M_t` the
//! lumped vertex areas of the current one. The surface rounds out to a sphere; the map sends
//! vertex `i` to the direction of `x_i` from the area centroid. Between steps the mesh is
//! centred and scaled to the unit sphere's area, so `τ` is in units of that sphere.
//!
//! The systems are symmetric positive definite and stiff (vertex areas against cotangent
//! weights); each is solved directly by faer's sparse Cholesky factorization, whose symbolic
//! part is computed once for all steps. Cotangents are clamped to `[0, COT_MAX]`: the
//! marching-tetrahedra meshes this runs on have slivers, whose huge weights would make the
//! system needlessly stiff, and non-negative weights keep `L` a graph Laplacian (positive
//! semi-definite, with a maximum principle that keeps triangles from folding over).

use glam::DVec3;

use crate::engine::geom::mesh::{flipped, vertex_areas};
use crate::engine::wrap::isosurface::SurfaceMesh;

const COT_MAX: f64 = 20.0;

/// A symmetric sparse matrix in CSR form (both triangles stored).
struct Csr {
    start: Vec<u32>,
    col: Vec<u32>,
    val: Vec<f64>,
}

impl Csr {
    #[cfg(test)]
    fn mul(&self, x: &[DVec3], out: &mut [DVec3]) {
        out.iter_mut().enumerate().for_each(|(i, o)| {
            let (a, b) = (self.start[i] as usize, self.start[i + 1] as usize);
            let mut s = DVec3::ZERO;
            for k in a..b {
                s += x[self.col[k] as usize] * self.val[k];
            }
            *o = s;
        });
    }
}

/// The cotangent stiffness matrix `L` (positive semi-definite: `L_ii = Σ w_ij`,
/// `L_ij = −w_ij`, `w_ij = ½ (cot α + cot β)`).
fn stiffness(mesh: &SurfaceMesh) -> Csr {
    let n = mesh.positions.len();
    let mut entries: Vec<(u32, u32, f64)> = Vec::with_capacity(mesh.triangles.len() * 6);
    for t in &mesh.triangles {
        for c in 0..3 {
            let (i, j, k) = (t[c], t[(c + 1) % 3], t[(c + 2) % 3]);
            let [pi, pj, pk] = [i, j, k].map(|v| mesh.positions[v as usize]);
            // The angle at k, opposite edge (i, j).
            let (u, v) = (pi - pk, pj - pk);
            let cross = u.cross(v).length();
            let cot = if cross > 1e-300 {
                (u.dot(v) / cross).clamp(0.0, COT_MAX)
            } else {
                COT_MAX
            };
            entries.push((i, j, 0.5 * cot));
            entries.push((j, i, 0.5 * cot));
        }
    }
    entries.sort_by_key(|a| (a.0, a.1));
    let mut start = vec![0u32; n + 1];
    let mut col = Vec::new();
    let mut val = Vec::new();
    let mut e = 0;
    for i in 0..n {
        let row_begin = col.len();
        col.push(i as u32);
        val.push(0.0);
        let mut diag = 0.0;
        while e < entries.len() && entries[e].0 as usize == i {
            let j = entries[e].1;
            let mut w = 0.0;
            while e < entries.len() && entries[e].0 as usize == i && entries[e].1 == j {
                w += entries[e].2;
                e += 1;
            }
            col.push(j);
            val.push(-w);
            diag += w;
        }
        val[row_begin] = diag;
        start[i + 1] = col.len() as u32;
    }
    Csr { start, col, val }
}

/// Centre at the area centroid and scale to total area 4π, in place; returns the areas.
fn normalize(positions: &mut [DVec3], triangles: &[[u32; 3]]) -> Vec<f64> {
    let m = vertex_areas(positions, triangles);
    let total: f64 = m.iter().sum();
    let centroid = positions
        .iter()
        .zip(&m)
        .map(|(p, &a)| *p * a)
        .sum::<DVec3>()
        / total.max(f64::MIN_POSITIVE);
    let s = (4.0 * std::f64::consts::PI / total.max(f64::MIN_POSITIVE)).sqrt();
    for p in positions.iter_mut() {
        *p = (*p - centroid) * s;
    }
    m.iter().map(|a| a * s * s).collect()
}

/// The flow's system `diag(m) + τ L`, lower triangle, column-major. Its pattern is `L`'s at
/// every step (only `m` changes), so the pattern and its symbolic Cholesky factorization
/// (the fill-reducing ordering and the elimination tree) are built once; each step only
/// refills the values and factorizes them numerically.
struct System {
    pattern: faer::sparse::SymbolicSparseColMat<usize>,
    symbolic: faer::sparse::linalg::solvers::SymbolicLlt<usize>,
    /// For each stored value, the entry of `L.val` it comes from and whether it is diagonal.
    source: Vec<(u32, bool)>,
    values: Vec<f64>,
}

impl System {
    fn new(l: &Csr) -> Option<System> {
        let n = l.start.len() - 1;
        // Column j of the lower triangle holds rows i ≥ j: row j of the symmetric CSR, whose
        // diagonal comes first and the other columns ascending.
        let mut col_ptr = vec![0usize; n + 1];
        let (mut row_idx, mut source) = (Vec::new(), Vec::new());
        for j in 0..n {
            for k in l.start[j] as usize..l.start[j + 1] as usize {
                let i = l.col[k] as usize;
                if i >= j {
                    row_idx.push(i);
                    source.push((k as u32, i == j));
                }
            }
            col_ptr[j + 1] = row_idx.len();
        }
        let pattern = faer::sparse::SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        let symbolic = faer::sparse::linalg::solvers::SymbolicLlt::try_new(
            pattern.as_ref(),
            faer::Side::Lower,
        )
        .ok()?;
        let values = vec![0.0; source.len()];
        Some(System {
            pattern,
            symbolic,
            source,
            values,
        })
    }

    /// Solves `(diag(m) + τ L) x = m ∘ x` in place; returns `false` if the matrix was not
    /// positive definite.
    fn step(&mut self, l: &Csr, m: &[f64], tau: f64, x: &mut [DVec3]) -> bool {
        use faer::linalg::solvers::Solve;
        use faer::sparse::linalg::solvers::Llt;
        use faer::sparse::SparseColMatRef;
        let rows = self.pattern.row_idx();
        for ((v, &(k, diag)), &i) in self.values.iter_mut().zip(&self.source).zip(rows) {
            *v = tau * l.val[k as usize] + if diag { m[i] } else { 0.0 };
        }
        let a = SparseColMatRef::new(self.pattern.as_ref(), &self.values);
        let Ok(llt) = Llt::try_new_with_symbolic(self.symbolic.clone(), a, faer::Side::Lower)
        else {
            return false;
        };
        let mut rhs = faer::Mat::<f64>::from_fn(x.len(), 3, |i, c| x[i][c] * m[i]);
        llt.solve_in_place(rhs.as_mut());
        for (i, p) in x.iter_mut().enumerate() {
            *p = DVec3::new(rhs[(i, 0)], rhs[(i, 1)], rhs[(i, 2)]);
        }
        x.iter().all(|p| p.is_finite())
    }
}

/// Unit vectors: the sphere map of a closed genus-0, outward-wound mesh after `steps` steps of
/// the flow with step `tau` (stops early once no triangle is flipped and the surface is
/// round to `roundness`: every vertex within that relative distance of the unit sphere).
pub fn sphere_map(mesh: &SurfaceMesh, steps: usize, tau: f64, roundness: f64) -> Vec<DVec3> {
    sphere_map_keeping(mesh, steps, tau, roundness, 0).0
}

/// [`sphere_map`], and for `keep` > 0 the flowed surface's positions after `keep` steps
/// (centred, scaled to area 4π; the last state reached if the flow stopped before): the flow
/// pulls protrusions into the body first, so an early state is the shape with its limbs
/// shortened.
pub fn sphere_map_keeping(
    mesh: &SurfaceMesh,
    steps: usize,
    tau: f64,
    roundness: f64,
    keep: usize,
) -> (Vec<DVec3>, Option<Vec<DVec3>>) {
    let l = stiffness(mesh);
    let mut x = mesh.positions.clone();
    let mut m = normalize(&mut x, &mesh.triangles);
    let mut kept = (keep > 0).then(|| x.clone());
    let Some(mut system) = System::new(&l) else {
        return (x.iter().map(|p| p.normalize_or_zero()).collect(), kept);
    };
    for step in 0..steps {
        let before = x.clone();
        if !system.step(&l, &m, tau, &mut x) {
            x = before;
            break;
        }
        m = normalize(&mut x, &mesh.triangles);
        if let Some(k) = kept.as_mut().filter(|_| step < keep) {
            k.clone_from(&x);
        }
        let round = x.iter().all(|p| (p.length() - 1.0).abs() < roundness);
        if round {
            let u: Vec<DVec3> = x.iter().map(|p| p.normalize_or_zero()).collect();
            if flipped(&u, &mesh.triangles) == 0 {
                return (u, kept);
            }
        }
    }
    (x.iter().map(|p| p.normalize_or_zero()).collect(), kept)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::wrap::isosurface::boundary;
    use crate::engine::wrap::solid::Solid;

    #[test]
    fn stiffness_rows_sum_to_zero_and_it_is_psd_on_a_test_vector() {
        let mesh = boundary(&Solid::from_fn([17, 17, 17], |p| p.length() < 1.0));
        let l = stiffness(&mesh);
        for i in 0..mesh.positions.len() {
            let s: f64 = (l.start[i]..l.start[i + 1])
                .map(|k| l.val[k as usize])
                .sum();
            assert!(s.abs() < 1e-9, "row {i} sums to {s}");
        }
        let x: Vec<DVec3> = mesh.positions.iter().map(|p| *p * p.x).collect();
        let mut lx = vec![DVec3::ZERO; x.len()];
        l.mul(&x, &mut lx);
        let q: f64 = x.iter().zip(&lx).map(|(a, b)| a.dot(*b)).sum();
        assert!(q >= 0.0, "xᵀLx = {q}");
    }

    #[test]
    fn a_dumbbell_maps_onto_the_sphere_without_flips() {
        // Two balls joined by a thin bar: the flow must not pinch the bar.
        let mesh = boundary(&Solid::from_fn([49, 49, 49], |p| {
            let a = (p - DVec3::new(-0.8, 0.0, 0.0)).length() < 0.55;
            let b = (p - DVec3::new(0.8, 0.0, 0.0)).length() < 0.55;
            let bar = p.x.abs() < 0.8 && (p.y * p.y + p.z * p.z).sqrt() < 0.15;
            a || b || bar
        }));
        assert_eq!(mesh.genus(), 0);
        let u = sphere_map(&mesh, 40, 0.5, 0.05);
        assert!(u.iter().all(|v| (v.length() - 1.0).abs() < 1e-9));
        let f = flipped(&u, &mesh.triangles);
        assert_eq!(f, 0, "{f} of {} triangles flipped", mesh.triangles.len());
    }
}
