//! Templates with their metadata, and the pool HOPformer's class head indexes.

use super::procedural::{closed_surface_report, template_mesh};
use super::template::{Articulation, Category, Mesh, PART_BOTTOM, PART_TOP};
use crate::error::{Error, Result};

/// Keypoints per part (farthest-point sampling on the part's vertices).
pub const KEYPOINTS_PER_PART: usize = 16;

/// A template and its metadata.
#[derive(Clone, Debug)]
pub struct Template {
    pub category: Category,
    /// Where it came from: `procedural <name>` or the OBJ path.
    pub source: String,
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

/// Largest distance between two vertices (exact, O(V²) — templates have a few thousand).
pub fn diameter(v: &[[f32; 3]]) -> f32 {
    let mut best = 0.0f64;
    for i in 0..v.len() {
        for j in i + 1..v.len() {
            let d: f64 = (0..3)
                .map(|k| (v[i][k] as f64 - v[j][k] as f64).powi(2))
                .sum();
            best = best.max(d);
        }
    }
    best.sqrt() as f32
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
