//! Degrees-of-scale: the per-category dimensions the paper's VLM prompts return (same JSON
//! objects), how they are measured on a template, and the non-uniform scaling that makes a
//! template match them — body and handle scaled separately.
//!
//! | category | keys | measured as |
//! | --- | --- | --- |
//! | bottle, can, cup, mug | `diameter`, `longest_side` | body diameter; height |
//! | bowl | `diameter`, `longest_side` (= depth) | body diameter; height |
//! | pan, saucepan | `diameter` (without the handle), `longest_side` (with it) | body diameter; extent along x |
//! | glass | `diameter_top`, `diameter_bottom`, `longest_side` | body diameter in the top / bottom 5 % of the height; height |
//! | plate | `diameter` | body diameter (thickness kept) |
//!
//! Body diameter = twice the largest distance of a body vertex from the y axis.

use super::pool::Template;
use super::template::{Category, Region};
use crate::error::{Error, Result};

/// Largest plausible dimension: anything above is a unit mistake or a bad estimate.
pub const MAX_DIMENSION_M: f32 = 2.0;
/// A glass's top and bottom diameters are measured in these fractions of its height.
const GLASS_BAND: f32 = 0.05;

/// Smallest plausible dimension (1 mm): below, a template would be scaled to (almost)
/// nothing — 1e-300 even becomes 0 as f32.
pub const MIN_DIMENSION_M: f32 = 1e-3;

/// Target dimensions in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DegreesOfScale {
    /// `{"diameter", "longest_side"}`.
    DiameterLength {
        /// Body diameter (without a handle).
        diameter: f32,
        /// Height, or the extent along x with the handle (pan, saucepan).
        longest_side: f32,
    },
    /// `{"diameter_top", "diameter_bottom", "longest_side"}` (glass).
    Glass {
        /// Body diameter in the top 5 % of the height.
        diameter_top: f32,
        /// Body diameter in the bottom 5 % of the height.
        diameter_bottom: f32,
        /// Height.
        longest_side: f32,
    },
    /// `{"diameter"}` (plate).
    Diameter {
        /// Body diameter (the thickness is kept).
        diameter: f32,
    },
}

/// The keys a category's JSON must hold, or `None` when it has no degrees-of-scale.
pub fn keys_of(category: &Category) -> Option<&'static [&'static str]> {
    match category {
        Category::Glass => Some(&["diameter_top", "diameter_bottom", "longest_side"]),
        Category::Plate => Some(&["diameter"]),
        Category::Bottle
        | Category::Can
        | Category::Cup
        | Category::Mug
        | Category::Bowl
        | Category::Pan
        | Category::Saucepan => Some(&["diameter", "longest_side"]),
        _ => None,
    }
}

impl DegreesOfScale {
    /// Parses the VLM's JSON object for `category`; missing, unknown, non-numeric,
    /// non-positive or implausible (over 2 m, under 1 mm) values are errors naming the key.
    pub fn from_json(category: &Category, json: &str) -> Result<DegreesOfScale> {
        let keys = keys_of(category).ok_or_else(|| {
            Error::Invalid(format!(
                "category `{}` has no degrees-of-scale",
                category.name()
            ))
        })?;
        let v: serde_json::Value = serde_json::from_str(json)
            .map_err(|e| Error::format("degrees-of-scale JSON", e.to_string()))?;
        let obj = v
            .as_object()
            .ok_or_else(|| Error::format("degrees-of-scale JSON", "expected an object"))?;
        let mut problems = Vec::new();
        for k in obj.keys() {
            if !keys.contains(&k.as_str()) {
                problems.push(format!(
                    "unexpected key `{k}` for {} (expected {keys:?})",
                    category.name()
                ));
            }
        }
        let mut vals = Vec::new();
        for &k in keys {
            match obj.get(k).map(|x| x.as_f64()) {
                None => problems.push(format!("missing key `{k}`")),
                Some(None) => problems.push(format!("`{k}` is not a number")),
                Some(Some(x)) if x <= 0.0 || !x.is_finite() => {
                    problems.push(format!("`{k}` = {x} must be positive (metres)"))
                }
                Some(Some(x)) if x > MAX_DIMENSION_M as f64 => problems.push(format!(
                    "`{k}` = {x} m is implausible (over {MAX_DIMENSION_M} m)"
                )),
                Some(Some(x)) if x < MIN_DIMENSION_M as f64 => problems.push(format!(
                    "`{k}` = {x} m is implausible (under {MIN_DIMENSION_M} m)"
                )),
                Some(Some(x)) => vals.push(x as f32),
            }
        }
        if !problems.is_empty() {
            return Err(Error::Invalid(format!(
                "degrees-of-scale for {}: {}",
                category.name(),
                problems.join("; ")
            )));
        }
        Ok(match keys.len() {
            3 => DegreesOfScale::Glass {
                diameter_top: vals[0],
                diameter_bottom: vals[1],
                longest_side: vals[2],
            },
            1 => DegreesOfScale::Diameter { diameter: vals[0] },
            _ => DegreesOfScale::DiameterLength {
                diameter: vals[0],
                longest_side: vals[1],
            },
        })
    }

