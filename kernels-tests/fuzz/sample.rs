//! Targets: EC-fit sample directories (`fit::sample::Sample::load`: `sample.json` and the
//! files it names — image, masks, object template or degrees-of-scale, hand mesh) and the fit
//! config JSON (`fit::FitConfig::from_json`).
//!
//! A sample input is an archive of the directory's files (see [`super::archive`]): a seed is
//! a small CPU-built sample written by `Sample::save`, plus variants with a degrees-of-scale
//! object and OBJ / PLY hand meshes; a mutation changes one file by its kind.

use super::mutate;
use super::object::check_template;
use super::{archive, first_line, unarchive, Ctx, Outcome, Rng, Target};
use hopgpu::fit::sample::{Camera, Contact, HandInit, ManoParams, Mask, Sample};
use hopgpu::fit::FitConfig;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::object::template::{Mesh, Region, PART_BOTTOM};
use hopgpu::object::{Category, Template};
use serde_json::{json, Value};

/// A tetrahedron-like closed box as the object (8 vertices, 12 faces).
pub fn small_template() -> Template {
    let v: Vec<[f32; 3]> = (0..8)
        .map(|i| {
            [
                if i & 1 == 0 { -0.04 } else { 0.04 },
                if i & 2 == 0 { 0.0 } else { 0.1 },
                if i & 4 == 0 { -0.04 } else { 0.04 },
            ]
        })
        .collect();
    let faces = vec![
        [0, 2, 3],
        [0, 3, 1],
        [4, 5, 7],
        [4, 7, 6],
        [0, 1, 5],
        [0, 5, 4],
        [2, 6, 7],
        [2, 7, 3],
        [0, 4, 6],
        [0, 6, 2],
        [1, 3, 7],
        [1, 7, 5],
    ];
    let n = v.len();
    let mesh = Mesh {
        vertices: v,
        faces,
        regions: vec![Region::Body; n],
        parts: vec![PART_BOTTOM; n],
    };
    Template::from_mesh(Category::Mug, "fuzz box".into(), mesh, None).expect("the seed template")
}

fn small_sample() -> Sample {
    let (w, h) = (12usize, 8usize);
    let mut object_mask = Mask::zeros(w, h);
    let mut hand_mask = Mask::zeros(w, h);
    for y in 2..6 {
        for x in 3..8 {
            object_mask.data[y * w + x] = 1.0;
        }
        hand_mask.data[y * w + 8] = 1.0;
    }
    let mut occlusion_mask = Mask::zeros(w, h);
    occlusion_mask.data[0] = 1.0;
    Sample {
        name: "fuzz".into(),
        image: Some(image::RgbImage::from_fn(24, 16, |x, y| {
            image::Rgb([x as u8 * 10, y as u8 * 15, 90])
        })),
        camera: Camera {
            fx: 30.0,
            fy: 30.0,
            cx: 12.0,
            cy: 8.0,
            width: 24,
            height: 16,
        },
        hand_mask,
        object_mask,
        occlusion_mask,
        side: Side::Right,
        hand: HandInit::Mano(ManoParams {
            global_orient: vec![0.1, 0.0, 0.0],
            hand_pose: vec![0.0; 45],
            betas: vec![0.0; 10],
            transl: vec![0.0, 0.0, 0.5],
            flat_hand_mean: true,
        }),
        object: small_template(),
        contacts: vec![
            Contact {
                hand_vertex: 100,
                face: 2,
                bary: [0.2, 0.3],
            },
            Contact {
                hand_vertex: 3105,
                face: 11,
                bary: [1.0, 0.0],
            },
        ],
        pose_priors: vec![[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]],
        dense_to_sparse: None,
    }
}

fn read_dir_files(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("reading the seed sample")
        .filter_map(|e| e.ok())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).expect("reading a seed file"),
            )
        })
        .collect();
    files.sort();
    files
}

fn set_json(files: &mut [(String, Vec<u8>)], f: impl FnOnce(&mut Value)) {
    if let Some(j) = files.iter_mut().find(|f| f.0 == "sample.json") {
        let mut v: Value = serde_json::from_slice(&j.1).expect("the seed sample.json");
        f(&mut v);
        j.1 = serde_json::to_vec_pretty(&v).expect("JSON");
    }
}

