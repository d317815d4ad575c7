//! An exact nearest-point index over a cloud that costs 4 bytes a point: an implicit,
//! balanced k-d tree stored as one permutation of the point indices (`u32`), over the
//! caller's own points (nothing is copied).
//!
//! The fit measures ([`crate::engine::measure`]) and the sample spacing
//! ([`crate::engine::cloud::topology::sample_spacing`]) ask it for the nearest input point of a few
//! thousand queries (mesh vertices, surface samples). An R*-tree of the points (`rstar`, its
//! leaves 80 bytes each) cost about 1.1 GB at ten million points, more than the rest of a job
//! together; this index is 40 MB there.
//!
//! Layout: the range `lo..hi` of `order` is a node; a node of more than [`LEAF`] points is
//! split at its median `mid = lo + (hi − lo) / 2` along axis `depth % 3`, the point
//! `order[mid]` is the node's own, `lo..mid` holds the points at or below it on that axis and
//! `mid + 1..hi` those at or above. Nothing else is stored.
//!
//! Exactness: a query returns the smallest squared distance `(p − q)·(p − q)` (glam's
//! `length_squared`, the same sum, in the same order, as `rstar`'s `distance_2`) over all
//! points, so the distance it reports is the one a brute-force search (or the R*-tree it
//! replaces) reports, to the bit. A far subtree is skipped only when the squared gap to the
//! splitting plane is already above the best: every point beyond the plane is at least that
//! far in floating point too (subtraction and addition of non-negative terms round
//! monotonically), so no skipped point could have been nearer.

use glam::DVec3;

/// Nodes of at most this many points are scanned, not split.
pub const LEAF: usize = 8;

/// Subtrees of at least this many points are built on two threads.
const PARALLEL_BUILD: usize = 1 << 16;

/// The index; borrows the points it was built over.
pub struct PointTree<'a> {
    points: &'a [DVec3],
    order: Vec<u32>,
}

impl<'a> PointTree<'a> {
    /// Builds the index (`O(P log P)`, 4 bytes a point). At most `u32::MAX` points.
    pub fn new(points: &'a [DVec3]) -> PointTree<'a> {
        assert!(
            points.len() <= u32::MAX as usize,
            "too many points for a u32 index"
        );
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        build(points, &mut order, 0);
        PointTree { points, order }
    }

    pub fn len(&self) -> usize {
        self.order.len()
    }

    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }

    /// The distance from `q` to its nearest point (infinite for no points).
    pub fn nearest_distance(&self, q: DVec3) -> f64 {
        self.best(q, false).sqrt()
    }

    /// The distance from `q` to its nearest point at a positive distance (a duplicate of `q`
    /// is skipped; infinite when every point sits on `q`).
    pub fn nearest_other_distance(&self, q: DVec3) -> f64 {
        self.best(q, true).sqrt()
    }

    /// The smallest squared distance (positive ones only, if `positive`).
    fn best(&self, q: DVec3, positive: bool) -> f64 {
        let mut best = f64::INFINITY;
        self.search(q, 0, self.order.len(), 0, positive, &mut best);
        best
    }

    fn search(&self, q: DVec3, lo: usize, hi: usize, depth: usize, pos: bool, best: &mut f64) {
        let consider = |i: u32, best: &mut f64| {
            let d2 = (self.points[i as usize] - q).length_squared();
            if d2 < *best && (!pos || d2 > 0.0) {
                *best = d2;
            }
        };
        if hi - lo <= LEAF {
            for &i in &self.order[lo..hi] {
                consider(i, best);
            }
            return;
        }
        let mid = lo + (hi - lo) / 2;
        let split = self.order[mid];
        consider(split, best);
        let axis = depth % 3;
        let gap = q[axis] - self.points[split as usize][axis];
        let (near, far) = if gap < 0.0 {
            ((lo, mid), (mid + 1, hi))
        } else {
            ((mid + 1, hi), (lo, mid))
        };
        self.search(q, near.0, near.1, depth + 1, pos, best);
        if gap * gap < *best {
            self.search(q, far.0, far.1, depth + 1, pos, best);
        }
    }
}

/// A point during the build: its coordinates rounded to `f32` beside its index, 16 bytes
/// read in place instead of a random read into the cloud (ten times faster at ten million
/// points; 16 bytes a point while the index is built, 4 after).
#[derive(Clone, Copy)]
struct Rec {
    key: [f32; 3],
    index: u32,
}

fn build(points: &[DVec3], order: &mut [u32], depth: usize) {
    if order.len() <= LEAF {
        return;
    }
    let mut recs: Vec<Rec> = order
        .iter()
        .map(|&i| {
            let p = points[i as usize];
            Rec {
                key: [p.x as f32, p.y as f32, p.z as f32],
                index: i,
            }
        })
        .collect();
    build_recs(points, &mut recs, depth);
    for (o, r) in order.iter_mut().zip(&recs) {
        *o = r.index;
    }
}

/// Orders records along `axis` as the points' `f64` coordinates are ordered: rounding to the
/// nearest `f32` never reverses an order, so the `f32` keys decide unless they are equal, and
/// the `f64` coordinates break those ties.
fn cmp_axis(points: &[DVec3], axis: usize, a: &Rec, b: &Rec) -> std::cmp::Ordering {
    a.key[axis]
        .total_cmp(&b.key[axis])
        .then_with(|| points[a.index as usize][axis].total_cmp(&points[b.index as usize][axis]))
}

