//! The network space: a class-I geodesic icosahedron of frequency `f` (SPEC §1).
//!
//! Each of the icosahedron's 20 faces is cut into `f²` triangles by a regular barycentric grid
//! and every grid point is pushed out to the unit sphere, giving `F = 20 f²` triangles and
//! `V = 10 f² + 2` vertices (shared edge and corner points appear once).
//!
//! What a caller may rely on:
//! - triangles are wound counter-clockwise seen from outside;
//! - vertices `0..12` are the icosahedron's corners (valence 5), all others have valence 6;
//! - `fans[i]` lists the triangles around vertex `i` in counter-clockwise order seen from
//!   outside, and `ring[i]` the neighbouring vertices in the same order, so that
//!   `triangles[fans[i][k]]` is `(i, ring[i][k], ring[i][k + 1])` up to rotation;
//! - the construction is deterministic: the same `f` always gives the same numbering.

pub mod locate;

use glam::DVec3;

/// Largest frequency we build (V = 163,842 at f = 128).
pub const MAX_FREQUENCY: u32 = 128;

/// A geodesic dome: neuron positions `n_i` on the unit sphere and the triangles between them.
#[derive(Debug, Clone)]
pub struct Dome {
    pub frequency: u32,
    /// `n_i`: fixed positions on the unit sphere.
    pub positions: Vec<DVec3>,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
    /// For each vertex, its incident triangles in counter-clockwise order.
    pub fans: Vec<Vec<u32>>,
    /// For each vertex, its neighbouring vertices in counter-clockwise order.
    pub ring: Vec<Vec<u32>>,
}

/// `V = 10 f² + 2`.
pub fn vertex_count(frequency: u32) -> usize {
    10 * (frequency as usize).pow(2) + 2
}

/// `F = 20 f²`.
pub fn triangle_count(frequency: u32) -> usize {
    20 * (frequency as usize).pow(2)
}

/// The smallest frequency whose dome has at least `target` vertices (at least 1), or `None`
/// when even [`MAX_FREQUENCY`] is too small.
pub fn frequency_for_vertices(target: usize) -> Option<u32> {
    (1..=MAX_FREQUENCY).find(|&f| vertex_count(f) >= target)
}

/// The 12 corners and 20 outward-wound faces of the regular icosahedron.
fn icosahedron() -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v = Vec::with_capacity(12);
    for &a in &[-1.0, 1.0] {
        for &b in &[-phi, phi] {
            v.push(DVec3::new(0.0, a, b));
            v.push(DVec3::new(a, b, 0.0));
            v.push(DVec3::new(b, 0.0, a));
        }
    }
    // Edges of the unnormalized icosahedron have length 2.
    let adjacent = |i: usize, j: usize| ((v[i] - v[j]).length() - 2.0).abs() < 1e-9;
    let mut faces = Vec::with_capacity(20);
    for i in 0..12 {
        for j in i + 1..12 {
            for k in j + 1..12 {
                if adjacent(i, j) && adjacent(j, k) && adjacent(i, k) {
                    let n = (v[j] - v[i]).cross(v[k] - v[i]);
                    let outward = n.dot(v[i] + v[j] + v[k]) > 0.0;
                    let t = if outward { [i, j, k] } else { [i, k, j] };
                    faces.push(t.map(|x| x as u32));
                }
            }
        }
    }
    debug_assert_eq!(faces.len(), 20);
    (v.into_iter().map(|p| p.normalize()).collect(), faces)
}

