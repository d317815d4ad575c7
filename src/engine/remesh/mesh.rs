//! The remesher's mesh: a closed, oriented triangle mesh in a corner table, with each vertex's
//! position in space and its point on the unit sphere, and the three local operations that
//! change its connectivity (split, collapse, flip).
//!
//! Half-edge `h = 3f + k` runs from corner `k` of face `f` to corner `k + 1`; `opp[h]` is the
//! half-edge of the neighbouring face along the same edge, the other way. Removed faces and
//! vertices stay in the arrays, marked, until [`RemeshMesh::compact`].
//!
//! The operations keep the mesh a closed 2-manifold and refuse (returning `false`, the mesh
//! untouched) whatever would make a spherical triangle non-positive: every new triangle's
//! sphere points `(u_a, u_b, u_c)` must satisfy `orient3d(u_a, u_b, u_c, 0) > floor`, evaluated
//! exactly (`robust`, Shewchuk's adaptive predicates). A triangulation of the sphere whose
//! triangles are all positive and cover it once is an embedding, so the piecewise-linear map
//! from the sphere to the mesh stays a bijection through any sequence of accepted operations.

use glam::DVec3;

/// No half-edge, face or vertex.
pub const NONE: u32 = u32::MAX;

/// The least `orient3d(u_a, u_b, u_c, 0)` (about twice the spherical area, for small
/// triangles) a new spherical triangle may have: exactly positive is not enough, since a
/// triangle that thin has a plain triple product of either sign (seen on Spot at 3000
/// vertices), and so would any reader that does not use exact predicates.
pub const ORIENT_FLOOR: f64 = 1e-14;

/// The corner table and the per-vertex data.
#[derive(Debug, Clone)]
pub struct RemeshMesh {
    /// Position in space (normalized coordinates while the stage runs).
    pub pos: Vec<DVec3>,
    /// Point on the unit sphere.
    pub sph: Vec<DVec3>,
    /// The vertex at each corner (`3f + k`).
    corner: Vec<u32>,
    /// The opposite half-edge of each half-edge.
    opp: Vec<u32>,
    /// One outgoing half-edge per vertex (`NONE` once the vertex is removed).
    out: Vec<u32>,
    /// Whether each face is live.
    live: Vec<bool>,
    faces: usize,
    vertices: usize,
    /// The least `orient3d(u_a, u_b, u_c, 0)` a new spherical triangle may have.
    pub floor: f64,
}

#[inline]
pub fn next(h: u32) -> u32 {
    if h % 3 == 2 {
        h - 2
    } else {
        h + 1
    }
}

#[inline]
pub fn prev(h: u32) -> u32 {
    if h.is_multiple_of(3) {
        h + 2
    } else {
        h - 1
    }
}

/// `orient3d(a, b, c, 0)`, exactly signed: positive when `(a, b, c)` winds counter-clockwise
/// seen from outside the sphere (the origin below their plane).
#[inline]
pub fn orient(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let p = |v: DVec3| robust::Coord3D {
        x: v.x,
        y: v.y,
        z: v.z,
    };
    robust::orient3d(p(a), p(b), p(c), p(DVec3::ZERO))
}

/// Why a mesh could not be taken in.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MeshError {
    #[error("the mesh has {0} vertices and {1} sphere points")]
    Lengths(usize, usize),
    #[error("triangle {0} has an out-of-range or repeated vertex")]
    BadTriangle(usize),
    #[error("edge {0}-{1} is not shared by exactly two oppositely wound triangles")]
    NotManifold(u32, u32),
    #[error("vertex {0} is in no triangle, or its triangles do not form one fan")]
    BadVertex(u32),
}