fn build_recs(points: &[DVec3], recs: &mut [Rec], depth: usize) {
    if recs.len() <= LEAF {
        return;
    }
    let axis = depth % 3;
    let mid = recs.len() / 2;
    recs.select_nth_unstable_by(mid, |a, b| cmp_axis(points, axis, a, b));
    let (left, right) = recs.split_at_mut(mid);
    let right = &mut right[1..];
    if left.len() >= PARALLEL_BUILD {
        rayon::join(
            || build_recs(points, left, depth + 1),
            || build_recs(points, right, depth + 1),
        );
    } else {
        build_recs(points, left, depth + 1);
        build_recs(points, right, depth + 1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rstar::RTree;

    fn brute(points: &[DVec3], q: DVec3, positive: bool) -> f64 {
        points
            .iter()
            .map(|p| (*p - q).length_squared())
            .filter(|&d| !positive || d > 0.0)
            .fold(f64::INFINITY, f64::min)
            .sqrt()
    }

    fn arb_points() -> impl Strategy<Value = Vec<DVec3>> {
        // Coordinates on a coarse lattice as well as anywhere, so that ties, duplicates and
        // points exactly on splitting planes are common.
        let coord = prop_oneof![(-4i32..=4).prop_map(|k| k as f64 * 0.25), -1.0..1.0f64];
        prop::collection::vec((coord.clone(), coord.clone(), coord), 0..300)
            .prop_map(|v| v.into_iter().map(|(x, y, z)| DVec3::new(x, y, z)).collect())
    }

    proptest! {
        #[test]
        fn nearest_distances_equal_brute_force_to_the_bit(
            points in arb_points(),
            queries in prop::collection::vec((-1.5..1.5f64, -1.5..1.5f64, -1.5..1.5f64), 1..20),
        ) {
            let tree = PointTree::new(&points);
            prop_assert_eq!(tree.len(), points.len());
            let mut qs: Vec<DVec3> = queries.into_iter().map(|(x, y, z)| DVec3::new(x, y, z)).collect();
            qs.extend(points.iter().take(10).copied());
            for q in qs {
                prop_assert_eq!(tree.nearest_distance(q).to_bits(), brute(&points, q, false).to_bits());
                prop_assert_eq!(
                    tree.nearest_other_distance(q).to_bits(),
                    brute(&points, q, true).to_bits()
                );
            }
        }

        #[test]
        fn nearest_distances_equal_the_r_tree_they_replace(
            points in prop::collection::vec((-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64), 1..2000),
            q in (-1.5..1.5f64, -1.5..1.5f64, -1.5..1.5f64),
        ) {
            let points: Vec<DVec3> = points.into_iter().map(|(x, y, z)| DVec3::new(x, y, z)).collect();
            let q = DVec3::new(q.0, q.1, q.2);
            let rtree = RTree::bulk_load(points.iter().map(|p| p.to_array()).collect());
            let want = rtree.nearest_neighbor(&q.to_array()).map(|n| (DVec3::from_array(*n) - q).length());
            prop_assert_eq!(Some(PointTree::new(&points).nearest_distance(q)), want);
        }
    }

    #[test]
    fn an_empty_tree_and_a_cloud_of_duplicates_answer_infinity_where_nothing_qualifies() {
        let none: Vec<DVec3> = Vec::new();
        assert!(PointTree::new(&none).is_empty());
        assert_eq!(
            PointTree::new(&none).nearest_distance(DVec3::ZERO),
            f64::INFINITY
        );
        let same = vec![DVec3::ONE; 50];
        let tree = PointTree::new(&same);
        assert_eq!(tree.nearest_distance(DVec3::ONE), 0.0);
        assert_eq!(tree.nearest_other_distance(DVec3::ONE), f64::INFINITY);
        assert_eq!(tree.nearest_other_distance(DVec3::ZERO), 3f64.sqrt());
    }

    #[test]
    fn a_large_tree_built_in_parallel_is_a_valid_kd_tree() {
        // Above PARALLEL_BUILD: every node's left points are at or below its own point on the
        // node's axis, its right points at or above.
        let n = 3 * PARALLEL_BUILD;
        let points: Vec<DVec3> = (0..n)
            .map(|i| {
                let t = i as f64 * 0.618_033_988_75;
                DVec3::new(t.fract(), (t * 7.1).fract(), (t * 13.7).sin())
            })
            .collect();
        let tree = PointTree::new(&points);
        let mut sorted = tree.order.clone();
        sorted.sort_unstable();
        assert!(sorted.iter().enumerate().all(|(i, &k)| i as u32 == k));
        fn check(t: &PointTree, lo: usize, hi: usize, depth: usize) {
            if hi - lo <= LEAF {
                return;
            }
            let mid = lo + (hi - lo) / 2;
            let axis = depth % 3;
            let s = t.points[t.order[mid] as usize][axis];
            assert!(t.order[lo..mid]
                .iter()
                .all(|&i| t.points[i as usize][axis] <= s));
            assert!(t.order[mid + 1..hi]
                .iter()
                .all(|&i| t.points[i as usize][axis] >= s));
            check(t, lo, mid, depth + 1);
            check(t, mid + 1, hi, depth + 1);
        }
        check(&tree, 0, n, 0);
        for q in [DVec3::ZERO, DVec3::splat(0.5), DVec3::new(2.0, -1.0, 0.3)] {
            assert_eq!(tree.nearest_distance(q), brute(&points, q, false));
        }
    }
}
