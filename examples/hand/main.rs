//! `hand`: poses a MANO hand on the GPU and writes it as OBJ (778-vertex and dense 3106-vertex
//! meshes) and as a PNG render. Uses the synthetic stand-in hand unless `--mano FILE` is given.

use std::path::PathBuf;
use std::process::ExitCode;

use hopgpu::hand::dense::DenseHand;
use hopgpu::hand::synthetic::flexion_axes;
use hopgpu::hand::{model_or_synthetic, HandPose, ManoInputs, ManoLayer, ManoModel, Side};
use hopgpu::io::obj::write_obj;
use hopgpu::io::overlay::{draw_meshes, save_png, Intrinsics, MeshDraw};
use hopgpu::kernels::rotations::cpu::{axis_angle_to_matrix, matmul3};
use hopgpu::{Gpu, PlanBuilder};

const USAGE: &str = "\
usage: hand [--mano FILE.safetensors] [--side right|left] [--out DIR]

Poses a hand three ways (flat, MANO's mean pose, a fist) in one batched GPU forward and writes
DIR/hand_{flat,mean,fist}.obj, DIR/hand_fist_dense.obj (3106 vertices) and DIR/hand.png
(the three renders side by side). Without --mano the synthetic stand-in hand is used
(the real MANO is licensed; see weights-format/MANO.md to convert it). Default DIR: out/hand";

struct Args {
    mano: Option<PathBuf>,
    side: Side,
    out: PathBuf,
}

fn parse() -> Result<Option<Args>, String> {
    let mut a = Args {
        mano: None,
        side: Side::Right,
        out: PathBuf::from("out/hand"),
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        match arg.as_str() {
            "--help" | "-h" => return Ok(None),
            "--mano" => a.mano = Some(PathBuf::from(value("--mano")?)),
            "--out" => a.out = PathBuf::from(value("--out")?),
            "--side" => {
                a.side = match value("--side")?.as_str() {
                    "right" => Side::Right,
                    "left" => Side::Left,
                    s => return Err(format!("--side must be right or left, not `{s}`")),
                }
            }
            other => return Err(format!("unknown argument `{other}` (see --help)")),
        }
    }
    Ok(Some(a))
}

/// Hand-pose axis-angles [45] of a fist: each finger joint flexed about its own axis.
fn fist(side: Side) -> Vec<f32> {
    let axes = flexion_axes(side);
    let amount = [
        1.2, 1.4, 1.0, 1.2, 1.4, 1.0, 1.2, 1.4, 1.0, 1.2, 1.4, 1.0, 0.4, 0.6, 0.8,
    ];
    (0..15)
        .flat_map(|j| axes[j].map(|c| c * amount[j]))
        .collect()
}

fn run(a: &Args) -> hopgpu::Result<()> {
    let model: ManoModel = model_or_synthetic(a.mano.as_deref(), a.side)?;
    println!("hand model: {}", model.source);
    let gpu = Gpu::new()?;
    println!("adapter: {}", gpu.adapter_name());
    let layer = ManoLayer::new(&gpu, &model)?;
    // Three hands: flat, mean (flat_hand_mean off is per call, so pass the mean explicitly), fist.
    let mut hand_pose = vec![0.0f32; 45];
    hand_pose.extend_from_slice(&model.hands_mean);
    hand_pose.extend(fist(a.side));
    // Global orientation: back of the hand towards the camera, fingers up the image.
    let view = matmul3(
        &axis_angle_to_matrix([0.0, 0.0, std::f64::consts::FRAC_PI_2]),
        &axis_angle_to_matrix([-std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
    );
    let view = if a.side == Side::Left {
        matmul3(
            &axis_angle_to_matrix([0.0, 0.0, std::f64::consts::PI]),
            &view,
        )
    } else {
        view
    };
    let go: Vec<f32> = (0..3).flat_map(|_| view.map(|x| x as f32)).collect();
    let hp_mats: Vec<f32> = hand_pose
        .chunks_exact(3)
        .flat_map(|v| {
            axis_angle_to_matrix([v[0] as f64, v[1] as f64, v[2] as f64]).map(|x| x as f32)
        })
        .collect();
    let transl: Vec<f32> = (0..3).flat_map(|_| [0.0, 0.0, 0.45]).collect();
    let t = [
        gpu.upload("betas", &[3, 10], &[0.0; 30])?,
        gpu.upload("global_orient", &[3, 9], &go)?,
        gpu.upload("hand_pose", &[3, 135], &hp_mats)?,
        gpu.upload("transl", &[3, 3], &transl)?,
    ];
    let mut plan = PlanBuilder::new(&gpu);
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let out = layer.forward(
        &mut plan,
        HandPose::Matrices,
        true,
        3,
        &ManoInputs {
            betas: v[0],
            global_orient: v[1],
            hand_pose: v[2],
            transl: v[3],
        },
    )?;
    plan.keep(out.vertices);
    let plan = plan.build()?;
    plan.run(&gpu)?;
    let verts = gpu.download(plan.output(out.vertices).expect("kept"))?;
    std::fs::create_dir_all(&a.out).map_err(|e| hopgpu::Error::io(&a.out, e))?;
    let faces = model.closed_faces();
    let n = 778 * 3;
    let names = ["flat", "mean", "fist"];
    let note = format!("{} — posed by hopgpu", model.source);
    let (w, h) = (360u32, 420u32);
    let mut sheet = image::RgbImage::from_pixel(3 * w, h, image::Rgb([28, 30, 40]));
    for (i, name) in names.iter().enumerate() {
        let vi = &verts[i * n..(i + 1) * n];
        write_obj(a.out.join(format!("hand_{name}.obj")), &note, vi, &faces)?;
        // Centre each panel on its hand.
        let (mut cx, mut cy) = (0.0, 0.0);
        for p in vi.chunks_exact(3) {
            cx += p[0] / p[2];
            cy += p[1] / p[2];
        }
        let k = Intrinsics {
            fx: 700.0,
            fy: 700.0,
            cx: w as f32 / 2.0 - 700.0 * cx / 778.0,
            cy: h as f32 / 2.0 - 700.0 * cy / 778.0,
        };
        let mut panel = image::RgbImage::from_pixel(w, h, image::Rgb([28, 30, 40]));
        draw_meshes(
            &mut panel,
            &k,
            &[MeshDraw {
                vertices: vi,
                faces: &faces,
                rgb: [226, 190, 160],
            }],
            1.0,
        )?;
        image::imageops::replace(&mut sheet, &panel, (i as u32 * w) as i64, 0);
    }
    let dense = DenseHand::new(&model)?;
    let fist_dense = dense.pose(&verts[2 * n..3 * n])?;
    write_obj(
        a.out.join("hand_fist_dense.obj"),
        &format!("{note}; dense 3106-vertex hand"),
        &fist_dense,
        &dense.faces,
    )?;
    save_png(&sheet, a.out.join("hand.png"))?;
    println!(
        "wrote {}/hand_{{flat,mean,fist}}.obj, hand_fist_dense.obj, hand.png",
        a.out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    match parse() {
        Ok(None) => {
            println!("{USAGE}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}\n\n{USAGE}");
            ExitCode::from(2)
        }
        Ok(Some(a)) => match run(&a) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
    }
}
