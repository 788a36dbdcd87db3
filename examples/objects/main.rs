//! `objects`: writes the procedural template pool as OBJ files and one PNG contact sheet
//! (each template posed on the GPU: a 3/4 view from above; the box with its lid half open).

use std::path::PathBuf;
use std::process::ExitCode;

use hopgpu::io::obj::write_obj;
use hopgpu::io::overlay::{draw_meshes, save_png, Intrinsics, MeshDraw};
use hopgpu::kernels::rotations::cpu::{axis_angle_to_matrix, matmul3};
use hopgpu::object::pose::{ObjectPoseInputs, ObjectPoser, ObjectRotation};
use hopgpu::object::template::Region;
use hopgpu::object::TemplatePool;
use hopgpu::{Gpu, PlanBuilder};

const USAGE: &str = "\
usage: objects [--out DIR]

Writes DIR/<category>.obj for the nine EPIC-Contact templates and the articulated box, and
DIR/pool.png, a contact sheet of all ten rendered after posing on the GPU. Default DIR: out/objects";

fn run(out: &PathBuf) -> hopgpu::Result<()> {
    let pool = TemplatePool::procedural()?;
    let gpu = Gpu::new()?;
    println!("adapter: {}", gpu.adapter_name());
    std::fs::create_dir_all(out).map_err(|e| hopgpu::Error::io(out, e))?;
    let (w, h, cols) = (300u32, 300u32, 5u32);
    let rows = (pool.templates.len() as u32).div_ceil(cols);
    let mut sheet = image::RgbImage::from_pixel(cols * w, rows * h, image::Rgb([28, 30, 40]));
    // Camera looks down at the object from 35° above, turned 30° about the up axis; the
    // canonical frame has y up, the camera y down: flip y (rotate 180° about x) first.
    let view = matmul3(
        &axis_angle_to_matrix([0.6, 0.0, 0.0]),
        &matmul3(
            &axis_angle_to_matrix([0.0, 0.5, 0.0]),
            &axis_angle_to_matrix([std::f64::consts::PI, 0.0, 0.0]),
        ),
    );
    for (i, t) in pool.templates.iter().enumerate() {
        let name = t.category.name();
        let verts: Vec<f32> = t.mesh.vertices.iter().flatten().copied().collect();
        let note = format!(
            "hopgpu {} ({} vertices, diameter {:.3} m)",
            t.source,
            t.mesh.vertices.len(),
            t.diameter
        );
        write_obj(
            out.join(format!("{name}.obj")),
            &note,
            &verts,
            &t.mesh.faces,
        )?;
        // Distance so the diameter fills ~70 % of the panel at focal length 500 px.
        let f = 500.0f32;
        let dist = f * t.diameter / (0.7 * w as f32);
        let c = t.root();
        let rc = [0, 1, 2].map(|r| (0..3).map(|k| view[r * 3 + k] as f32 * c[k]).sum::<f32>());
        let tensors = [
            gpu.upload("rot", &[1, 9], &view.map(|x| x as f32))?,
            gpu.upload("transl", &[1, 3], &[-rc[0], -rc[1], dist - rc[2]])?,
            gpu.upload(
                "angle",
                &[1],
                &[if t.articulation.is_some() { 0.6 } else { 0.0 }],
            )?,
        ];
        let poser = ObjectPoser::new(&gpu, t)?;
        let mut plan = PlanBuilder::new(&gpu);
        let v: Vec<_> = tensors.iter().map(|x| plan.external(x)).collect();
        let posed = poser.forward(
            &mut plan,
            ObjectRotation::Matrix,
            1,
            &ObjectPoseInputs {
                rotation: v[0],
                translation: v[1],
                articulation: v[2],
            },
        )?;
        plan.keep(posed.vertices);
        let plan = plan.build()?;
        plan.run(&gpu)?;
        let pv = gpu.download(plan.output(posed.vertices).expect("kept"))?;
        // Colour body, handle and lid apart: split faces by their first vertex's region.
        let mut by_region: [Vec<[u32; 3]>; 3] = Default::default();
        for f in &t.mesh.faces {
            let r = match t.mesh.regions[f[0] as usize] {
                Region::Body => 0,
                Region::Handle => 1,
                Region::Lid => 2,
            };
            by_region[r].push(*f);
        }
        let colours = [[170, 190, 215], [215, 150, 90], [140, 200, 140]];
        let draws: Vec<MeshDraw> = by_region
            .iter()
            .zip(colours)
            .map(|(faces, rgb)| MeshDraw {
                vertices: &pv,
                faces,
                rgb,
            })
            .collect();
        let k = Intrinsics {
            fx: f,
            fy: f,
            cx: w as f32 / 2.0,
            cy: h as f32 / 2.0,
        };
        let mut panel = image::RgbImage::from_pixel(w, h, image::Rgb([28, 30, 40]));
        draw_meshes(&mut panel, &k, &draws, 1.0)?;
        image::imageops::replace(
            &mut sheet,
            &panel,
            ((i as u32 % cols) * w) as i64,
            ((i as u32 / cols) * h) as i64,
        );
        println!(
            "{name:<9} {:>5} vertices {:>5} faces  diameter {:.3} m  symmetric {}  keypoints {}",
            t.mesh.vertices.len(),
            t.mesh.faces.len(),
            t.diameter,
            t.symmetry_axis.is_some(),
            t.keypoints.len()
        );
    }
    save_png(&sheet, out.join("pool.png"))?;
    println!("wrote {}/<category>.obj and pool.png", out.display());
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut out = PathBuf::from("out/objects");
    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--help" | "-h" => {
                println!("{USAGE}");
                return ExitCode::SUCCESS;
            }
            "--out" if i + 1 < args.len() => {
                out = PathBuf::from(&args[i + 1]);
                i += 1;
            }
            other => {
                eprintln!("error: unexpected argument `{other}`\n\n{USAGE}");
                return ExitCode::from(2);
            }
        }
        i += 1;
    }
    match run(&out) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
