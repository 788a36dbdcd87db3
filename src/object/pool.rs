//! Templates with their metadata, and the pool HOPformer's class head indexes.

use super::procedural::{closed_surface_report, template_mesh};
use super::template::{Articulation, Category, Mesh, PART_BOTTOM, PART_TOP};
use crate::error::{Error, Result};

/// Keypoints per part (farthest-point sampling on the part's vertices).
pub const KEYPOINTS_PER_PART: usize = 16;

/// A template and its metadata.
#[derive(Clone, Debug)]
pub struct Template {
    /// The category the template stands for.
    pub category: Category,
    /// Where it came from: `procedural <name>` or the OBJ path.
    pub source: String,
    /// The mesh in the canonical frame (metres, +y up; see [`super::template`]).
    pub mesh: Mesh,
    /// The hinge of a two-part object.
    pub articulation: Option<Articulation>,
    /// The rotational-symmetry axis through the origin, where the object has one.
    pub symmetry_axis: Option<[f32; 3]>,
    /// Largest vertex-to-vertex distance, metres.
    pub diameter: f32,
    /// Keypoint vertex ids: [`KEYPOINTS_PER_PART`] per part (fewer if a part is smaller).
    pub keypoints: Vec<u32>,
    /// Problems found in the mesh (open or non-manifold edges, inverted orientation), for
    /// the caller to read; empty for the procedural templates.
    pub warnings: Vec<String>,
}

/// Whether a category is rotationally symmetric about +y (cup and mug only without a handle).
fn symmetric(category: &Category, mesh: &Mesh) -> bool {
    let has_handle = mesh.regions.contains(&super::template::Region::Handle);
    match category {
        Category::Bottle | Category::Can | Category::Glass | Category::Plate | Category::Bowl => {
            true
        }
        Category::Cup | Category::Mug => !has_handle,
        _ => false,
    }
}

impl Template {
    /// The procedural template of a category (`Custom` has none).
    pub fn procedural(category: &Category) -> Result<Template> {
        let (mesh, articulation) = template_mesh(category).ok_or_else(|| {
            Error::Invalid(format!(
                "no procedural template for category `{}`",
                category.name()
            ))
        })?;
        Template::from_mesh(
            category.clone(),
            format!("procedural {}", category.name()),
            mesh,
            articulation,
        )
    }

    /// Wraps a mesh, computing its metadata and checking it.
    pub fn from_mesh(
        category: Category,
        source: String,
        mesh: Mesh,
        articulation: Option<Articulation>,
    ) -> Result<Template> {
        let n = mesh.vertices.len();
        if n == 0 || mesh.faces.is_empty() {
            return Err(Error::Invalid(format!(
                "{source}: the mesh has {n} vertices and {} faces",
                mesh.faces.len()
            )));
        }
        if mesh.regions.len() != n || mesh.parts.len() != n {
            return Err(Error::Invalid(format!(
                "{source}: {n} vertices but {} regions and {} part ids",
                mesh.regions.len(),
                mesh.parts.len()
            )));
        }
        if let Some((i, f)) = mesh
            .faces
            .iter()
            .enumerate()
            .find(|(_, f)| f.iter().any(|&v| v as usize >= n))
        {
            return Err(Error::Invalid(format!(
                "{source}: face {i} {f:?} refers past the {n} vertices"
            )));
        }
        if let Some(p) = mesh
            .parts
            .iter()
            .find(|&&p| p != PART_TOP && p != PART_BOTTOM)
        {
            return Err(Error::Invalid(format!(
                "{source}: part id {p} (expected {PART_TOP} top or {PART_BOTTOM} bottom)"
            )));
        }
        if mesh.parts.contains(&PART_TOP) != articulation.is_some() {
            return Err(Error::Invalid(format!(
                "{source}: a top part needs a hinge and a hinge needs a top part"
            )));
        }
        if let Some((i, v)) = mesh.vertices.iter().enumerate().find(|(_, v)| {
            v.iter()
                .any(|x| !x.is_finite() || x.abs() > super::load::MAX_COORDINATE_M)
        }) {
            return Err(Error::Invalid(format!(
                "{source}: vertex {i} is {v:?}: every coordinate must be finite and at most {} m",
                super::load::MAX_COORDINATE_M
            )));
        }
        let warnings = closed_surface_report(&mesh);
        let symmetry_axis = symmetric(&category, &mesh).then_some([0.0, 1.0, 0.0]);
        let diameter = diameter(&mesh.vertices);
        let mut keypoints = Vec::new();
        for part in [PART_TOP, PART_BOTTOM] {
            let ids: Vec<u32> = (0..n as u32)
                .filter(|&i| mesh.parts[i as usize] == part)
                .collect();
            keypoints.extend(farthest_points(&mesh.vertices, &ids, KEYPOINTS_PER_PART));
        }
        Ok(Template {
            category,
            source,
            mesh,
            articulation,
            symmetry_axis,
            diameter,
            keypoints,
            warnings,
        })
    }

