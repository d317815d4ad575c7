//! The boundary of a [`Solid`] as a closed triangle mesh, by marching tetrahedra.
//!
//! Each lattice cube is cut into the six tetrahedra of its Kuhn triangulation (all around the
//! diagonal from corner `000` to `111`, so neighbouring cubes' faces match). The indicator
//! "inside" is ±1 at lattice points and linear in each tetrahedron, so its zero set is a
//! piecewise-linear 2-manifold without boundary: every mesh edge has exactly two triangles,
//! whatever the solid looks like (no ambiguous cases, unlike marching cubes). Vertices sit at
//! the midpoints of lattice edges (cube edges, face and cube diagonals) that cross from
//! inside to outside, one per such edge. Triangles are wound counter-clockwise seen from
//! outside the solid.
//!
//! Only the largest connected component (by triangle count) is kept: specks around outliers
//! are dropped. Its Euler characteristic `V − E + F = 2 − 2g` gives the genus.

use std::collections::HashMap;

use glam::DVec3;

use crate::engine::wrap::solid::Solid;

/// A closed, consistently wound triangle mesh.
#[derive(Debug, Clone, Default)]
pub struct SurfaceMesh {
    pub positions: Vec<DVec3>,
    pub triangles: Vec<[u32; 3]>,
}

impl SurfaceMesh {
    /// `V − E + F` (each edge counted once).
    pub fn euler_characteristic(&self) -> i64 {
        let mut edges = std::collections::HashSet::new();
        for t in &self.triangles {
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                edges.insert((a.min(b), a.max(b)));
            }
        }
        self.positions.len() as i64 - edges.len() as i64 + self.triangles.len() as i64
    }

    /// `g` from `χ = 2 − 2g`, for a connected closed mesh.
    pub fn genus(&self) -> i64 {
        (2 - self.euler_characteristic()) / 2
    }
}

/// The six Kuhn tetrahedra of a cube as corner codes (`x + 2y + 4z`).
const TETS: [[u8; 4]; 6] = [
    [0, 1, 3, 7],
    [0, 1, 5, 7],
    [0, 2, 3, 7],
    [0, 2, 6, 7],
    [0, 4, 5, 7],
    [0, 4, 6, 7],
];

/// The solid's boundary (largest component).
pub fn boundary(solid: &Solid) -> SurfaceMesh {
    let l = &solid.lattice;
    let [nx, ny, nz] = l.dims;
    let mut vertex_of: HashMap<(u32, u32), u32> = HashMap::new();
    let mut positions = Vec::new();
    let mut triangles = Vec::new();
    let mut vertex = |a: usize, b: usize, positions: &mut Vec<DVec3>| -> u32 {
        let key = (a.min(b) as u32, a.max(b) as u32);
        *vertex_of.entry(key).or_insert_with(|| {
            // Where the field, linear along the edge, is zero; the midpoint without a field.
            let t = solid.field.as_ref().map_or(0.5, |f| {
                let (fa, fb) = (f[a], f[b]);
                if fa != fb {
                    (fa / (fa - fb)).clamp(0.05, 0.95)
                } else {
                    0.5
                }
            });
            positions.push(l.point(a) + (l.point(b) - l.point(a)) * t);
            (positions.len() - 1) as u32
        })
    };
    for k in 0..nz.saturating_sub(1) {
        for j in 0..ny.saturating_sub(1) {
            for i in 0..nx.saturating_sub(1) {
                let corner = |c: u8| {
                    l.index(
                        i + (c & 1) as usize,
                        j + ((c >> 1) & 1) as usize,
                        k + ((c >> 2) & 1) as usize,
                    )
                };
                let ids: [usize; 8] = std::array::from_fn(|c| corner(c as u8));
                let count = ids.iter().filter(|&&x| solid.inside[x]).count();
                if count == 0 || count == 8 {
                    continue;
                }
                for tet in TETS {
                    let v = tet.map(|c| ids[c as usize]);
                    let ins: Vec<usize> = v.iter().copied().filter(|&x| solid.inside[x]).collect();
                    let outs: Vec<usize> =
                        v.iter().copied().filter(|&x| !solid.inside[x]).collect();
                    // Direction from the inside corners to the outside ones: the outward side.
                    let centroid =
                        |s: &[usize]| s.iter().map(|&x| l.point(x)).sum::<DVec3>() / s.len() as f64;
                    let polygon: Vec<u32> = match ins.len() {
                        1 => outs
                            .iter()
                            .map(|&o| vertex(ins[0], o, &mut positions))
                            .collect(),
                        3 => ins
                            .iter()
                            .map(|&x| vertex(x, outs[0], &mut positions))
                            .collect(),
                        2 => [(0, 0), (0, 1), (1, 1), (1, 0)]
                            .iter()
                            .map(|&(a, b)| vertex(ins[a], outs[b], &mut positions))
                            .collect(),
                        _ => continue,
                    };
                    let outward = centroid(&outs) - centroid(&ins);
                    let mut emit = |t: [u32; 3]| {
                        let [a, b, c] = t.map(|x| positions[x as usize]);
                        if (b - a).cross(c - a).dot(outward) >= 0.0 {
                            triangles.push(t);
                        } else {
                            triangles.push([t[0], t[2], t[1]]);
                        }
                    };
                    emit([polygon[0], polygon[1], polygon[2]]);
                    if polygon.len() == 4 {
                        emit([polygon[0], polygon[2], polygon[3]]);
                    }
                }
            }
        }
    }
    largest_component(&SurfaceMesh {
        positions,
        triangles,
    })
}

