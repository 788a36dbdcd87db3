//! Exact nearest-neighbour search in 3D: a static k-d tree with tight node boxes.
//!
//! ARCTIC finds, for every MANO vertex, the closest object vertex with PyTorch3D's `knn_points`
//! (K = 1, squared Euclidean distance). This tree gives the same answer: the closest point by
//! squared distance in `f32`, ties broken towards the lowest point index. Points with a
//! non-finite coordinate are left out of the tree; a non-finite query finds nothing.

use glam::Vec3;

/// Points per leaf: small enough that leaf scans are short, large enough that the tree is shallow.
const LEAF_SIZE: usize = 8;

/// The answer to one query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbour {
    /// Index of the closest point in the slice the tree was built from.
    pub index: usize,
    /// Euclidean distance to it (same unit as the points).
    pub dist: f32,
}

/// A tree node: the tight bounding box of its points, and either a point range (leaf) or two
/// children. Pruning on tight boxes (rather than on the splitting planes alone) keeps queries
/// far from a surface-like point set cheap.
#[derive(Clone, Copy, Debug)]
struct Node {
    lo: Vec3,
    hi: Vec3,
    /// Leaf: `sorted[a..b]`. Inner node: children `a` and `b`.
    a: u32,
    b: u32,
    leaf: bool,
}

impl Node {
    /// Squared distance from `q` to the box (0 inside).
    fn dist2(&self, q: Vec3) -> f32 {
        (self.lo - q)
            .max(q - self.hi)
            .max(Vec3::ZERO)
            .length_squared()
    }
}

/// A k-d tree over a fixed point set.
#[derive(Clone, Debug)]
pub struct KdTree {
    /// The finite points, in tree order.
    sorted: Vec<Vec3>,
    /// Original index of each entry of `sorted`.
    original: Vec<u32>,
    nodes: Vec<Node>,
}

impl KdTree {
    /// Builds the tree over `points` (any count; non-finite points are skipped).
    pub fn build(points: &[Vec3]) -> Self {
        let mut items: Vec<(Vec3, u32)> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.is_finite())
            .map(|(i, p)| (*p, i as u32))
            .collect();
        let mut nodes = Vec::with_capacity(2 * items.len() / LEAF_SIZE + 1);
        if !items.is_empty() {
            let n = items.len();
            build_node(&mut items, 0, n, &mut nodes);
        }
        let (sorted, original) = items.into_iter().unzip();
        Self {
            sorted,
            original,
            nodes,
        }
    }

    /// Number of (finite) points in the tree.
    pub fn len(&self) -> usize {
        self.sorted.len()
    }

    /// Whether the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.sorted.is_empty()
    }

    /// The closest point to `q`, or `None` when the tree is empty or `q` is not finite.
    pub fn nearest(&self, q: Vec3) -> Option<Neighbour> {
        if self.nodes.is_empty() || !q.is_finite() {
            return None;
        }
        let mut best = Best {
            d2: f32::INFINITY,
            pos: usize::MAX,
            index: u32::MAX,
        };
        self.search(0, q, &mut best);
        (best.pos != usize::MAX).then(|| Neighbour {
            index: best.index as usize,
            dist: best.d2.sqrt(),
        })
    }

    /// The `k` closest points to `q`, closest first (ties towards the lower index); fewer when
    /// the tree holds fewer. Linear in the tree size: meant for small `k` on few queries.
    pub fn k_nearest(&self, q: Vec3, k: usize) -> Vec<Neighbour> {
        if !q.is_finite() || k == 0 {
            return Vec::new();
        }
        let mut all: Vec<(f32, u32)> = self
            .sorted
            .iter()
            .zip(&self.original)
            .map(|(p, &i)| ((*p - q).length_squared(), i))
            .collect();
        let k = k.min(all.len());
        all.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all[..k]
            .iter()
            .map(|&(d2, i)| Neighbour {
                index: i as usize,
                dist: d2.sqrt(),
            })
            .collect()
    }

    fn search(&self, node: usize, q: Vec3, best: &mut Best) {
        let n = self.nodes[node];
        if n.leaf {
            for pos in n.a as usize..n.b as usize {
                let d2 = (self.sorted[pos] - q).length_squared();
                let index = self.original[pos];
                if d2 < best.d2 || (d2 == best.d2 && index < best.index) {
                    *best = Best { d2, pos, index };
                }
            }
            return;
        }
        let (l, r) = (n.a as usize, n.b as usize);
        let (dl, dr) = (self.nodes[l].dist2(q), self.nodes[r].dist2(q));
        let ((near, dn), (far, df)) = if dl <= dr {
            ((l, dl), (r, dr))
        } else {
            ((r, dr), (l, dl))
        };
        // `<=` so that an equally distant point with a lower index is still found.
        if dn <= best.d2 {
            self.search(near, q, best);
        }
        if df <= best.d2 {
            self.search(far, q, best);
        }
    }
}