    /// The object root: centroid of the bottom part's vertices (all vertices for one part).
    pub fn root(&self) -> [f32; 3] {
        let mut s = [0.0f64; 3];
        let mut n = 0usize;
        for (v, &p) in self.mesh.vertices.iter().zip(&self.mesh.parts) {
            if p == PART_BOTTOM {
                for i in 0..3 {
                    s[i] += v[i] as f64;
                }
                n += 1;
            }
        }
        s.map(|x| (x / n.max(1) as f64) as f32)
    }
}

/// Squared distance of two vertices in f64 — the one formula [`diameter`] and its reference
/// use, so that both give bit-identical results.
fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    (0..3).map(|k| (a[k] as f64 - b[k] as f64).powi(2)).sum()
}

/// Largest distance between two vertices, exact: the same value as comparing every pair (see
/// [`diameter_brute_force`]), found by a branch-and-bound over a k-d tree — a pair of nodes
/// whose largest possible distance does not beat the best pair so far is skipped — started
/// from a near-optimal pair (repeated farthest-point sweeps). Two bounds prune: the nodes'
/// boxes, and cones of directions from the cloud's centre with the nodes' radius ranges (the
/// one that keeps round shapes fast: box corners stick out of a sphere). 250 000 vertices
/// take well under a second whatever the shape. Vertices with a NaN coordinate are ignored
/// (every distance to them is NaN); infinite coordinates are handled as the brute force does.
pub fn diameter(v: &[[f32; 3]]) -> f32 {
    let pts: Vec<[f32; 3]> = v
        .iter()
        .filter(|p| !p.iter().any(|x| x.is_nan()))
        .copied()
        .collect();
    if pts.iter().any(|p| p.iter().any(|x| x.is_infinite())) {
        return diameter_with_infinities(&pts);
    }
    if pts.len() < 2 {
        return 0.0;
    }
    // A good first pair: from each of a few extreme points, sweep to the farthest point twice.
    let mut best = 0.0f64;
    let mut starts = Vec::new();
    for k in 0..3 {
        let by = |a: &&[f32; 3], b: &&[f32; 3]| a[k].total_cmp(&b[k]);
        starts.extend(pts.iter().min_by(by).copied());
        starts.extend(pts.iter().max_by(by).copied());
    }
    for s in starts {
        let mut from = s;
        for _ in 0..2 {
            let (d, far) = pts
                .iter()
                .map(|p| (dist2(&from, p), *p))
                .fold((0.0f64, from), |acc, x| if x.0 > acc.0 { x } else { acc });
            best = best.max(d);
            from = far;
        }
    }
    let tree = KdTree::build(&pts);
    tree.farthest_pair(0, 0, &mut best);
    best.sqrt() as f32
}

/// The O(V²) reference of [`diameter`] (every pair; kept for tests and small inputs).
pub fn diameter_brute_force(v: &[[f32; 3]]) -> f32 {
    let mut best = 0.0f64;
    for i in 0..v.len() {
        for j in i + 1..v.len() {
            best = best.max(dist2(&v[i], &v[j]));
        }
    }
    best.sqrt() as f32
}

/// With an infinite coordinate, a pair's squared distance is NaN when both points hold the
/// same infinity on an axis, else +inf when either holds one: the brute force's answer is
/// infinite iff two points of different "infinity patterns" (per axis: finite, +inf or −inf)
/// exist, one of them with an infinity and no shared infinity — decided on the at most 27
/// patterns; otherwise it is the diameter of the finite points.
fn diameter_with_infinities(pts: &[[f32; 3]]) -> f32 {
    let mut patterns: Vec<[f32; 3]> = Vec::new();
    for p in pts {
        let k = p.map(|x| if x.is_infinite() { x } else { 0.0 });
        if !patterns.contains(&k) {
            patterns.push(k);
        }
    }
    for (i, a) in patterns.iter().enumerate() {
        if patterns[i + 1..].iter().any(|b| dist2(a, b).is_infinite()) {
            return f32::INFINITY;
        }
    }
    let finite: Vec<[f32; 3]> = pts
        .iter()
        .filter(|p| p.iter().all(|x| x.is_finite()))
        .copied()
        .collect();
    diameter(&finite)
}