fn sample_seeds() -> Vec<Vec<u8>> {
    let ctx = Ctx::new("sample-seeds");
    let dir = ctx.dir().join("seed");
    small_sample().save(&dir).expect("saving the seed sample");
    let base = read_dir_files(&dir);
    let mut seeds = vec![archive(&base)];

    // The procedural mug scaled by a degrees-of-scale file.
    let mut dos = base.clone();
    dos.retain(|f| f.0 != "object.obj");
    dos.push((
        "scale.json".into(),
        br#"{"diameter": 0.08, "longest_side": 0.1}"#.to_vec(),
    ));
    set_json(&mut dos, |v| {
        v["object"] = json!({"category": "mug", "degrees_of_scale": "scale.json"});
    });
    seeds.push(archive(&dos));

    // Hand meshes: OBJ and ASCII PLY of the synthetic left hand's template.
    let hand = synthetic_hand(Side::Left);
    let mut obj = String::from("# hand\n");
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        hand.v_template.len() / 3
    );
    for v in hand.v_template.chunks_exact(3) {
        obj.push_str(&format!("v {} {} {}\n", v[0], v[1], v[2] + 0.5));
        ply.push_str(&format!("{} {} {}\n", v[0], v[1], v[2] + 0.5));
    }
    for (name, text) in [("hand.obj", obj), ("hand.ply", ply)] {
        let mut m = base.clone();
        m.push((name.into(), text.into_bytes()));
        set_json(&mut m, |v| {
            v["hand"] = json!({"side": "left", "mesh": name});
        });
        seeds.push(archive(&m));
    }
    seeds
}

const SAMPLE_WORDS: [&str; 31] = [
    "image",
    "camera",
    "fx",
    "fy",
    "cx",
    "cy",
    "width",
    "height",
    "masks",
    "hand",
    "object",
    "occlusion",
    "side",
    "mano",
    "mesh",
    "global_orient",
    "hand_pose",
    "betas",
    "transl",
    "flat_hand_mean",
    "category",
    "degrees_of_scale",
    "template",
    "contacts",
    "hand_vertex",
    "face",
    "bary",
    "pose_priors",
    "diameter",
    "longest_side",
    "hand.ply",
];

const MESH_LINES: [&str; 12] = [
    "v 1e30 0 0",
    "v 3.4e38 0 0",
    "v nan 0 0",
    "v 1 2",
    "f 1 2 3",
    "element vertex 778",
    "element vertex 99999999999",
    "element vertex 0",
    "format binary_little_endian 1.0",
    "end_header",
    "mtllib /dev/zero",
    "v 0.1 0.2 0.3 1e-38",
];

fn by_name(name: &str, rng: &mut Rng, data: &[u8], donors: &[Vec<u8>]) -> Vec<u8> {
    if name.ends_with(".json") {
        mutate::json_mutate(rng, data, donors, &SAMPLE_WORDS)
    } else if name.ends_with(".png") {
        mutate::picture(rng, data, donors)
    } else {
        mutate::text(rng, data, donors, &MESH_LINES)
    }
}

fn sample_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    // sample.json is where most of the structure is: mutate it most often.
    if rng.one_in(2) {
        if let Some(mut files) = unarchive(data) {
            if let Some(i) = files.iter().position(|f| f.0 == "sample.json") {
                let donors: Vec<Vec<u8>> = others
                    .iter()
                    .filter_map(|o| unarchive(o))
                    .filter_map(|fs| fs.into_iter().find(|f| f.0 == "sample.json").map(|f| f.1))
                    .collect();
                files[i].1 = by_name("sample.json", rng, &files[i].1, &donors);
                return archive(&files);
            }
        }
    }
    mutate::archive_mutate(rng, data, others, by_name)
}

fn string_values(v: &Value, out: &mut Vec<String>) {
    match v {
        Value::String(s) if !s.is_empty() => out.push(s.clone()),
        Value::Array(a) => a.iter().for_each(|x| string_values(x, out)),
        Value::Object(o) => o.values().for_each(|x| string_values(x, out)),
        _ => {}
    }
}

