//! Target: published EC-fit's input folders (`fit::ecfit::load`): the frame, the three masks,
//! WiLoR's PLY hand and `wilor_output.pkl`, `object.obj` and `corresponding_contacts.json`.
//!
//! An input is an archive of the folder's files (see [`super::archive`]). The seed is a small
//! right-hand folder built here: tiny masks, the synthetic hand posed by the `pickles/`
//! fixture's WiLoR parameters as a binary PLY, the fuzz box as the object and contacts on it;
//! a mutation changes one file by its kind (the pickle and PLY bytewise, the JSON by its
//! structure, the pictures as pictures).

use super::mutate;
use super::sample::small_template;
use super::{archive, first_line, unarchive, Ctx, Outcome, Rng, Target};
use hopgpu::fit::ecfit;
use hopgpu::hand::{forward_cpu, synthetic_hand, HandPose, Side};
use hopgpu::object::Category;

fn png(w: u32, h: u32, on: impl Fn(u32, u32) -> bool) -> Vec<u8> {
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb(if on(x, y) { [255, 200, 255] } else { [0, 0, 0] })
    });
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .expect("encoding a seed PNG");
    out.into_inner()
}

/// A binary little-endian PLY as trimesh writes WiLoR's `{side}_hand_posed_mesh.ply`.
pub fn ply(v: &[f32], f: &[[u32; 3]]) -> Vec<u8> {
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\n\
         property float y\nproperty float z\nelement face {}\n\
         property list uchar int vertex_indices\nend_header\n",
        v.len() / 3,
        f.len()
    )
    .into_bytes();
    v.iter().for_each(|x| b.extend(x.to_le_bytes()));
    for t in f {
        b.push(3);
        t.iter().for_each(|i| b.extend((*i as i32).to_le_bytes()));
    }
    b
}

fn seeds() -> Vec<Vec<u8>> {
    let pkl = include_bytes!("../pickles/wilor_output.pkl").to_vec();
    let w = hopgpu::fit::wilor_output::WilorOutput::from_pickle(
        &hopgpu::io::pickle::Pickle::parse("seed.pkl", &pkl, &Default::default())
            .expect("the fixture pickle"),
    )
    .expect("the fixture's WiLoR output");
    let m = w
        .right
        .as_ref()
        .expect("a right hand")
        .mano_params(Side::Right);
    let model = synthetic_hand(Side::Right);
    let hand = forward_cpu(
        &model,
        HandPose::AxisAngle,
        true,
        &m.betas,
        &m.global_orient,
        &m.hand_pose,
        [m.transl[0], m.transl[1], m.transl[2]],
    );
    let hv: Vec<f32> = hand.vertices.iter().map(|&x| x as f32).collect();
    let t = small_template();
    let mut obj = String::new();
    for v in &t.mesh.vertices {
        obj += &format!("v {} {} {}\n", v[0], v[1], v[2]);
    }
    for f in &t.mesh.faces {
        obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    let contacts = br#"{"data": [
        {"name": "humanShapeA", "contactPoints": ["v 744", "v 2973"]},
        {"name": "objShapeA", "contactPoints": ["f 1 0.2 0.3 0.5", "f 5 0.1 0.1 0.8"]},
        {"name": "humanShapeB", "contactPoints": ["v 100"]},
        {"name": "objShapeB", "contactPoints": ["v 3"]}]}"#;
    let files = vec![
        (
            "frame_0000000001.png".to_string(),
            png(19, 11, |x, _| x % 3 == 0),
        ),
        ("hand_mask.png".into(), png(21, 12, |x, y| x < 12 && y > 3)),
        ("object_mask.png".into(), png(21, 12, |x, y| x > 9 && y < 8)),
        ("occ_obj_mask.png".into(), png(21, 12, |x, _| x == 15)),
        ("right_hand_posed_mesh.ply".into(), ply(&hv, &model.faces)),
        ("wilor_output.pkl".into(), pkl),
        ("object.obj".into(), obj.into_bytes()),
        ("corresponding_contacts.json".into(), contacts.to_vec()),
    ];
    vec![archive(&files)]
}

const WORDS: [&str; 8] = [
    "data",
    "name",
    "contactPoints",
    "humanShapeA",
    "objShapeA",
    "v 3105",
    "f 11 1 0 0",
    "e 1 2 0.5",
];

fn by_name(name: &str, rng: &mut Rng, data: &[u8], donors: &[Vec<u8>]) -> Vec<u8> {
    if name.ends_with(".json") {
        mutate::json_mutate(rng, data, donors, &WORDS)
    } else if name.ends_with(".png") || name.ends_with(".jpg") {
        mutate::picture(rng, data, donors)
    } else if name.ends_with(".obj") {
        mutate::text(rng, data, donors, &["v 1e30 0 0", "f 1 2 3", "v nan 0 0"])
    } else {
        mutate::bytes(rng, data, donors)
    }
}

fn mutate_folder(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    mutate::archive_mutate(rng, data, others, by_name)
}

fn run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let Some(files) = unarchive(input) else {
        return Outcome::Rejected("not an archive".into());
    };
    let dir = ctx.case_dir(&files);
    match ecfit::load(&dir, Some(Category::Mug)) {
        Ok(f) => {
            let s = &f.sample;
            if let Err(e) = s.validate() {
                return Outcome::Bug(format!("a loaded folder does not validate: {e}"));
            }
            let c = s.camera;
            if ![c.fx, c.fy, c.cx, c.cy].iter().all(|v| v.is_finite()) {
                return Outcome::Bug(format!("camera {c:?}"));
            }
            for (n, m) in [
                ("hand", &s.hand_mask),
                ("object", &s.object_mask),
                ("occlusion", &s.occlusion_mask),
            ] {
                if (m.width, m.height) != (c.width, c.height)
                    || m.data.iter().any(|v| !(0.0..=1.0).contains(v))
                {
                    return Outcome::Bug(format!(
                        "{n} mask not a [0, 1] image of the camera's size"
                    ));
                }
            }
            Outcome::Accepted
        }
        Err(e) => {
            let msg = e.to_string();
            if msg.contains(&dir.display().to_string()) {
                Outcome::Rejected(msg)
            } else {
                Outcome::Bug(format!(
                    "the error names neither the folder nor a file in it: {}",
                    first_line(&msg)
                ))
            }
        }
    }
}

pub static ECFIT_FOLDER: Target = Target {
    name: "ecfit_folder",
    about: "published EC-fit input folders: fit::ecfit::load (frame, masks, PLY, wilor_output.pkl, object.obj, PICO contacts)",
    seeds,
    mutate: mutate_folder,
    run,
    max_len: 1 << 18,
    alloc_limit: 3 << 30,
    test_iterations: 400,
};