/// A point of the k-d tree: its coordinates, and its direction (unit, or zero at the centre)
/// and distance from the cloud's centre.
#[derive(Clone, Copy)]
struct KdPoint {
    p: [f32; 3],
    dir: [f64; 3],
    r: f64,
}

/// A k-d tree over points; each node holds an index range of `pts`, its bounding box, and a
/// cone (axis, cosine and sine of the half-angle) holding the directions of its points from
/// the centre, with their range of distances from it.
struct KdTree {
    pts: Vec<KdPoint>,
    nodes: Vec<KdNode>,
}

struct KdNode {
    lo: [f32; 3],
    hi: [f32; 3],
    axis: [f64; 3],
    cos_a: f64,
    sin_a: f64,
    r_min: f64,
    r_max: f64,
    start: usize,
    end: usize,
    /// Children, or `None` for a leaf.
    kids: Option<(usize, usize)>,
}

const KD_LEAF: usize = 16;

/// Relative slack added to the cone bound: far above its rounding errors (~1e-15), far below
/// what separates node pairs in practice.
const CONE_SLACK: f64 = 1e-9;

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross_norm(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let c = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    dot(&c, &c).sqrt()
}

/// (cos, sin) of the sum of two angles in [0, π] given as (cos, sin), or `None` when the
/// sum may reach π (the sine of the sum is negative or zero).
fn add_angles(a: (f64, f64), b: (f64, f64)) -> Option<(f64, f64)> {
    let c = a.0 * b.0 - a.1 * b.1;
    let s = a.1 * b.0 + a.0 * b.1;
    // sin > 0: the sum is in (0, π); sin = 0 and cos > 0: the sum is 0. Otherwise it is π or
    // more (rounding near π errs towards `None`, the conservative answer).
    if s > 0.0 || (s == 0.0 && c > 0.0) {
        Some((c, s))
    } else {
        None
    }
}

