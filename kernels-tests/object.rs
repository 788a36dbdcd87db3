//! The template pool: watertight, outward, real-sized templates; degrees-of-scale within 1 %;
//! precise errors for bad scale JSON and malformed OBJ; GPU posing equals the twin.

use crate::common::*;
use hopgpu::kernels::object_pose::{cpu as pose_cpu, Hinge};
use hopgpu::kernels::rotations::cpu::axis_angle_to_matrix;
use hopgpu::object::load::{check_obj_text, load_obj};
use hopgpu::object::pose::{ObjectPoseInputs, ObjectPoser, ObjectRotation};
use hopgpu::object::procedural::closed_surface_report;
use hopgpu::object::scale::{measure, scale_to};
use hopgpu::object::template::{PART_BOTTOM, PART_TOP};
use hopgpu::object::{Category, DegreesOfScale, Template, TemplatePool};
use hopgpu::PlanBuilder;

fn volume(t: &Template) -> f64 {
    t.mesh
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| t.mesh.vertices[i as usize].map(|x| x as f64));
            (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))
                / 6.0
        })
        .sum()
}

fn edge_counts(t: &Template) -> std::collections::HashMap<(u32, u32), i32> {
    let mut m = std::collections::HashMap::new();
    for f in &t.mesh.faces {
        for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
            *m.entry((a.min(b), a.max(b))).or_insert(0) += 1;
        }
    }
    m
}

#[test]
fn every_template_is_watertight_outward_and_has_metadata() {
    let pool = TemplatePool::procedural().unwrap();
    assert_eq!(pool.templates.len(), 10);
    for t in &pool.templates {
        let name = t.category.name();
        // Each undirected edge in exactly two faces (independent of the library's own report).
        assert!(
            edge_counts(t).values().all(|&c| c == 2),
            "{name}: an edge is not shared by exactly two faces"
        );
        assert!(
            volume(t) > 0.0,
            "{name}: signed volume {} is not positive",
            volume(t)
        );
        assert!(
            closed_surface_report(&t.mesh).is_empty() && t.warnings.is_empty(),
            "{name}: {:?}",
            t.warnings
        );
        let nv = t.mesh.vertices.len();
        assert!((200..=2500).contains(&nv), "{name}: {nv} vertices");
        assert!(
            t.diameter > 0.05 && t.diameter < 0.8,
            "{name}: diameter {}",
            t.diameter
        );
        let parts = t.mesh.parts.iter().filter(|&&p| p == PART_TOP).count();
        assert_eq!(
            t.keypoints.len(),
            if parts > 0 { 32 } else { 16 },
            "{name} keypoints"
        );
        let want_sym = matches!(
            t.category,
            Category::Bottle
                | Category::Can
                | Category::Glass
                | Category::Plate
                | Category::Bowl
                | Category::Cup
        );
        assert_eq!(t.symmetry_axis.is_some(), want_sym, "{name} symmetry");
    }
    let boxt = pool.by_category(&Category::Box).unwrap();
    assert!(
        boxt.articulation.is_some()
            && boxt.mesh.parts.contains(&PART_TOP)
            && boxt.mesh.parts.contains(&PART_BOTTOM)
    );
}

#[test]
fn sizes_are_those_of_real_objects() {
    let dims = |t: &Template| {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for v in &t.mesh.vertices {
            for i in 0..3 {
                lo[i] = lo[i].min(v[i]);
                hi[i] = hi[i].max(v[i]);
            }
        }
        [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]
    };
    let pool = TemplatePool::procedural().unwrap();
    // (category, x, y (up), z) in metres, from the issue's examples; ±20 %.
    for (c, want) in [
        (Category::Bottle, [0.07, 0.21, 0.07]),
        (Category::Plate, [0.20, 0.015, 0.20]),
        (Category::Pan, [0.60, 0.07, 0.32]),
    ] {
        let got = dims(pool.by_category(&c).unwrap());
        for i in 0..3 {
            assert!(
                (got[i] - want[i]).abs() <= 0.2 * want[i],
                "{} extent {i}: {} vs {}",
                c.name(),
                got[i],
                want[i]
            );
        }
    }
}