/// The connected component with the most triangles, vertices renumbered in first-use order.
pub fn largest_component(mesh: &SurfaceMesh) -> SurfaceMesh {
    let n = mesh.positions.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            parent[x as usize] = parent[parent[x as usize] as usize];
            x = parent[x as usize];
        }
        x
    }
    for t in &mesh.triangles {
        let r0 = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let r = find(&mut parent, v);
            if r != r0 {
                let (a, b) = (r.min(r0), r.max(r0));
                parent[b as usize] = a;
            }
        }
    }
    let mut count: HashMap<u32, usize> = HashMap::new();
    for t in &mesh.triangles {
        *count.entry(find(&mut parent, t[0])).or_default() += 1;
    }
    let Some(best) = count
        .iter()
        .max_by_key(|(&root, &c)| (c, std::cmp::Reverse(root)))
        .map(|(&r, _)| r)
    else {
        return SurfaceMesh::default();
    };
    let mut new_index = vec![u32::MAX; n];
    let mut out = SurfaceMesh::default();
    for t in &mesh.triangles {
        if find(&mut parent, t[0]) != best {
            continue;
        }
        out.triangles.push(t.map(|v| {
            if new_index[v as usize] == u32::MAX {
                new_index[v as usize] = out.positions.len() as u32;
                out.positions.push(mesh.positions[v as usize]);
            }
            new_index[v as usize]
        }));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::wrap::solid::Solid;

    fn closed_and_wound(m: &SurfaceMesh) {
        // Every directed edge appears once and its reverse once: closed, manifold, oriented.
        let mut directed = HashMap::new();
        for t in &m.triangles {
            for e in 0..3 {
                *directed.entry((t[e], t[(e + 1) % 3])).or_insert(0) += 1;
            }
        }
        for (&(a, b), &c) in &directed {
            assert_eq!(c, 1, "directed edge {a}->{b} used {c} times");
            assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}-{b} has no twin");
        }
        // Outward: the signed volume is positive.
        let vol: f64 = m
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|v| m.positions[v as usize]);
                a.dot(b.cross(c)) / 6.0
            })
            .sum();
        assert!(vol > 0.0, "signed volume {vol}");
    }

    #[test]
    fn a_ball_gives_a_closed_outward_sphere_of_genus_0() {
        let s = Solid::from_fn([31, 31, 31], |p| p.length() < 1.0);
        let m = boundary(&s);
        closed_and_wound(&m);
        assert_eq!(m.euler_characteristic(), 2);
        let r: Vec<f64> = m.positions.iter().map(|p| p.length()).collect();
        let h = s.lattice.h;
        assert!(r.iter().all(|&r| (r - 1.0).abs() < h), "{r:?}");
    }

    #[test]
    fn a_solid_torus_has_genus_1_and_two_tori_keep_the_larger() {
        let torus = |p: DVec3, c: DVec3, big: f64, small: f64| {
            let q = p - c;
            let d = ((q.x * q.x + q.y * q.y).sqrt() - big).hypot(q.z);
            d < small
        };
        let s = Solid::from_fn([41, 41, 41], |p| {
            torus(p, DVec3::ZERO, 0.8, 0.3) || torus(p, DVec3::new(0.0, 0.0, 1.2), 0.2, 0.1)
        });
        let m = boundary(&s);
        closed_and_wound(&m);
        assert_eq!(m.genus(), 1);
        assert!(
            m.positions.iter().all(|p| p.z < 0.7),
            "the small torus was kept"
        );
    }

    #[test]
    fn cubes_touching_at_one_edge_still_give_a_manifold() {
        // Two lattice cells sharing only an edge: the case marching cubes gets ambiguous.
        let s = Solid::from_fn([7, 7, 7], |p| {
            let a = p.x.abs() < 0.6 && p.y.abs() < 0.6 && p.z.abs() < 0.6;
            let b = (p.x - 1.0).abs() < 0.3 && (p.y - 1.0).abs() < 0.3 && p.z.abs() < 0.6;
            a || b
        });
        let m = boundary(&s);
        closed_and_wound(&m);
    }
}