impl KdTree {
    fn build(pts: &[[f32; 3]]) -> KdTree {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in pts {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k] as f64);
                hi[k] = hi[k].max(p[k] as f64);
            }
        }
        let centre: [f64; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
        let pts = pts
            .iter()
            .map(|p| {
                let d: [f64; 3] = std::array::from_fn(|k| p[k] as f64 - centre[k]);
                let r = dot(&d, &d).sqrt();
                let dir = if r > 0.0 { d.map(|x| x / r) } else { [0.0; 3] };
                KdPoint { p: *p, dir, r }
            })
            .collect();
        let mut t = KdTree {
            pts,
            nodes: Vec::new(),
        };
        let n = t.pts.len();
        t.node(0, n);
        t
    }

    /// Builds the node over `pts[start..end]` and returns its index.
    fn node(&mut self, start: usize, end: usize) -> usize {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let (mut r_min, mut r_max) = (f64::INFINITY, 0.0f64);
        let mut sum = [0.0f64; 3];
        for q in &self.pts[start..end] {
            for k in 0..3 {
                lo[k] = lo[k].min(q.p[k]);
                hi[k] = hi[k].max(q.p[k]);
                sum[k] += q.dir[k];
            }
            r_min = r_min.min(q.r);
            r_max = r_max.max(q.r);
        }
        let len = dot(&sum, &sum).sqrt();
        let axis = if len > 0.0 {
            sum.map(|x| x / len)
        } else {
            [1.0, 0.0, 0.0]
        };
        // The widest direction from the axis (points at the centre have none: their distance
        // to anything is covered by the radius range alone).
        let (mut cos_a, mut sin_a) = (1.0f64, 0.0f64);
        for q in &self.pts[start..end] {
            if q.r > 0.0 {
                let c = dot(&axis, &q.dir);
                if c < cos_a {
                    cos_a = c;
                    // Accurate for small angles; near π it cannot be, and the node is huge.
                    sin_a = if c > 0.0 {
                        cross_norm(&axis, &q.dir)
                    } else {
                        (1.0 - c * c).max(0.0).sqrt()
                    };
                }
            }
        }
        // A half-angle over π/2 stays conservative only as π: such nodes are near the root.
        if cos_a <= 0.0 {
            (cos_a, sin_a) = (-1.0, 0.0);
        }
        let id = self.nodes.len();
        self.nodes.push(KdNode {
            lo,
            hi,
            axis,
            cos_a,
            sin_a,
            r_min,
            r_max,
            start,
            end,
            kids: None,
        });
        if end - start > KD_LEAF {
            let k = (0..3)
                .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
                .unwrap_or(0);
            let mid = start + (end - start) / 2;
            self.pts[start..end]
                .select_nth_unstable_by(mid - start, |a, b| a.p[k].total_cmp(&b.p[k]));
            let a = self.node(start, mid);
            let b = self.node(mid, end);
            self.nodes[id].kids = Some((a, b));
        }
        id
    }

    /// Two upper bounds of the squared distance between a point of node `a` and one of `b`:
    /// the box bound — computed so that it is ≥ `dist2` of any such pair in floating point
    /// too (every step is monotone in the per-axis distance) — and the cone bound (law of
    /// cosines with the widest possible angle, padded by [`CONE_SLACK`]).
    fn box_bound(&self, a: usize, b: usize) -> f64 {
        let (na, nb) = (&self.nodes[a], &self.nodes[b]);
        (0..3)
            .map(|k| {
                let d1 = (na.hi[k] as f64 - nb.lo[k] as f64).abs();
                let d2 = (nb.hi[k] as f64 - na.lo[k] as f64).abs();
                d1.max(d2).powi(2)
            })
            .sum()
    }

    /// See [`KdTree::box_bound`].
    fn cone_bound(&self, a: usize, b: usize) -> f64 {
        let (na, nb) = (&self.nodes[a], &self.nodes[b]);
        // cos of the widest angle between a direction of `a` and one of `b`: the angle between
        // the axes plus both half-angles, at most π.
        let theta = (dot(&na.axis, &nb.axis), cross_norm(&na.axis, &nb.axis));
        let widest = (na.cos_a > -1.0 && nb.cos_a > -1.0)
            .then(|| add_angles((na.cos_a, na.sin_a), (nb.cos_a, nb.sin_a)))
            .flatten()
            .and_then(|half| add_angles(theta, half));
        let c = widest.map_or(-1.0, |(c, _)| c.clamp(-1.0, 1.0));
        // ra² + rb² − 2·ra·rb·c is convex in each radius: its maximum is at a corner.
        let mut cone = 0.0f64;
        for ra in [na.r_min, na.r_max] {
            for rb in [nb.r_min, nb.r_max] {
                cone = cone.max(ra * ra + rb * rb - 2.0 * ra * rb * c);
            }
        }
        cone + CONE_SLACK * (na.r_max + nb.r_max).powi(2)
    }

    /// Raises `best` to the largest squared distance between a point of `a` and one of `b`.
    fn farthest_pair(&self, a: usize, b: usize, best: &mut f64) {
        if self.box_bound(a, b) <= *best || self.cone_bound(a, b) <= *best {
            return;
        }
        let (na, nb) = (&self.nodes[a], &self.nodes[b]);
        match (na.kids, nb.kids) {
            (None, None) => {
                for i in na.start..na.end {
                    let p = self.pts[i].p;
                    let from = if a == b { i + 1 } else { nb.start };
                    for q in &self.pts[from..nb.end] {
                        let d = dist2(&p, &q.p);
                        if d > *best {
                            *best = d;
                        }
                    }
                }
            }
            _ if a == b => {
                if let Some((l, r)) = na.kids {
                    self.farthest_pair(l, r, best);
                    self.farthest_pair(l, l, best);
                    self.farthest_pair(r, r, best);
                }
            }
            (ka, kb) => {
                // Split the node with more points (a leaf is never split).
                let split_a = match (ka, kb) {
                    (Some(_), None) => true,
                    (None, Some(_)) => false,
                    _ => na.end - na.start >= nb.end - nb.start,
                };
                let pairs = if split_a {
                    let (l, r) = ka.unwrap_or((a, a));
                    [(l, b), (r, b)]
                } else {
                    let (l, r) = kb.unwrap_or((b, b));
                    [(a, l), (a, r)]
                };
                // The more promising pair first: it raises `best` sooner.
                let (b0, b1) = (
                    self.box_bound(pairs[0].0, pairs[0].1),
                    self.box_bound(pairs[1].0, pairs[1].1),
                );
                let (p, q) = if b0 >= b1 {
                    (pairs[0], pairs[1])
                } else {
                    (pairs[1], pairs[0])
                };
                self.farthest_pair(p.0, p.1, best);
                self.farthest_pair(q.0, q.1, best);
            }
        }
    }
}