    /// The same JSON object.
    pub fn to_json(&self) -> String {
        match self {
            DegreesOfScale::DiameterLength { diameter, longest_side } => format!("{{\"diameter\": {diameter}, \"longest_side\": {longest_side}}}"),
            DegreesOfScale::Glass { diameter_top, diameter_bottom, longest_side } => format!("{{\"diameter_top\": {diameter_top}, \"diameter_bottom\": {diameter_bottom}, \"longest_side\": {longest_side}}}"),
            DegreesOfScale::Diameter { diameter } => format!("{{\"diameter\": {diameter}}}"),
        }
    }
}

fn radial(v: &[f32; 3]) -> f32 {
    (v[0] * v[0] + v[2] * v[2]).sqrt()
}

fn body_diameter(t: &Template, filter: impl Fn(&[f32; 3]) -> bool) -> f32 {
    2.0 * t
        .mesh
        .vertices
        .iter()
        .zip(&t.mesh.regions)
        .filter(|(v, r)| **r == Region::Body && filter(v))
        .map(|(v, _)| radial(v))
        .fold(0.0, f32::max)
}

fn y_range(t: &Template) -> (f32, f32) {
    t.mesh
        .vertices
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v[1]), hi.max(v[1]))
        })
}

/// Measures a template's degrees-of-scale (the definitions in the module docs).
pub fn measure(t: &Template) -> Result<DegreesOfScale> {
    let (lo, hi) = y_range(t);
    let height = hi - lo;
    Ok(match &t.category {
        Category::Glass => {
            let band = GLASS_BAND * height;
            DegreesOfScale::Glass {
                diameter_top: body_diameter(t, |v| v[1] >= hi - band),
                diameter_bottom: body_diameter(t, |v| v[1] <= lo + band),
                longest_side: height,
            }
        }
        Category::Plate => DegreesOfScale::Diameter {
            diameter: body_diameter(t, |_| true),
        },
        Category::Pan | Category::Saucepan => {
            let (xlo, xhi) = t
                .mesh
                .vertices
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), v| {
                    (a.min(v[0]), b.max(v[0]))
                });
            DegreesOfScale::DiameterLength {
                diameter: body_diameter(t, |_| true),
                longest_side: xhi - xlo,
            }
        }
        c if keys_of(c).is_some() => DegreesOfScale::DiameterLength {
            diameter: body_diameter(t, |_| true),
            longest_side: height,
        },
        c => {
            return Err(Error::Invalid(format!(
                "category `{}` has no degrees-of-scale",
                c.name()
            )))
        }
    })
}