impl Dome {
    /// Builds the dome of frequency `f` (1 ≤ f ≤ [`MAX_FREQUENCY`]).
    ///
    /// # Panics
    /// If `f` is outside that range; callers validate user input first.
    pub fn new(f: u32) -> Dome {
        assert!(
            (1..=MAX_FREQUENCY).contains(&f),
            "frequency {f} out of range 1..=128"
        );
        let (corners, faces) = icosahedron();
        let fu = f as usize;
        let mut positions: Vec<DVec3> = corners.clone();
        positions.reserve(vertex_count(f) - 12);

        // Edge points: for each icosahedron edge (lo < hi), points k = 1..f-1 measured from lo.
        let mut edge_base = std::collections::BTreeMap::new();
        for face in &faces {
            for e in 0..3 {
                let (a, b) = (face[e], face[(e + 1) % 3]);
                let key = (a.min(b), a.max(b));
                edge_base.entry(key).or_insert_with(|| {
                    let base = positions.len() as u32;
                    let (p, q) = (corners[key.0 as usize], corners[key.1 as usize]);
                    for k in 1..fu {
                        let t = k as f64 / f as f64;
                        positions.push((p + (q - p) * t).normalize());
                    }
                    base
                });
            }
        }
        // Index of the point k steps from `from` towards `to` on an icosahedron edge.
        let edge_point = |from: u32, to: u32, k: usize| -> u32 {
            if k == 0 {
                return from;
            }
            if k == fu {
                return to;
            }
            let key = (from.min(to), from.max(to));
            let base = edge_base[&key];
            let k_from_lo = if from < to { k } else { fu - k };
            base + (k_from_lo - 1) as u32
        };

        let mut triangles = Vec::with_capacity(triangle_count(f));
        let mut grid = vec![0u32; (fu + 1) * (fu + 1)];
        for face in &faces {
            let [a, b, c] = *face;
            let (pa, pb, pc) = (
                corners[a as usize],
                corners[b as usize],
                corners[c as usize],
            );
            // Grid point (i, j) is A + i/f (B - A) + j/f (C - A).
            for i in 0..=fu {
                for j in 0..=fu - i {
                    let idx = if j == 0 {
                        edge_point(a, b, i)
                    } else if i == 0 {
                        edge_point(a, c, j)
                    } else if i + j == fu {
                        edge_point(b, c, j)
                    } else {
                        let p = pa
                            + (pb - pa) * (i as f64 / f as f64)
                            + (pc - pa) * (j as f64 / f as f64);
                        positions.push(p.normalize());
                        (positions.len() - 1) as u32
                    };
                    grid[i * (fu + 1) + j] = idx;
                }
            }
            let g = |i: usize, j: usize| grid[i * (fu + 1) + j];
            for i in 0..fu {
                for j in 0..fu - i {
                    triangles.push([g(i, j), g(i + 1, j), g(i, j + 1)]);
                    if i + j + 2 <= fu {
                        triangles.push([g(i + 1, j), g(i + 1, j + 1), g(i, j + 1)]);
                    }
                }
            }
        }
        debug_assert_eq!(positions.len(), vertex_count(f));
        let (fans, ring) = ordered_fans(positions.len(), &triangles);
        Dome {
            frequency: f,
            positions,
            triangles,
            fans,
            ring,
        }
    }

    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Mean great-circle length of the dome's edges, in radians.
    pub fn mean_edge_angle(&self) -> f64 {
        let (mut sum, mut n) = (0.0, 0usize);
        for t in &self.triangles {
            for e in 0..3 {
                let (a, b) = (t[e] as usize, t[(e + 1) % 3] as usize);
                sum += self.positions[a]
                    .dot(self.positions[b])
                    .clamp(-1.0, 1.0)
                    .acos();
                n += 1;
            }
        }
        sum / n as f64
    }
}

