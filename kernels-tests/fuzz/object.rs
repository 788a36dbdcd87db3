//! Targets: OBJ text (`object::load::check_obj_text`), OBJ templates (`object::load::load_obj`
//! from a file) and degrees-of-scale JSON (`object::scale::DegreesOfScale::from_json`, then
//! `scale_to` on the procedural template).

use std::collections::HashMap;

use super::mutate;
use super::{rejected_naming, Ctx, Outcome, Rng, Target};
use hopgpu::object::load::{check_obj_text, load_obj};
use hopgpu::object::scale::{measure, scale_to, DegreesOfScale};

fn dims(d: &DegreesOfScale) -> Vec<f32> {
    match *d {
        DegreesOfScale::DiameterLength {
            diameter,
            longest_side,
        } => vec![diameter, longest_side],
        DegreesOfScale::Glass {
            diameter_top,
            diameter_bottom,
            longest_side,
        } => vec![diameter_top, diameter_bottom, longest_side],
        DegreesOfScale::Diameter { diameter } => vec![diameter],
    }
}
use hopgpu::object::{Category, Template};

/// Coordinates a template may hold (metres), as the OBJ loader promises.
const MAX_COORD_M: f32 = 1e4;

const CUBE: &str = "\
# a unit cube in two groups
mtllib cube.mtl
o body
v -0.05 0 -0.05
v 0.05 0 -0.05
v 0.05 0.1 -0.05
v -0.05 0.1 -0.05
v -0.05 0 0.05
v 0.05 0 0.05
v 0.05 0.1 0.05
v -0.05 0.1 0.05
vt 0 0
vt 1 0
vt 1 1
vn 0 0 1
usemtl red
s off
f 1/1/1 4/2/1 3/3/1 2/1/1
f 5 6 7 8
f 1 2 6 5
f 2//1 3//1 7//1 6//1
g handle
f 3 4 8
f -1 -2 -5
f 1 5 8 4
";

const TETRA: &str =
    "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

const OBJ_LINES: [&str; 26] = [
    "mtllib /dev/zero",
    "mtllib ../../../../etc/hostname",
    "usemtl red",
    "v 1e30 0 0",
    "v 3.4e38 3.4e38 3.4e38",
    "v 0.1 0.2 0.3 1e-38",
    "v 0.1 0.2 0.3 0",
    "v 1 2 3 0.5 0.5 0.5",
    "v 1 2 3 4 5",
    "v nan 0 0",
    "vt 0.5 0.5",
    "vn 0 1 0",
    "f 1 2 3",
    "f -1 -2 -3",
    "f 1/1 2/2 3/3",
    "f 1/9/9 2/9/9 3/9/9",
    "f 1/-9 2/-9 3/-9",
    "f 1//-9 2//-9 3//-9",
    "f 1/0/0 2/0/0 3/0/0",
    "f 1 2",
    "l 1 2",
    "p 1",
    "o handle",
    "g",
    "s 1",
    "f 1 1 1",
];

fn obj_seeds() -> Vec<Vec<u8>> {
    vec![CUBE.as_bytes().to_vec(), TETRA.as_bytes().to_vec()]
}

fn obj_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    mutate::text(rng, data, others, &OBJ_LINES)
}

fn obj_text_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(input) else {
        return Outcome::Rejected("not UTF-8".into());
    };
    match check_obj_text("fuzz.obj", text) {
        Ok(()) => Outcome::Accepted,
        Err(e) => {
            let o = rejected_naming(&e, "fuzz.obj");
            if matches!(o, Outcome::Rejected(_)) && !e.to_string().contains("line ") {
                return Outcome::Bug(format!("the error names no line: {e}"));
            }
            o
        }
    }
}

pub static OBJ_TEXT: Target = Target {
    name: "obj_text",
    about: "OBJ text checks: object::load::check_obj_text",
    seeds: obj_seeds,
    mutate: obj_mutate,
    run: obj_text_run,
    max_len: 1 << 15,
    alloc_limit: 64 << 20,
    test_iterations: 60000,
};

/// Checks a template the loaders returned: finite, plausible vertices, faces inside, a
/// finite diameter.
pub fn check_template(t: &Template) -> Outcome {
    let n = t.mesh.vertices.len();
    if let Some((i, v)) = t
        .mesh
        .vertices
        .iter()
        .enumerate()
        .find(|(_, v)| v.iter().any(|x| !x.is_finite() || x.abs() > MAX_COORD_M))
    {
        return Outcome::Bug(format!("template vertex {i} is {v:?}"));
    }
    if t.mesh.faces.iter().flatten().any(|&f| f as usize >= n) {
        return Outcome::Bug("a face refers past the vertices".into());
    }
    if !(t.diameter.is_finite() && t.diameter >= 0.0) {
        return Outcome::Bug(format!("diameter {}", t.diameter));
    }
    Outcome::Accepted
}