fn sample_run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let Some(files) = unarchive(input) else {
        return Outcome::Rejected("not an archive".into());
    };
    let dir = ctx.case_dir(&files);
    match Sample::load(&dir) {
        Ok(s) => {
            if let Err(e) = s.validate() {
                return Outcome::Bug(format!("a loaded sample does not validate: {e}"));
            }
            let o = check_template(&s.object);
            if o != Outcome::Accepted {
                return o;
            }
            let c = s.camera;
            if ![c.fx, c.fy, c.cx, c.cy].iter().all(|v| v.is_finite()) {
                return Outcome::Bug(format!("camera {c:?}"));
            }
            if s.object_contact_points().iter().any(|v| !v.is_finite()) {
                return Outcome::Bug("non-finite contact point".into());
            }
            if let HandInit::Mesh(v) = &s.hand {
                if v.vertices.iter().any(|x| !x.is_finite()) {
                    return Outcome::Bug("non-finite hand mesh".into());
                }
            }
            Outcome::Accepted
        }
        Err(e) => {
            let msg = e.to_string();
            // The error names the sample directory, or a file sample.json names.
            let mut names = vec![dir.display().to_string()];
            if let Some(j) = files.iter().find(|f| f.0 == "sample.json") {
                if let Ok(v) = serde_json::from_slice::<Value>(&j.1) {
                    string_values(&v, &mut names);
                }
            }
            if names.iter().any(|n| msg.contains(n.as_str())) {
                Outcome::Rejected(msg)
            } else {
                Outcome::Bug(format!(
                    "the error names neither the sample nor a file it names: {}",
                    first_line(&msg)
                ))
            }
        }
    }
}

pub static SAMPLE: Target = Target {
    name: "sample",
    about: "EC-fit sample directories: fit::sample::Sample::load (sample.json, image, masks, OBJ template or degrees-of-scale, OBJ/PLY hand mesh)",
    seeds: sample_seeds,
    mutate: sample_mutate,
    run: sample_run,
    max_len: 1 << 18,
    alloc_limit: 3 << 30,
    test_iterations: 2500,
};

// ------------------------------------------------------------------------------------------

fn fit_config_seeds() -> Vec<Vec<u8>> {
    vec![
        serde_json::to_vec_pretty(&FitConfig::default()).expect("JSON"),
        br#"{"initialisations": 4, "render_size": 20, "sdf_pitch": 0.006}"#.to_vec(),
        b"{}".to_vec(),
    ]
}

fn fit_config_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    let words = [
        "stage1",
        "stage2",
        "stage3",
        "steps",
        "lr_rotation",
        "weights",
        "contact",
        "initialisations",
        "seed",
        "render_size",
        "sigma",
        "faces_per_pixel",
        "sdf_pitch",
        "adam_betas",
        "adam_eps",
        "window_margin",
    ];
    mutate::json_mutate(rng, data, others, &words)
}

fn fit_config_run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let p = ctx.file("fuzz-fit.json", input);
    match FitConfig::from_json(&p) {
        Ok(c) => {
            let w = c.weights;
            let mut floats = vec![
                c.window_margin,
                c.sigma,
                c.sdf_pitch,
                c.adam_betas[0],
                c.adam_betas[1],
                c.adam_eps,
                w.contact,
                w.object_mask,
                w.object_centroid,
                w.object_penetration,
                w.scale,
                w.hand_mask,
                w.hand_centroid,
                w.hand_penetration,
                w.hand_regulariser,
                w.hand_contact,
            ];
            for s in [c.stage1, c.stage2, c.stage3] {
                floats.extend([s.lr_rotation, s.lr_translation, s.lr_scale]);
            }
            if floats.iter().any(|v| !v.is_finite()) {
                return Outcome::Bug(format!("accepted a non-finite setting: {c:?}"));
            }
            Outcome::Accepted
        }
        Err(e) => super::rejected_naming(&e, "fuzz-fit.json"),
    }
}

pub static FIT_CONFIG: Target = Target {
    name: "fit_config",
    about: "the EC-fit config JSON: fit::FitConfig::from_json",
    seeds: fit_config_seeds,
    mutate: fit_config_mutate,
    run: fit_config_run,
    max_len: 1 << 16,
    alloc_limit: 64 << 20,
    test_iterations: 5000,
};