/// For every vertex of a closed, consistently wound triangle mesh: its incident triangles and
/// neighbours in counter-clockwise order.
pub fn ordered_fans(vertex_count: usize, triangles: &[[u32; 3]]) -> (Vec<Vec<u32>>, Vec<Vec<u32>>) {
    // For vertex v, triangle t = (v, a, b) after rotation: "a" is where t starts around v.
    let mut incident: Vec<Vec<(u32, u32, u32)>> = vec![Vec::new(); vertex_count];
    for (ti, t) in triangles.iter().enumerate() {
        for e in 0..3 {
            let (v, a, b) = (t[e], t[(e + 1) % 3], t[(e + 2) % 3]);
            incident[v as usize].push((ti as u32, a, b));
        }
    }
    let mut fans = Vec::with_capacity(vertex_count);
    let mut rings = Vec::with_capacity(vertex_count);
    for inc in incident {
        let mut fan = Vec::with_capacity(inc.len());
        let mut ring = Vec::with_capacity(inc.len());
        if let Some(&(t0, a0, b0)) = inc.iter().min_by_key(|x| x.0) {
            let (mut t, mut a, mut b) = (t0, a0, b0);
            loop {
                fan.push(t);
                ring.push(a);
                // The next triangle counter-clockwise shares the edge (v, b) as its "a" side.
                match inc.iter().find(|x| x.1 == b) {
                    Some(&(tn, an, bn)) if tn != t0 && fan.len() < inc.len() => {
                        t = tn;
                        a = an;
                        b = bn;
                    }
                    _ => break,
                }
            }
        }
        fans.push(fan);
        rings.push(ring);
    }
    (fans, rings)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    const FREQS: &[u32] = &[1, 2, 3, 4, 5, 6, 16, 24, 36, 64];

    fn edge_counts(d: &Dome) -> HashMap<(u32, u32), usize> {
        let mut m = HashMap::new();
        for t in &d.triangles {
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                *m.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        m
    }

    #[test]
    fn dome_has_the_specified_vertex_and_face_counts() {
        let expected_v = [12, 42, 92, 162, 252, 362, 2562, 5762, 12962, 40962];
        for (&f, &v) in FREQS.iter().zip(expected_v.iter()) {
            let d = Dome::new(f);
            assert_eq!(d.positions.len(), v, "V at f = {f}");
            assert_eq!(d.triangles.len(), 20 * (f as usize).pow(2), "F at f = {f}");
        }
    }

    #[test]
    fn every_edge_is_in_exactly_two_triangles_and_euler_characteristic_is_two() {
        for &f in FREQS {
            let d = Dome::new(f);
            let edges = edge_counts(&d);
            assert!(
                edges.values().all(|&c| c == 2),
                "non-manifold edge at f = {f}"
            );
            let chi = d.positions.len() as i64 - edges.len() as i64 + d.triangles.len() as i64;
            assert_eq!(chi, 2, "Euler characteristic at f = {f}");
        }
    }

    #[test]
    fn exactly_twelve_vertices_have_valence_five_and_the_rest_six() {
        for &f in FREQS {
            let d = Dome::new(f);
            let five = d.fans.iter().filter(|fan| fan.len() == 5).count();
            let six = d.fans.iter().filter(|fan| fan.len() == 6).count();
            assert_eq!(five, 12, "valence-5 count at f = {f}");
            assert_eq!(five + six, d.positions.len(), "other valences at f = {f}");
            if f > 1 {
                assert!((0..12).all(|i| d.fans[i].len() == 5));
            }
        }
    }

    #[test]
    fn triangles_are_wound_outward_and_vertices_lie_on_the_unit_sphere() {
        for &f in FREQS {
            let d = Dome::new(f);
            for p in &d.positions {
                assert!((p.length() - 1.0).abs() < 1e-12);
            }
            for t in &d.triangles {
                let [a, b, c] = t.map(|i| d.positions[i as usize]);
                let n = (b - a).cross(c - a);
                assert!(n.dot(a + b + c) > 0.0, "inward triangle at f = {f}");
                assert!(n.length() > 0.0);
            }
        }
    }

    #[test]
    fn fans_are_ordered_counter_clockwise_and_match_the_ring() {
        for &f in &[1, 3, 16] {
            let d = Dome::new(f);
            for v in 0..d.positions.len() {
                let (fan, ring) = (&d.fans[v], &d.ring[v]);
                assert_eq!(fan.len(), ring.len());
                for k in 0..fan.len() {
                    let t = d.triangles[fan[k] as usize];
                    let r = t.iter().position(|&x| x == v as u32).unwrap();
                    let rotated = [t[r], t[(r + 1) % 3], t[(r + 2) % 3]];
                    assert_eq!(rotated, [v as u32, ring[k], ring[(k + 1) % ring.len()]]);
                }
                // Counter-clockwise around the outward normal: consecutive neighbours turn left.
                let n = d.positions[v];
                let mut turn = 0.0;
                for k in 0..ring.len() {
                    // Neighbour directions projected onto the tangent plane at n.
                    let tangent = |p: DVec3| (p - n) - n * (p - n).dot(n);
                    let a = tangent(d.positions[ring[k] as usize]);
                    let b = tangent(d.positions[ring[(k + 1) % ring.len()] as usize]);
                    let s = a.cross(b).dot(n);
                    assert!(s > 0.0);
                    turn += s.atan2(a.dot(b));
                }
                assert!(
                    (turn - std::f64::consts::TAU).abs() < 1e-6,
                    "fan winds once"
                );
            }
        }
    }

    #[test]
    fn no_two_vertices_coincide() {
        let d = Dome::new(24);
        let min_sep = d.mean_edge_angle() * 0.5;
        let mut sorted: Vec<_> = d.positions.iter().enumerate().collect();
        sorted.sort_by(|a, b| a.1.x.total_cmp(&b.1.x));
        for i in 0..sorted.len() {
            for j in i + 1..sorted.len() {
                if sorted[j].1.x - sorted[i].1.x > min_sep {
                    break;
                }
                assert!((*sorted[i].1 - *sorted[j].1).length() > min_sep * 0.5);
            }
        }
    }

    #[test]
    fn target_vertices_picks_the_smallest_sufficient_frequency() {
        assert_eq!(frequency_for_vertices(1), Some(1));
        assert_eq!(frequency_for_vertices(12), Some(1));
        assert_eq!(frequency_for_vertices(13), Some(2));
        assert_eq!(frequency_for_vertices(2562), Some(16));
        assert_eq!(frequency_for_vertices(2563), Some(17));
        assert_eq!(frequency_for_vertices(vertex_count(128) + 1), None);
    }

    #[test]
    fn largest_frequency_builds() {
        let d = Dome::new(MAX_FREQUENCY);
        assert_eq!(d.positions.len(), 163_842);
    }

    mod props {
        use crate::engine::dome::*;
        use proptest::prelude::*;
        use std::collections::HashMap;

        /// Inradius over circumradius of the regular icosahedron, `φ² / (√3 · √(φ² + 1))`,
        /// from its closed form (not from the dome).
        fn icosahedron_in_over_circumradius() -> f64 {
            let phi = (1.0 + 5f64.sqrt()) / 2.0;
            phi * phi / (3f64.sqrt() * (phi * phi + 1.0).sqrt())
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(24))]

            /// Everything SPEC §1 promises, for a random frequency, checked from the triangle
            /// list alone (not from the construction's own grid).
            #[test]
            fn dome_of_any_frequency_is_a_closed_outward_genus_zero_sphere(f in 1u32..=40) {
                let d = Dome::new(f);
                let (v, n) = (d.positions.len(), d.triangles.len());
                let f2 = (f as usize) * (f as usize);
                prop_assert_eq!(v, 10 * f2 + 2);
                prop_assert_eq!(n, 20 * f2);

                // Every directed edge once, and its reverse once: each undirected edge lies in
                // exactly two triangles, which traverse it in opposite directions.
                let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
                for t in &d.triangles {
                    prop_assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2]);
                    for e in 0..3 {
                        *directed.entry((t[e], t[(e + 1) % 3])).or_default() += 1;
                    }
                }
                for (&(a, b), &c) in &directed {
                    prop_assert_eq!(c, 1, "edge {}->{} used {} times", a, b, c);
                    prop_assert_eq!(directed.get(&(b, a)).copied(), Some(1), "edge {}->{} has no twin", a, b);
                }
                let edges = directed.len() / 2;
                prop_assert_eq!(v as i64 - edges as i64 + n as i64, 2, "Euler characteristic");

                // Valence from the edges: exactly 12 fives (the corners 0..12), the rest six.
                let mut valence = vec![0usize; v];
                for &(a, _) in directed.keys() {
                    valence[a as usize] += 1;
                }
                prop_assert_eq!(valence.iter().filter(|&&k| k == 5).count(), 12);
                prop_assert!(valence.iter().all(|&k| k == 5 || k == 6));
                prop_assert!(valence[..12].iter().all(|&k| k == 5));
                for (i, fan) in d.fans.iter().enumerate() {
                    prop_assert_eq!(fan.len(), valence[i]);
                }

                for p in &d.positions {
                    prop_assert!((p.length() - 1.0).abs() < 1e-12);
                }
                // Outward: each triangle's normal points away from the centre.
                for t in &d.triangles {
                    let [a, b, c] = t.map(|i| d.positions[i as usize]);
                    prop_assert!((b - a).cross(c - a).dot(a + b + c) > 0.0);
                }

                // Fans: triangle k around i is (i, ring[k], ring[k+1]) and the ring turns
                // counter-clockwise about the outward normal.
                for i in 0..v {
                    let (fan, ring) = (&d.fans[i], &d.ring[i]);
                    prop_assert_eq!(fan.len(), ring.len());
                    let m = ring.len();
                    for k in 0..m {
                        let t = d.triangles[fan[k] as usize];
                        let r = t.iter().position(|&x| x == i as u32);
                        prop_assert!(r.is_some(), "fan triangle without its vertex");
                        let r = r.unwrap();
                        prop_assert_eq!([t[r], t[(r + 1) % 3], t[(r + 2) % 3]], [i as u32, ring[k], ring[(k + 1) % m]]);
                        let n = d.positions[i];
                        let a = d.positions[ring[k] as usize] - n;
                        let b = d.positions[ring[(k + 1) % m] as usize] - n;
                        prop_assert!(a.cross(b).dot(n) > 0.0, "fan of {} turns clockwise", i);
                    }
                }

                // Edge lengths: a flat grid edge of length ℓ at distance ρ ∈ [r, 1] from the
                // centre projects to an arc between ℓ·r/ρ² ≥ ℓ·r and ℓ/ρ ≤ ℓ/r, so arcs differ
                // by at most 1/r²; chords are within 5% of arcs (arcs ≤ 1.11 rad).
                let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
                for &(a, b) in directed.keys() {
                    let l = d.positions[a as usize].distance(d.positions[b as usize]);
                    lo = lo.min(l);
                    hi = hi.max(l);
                }
                let r = icosahedron_in_over_circumradius();
                prop_assert!(hi / lo <= 1.0 / (r * r) / 0.95, "edge ratio {} at f = {}", hi / lo, f);
            }
        }
    }
}