/// Farthest-point sampling of `k` ids from `ids`: start at the vertex farthest from their
/// centroid, then repeatedly the one farthest from those chosen (ties → the lower id).
pub fn farthest_points(v: &[[f32; 3]], ids: &[u32], k: usize) -> Vec<u32> {
    if ids.is_empty() {
        return Vec::new();
    }
    let p = |i: u32| v[i as usize].map(|x| x as f64);
    let d2 = |a: [f64; 3], b: [f64; 3]| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>();
    let mut c = [0.0; 3];
    for &i in ids {
        for (ck, pk) in c.iter_mut().zip(p(i)) {
            *ck += pk / ids.len() as f64;
        }
    }
    let argmax = |score: &dyn Fn(u32) -> f64| {
        ids.iter()
            .copied()
            .fold((f64::NEG_INFINITY, 0u32), |best, i| {
                if score(i) > best.0 {
                    (score(i), i)
                } else {
                    best
                }
            })
            .1
    };
    let first = argmax(&|i| d2(p(i), c));
    let mut chosen = vec![first];
    let mut dist: Vec<f64> = ids.iter().map(|&i| d2(p(i), p(first))).collect();
    while chosen.len() < k.min(ids.len()) {
        let (mut best, mut at) = (f64::NEG_INFINITY, 0);
        for (j, &d) in dist.iter().enumerate() {
            if d > best {
                best = d;
                at = j;
            }
        }
        let next = ids[at];
        chosen.push(next);
        for (j, &i) in ids.iter().enumerate() {
            dist[j] = dist[j].min(d2(p(i), p(next)));
        }
    }
    chosen
}

/// The template pool: class index → template.
#[derive(Clone, Debug)]
pub struct TemplatePool {
    /// The templates, in class-index order.
    pub templates: Vec<Template>,
}

impl TemplatePool {
    /// The nine EPIC-Contact categories in [`Category::EPIC`] order (class index = position),
    /// then the articulated box.
    pub fn procedural() -> Result<TemplatePool> {
        let mut templates: Vec<Template> = Category::EPIC
            .iter()
            .map(Template::procedural)
            .collect::<Result<_>>()?;
        templates.push(Template::procedural(&Category::Box)?);
        Ok(TemplatePool { templates })
    }

    /// Adds (or replaces, by category) a template; returns its class index.
    pub fn insert(&mut self, t: Template) -> usize {
        match self.templates.iter().position(|x| x.category == t.category) {
            Some(i) => {
                self.templates[i] = t;
                i
            }
            None => {
                self.templates.push(t);
                self.templates.len() - 1
            }
        }
    }

    /// The template of a class index.
    pub fn get(&self, class: usize) -> Result<&Template> {
        self.templates.get(class).ok_or_else(|| {
            Error::Invalid(format!(
                "class index {class} outside the pool's {} templates",
                self.templates.len()
            ))
        })
    }