struct Best {
    d2: f32,
    pos: usize,
    index: u32,
}

fn build_node(items: &mut [(Vec3, u32)], start: usize, end: usize, nodes: &mut Vec<Node>) -> u32 {
    let slice = &mut items[start..end];
    let (lo, hi) = slice
        .iter()
        .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), (p, _)| {
            (lo.min(*p), hi.max(*p))
        });
    let id = nodes.len();
    nodes.push(Node {
        lo,
        hi,
        a: start as u32,
        b: end as u32,
        leaf: true,
    });
    let extent = hi - lo;
    // Small, or every point identical: one leaf, scanned in full.
    if end - start <= LEAF_SIZE || extent.max_element() <= 0.0 {
        return id as u32;
    }
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    let mid = slice.len() / 2;
    slice.select_nth_unstable_by(mid, |a, b| a.0[axis].total_cmp(&b.0[axis]));
    let left = build_node(items, start, start + mid, nodes);
    let right = build_node(items, start + mid, end, nodes);
    nodes[id] = Node {
        lo,
        hi,
        a: left,
        b: right,
        leaf: false,
    };
    id as u32
}

/// Brute-force reference: the closest finite point of `points` to `q` (ties: lowest index).
pub fn nearest_brute(points: &[Vec3], q: Vec3) -> Option<Neighbour> {
    if !q.is_finite() {
        return None;
    }
    let mut best: Option<(f32, usize)> = None;
    for (i, p) in points.iter().enumerate() {
        if !p.is_finite() {
            continue;
        }
        let d2 = (*p - q).length_squared();
        if best.is_none_or(|(b, _)| d2 < b) {
            best = Some((d2, i));
        }
    }
    best.map(|(d2, index)| Neighbour {
        index,
        dist: d2.sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    /// Deterministic pseudo-random numbers in [0, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 40) as f32) / ((1u64 << 24) as f32)
        }
        fn point(&mut self, scale: f32) -> Vec3 {
            Vec3::new(self.next(), self.next(), self.next()) * scale
        }
    }

    #[test]
    fn matches_brute_force_on_random_points() {
        let mut rng = Lcg(7);
        let pts: Vec<Vec3> = (0..3000).map(|_| rng.point(0.2)).collect();
        let tree = KdTree::build(&pts);
        assert_eq!(tree.len(), 3000);
        for _ in 0..2000 {
            let q = rng.point(0.4) - Vec3::splat(0.1);
            assert_eq!(tree.nearest(q), nearest_brute(&pts, q));
        }
    }

    #[test]
    fn grid_points_with_ties_pick_lowest_index() {
        // Integer grid, queries at cell centres: up to 8 equidistant neighbours.
        let pts: Vec<Vec3> = (0..1000)
            .map(|i| Vec3::new((i % 10) as f32, ((i / 10) % 10) as f32, (i / 100) as f32))
            .collect();
        let tree = KdTree::build(&pts);
        for i in 0..9 {
            let q = Vec3::new(i as f32 + 0.5, 4.5, 2.5);
            let got = tree.nearest(q).unwrap();
            assert_eq!(Some(got), nearest_brute(&pts, q));
            assert_eq!(
                got.index,
                200 + 40 + i,
                "lowest of the 8 equidistant corners"
            );
        }
        // Duplicated points: the lower index wins.
        let dup = vec![Vec3::ONE; 20];
        assert_eq!(KdTree::build(&dup).nearest(Vec3::ZERO).unwrap().index, 0);
    }

    #[test]
    fn exact_distance_of_a_known_point() {
        let pts = vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(0.003, 0.004, 0.0)];
        let n = KdTree::build(&pts)
            .nearest(Vec3::new(0.003, 0.004, 0.012))
            .unwrap();
        assert_eq!(n.index, 1);
        assert!((n.dist - 0.012).abs() < 1e-7);
    }

    #[test]
    fn nan_points_skipped_and_nan_queries_find_nothing() {
        let pts = vec![
            Vec3::NAN,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(f32::INFINITY, 0.0, 0.0),
        ];
        let tree = KdTree::build(&pts);
        assert_eq!(tree.len(), 1);
        assert_eq!(tree.nearest(Vec3::ZERO).unwrap().index, 1);
        assert!(tree.nearest(Vec3::NAN).is_none());
        assert!(KdTree::build(&[]).nearest(Vec3::ZERO).is_none());
        assert!(KdTree::build(&[Vec3::NAN]).is_empty());
    }

    #[test]
    fn k_nearest_orders_by_distance() {
        let pts: Vec<Vec3> = (0..10).map(|i| Vec3::new(i as f32, 0.0, 0.0)).collect();
        let tree = KdTree::build(&pts);
        let got: Vec<usize> = tree
            .k_nearest(Vec3::new(4.2, 0.0, 0.0), 3)
            .iter()
            .map(|n| n.index)
            .collect();
        assert_eq!(got, vec![4, 5, 3]);
        assert_eq!(tree.k_nearest(Vec3::ZERO, 50).len(), 10);
    }

    /// `cargo test --release -- --ignored --nocapture nn_timing`: 1000 frames of a 3000-vertex
    /// object, two 778-vertex hands queried per frame (the ARCTIC contact field), single thread.
    #[test]
    #[ignore]
    fn nn_timing_1000_frames() {
        let mut rng = Lcg(11);
        // Object: 3000 vertices on a 6 cm sphere; hands: 2 x 778 vertices in a 12 cm box beside
        // it (partly inside the sphere's bounding box, as a grasping hand).
        let frames: Vec<(Vec<Vec3>, Vec<Vec3>)> = (0..1000)
            .map(|t| {
                let shift = Vec3::new(t as f32 * 1e-4, 0.0, 0.5);
                let obj = (0..3000)
                    .map(|_| (rng.point(2.0) - Vec3::ONE).normalize_or(Vec3::X) * 0.06 + shift)
                    .collect();
                let hands = (0..2 * 778)
                    .map(|_| rng.point(0.12) + Vec3::new(0.0, -0.06, -0.06) + shift)
                    .collect();
                (obj, hands)
            })
            .collect();
        let start = Instant::now();
        let trees: Vec<KdTree> = frames.iter().map(|(obj, _)| KdTree::build(obj)).collect();
        let built = start.elapsed();
        let mut checksum = 0.0f64;
        for ((_, hands), tree) in frames.iter().zip(&trees) {
            for q in hands {
                checksum += tree.nearest(*q).map_or(0.0, |n| n.dist as f64);
            }
        }
        let el = start.elapsed();
        println!(
            "build {:.1} ms, queries {:.1} ms",
            built.as_secs_f64() * 1e3,
            (el - built).as_secs_f64() * 1e3
        );
        println!(
            "k-d tree NN, 1000 frames x (build 3000 + query 1556): {:.1} ms total, {:.3} ms/frame (checksum {checksum:.3})",
            el.as_secs_f64() * 1e3,
            el.as_secs_f64()
        );
    }
}