#[test]
fn degrees_of_scale_are_met_within_one_percent() {
    let pool = TemplatePool::procedural().unwrap();
    let cases = [
        (Category::Pan, r#"{"diameter": 0.24, "longest_side": 0.45}"#),
        (
            Category::Saucepan,
            r#"{"diameter": 0.16, "longest_side": 0.40}"#,
        ),
        (
            Category::Bottle,
            r#"{"diameter": 0.08, "longest_side": 0.30}"#,
        ),
        (
            Category::Bowl,
            r#"{"diameter": 0.20, "longest_side": 0.05}"#,
        ),
        (
            Category::Can,
            r#"{"diameter": 0.053, "longest_side": 0.16}"#,
        ),
        (Category::Cup, r#"{"diameter": 0.09, "longest_side": 0.12}"#),
        (Category::Mug, r#"{"diameter": 0.07, "longest_side": 0.11}"#),
        (
            Category::Glass,
            r#"{"diameter_top": 0.09, "diameter_bottom": 0.05, "longest_side": 0.15}"#,
        ),
        (Category::Plate, r#"{"diameter": 0.27}"#),
    ];
    for (c, json) in cases {
        let t = pool.by_category(&c).unwrap();
        let target = DegreesOfScale::from_json(&c, json).unwrap();
        let scaled = scale_to(t, &target).unwrap();
        let got = measure(&scaled).unwrap();
        let pairs: Vec<(f32, f32)> = match (got, target) {
            (
                DegreesOfScale::DiameterLength {
                    diameter: a,
                    longest_side: b,
                },
                DegreesOfScale::DiameterLength {
                    diameter: x,
                    longest_side: y,
                },
            ) => vec![(a, x), (b, y)],
            (
                DegreesOfScale::Glass {
                    diameter_top: a,
                    diameter_bottom: b,
                    longest_side: c,
                },
                DegreesOfScale::Glass {
                    diameter_top: x,
                    diameter_bottom: y,
                    longest_side: z,
                },
            ) => vec![(a, x), (b, y), (c, z)],
            (
                DegreesOfScale::Diameter { diameter: a },
                DegreesOfScale::Diameter { diameter: x },
            ) => vec![(a, x)],
            other => panic!("{}: {other:?}", c.name()),
        };
        for (g, w) in pairs {
            assert!(
                (g - w).abs() <= 0.01 * w,
                "{}: measured {g} for target {w}",
                c.name()
            );
        }
        assert!(
            scaled.warnings.is_empty() && volume(&scaled) > 0.0,
            "{}: scaling broke the mesh",
            c.name()
        );
    }
}

#[test]
fn bad_scale_json_names_the_key() {
    let e = |c: Category, j: &str| DegreesOfScale::from_json(&c, j).unwrap_err().to_string();
    assert!(e(Category::Pan, r#"{"diameter": 0.2}"#).contains("missing key `longest_side`"));
    assert!(e(
        Category::Glass,
        r#"{"diameter_top": 0.08, "diameter_bottom": -0.05, "longest_side": 0.1}"#
    )
    .contains("`diameter_bottom` = -0.05 must be positive"));
    assert!(e(
        Category::Bottle,
        r#"{"diameter": 0.07, "longest_side": 21}"#
    )
    .contains("`longest_side` = 21 m is implausible"));
    // Found by fuzzing: 1e-45 and 1e-300 m scaled templates to nothing.
    for tiny in ["1e-45", "1e-300", "0.0009"] {
        let j = format!(r#"{{"diameter": {tiny}}}"#);
        assert!(
            e(Category::Plate, &j).contains("implausible (under 0.001 m)"),
            "{tiny}"
        );
    }
    assert!(e(Category::Plate, r#"{"diameter": 0.2, "height": 0.02}"#)
        .contains("unexpected key `height`"));
    assert!(
        e(Category::Can, r#"{"diameter": "big", "longest_side": 0.1}"#)
            .contains("`diameter` is not a number")
    );
    assert!(e(Category::Mug, "[1, 2]").contains("expected an object"));
}

#[test]
fn obj_templates_load_with_warnings_and_malformed_lines_are_named() {
    let dir = std::env::temp_dir().join(format!("hopgpu-obj-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A closed tetrahedron with texture coordinates (seams must not open it) and an open one.
    let closed = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nf 1/1 3/1 2/1\nf 1/1 2/1 4/1\nf 2/1 3/1 4/1\nf 3/1 1/1 4/1\n";
    std::fs::write(dir.join("closed.obj"), closed).unwrap();
    let t = load_obj(dir.join("closed.obj"), Category::Custom("tetra".into())).unwrap();
    assert_eq!(t.mesh.vertices.len(), 4);
    assert!(t.warnings.is_empty(), "{:?}", t.warnings);
    std::fs::write(
        dir.join("open.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\n",
    )
    .unwrap();
    let t = load_obj(dir.join("open.obj"), Category::Custom("open".into())).unwrap();
    assert!(
        t.warnings.iter().any(|w| w.contains("open")),
        "{:?}",
        t.warnings
    );
    let e = check_obj_text("bad.obj", "v 0 0 0\nv 1 0\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.obj") && e.contains("line 2"), "{e}");
    let e = check_obj_text("bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 4") && e.contains("7"), "{e}");
    let e = check_obj_text("bad.obj", "v 0 0 nan\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 1"), "{e}");
}

#[test]
fn gpu_posing_matches_twin_for_the_articulated_box_in_every_rotation_form() {
    let pool = TemplatePool::procedural().unwrap();
    let t = pool.by_category(&Category::Box).unwrap();
    let a = t.articulation.unwrap();
    let hinge = Hinge {
        pivot: a.pivot,
        axis: a.axis,
    };
    let g = gpu();
    let poser = ObjectPoser::new(g, t).unwrap();
    let batch = 5;
    let mut rng = Rng::new(160);
    let aa: Vec<f32> = rng.vec(batch * 3, 2.0);
    let mats: Vec<f32> = aa
        .chunks_exact(3)
        .flat_map(|v| {
            axis_angle_to_matrix([v[0] as f64, v[1] as f64, v[2] as f64]).map(|x| x as f32)
        })
        .collect();
    let d6: Vec<f32> = mats.chunks_exact(9).flat_map(|m| m[..6].to_vec()).collect();
    let tr = rng.vec(batch * 3, 0.5);
    let ang: Vec<f32> = rng.vec(batch, 1.0).iter().map(|x| x.abs()).collect();
    let flat: Vec<f32> = t.mesh.vertices.iter().flatten().copied().collect();
    let top: Vec<f32> = t
        .mesh
        .parts
        .iter()
        .map(|&p| (p == PART_TOP) as u8 as f32)
        .collect();
    let want: Vec<f32> = (0..batch)
        .flat_map(|b| {
            pose_cpu::pose(
                &hinge,
                &flat,
                &top,
                mats[b * 9..b * 9 + 9].try_into().unwrap(),
                [tr[b * 3], tr[b * 3 + 1], tr[b * 3 + 2]],
                ang[b],
            )
        })
        .collect();
    for (form, rot) in [
        (ObjectRotation::Matrix, &mats),
        (ObjectRotation::AxisAngle, &aa),
        (ObjectRotation::Rot6d, &d6),
    ] {
        let per = rot.len() / batch;
        let tensors = [
            upload("rot", &[batch, per], rot),
            upload("tr", &[batch, 3], &tr),
            upload("ang", &[batch], &ang),
        ];
        let mut plan = PlanBuilder::new(g);
        let v: Vec<_> = tensors.iter().map(|x| plan.external(x)).collect();
        let out = poser
            .forward(
                &mut plan,
                form,
                batch,
                &ObjectPoseInputs {
                    rotation: v[0],
                    translation: v[1],
                    articulation: v[2],
                },
            )
            .unwrap();
        plan.keep(out.vertices);
        plan.keep(out.keypoints);
        let plan = plan.build().unwrap();
        plan.run(g).unwrap();
        let got = g.download(plan.output(out.vertices).unwrap()).unwrap();
        assert_close(&format!("box posed via {form:?}"), &got, &want, 1e-5);
        // Keypoints are posed vertices.
        let kp = g.download(plan.output(out.keypoints).unwrap()).unwrap();
        let nv = t.mesh.vertices.len();
        let want_kp: Vec<f32> = (0..batch)
            .flat_map(|b| {
                t.keypoints
                    .iter()
                    .flat_map(move |&i| (0..3).map(move |c| (b, i as usize, c)))
            })
            .map(|(b, i, c)| want[(b * nv + i) * 3 + c])
            .collect();
        assert_close("keypoints", &kp, &want_kp, 1e-5);
    }
    // Opening the lid raises it: the top part's highest point goes up (canonical pose).
    let ident = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let closed = pose_cpu::pose(&hinge, &flat, &top, &ident, [0.0; 3], 0.0);
    let open = pose_cpu::pose(&hinge, &flat, &top, &ident, [0.0; 3], 1.0);
    let max_top_y = |v: &[f32]| {
        (0..top.len())
            .filter(|&i| top[i] != 0.0)
            .map(|i| v[i * 3 + 1])
            .fold(f32::NEG_INFINITY, f32::max)
    };
    assert!(
        max_top_y(&open) > max_top_y(&closed) + 0.02,
        "the lid does not open upwards"
    );
}

#[test]
fn root_is_the_bottom_part_centroid() {
    let pool = TemplatePool::procedural().unwrap();
    let t = pool.by_category(&Category::Box).unwrap();
    let r = t.root();
    let bottom: Vec<&[f32; 3]> = t
        .mesh
        .vertices
        .iter()
        .zip(&t.mesh.parts)
        .filter(|(_, p)| **p == PART_BOTTOM)
        .map(|(v, _)| v)
        .collect();
    for i in 0..3 {
        let mean = bottom.iter().map(|v| v[i] as f64).sum::<f64>() / bottom.len() as f64;
        assert!((r[i] as f64 - mean).abs() < 1e-6);
    }
    let can = pool.by_category(&Category::Can).unwrap();
    assert!(
        can.root()[0].abs() < 1e-3 && can.root()[2].abs() < 1e-3,
        "a can's root lies on its axis"
    );
}