/// A copy of `t` scaled non-uniformly to `target` (the variant must fit the category):
/// * height-type categories: the body's radius by diameter ratio, heights by the height ratio;
///   a handle keeps its shape, is stretched in y with the body and moved out with the rim;
/// * glass: the radius factor is the bottom ratio in the bottom 5 % of the height, the top
///   ratio in the top 5 %, and varies linearly in between;
/// * pan, saucepan: the body uniformly by the diameter ratio; the handle moves with the rim
///   and is stretched along x so that the overall length is `longest_side`;
/// * plate: the radius by the diameter ratio, thickness unchanged.
pub fn scale_to(t: &Template, target: &DegreesOfScale) -> Result<Template> {
    let now = measure(t)?;
    let mismatch = || {
        Error::Invalid(format!(
            "degrees-of-scale {target:?} do not fit category `{}`",
            t.category.name()
        ))
    };
    let mut out = t.clone();
    let (lo, hi) = y_range(t);
    let verts = &mut out.mesh.vertices;
    let regions = &t.mesh.regions;
    match (&t.category, now, *target) {
        (
            Category::Pan | Category::Saucepan,
            DegreesOfScale::DiameterLength { diameter: d0, .. },
            DegreesOfScale::DiameterLength {
                diameter: d1,
                longest_side: l1,
            },
        ) => {
            let s = d1 / d0;
            // The handle's attachment (its smallest x) follows the rim; its tip lands where the
            // overall length asks: far body edge at −r·s.
            let r1 = d1 / 2.0;
            let handle_x: Vec<f32> = t
                .mesh
                .vertices
                .iter()
                .zip(regions)
                .filter(|(_, r)| **r == Region::Handle)
                .map(|(v, _)| v[0])
                .collect();
            let (a0, tip0) = handle_x
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                });
            let a1 = a0 * s;
            let tip1 = l1 - r1;
            if !handle_x.is_empty() && tip1 <= a1 {
                return Err(Error::Invalid(format!(
                    "longest_side {l1} m leaves no room for the handle beyond the {d1} m body"
                )));
            }
            let stretch = if handle_x.is_empty() {
                1.0
            } else {
                (tip1 - a1) / (tip0 - a0)
            };
            for (v, r) in verts.iter_mut().zip(regions) {
                if *r == Region::Handle {
                    *v = [a1 + (v[0] - a0) * stretch, v[1] * s, v[2] * s];
                } else {
                    *v = [v[0] * s, v[1] * s, v[2] * s];
                }
            }
        }
        (
            Category::Glass,
            DegreesOfScale::Glass {
                diameter_top: t0,
                diameter_bottom: b0,
                longest_side: h0,
            },
            DegreesOfScale::Glass {
                diameter_top: t1,
                diameter_bottom: b1,
                longest_side: h1,
            },
        ) => {
            let (st, sb, sy) = (t1 / t0, b1 / b0, h1 / h0);
            for v in verts.iter_mut() {
                // Constant in the measuring bands, so that they measure the targets exactly
                // whatever the ratio (found by fuzzing: a linear ramp over the whole height
                // put a 15:1 glass's top 18 % off); linear between them.
                let u = (v[1] - lo) / (hi - lo);
                let u = ((u - GLASS_BAND) / (1.0 - 2.0 * GLASS_BAND)).clamp(0.0, 1.0);
                let sr = sb + (st - sb) * u;
                *v = [v[0] * sr, lo + (v[1] - lo) * sy, v[2] * sr];
            }
        }
        (
            Category::Plate,
            DegreesOfScale::Diameter { diameter: d0 },
            DegreesOfScale::Diameter { diameter: d1 },
        ) => {
            let s = d1 / d0;
            for v in verts.iter_mut() {
                *v = [v[0] * s, v[1], v[2] * s];
            }
        }
        (
            _,
            DegreesOfScale::DiameterLength {
                diameter: d0,
                longest_side: h0,
            },
            DegreesOfScale::DiameterLength {
                diameter: d1,
                longest_side: h1,
            },
        ) => {
            let (sr, sy) = (d1 / d0, h1 / h0);
            let shift = (d1 - d0) / 2.0;
            for (v, r) in verts.iter_mut().zip(regions) {
                if *r == Region::Handle {
                    *v = [v[0] + shift, lo + (v[1] - lo) * sy, v[2]];
                } else {
                    *v = [v[0] * sr, lo + (v[1] - lo) * sy, v[2] * sr];
                }
            }
        }
        _ => return Err(mismatch()),
    }
    let rebuilt = Template::from_mesh(
        out.category.clone(),
        format!("{} scaled to {}", t.source, target.to_json()),
        out.mesh,
        out.articulation,
    )?;
    Ok(rebuilt)
}