    /// The template of a category.
    pub fn by_category(&self, c: &Category) -> Option<&Template> {
        self.templates.iter().find(|t| &t.category == c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Rng(u64);
    impl Rng {
        fn unit(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
        fn sym(&mut self) -> f32 {
            2.0 * self.unit() - 1.0
        }
    }

    /// Point clouds of several shapes: a cube, a sphere's surface, a cylinder's rims, a flat
    /// disc, a line, clusters, grid points (many ties) and duplicates.
    fn clouds(n: usize, seed: u64) -> Vec<Vec<[f32; 3]>> {
        let mut r = Rng(seed | 1);
        let mut out = Vec::new();
        out.push((0..n).map(|_| [r.sym(), r.sym(), r.sym()]).collect());
        out.push(
            (0..n)
                .map(|_| {
                    let p = [r.sym(), r.sym(), r.sym()];
                    let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt().max(1e-6);
                    p.map(|x| 0.05 * x / l)
                })
                .collect(),
        );
        out.push(
            (0..n)
                .map(|i| {
                    let a = r.unit() * std::f32::consts::TAU;
                    [
                        0.04 * a.cos(),
                        if i % 2 == 0 { 0.0 } else { 0.1 },
                        0.04 * a.sin(),
                    ]
                })
                .collect(),
        );
        out.push((0..n).map(|_| [r.sym(), 0.0, r.sym() * 1e-3]).collect());
        out.push((0..n).map(|_| [r.sym() * 3.0, 0.0, 0.0]).collect());
        out.push(
            (0..n)
                .map(|i| {
                    let c = (i % 4) as f32 * 10.0;
                    [c + 1e-3 * r.sym(), c + 1e-3 * r.sym(), 1e-3 * r.sym()]
                })
                .collect(),
        );
        out.push(
            (0..n)
                .map(|i| [(i % 7) as f32, ((i / 7) % 5) as f32, (i / 35) as f32 * 0.5])
                .collect(),
        );
        out.push(vec![[0.5, -0.25, 2.0]; n]);
        out
    }

    #[test]
    fn diameter_equals_the_brute_force_bit_for_bit() {
        for n in [0, 1, 2, 3, 5, 17, 40, 333, 2000] {
            for (s, c) in clouds(n, 11 + n as u64).iter().enumerate() {
                let (fast, slow) = (diameter(c), diameter_brute_force(c));
                assert_eq!(
                    fast.to_bits(),
                    slow.to_bits(),
                    "n {n}, shape {s}: {fast} vs {slow}"
                );
            }
        }
        // The procedural templates (real meshes of a few thousand vertices).
        for c in Category::EPIC.iter().chain([&Category::Box]) {
            let t = Template::procedural(c).unwrap();
            let slow = diameter_brute_force(&t.mesh.vertices);
            assert_eq!(t.diameter.to_bits(), slow.to_bits(), "{}", c.name());
        }
        // Non-finite coordinates: NaN points are ignored, infinities as the brute force has it.
        let nan = [[0.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0], [3.0, 4.0, 0.0]];
        assert_eq!(diameter(&nan), diameter_brute_force(&nan));
        assert_eq!(diameter(&nan), 5.0);
        for pts in [
            vec![[0.0, 0.0, 0.0], [f32::INFINITY, 0.0, 0.0]],
            vec![[f32::INFINITY, 0.0, 0.0], [f32::INFINITY, 1.0, 0.0]],
            vec![
                [f32::INFINITY, 0.0, 0.0],
                [f32::NEG_INFINITY, 0.0, 0.0],
                [1.0, 2.0, 2.0],
            ],
            vec![
                [f32::INFINITY, 0.0, 0.0],
                [f32::INFINITY, 0.0, 0.0],
                [0.0, 0.0, 0.0],
            ],
            vec![
                [f32::INFINITY, 0.0, 0.0],
                [f32::INFINITY, 5.0, 0.0],
                [0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
        ] {
            let (fast, slow) = (diameter(&pts), diameter_brute_force(&pts));
            assert!(
                fast == slow || (fast.is_nan() && slow.is_nan()),
                "{pts:?}: {fast} vs {slow}"
            );
        }
    }

    #[test]
    fn diameter_equals_the_brute_force_on_many_small_clouds() {
        for seed in 0..60u64 {
            let n = 50 + (seed as usize * 37) % 400;
            for (s, c) in clouds(n, 1000 + seed).iter().enumerate() {
                let (fast, slow) = (diameter(c), diameter_brute_force(c));
                assert_eq!(fast.to_bits(), slow.to_bits(), "seed {seed}, shape {s}");
            }
        }
    }

    #[test]
    fn diameter_is_fast_at_a_quarter_million_vertices() {
        // Was O(V²): 171 s at 250k vertices. The sphere is the hard case for pruning (every
        // point is nearly as far from the centre as the diameter's ends).
        for (s, c) in clouds(250_000, 5).iter().enumerate().take(4) {
            let start = std::time::Instant::now();
            let d = diameter(c);
            let t = start.elapsed().as_secs_f64();
            println!(
                "diameter of 250k points, shape {s}: {d} in {:.1} ms",
                t * 1e3
            );
            assert!(d > 0.0);
            assert!(t < 3.0, "shape {s}: {t:.2} s");
        }
    }
}