impl RemeshMesh {
    /// Takes in a closed, consistently wound triangle mesh with a sphere point per vertex.
    pub fn new(
        pos: Vec<DVec3>,
        sph: Vec<DVec3>,
        triangles: &[[u32; 3]],
    ) -> Result<RemeshMesh, MeshError> {
        let n = pos.len();
        if sph.len() != n {
            return Err(MeshError::Lengths(n, sph.len()));
        }
        let mut corner = Vec::with_capacity(3 * triangles.len());
        for (i, t) in triangles.iter().enumerate() {
            if t.iter().any(|&v| v as usize >= n) || t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                return Err(MeshError::BadTriangle(i));
            }
            corner.extend_from_slice(t);
        }
        let hn = corner.len();
        // Pair half-edges by sorting (from, to) keys: a half-edge and its opposite have the
        // same unordered key.
        let mut keys: Vec<(u32, u32, u32)> = (0..hn as u32)
            .map(|h| {
                let (a, b) = (corner[h as usize], corner[next(h) as usize]);
                (a.min(b), a.max(b), h)
            })
            .collect();
        keys.sort_unstable();
        let mut opp = vec![NONE; hn];
        let mut i = 0;
        while i < keys.len() {
            let (a, b, h) = keys[i];
            let pair = keys.get(i + 1).filter(|k| k.0 == a && k.1 == b);
            let third = keys.get(i + 2).is_some_and(|k| k.0 == a && k.1 == b);
            match pair {
                Some(&(_, _, g)) if !third && corner[h as usize] != corner[g as usize] => {
                    opp[h as usize] = g;
                    opp[g as usize] = h;
                    i += 2;
                }
                _ => return Err(MeshError::NotManifold(a, b)),
            }
        }
        let mut out = vec![NONE; n];
        for h in 0..hn as u32 {
            out[corner[h as usize] as usize] = h;
        }
        let mesh = RemeshMesh {
            pos,
            sph,
            live: vec![true; triangles.len()],
            faces: triangles.len(),
            vertices: n,
            corner,
            opp,
            out,
            floor: ORIENT_FLOOR,
        };
        // Each vertex's half-edges must form one fan (no pinched vertex).
        let mut seen = vec![0u32; n];
        for h in 0..hn as u32 {
            seen[mesh.corner[h as usize] as usize] += 1;
        }
        for v in 0..n as u32 {
            if mesh.out[v as usize] == NONE || mesh.valence(v) != seen[v as usize] as usize {
                return Err(MeshError::BadVertex(v));
            }
        }
        Ok(mesh)
    }

    pub fn vertex_count(&self) -> usize {
        self.vertices
    }

    pub fn face_count(&self) -> usize {
        self.faces
    }

    /// The arrays' length for vertices (live or not).
    pub fn vertex_slots(&self) -> usize {
        self.pos.len()
    }

    pub fn is_live_vertex(&self, v: u32) -> bool {
        self.out[v as usize] != NONE
    }

    pub fn is_live_face(&self, f: u32) -> bool {
        self.live[f as usize]
    }

    pub fn face_slots(&self) -> usize {
        self.live.len()
    }

    /// The vertex a half-edge starts from.
    #[inline]
    pub fn from(&self, h: u32) -> u32 {
        self.corner[h as usize]
    }

    /// The vertex a half-edge ends at.
    #[inline]
    pub fn to(&self, h: u32) -> u32 {
        self.corner[next(h) as usize]
    }

    #[inline]
    pub fn opp(&self, h: u32) -> u32 {
        self.opp[h as usize]
    }

    /// The face's three vertices.
    pub fn face(&self, f: u32) -> [u32; 3] {
        let c = 3 * f as usize;
        [self.corner[c], self.corner[c + 1], self.corner[c + 2]]
    }

    /// The outgoing half-edges of `v`, once each, turning one way around it.
    pub fn outgoing(&self, v: u32) -> Outgoing<'_> {
        let start = self.out[v as usize];
        Outgoing {
            mesh: self,
            start,
            h: start,
            done: start == NONE,
        }
    }

    pub fn valence(&self, v: u32) -> usize {
        self.outgoing(v).count()
    }

    /// Every live half-edge `h` with `from(h) < to(h)`: each edge once.
    pub fn edges(&self) -> impl Iterator<Item = u32> + '_ {
        (0..self.corner.len() as u32)
            .filter(|&h| self.live[(h / 3) as usize] && self.from(h) < self.to(h))
    }

    /// The neighbours of `v`, in the order of [`RemeshMesh::outgoing`].
    pub fn neighbours(&self, v: u32) -> impl Iterator<Item = u32> + '_ {
        self.outgoing(v).map(|g| self.to(g))
    }

    /// Whether the spherical triangle `(a, b, c)` is positive by more than [`RemeshMesh::floor`].
    fn positive_at(&self, a: DVec3, b: DVec3, c: DVec3) -> bool {
        orient(a, b, c) > self.floor
    }

    fn positive(&self, a: u32, b: u32, c: u32) -> bool {
        self.positive_at(
            self.sph[a as usize],
            self.sph[b as usize],
            self.sph[c as usize],
        )
    }

    /// Splits the edge of `h` at `(p, u)`: the new vertex at position `p` and sphere point
    /// `u`. Refused when one of the four new spherical triangles would not be positive.
    /// Returns the new vertex.
    pub fn split(&mut self, h: u32, p: DVec3, u: DVec3) -> Option<u32> {
        let o = self.opp(h);
        let (n0, p0) = (next(h), prev(h));
        let p1 = prev(o);
        let (a, b, c, d) = (self.from(h), self.to(h), self.from(p0), self.from(p1));
        let m = self.pos.len() as u32;
        let (ua, ub, uc, ud) = (
            self.sph[a as usize],
            self.sph[b as usize],
            self.sph[c as usize],
            self.sph[d as usize],
        );
        if !(self.positive_at(ua, u, uc)
            && self.positive_at(u, ub, uc)
            && self.positive_at(u, ua, ud)
            && self.positive_at(ub, u, ud))
        {
            return None;
        }
        self.pos.push(p);
        self.sph.push(u);
        let x_bc = self.opp(n0);
        let x_bd = self.opp(p1);
        // f0 = [a, m, c]; f1 = [m, a, d]; f2 = [m, b, c]; f3 = [b, m, d].
        self.corner[n0 as usize] = m;
        self.corner[o as usize] = m;
        let f2 = self.live.len() as u32;
        let f3 = f2 + 1;
        self.corner.extend_from_slice(&[m, b, c, b, m, d]);
        self.opp.extend_from_slice(&[NONE; 6]);
        self.live.extend_from_slice(&[true, true]);
        let (q0, q1, q2) = (3 * f2, 3 * f2 + 1, 3 * f2 + 2);
        let (r0, r1, r2) = (3 * f3, 3 * f3 + 1, 3 * f3 + 2);
        self.link(h, o);
        self.link(n0, q2);
        self.link(q0, r0);
        self.link(q1, x_bc);
        self.link(p1, r1);
        self.link(r2, x_bd);
        self.out.push(n0);
        self.out[b as usize] = q1;
        self.faces += 2;
        self.vertices += 1;
        Some(m)
    }

    /// Flips the edge of `h` (`a → b` between `(a, b, c)` and `(b, a, d)`) to `c – d`. Refused
    /// when `c – d` is already an edge, `a` or `b` would drop below valence 3, or a new spherical
    /// triangle would not be positive.
    pub fn flip(&mut self, h: u32) -> bool {
        let o = self.opp(h);
        let (n0, p0) = (next(h), prev(h));
        let (n1, p1) = (next(o), prev(o));
        let (a, b, c, d) = (self.from(h), self.to(h), self.from(p0), self.from(p1));
        if c == d || self.valence(a) <= 3 || self.valence(b) <= 3 {
            return false;
        }
        if self.outgoing(c).any(|g| self.to(g) == d) {
            return false;
        }
        if !(self.positive(a, d, c) && self.positive(b, c, d)) {
            return false;
        }
        let (x_ad, x_db, x_bc, x_ca) = (self.opp(n1), self.opp(p1), self.opp(n0), self.opp(p0));
        let (f0, f1) = (h / 3, o / 3);
        let (e0, e1) = (3 * f0, 3 * f1);
        self.corner[e0 as usize..e0 as usize + 3].copy_from_slice(&[a, d, c]);
        self.corner[e1 as usize..e1 as usize + 3].copy_from_slice(&[b, c, d]);
        self.link(e0, x_ad);
        self.link(e0 + 1, e1 + 1);
        self.link(e0 + 2, x_ca);
        self.link(e1, x_bc);
        self.link(e1 + 2, x_db);
        self.out[a as usize] = e0;
        self.out[b as usize] = e1;
        self.out[c as usize] = e0 + 2;
        self.out[d as usize] = e1 + 2;
        true
    }

    /// Whether collapsing `h` (`a → b`) keeps the mesh a manifold: the common neighbours of
    /// `a` and `b` are exactly the two opposite corners, the mesh keeps more than four
    /// vertices, and neither opposite corner drops below valence 3.
    pub fn link_condition(&self, h: u32) -> bool {
        let o = self.opp(h);
        let (a, b) = (self.from(h), self.to(h));
        let (c, d) = (self.from(prev(h)), self.from(prev(o)));
        if self.vertices <= 4 || self.valence(c) <= 3 || self.valence(d) <= 3 {
            return false;
        }
        let mut common = 0;
        for g in self.outgoing(a) {
            let x = self.to(g);
            if x != b && self.outgoing(b).any(|k| self.to(k) == x) {
                if x != c && x != d {
                    return false;
                }
                common += 1;
            }
        }
        common == 2
    }

    /// Collapses `h` (`a → b`): `a` is removed and `b` moves to `(p, u)`. Refused when the
    /// link condition fails or a triangle of `b`'s new fan would not be positive on the sphere.
    pub fn collapse(&mut self, h: u32, p: DVec3, u: DVec3) -> bool {
        if !self.link_condition(h) {
            return false;
        }
        let o = self.opp(h);
        let (a, b) = (self.from(h), self.to(h));
        let old_u = self.sph[b as usize];
        self.sph[b as usize] = u;
        // b's whole new fan: a's triangles with a → b, and b's own except the two removed.
        let (f0, f1) = (h / 3, o / 3);
        let ok = self
            .outgoing(a)
            .chain(self.outgoing(b))
            .filter(|g| g / 3 != f0 && g / 3 != f1)
            .all(|g| {
                let (x, y) = (self.to(g), self.from(prev(g)));
                self.positive(b, x, y)
            });
        if !ok {
            self.sph[b as usize] = old_u;
            return false;
        }
        self.pos[b as usize] = p;
        let (n0, p0) = (next(h), prev(h));
        let (n1, p1) = (next(o), prev(o));
        let (c, d) = (self.from(p0), self.from(p1));
        let (x_cb, x_ac) = (self.opp(n0), self.opp(p0));
        let (x_da, x_bd) = (self.opp(n1), self.opp(p1));
        let around: Vec<u32> = self.outgoing(a).collect();
        for g in around {
            self.corner[g as usize] = b;
        }
        self.link(x_cb, x_ac);
        self.link(x_da, x_bd);
        self.live[f0 as usize] = false;
        self.live[f1 as usize] = false;
        for f in [f0, f1] {
            for k in 0..3 {
                self.opp[(3 * f + k) as usize] = NONE;
            }
        }
        self.out[a as usize] = NONE;
        self.out[b as usize] = x_bd;
        self.out[c as usize] = x_cb;
        self.out[d as usize] = x_da;
        self.faces -= 2;
        self.vertices -= 1;
        true
    }

    fn link(&mut self, g: u32, h: u32) {
        self.opp[g as usize] = h;
        self.opp[h as usize] = g;
    }

    /// The live vertices' positions and sphere points and the live triangles, renumbered.
    pub fn compact(&self) -> (Vec<DVec3>, Vec<DVec3>, Vec<[u32; 3]>) {
        let mut index = vec![NONE; self.pos.len()];
        let (mut pos, mut sph) = (Vec::with_capacity(self.vertices), Vec::new());
        for (v, slot) in index.iter_mut().enumerate() {
            if self.out[v] != NONE {
                *slot = pos.len() as u32;
                pos.push(self.pos[v]);
                sph.push(self.sph[v]);
            }
        }
        let tris = (0..self.live.len() as u32)
            .filter(|&f| self.live[f as usize])
            .map(|f| self.face(f).map(|v| index[v as usize]))
            .collect();
        (pos, sph, tris)
    }

    /// The live triangles, with the arrays' own vertex numbering.
    pub fn triangles(&self) -> Vec<[u32; 3]> {
        (0..self.live.len() as u32)
            .filter(|&f| self.live[f as usize])
            .map(|f| self.face(f))
            .collect()
    }

    /// Everything the operations promise, checked from scratch: every live half-edge paired
    /// with an opposite one the other way, every live vertex's fan whole, every spherical
    /// triangle positive (exactly), the Euler characteristic 2. `Err` names the first breach.
    pub fn check(&self) -> Result<(), String> {
        for h in 0..self.corner.len() as u32 {
            if !self.live[(h / 3) as usize] {
                continue;
            }
            let o = self.opp(h);
            if o == NONE || !self.live[(o / 3) as usize] || self.opp(o) != h {
                return Err(format!("half-edge {h} is unpaired"));
            }
            if self.from(o) != self.to(h) || self.to(o) != self.from(h) {
                return Err(format!("half-edge {h} and its opposite disagree"));
            }
        }
        let mut corners = vec![0usize; self.pos.len()];
        for f in 0..self.live.len() as u32 {
            if self.live[f as usize] {
                for v in self.face(f) {
                    if self.out[v as usize] == NONE {
                        return Err(format!("face {f} uses removed vertex {v}"));
                    }
                    corners[v as usize] += 1;
                }
                let [a, b, c] = self.face(f);
                if orient(
                    self.sph[a as usize],
                    self.sph[b as usize],
                    self.sph[c as usize],
                ) <= 0.0
                {
                    return Err(format!("spherical triangle {f} is not positive"));
                }
            }
        }
        for v in 0..self.pos.len() as u32 {
            if self.out[v as usize] != NONE && self.valence(v) != corners[v as usize] {
                return Err(format!("vertex {v}'s fan is not whole"));
            }
        }
        let e = 3 * self.faces / 2;
        let chi = self.vertices as i64 - e as i64 + self.faces as i64;
        if chi != 2 {
            return Err(format!("Euler characteristic {chi}"));
        }
        Ok(())
    }
}

/// [`RemeshMesh::outgoing`].
pub struct Outgoing<'a> {
    mesh: &'a RemeshMesh,
    start: u32,
    h: u32,
    done: bool,
}

impl Iterator for Outgoing<'_> {
    type Item = u32;
    fn next(&mut self) -> Option<u32> {
        if self.done {
            return None;
        }
        let h = self.h;
        // The half-edge into `v` in this face, then the one out of `v` in the next face.
        self.h = self.mesh.opp(prev(h));
        if self.h == self.start || self.h == NONE {
            self.done = true;
        }
        Some(h)
    }
}

/// The solid angle of the spherical triangle `(a, b, c)` (unit vectors), signed like its
/// orientation (Van Oosterom and Strackee 1983).
pub fn solid_angle(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let num = a.dot(b.cross(c));
    let den = 1.0 + a.dot(b) + b.dot(c) + c.dot(a);
    2.0 * num.atan2(den)
}