fn obj_load_run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let p = ctx.file("fuzz.obj", input);
    match load_obj(&p, Category::Mug) {
        Ok(t) => check_template(&t),
        Err(e) => rejected_naming(&e, "fuzz.obj"),
    }
}

pub static OBJ_LOAD: Target = Target {
    name: "obj_load",
    about: "OBJ templates: object::load::load_obj on a file (tobj, metadata, checks)",
    seeds: obj_seeds,
    mutate: obj_mutate,
    run: obj_load_run,
    max_len: 1 << 15,
    alloc_limit: 64 << 20,
    test_iterations: 6000,
};

// ------------------------------------------------------------------------------------------

fn dos_seeds() -> Vec<Vec<u8>> {
    [
        "mug\n{\"diameter\": 0.08, \"longest_side\": 0.1}",
        "glass\n{\"diameter_top\": 0.07, \"diameter_bottom\": 0.05, \"longest_side\": 0.12}",
        "plate\n{\"diameter\": 0.25}",
        "pan\n{\"diameter\": 0.24, \"longest_side\": 0.45}",
        "saucepan\n{\"diameter\": 0.16, \"longest_side\": 0.35}",
        "bottle\n{\"diameter\": 0.07, \"longest_side\": 0.25}",
        "bowl\n{\"diameter\": 0.15, \"longest_side\": 0.07}",
    ]
    .iter()
    .map(|s| s.as_bytes().to_vec())
    .collect()
}

fn dos_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    let Some(nl) = data.iter().position(|&c| c == b'\n') else {
        return mutate::text(rng, data, others, &[]);
    };
    let (head, json) = (&data[..=nl], &data[nl + 1..]);
    if rng.one_in(8) {
        let cats = [
            "mug", "glass", "plate", "pan", "saucepan", "bottle", "bowl", "can", "cup", "box",
            "custom",
        ];
        let mut out = format!("{}\n", rng.pick(&cats)).into_bytes();
        out.extend_from_slice(json);
        return out;
    }
    let words = [
        "diameter",
        "longest_side",
        "diameter_top",
        "diameter_bottom",
    ];
    let donors: Vec<Vec<u8>> = others
        .iter()
        .filter_map(|o| {
            o.iter()
                .position(|&c| c == b'\n')
                .map(|i| o[i + 1..].to_vec())
        })
        .collect();
    let mut out = head.to_vec();
    out.extend(mutate::json_mutate(rng, json, &donors, &words));
    out
}

fn dos_run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(input) else {
        return Outcome::Rejected("not UTF-8".into());
    };
    let (cat, json) = text.split_once('\n').unwrap_or((text, ""));
    let category = Category::from_name(cat.trim());
    let dos = match DegreesOfScale::from_json(&category, json) {
        Ok(d) => d,
        Err(e) => return Outcome::Rejected(e.to_string()),
    };
    let cache: &mut HashMap<String, Option<Template>> = ctx.state(HashMap::new);
    let template = cache
        .entry(category.name().to_string())
        .or_insert_with(|| Template::procedural(&category).ok());
    let Some(template) = template.as_ref() else {
        return Outcome::Rejected("no procedural template".into());
    };
    match scale_to(template, &dos) {
        Ok(t) => {
            let o = check_template(&t);
            if o != Outcome::Accepted {
                return o;
            }
            // The scaled template measures what was asked, within 1 %.
            let got = match measure(&t) {
                Ok(m) => m,
                Err(e) => return Outcome::Bug(format!("scaled to {dos:?}, not measurable: {e}")),
            };
            let (a, b) = (dims(&got), dims(&dos));
            let off = |(g, w): (&f32, &f32)| (g - w).abs() > 0.01 * w || !g.is_finite();
            if a.len() != b.len() || a.iter().zip(&b).any(off) {
                return Outcome::Bug(format!("scaled to {dos:?}, measures {got:?}"));
            }
            Outcome::Accepted
        }
        Err(e) => Outcome::Rejected(e.to_string()),
    }
}

pub static DEGREES_OF_SCALE: Target = Target {
    name: "degrees_of_scale",
    about: "degrees-of-scale JSON: object::scale::DegreesOfScale::from_json (input: category line, then JSON), then scale_to",
    seeds: dos_seeds,
    mutate: dos_mutate,
    run: dos_run,
    max_len: 1 << 14,
    alloc_limit: 64 << 20,
    test_iterations: 15000,
};
