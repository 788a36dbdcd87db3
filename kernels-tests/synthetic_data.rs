//! The synthetic training-data generator (`data::synthetic`) and its dataset folder: the same
//! seed gives the same bytes; labels agree with the picture (checked with this file's own
//! projection and rasterisation); hands touch the object; the reader returns what the writer
//! wrote; bad inputs are errors naming the field.

use std::path::{Path, PathBuf};

use hopgpu::data::synthetic::{sample_seed, SEG_BACKGROUND, SEG_LEFT, SEG_OBJECT, SEG_RIGHT};
use hopgpu::data::{read_index, read_sample, write_dataset, write_sample, Generator, SynthConfig};
use hopgpu::hand::{forward_cpu, synthetic_hand, HandPose, Side};
use hopgpu::object::template::PART_TOP;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hopgpu-synth-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn generator() -> &'static Generator {
    static G: std::sync::OnceLock<Generator> = std::sync::OnceLock::new();
    G.get_or_init(|| Generator::synthetic().unwrap())
}

const CFG: SynthConfig = SynthConfig {
    width: 160,
    height: 120,
    fixed_camera: false,
    plain_background: false,
    class_colours: false,
    close_framing: false,
    egocentric_hands: false,
};

fn project(k: [f32; 4], p: [f32; 3]) -> [f64; 2] {
    let [fx, fy, cx, cy] = k.map(|x| x as f64);
    let z = p[2] as f64;
    [fx * p[0] as f64 / z + cx, fy * p[1] as f64 / z + cy]
}

fn dist_point_triangle(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> f64 {
    // Minimum over a fine barycentric grid and the exact plane projection when inside: an
    // independent (slow, simple) estimate, exact to well under a millimetre for cm triangles.
    let sub = |x: [f64; 3], y: [f64; 3]| [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
    let dot = |x: [f64; 3], y: [f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let (e0, e1) = (sub(b, a), sub(c, a));
    let n = [
        e0[1] * e1[2] - e0[2] * e1[1],
        e0[2] * e1[0] - e0[0] * e1[2],
        e0[0] * e1[1] - e0[1] * e1[0],
    ];
    let nn = dot(n, n);
    let mut best = f64::INFINITY;
    if nn > 1e-30 {
        let d = dot(sub(p, a), n) / nn;
        let q = [p[0] - d * n[0], p[1] - d * n[1], p[2] - d * n[2]];
        // Barycentrics of q.
        let (d00, d01, d11) = (dot(e0, e0), dot(e0, e1), dot(e1, e1));
        let v2 = sub(q, a);
        let (d20, d21) = (dot(v2, e0), dot(v2, e1));
        let den = d00 * d11 - d01 * d01;
        let v = (d11 * d20 - d01 * d21) / den;
        let w = (d00 * d21 - d01 * d20) / den;
        if v >= 0.0 && w >= 0.0 && v + w <= 1.0 {
            best = d.abs() * nn.sqrt();
        }
    }
    let steps = 8;
    for i in 0..=steps {
        for j in 0..=steps - i {
            let (u, v) = (i as f64 / steps as f64, j as f64 / steps as f64);
            let q: [f64; 3] = std::array::from_fn(|k| a[k] + u * e0[k] + v * e1[k]);
            best = best.min(dot(sub(p, q), sub(p, q)).sqrt());
        }
    }
    best
}

#[test]
fn same_seed_same_bytes_other_seed_differs() {
    let g = generator();
    let a = g.sample(11, &CFG).unwrap();
    let b = g.sample(11, &CFG).unwrap();
    assert_eq!(a.image.as_raw(), b.image.as_raw());
    assert_eq!(a.segmentation, b.segmentation);
    assert_eq!(a.labels, b.labels);
    let (d1, d2) = (tmp("det1"), tmp("det2"));
    write_sample(&d1, "s", &a).unwrap();
    write_sample(&d2, "s", &b).unwrap();
    for f in ["images/s.png", "masks/s.png", "labels/s.json"] {
        let (x, y) = (
            std::fs::read(d1.join(f)).unwrap(),
            std::fs::read(d2.join(f)).unwrap(),
        );
        assert!(
            !x.is_empty() && x == y,
            "{f} differs between two runs of one seed"
        );
    }
    let c = g.sample(12, &CFG).unwrap();
    assert_ne!(a.image.as_raw(), c.image.as_raw());
    assert_ne!(a.labels.object.translation, c.labels.object.translation);
    // The dataset seed mixes with the index: neighbours differ.
    assert_ne!(sample_seed(0, 0), sample_seed(0, 1));
    assert_ne!(sample_seed(0, 1), sample_seed(1, 0));
}

#[test]
fn labels_agree_with_the_image() {
    let g = generator();
    let (mut on_own, mut in_image, mut two_hands, mut articulated_seen) = (0usize, 0usize, 0, 0);
    let mut classes = std::collections::BTreeSet::new();
    for seed in 0..24u64 {
        let s = g.sample(seed, &CFG).unwrap();
        let l = &s.labels;
        let (w, h) = (l.width, l.height);
        assert_eq!((w, h), (CFG.width, CFG.height));
        let k = l.intrinsics;
        let seg = |x: i64, y: i64| -> u8 {
            if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                SEG_BACKGROUND
            } else {
                s.segmentation[y as usize * w + x as usize]
            }
        };
        assert!(l.right.present || l.left.present, "seed {seed}: no hand");
        two_hands += (l.right.present && l.left.present) as usize;
        for (hand, id, side) in [
            (&l.right, SEG_RIGHT, Side::Right),
            (&l.left, SEG_LEFT, Side::Left),
        ] {
            let area = s.segmentation.iter().filter(|&&v| v == id).count();
            if !hand.present {
                assert_eq!(area, 0, "seed {seed}: pixels of an absent {side:?} hand");
                continue;
            }
            // The box is the projected vertices' box.
            let b = hand.bbox.unwrap();
            let mut lo = [f64::INFINITY; 2];
            let mut hi = [f64::NEG_INFINITY; 2];
            for &p in &hand.vertices {
                let q = project(k, p);
                assert!(p[2] > 0.05, "seed {seed}: vertex behind the camera");
                for i in 0..2 {
                    lo[i] = lo[i].min(q[i]);
                    hi[i] = hi[i].max(q[i]);
                }
            }
            for (got, want) in [(b[0], lo[0]), (b[1], lo[1]), (b[2], hi[0]), (b[3], hi[1])] {
                assert!((got as f64 - want).abs() < 1e-2, "seed {seed}: box {b:?}");
            }
            // The MANO parameters give the vertices.
            let m = hopgpu::hand::synthetic_hand(side);
            let t = [hand.transl[0], hand.transl[1], hand.transl[2]];
            let o = forward_cpu(
                &m,
                HandPose::AxisAngle,
                hand.flat_hand_mean,
                &hand.betas,
                &hand.global_orient,
                &hand.hand_pose,
                t,
            );
            for (i, p) in hand.vertices.iter().enumerate() {
                for (c, &x) in p.iter().enumerate() {
                    assert!((o.vertices[i * 3 + c] - x as f64).abs() < 1e-5);
                }
            }
            // 2D keypoints are the projected 3D ones and land on the hand or on whatever is
            // in front of it, never on background (1-pixel slack).
            for (p3, p2) in hand.keypoints_3d.iter().zip(&hand.keypoints_2d) {
                let q = project(k, *p3);
                assert!((q[0] - p2[0] as f64).abs() < 1e-2 && (q[1] - p2[1] as f64).abs() < 1e-2);
                let (x, y) = (q[0].floor() as i64, q[1].floor() as i64);
                if x < 1 || y < 1 || x >= w as i64 - 1 || y >= h as i64 - 1 {
                    continue;
                }
                in_image += 1;
                let around: Vec<u8> = (-1..=1)
                    .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
                    .map(|(dx, dy)| seg(x + dx, y + dy))
                    .collect();
                assert!(
                    around.iter().any(|&v| v != SEG_BACKGROUND),
                    "seed {seed}: {side:?} keypoint at ({x}, {y}) on background"
                );
                on_own += around.contains(&id) as usize;
            }
            // Hand pixels are skin-coloured: red above blue.
            let skin = s
                .segmentation
                .iter()
                .enumerate()
                .filter(|(_, &v)| v == id)
                .filter(|(i, _)| {
                    let p = s.image.as_raw();
                    p[i * 3] >= p[i * 3 + 2]
                })
                .count();
            assert!(
                skin as f64 >= 0.9 * area as f64,
                "seed {seed}: {skin} of {area} {side:?} pixels skin-coloured"
            );
            // Contact: some hand vertex within 4 mm of the object surface.
            let tpl = g.pool.get(l.object.class).unwrap();
            let ov = |i: u32| l.object.vertices[i as usize].map(|x| x as f64);
            let mut olo = [f64::INFINITY; 3];
            let mut ohi = [f64::NEG_INFINITY; 3];
            for p in &l.object.vertices {
                for c in 0..3 {
                    olo[c] = olo[c].min(p[c] as f64);
                    ohi[c] = ohi[c].max(p[c] as f64);
                }
            }
            let mut best = f64::INFINITY;
            for p in &hand.vertices {
                let p = p.map(|x| x as f64);
                if (0..3).any(|c| p[c] < olo[c] - 0.01 || p[c] > ohi[c] + 0.01) {
                    continue;
                }
                for f in &tpl.mesh.faces {
                    let (a, b, c) = (ov(f[0]), ov(f[1]), ov(f[2]));
                    let near = (0..3).all(|i| {
                        p[i] >= a[i].min(b[i]).min(c[i]) - best.min(0.01)
                            && p[i] <= a[i].max(b[i]).max(c[i]) + best.min(0.01)
                    });
                    if near {
                        best = best.min(dist_point_triangle(p, a, b, c));
                    }
                }
            }
            assert!(
                best <= 0.004,
                "seed {seed}: {side:?} hand {:.1} mm from the object",
                best * 1e3
            );
        }
        // Object: class, pose (R · p + t for the rigid part), box, mask vs silhouette.
        let o = &l.object;
        let tpl = g.pool.get(o.class).unwrap();
        assert_eq!(o.name, tpl.category.name());
        classes.insert(o.class);
        assert_eq!(o.vertices.len(), tpl.mesh.vertices.len());
        articulated_seen += (o.articulated && o.articulation > 0.05) as usize;
        for (i, (p, q)) in tpl.mesh.vertices.iter().zip(&o.vertices).enumerate() {
            if tpl.mesh.parts[i] == PART_TOP && o.articulated {
                continue;
            }
            for (r, &qr) in q.iter().enumerate() {
                let v: f64 = (0..3)
                    .map(|c| o.rotation[r][c] as f64 * p[c] as f64)
                    .sum::<f64>()
                    + o.translation[r] as f64;
                assert!(
                    (v - qr as f64).abs() < 1e-5,
                    "seed {seed}: object vertex {i}"
                );
            }
        }
        for i in 0..6 {
            assert_eq!(o.rot6d[i], o.rotation[i / 3][i % 3]);
        }
        // Own silhouette: pixel centres inside any projected triangle.
        let sp: Vec<[f64; 2]> = o.vertices.iter().map(|&p| project(k, p)).collect();
        let mut sil = vec![false; w * h];
        for f in &tpl.mesh.faces {
            let t = f.map(|i| sp[i as usize]);
            let x0 = t
                .iter()
                .map(|q| q[0])
                .fold(f64::INFINITY, f64::min)
                .max(0.0) as usize;
            let y0 = t
                .iter()
                .map(|q| q[1])
                .fold(f64::INFINITY, f64::min)
                .max(0.0) as usize;
            let x1 = t.iter().map(|q| q[0]).fold(f64::NEG_INFINITY, f64::max);
            let y1 = t.iter().map(|q| q[1]).fold(f64::NEG_INFINITY, f64::max);
            if x1 < 0.0 || y1 < 0.0 {
                continue;
            }
            let (x1, y1) = ((x1 as usize).min(w - 1), (y1 as usize).min(h - 1));
            let e = |a: [f64; 2], b: [f64; 2], p: [f64; 2]| {
                (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
            };
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let p = [x as f64 + 0.5, y as f64 + 0.5];
                    let (a, b, c) = (e(t[0], t[1], p), e(t[1], t[2], p), e(t[2], t[0], p));
                    if (a >= 0.0 && b >= 0.0 && c >= 0.0) || (a <= 0.0 && b <= 0.0 && c <= 0.0) {
                        sil[y * w + x] = true;
                    }
                }
            }
        }
        let sil_area = sil.iter().filter(|&&v| v).count();
        let outside = (0..w * h)
            .filter(|&i| s.segmentation[i] == SEG_OBJECT && !sil[i])
            .count();
        let missing = (0..w * h)
            .filter(|&i| sil[i] && s.segmentation[i] != SEG_OBJECT && s.segmentation[i] < SEG_RIGHT)
            .count();
        assert!(
            sil_area > 20,
            "seed {seed}: object silhouette of {sil_area} pixels"
        );
        let slack = 0.02 * sil_area as f64 + 3.0;
        assert!(
            (outside as f64) <= slack && (missing as f64) <= slack,
            "seed {seed}: object mask vs silhouette of {sil_area}: {outside} outside, {missing} \
             missing and not behind a hand"
        );
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for q in &sp {
            for i in 0..2 {
                lo[i] = lo[i].min(q[i]);
                hi[i] = hi[i].max(q[i]);
            }
        }
        assert!((o.bbox[0] as f64 - lo[0]).abs() < 1e-2 && (o.bbox[3] as f64 - hi[1]).abs() < 1e-2);
    }
    assert!(in_image > 100, "{in_image} keypoints in the image");
    assert!(
        on_own as f64 >= 0.6 * in_image as f64,
        "{on_own} of {in_image} keypoints on their own hand"
    );
    assert!(two_hands >= 3, "{two_hands} two-hand samples of 24");
    assert!(classes.len() >= 6, "classes seen: {classes:?}");
    let _ = articulated_seen;
}

#[test]
fn reader_round_trips_the_writer() {
    let g = generator();
    let dir = tmp("roundtrip");
    let mut calls = Vec::new();
    let idx = write_dataset(&dir, g, &CFG, 5, 3, &mut |d, n| calls.push((d, n))).unwrap();
    assert_eq!(calls, vec![(1, 3), (2, 3), (3, 3)]);
    let back = read_index(&dir).unwrap();
    assert_eq!(back, idx);
    assert_eq!(back.samples.len(), 3);
    let frames: Vec<PathBuf> = back
        .samples
        .iter()
        .map(|n| dir.join("images").join(format!("{n}.png")))
        .collect();
    let text = std::fs::read_to_string(dir.join("hand_boxes.json")).unwrap();
    let boxes =
        hopgpu::hopformer::video::parse_hand_boxes(&text, "hand_boxes.json", &frames).unwrap();
    for (i, name) in back.samples.iter().enumerate() {
        let r = read_sample(&dir, name).unwrap();
        let want = g.sample(sample_seed(5, i as u64), &CFG).unwrap();
        assert_eq!(r.labels, want.labels);
        assert_eq!(r.image.as_raw(), want.image.as_raw());
        assert_eq!(r.segmentation, want.segmentation);
        assert_eq!(boxes[i], want.labels.hand_boxes());
    }
}

fn labels_json(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("labels/s.json")).unwrap()).unwrap()
}

#[test]
fn bad_inputs_are_errors_naming_the_field() {
    let g = generator();
    for (cfg, field) in [
        (
            SynthConfig {
                width: 0,
                height: 64,
                fixed_camera: false,
                plain_background: false,
                class_colours: false,
                close_framing: false,
                egocentric_hands: false,
            },
            "width",
        ),
        (
            SynthConfig {
                width: 64,
                height: 100_000,
                fixed_camera: false,
                plain_background: false,
                class_colours: false,
                close_framing: false,
                egocentric_hands: false,
            },
            "height",
        ),
    ] {
        let e = g.sample(1, &cfg).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
    let e = write_dataset(&tmp("zero"), g, &CFG, 0, 0, &mut |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("count"), "{e}");
    let dir = tmp("bad");
    let s = g.sample(3, &CFG).unwrap();
    write_sample(&dir, "s", &s).unwrap();
    assert!(read_sample(&dir, "s").is_ok());
    assert!(write_sample(&dir, "../s", &s)
        .unwrap_err()
        .to_string()
        .contains("../s"));
    let present = if s.labels.right.present {
        "right"
    } else {
        "left"
    };
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let p = present.to_string();
    let cases: Vec<(Edit, String)> = vec![
        (
            Box::new({
                let p = p.clone();
                move |j| {
                    j[&p]["vertices"].as_array_mut().unwrap().pop();
                }
            }),
            format!("{present}.vertices"),
        ),
        (
            Box::new({
                let p = p.clone();
                move |j| j[&p]["box"] = serde_json::Value::Null
            }),
            format!("{present}.box"),
        ),
        (
            Box::new(|j| j["intrinsics"][0] = serde_json::json!(-5.0)),
            "intrinsics".into(),
        ),
        (
            Box::new(|j| j["object"]["rot6d"][1] = serde_json::json!(0.77)),
            "object.rot6d".into(),
        ),
        (
            Box::new(|j| j["object"]["rotation"][0][0] = serde_json::json!(3.0)),
            "object.rotation".into(),
        ),
        (
            Box::new(|j| j["k"][0][2] = serde_json::json!(1.0)),
            "k".into(),
        ),
        (
            Box::new(|j| j["format"] = serde_json::json!("other")),
            "format".into(),
        ),
        (
            Box::new(|j| j["width"] = serde_json::json!(8)),
            "width".into(),
        ),
    ];
    let original = labels_json(&dir);
    for (edit, field) in cases {
        let mut j = original.clone();
        edit(&mut j);
        std::fs::write(dir.join("labels/s.json"), j.to_string()).unwrap();
        let e = read_sample(&dir, "s").unwrap_err().to_string();
        assert!(e.contains(&field), "expected `{field}` in: {e}");
    }
    // Image or mask of the wrong size, a mask value outside 0..=3.
    std::fs::write(dir.join("labels/s.json"), original.to_string()).unwrap();
    image::RgbImage::new(10, 10)
        .save(dir.join("images/s.png"))
        .unwrap();
    let e = read_sample(&dir, "s").unwrap_err().to_string();
    assert!(e.contains("images/s.png") && e.contains("160×120"), "{e}");
    write_sample(&dir, "s", &s).unwrap();
    image::GrayImage::from_pixel(160, 120, image::Luma([7]))
        .save(dir.join("masks/s.png"))
        .unwrap();
    let e = read_sample(&dir, "s").unwrap_err().to_string();
    assert!(e.contains("masks/s.png") && e.contains("7"), "{e}");
    // index.json.
    std::fs::write(
        dir.join("index.json"),
        r#"{"format":"hopgpu-synth-dataset-v1","seed":0,"width":160,"height":120,"samples":["a/b"],"classes":[]}"#,
    )
    .unwrap();
    let e = read_index(&dir).unwrap_err().to_string();
    assert!(e.contains("samples[0]"), "{e}");
}

/// The mean colour of the object's pixels, normalised to unit sum (chromaticity).
fn object_chromaticity(s: &hopgpu::data::synthetic::SynthSample) -> Option<[f64; 3]> {
    let mut sum = [0.0f64; 3];
    let mut n = 0usize;
    for (i, &id) in s.segmentation.iter().enumerate() {
        if id == SEG_OBJECT {
            let p = s.image.as_raw();
            for c in 0..3 {
                sum[c] += p[i * 3 + c] as f64;
            }
            n += 1;
        }
    }
    let total: f64 = sum.iter().sum();
    (n >= 20 && total > 0.0).then(|| sum.map(|x| x / total))
}

#[test]
fn easy_scene_options_change_only_what_they_name() {
    use hopgpu::data::synthetic::{CLASS_COLOURS, PLAIN_BACKGROUND};
    let g = generator();
    let base = SynthConfig {
        fixed_camera: true,
        ..CFG
    };
    let plain = SynthConfig {
        plain_background: true,
        ..base
    };
    let coloured = SynthConfig {
        class_colours: true,
        ..base
    };
    let close = SynthConfig {
        close_framing: true,
        ..base
    };
    let (mut checked_colour, mut small_without) = (0, 0);
    for seed in 0..16u64 {
        let a = g.sample(seed, &base).unwrap();
        let p = g.sample(seed, &plain).unwrap();
        let c = g.sample(seed, &coloured).unwrap();
        // The same scene: labels and segmentation.
        for other in [&p, &c] {
            assert_eq!(other.segmentation, a.segmentation, "seed {seed}");
            assert_eq!(other.labels.object.vertices, a.labels.object.vertices);
            assert_eq!(other.labels.right.vertices, a.labels.right.vertices);
            assert_eq!(other.labels.left.vertices, a.labels.left.vertices);
        }
        let (pa, pp, pc) = (a.image.as_raw(), p.image.as_raw(), c.image.as_raw());
        for (i, &id) in a.segmentation.iter().enumerate() {
            let px = |v: &[u8]| [v[i * 3], v[i * 3 + 1], v[i * 3 + 2]];
            match id {
                SEG_BACKGROUND => {
                    // The grey under the sensor noise (at most ± 6).
                    let near = (0..3).all(|k| px(pp)[k].abs_diff(PLAIN_BACKGROUND[k]) <= 6);
                    assert!(near, "seed {seed} pixel {i}: {:?}", px(pp));
                    assert_eq!(px(pc), px(pa), "seed {seed} pixel {i}");
                }
                SEG_OBJECT => assert_eq!(px(pp), px(pa)),
                // Hands keep their colours under both options.
                _ => {
                    assert_eq!(px(pp), px(pa));
                    assert_eq!(px(pc), px(pa));
                }
            }
        }
        // The class colour: the object's chromaticity is its class's (light tints ≤ 15 %,
        // jitter ± 0.06), nearer to it than to any other chromatic class.
        let class = c.labels.object.class;
        let chroma = |rgb: [f64; 3]| {
            let t: f64 = rgb.iter().sum();
            rgb.map(|x| x / t)
        };
        let dist =
            |u: [f64; 3], v: [f64; 3]| (0..3).map(|k| (u[k] - v[k]).powi(2)).sum::<f64>().sqrt();
        let grey = |rgb: [f64; 3]| rgb.iter().all(|&x| (x - rgb[0]).abs() < 0.05);
        if let Some(got) = object_chromaticity(&c) {
            if !grey(CLASS_COLOURS[class]) {
                let want = chroma(CLASS_COLOURS[class]);
                let nearest = (0..CLASS_COLOURS.len())
                    .filter(|&k| !grey(CLASS_COLOURS[k]))
                    .min_by(|&x, &y| {
                        dist(got, chroma(CLASS_COLOURS[x]))
                            .total_cmp(&dist(got, chroma(CLASS_COLOURS[y])))
                    })
                    .unwrap();
                assert_eq!(nearest, class, "seed {seed}: {got:?} vs {want:?}");
                checked_colour += 1;
            }
        }
        // Close framing: the scene's bounding sphere (box centre, farthest vertex) at its
        // centre's depth projects to 28–45 % of the shorter side.
        let share = |s: &hopgpu::data::synthetic::SynthSample| {
            let l = &s.labels;
            let mut all: Vec<[f32; 3]> = l.object.vertices.clone();
            for h in [&l.right, &l.left] {
                all.extend(&h.vertices);
            }
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for p in &all {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k] as f64);
                    hi[k] = hi[k].max(p[k] as f64);
                }
            }
            let centre: [f64; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
            let r = all
                .iter()
                .map(|p| dist(p.map(|x| x as f64), centre))
                .fold(0.0, f64::max);
            l.intrinsics[0] as f64 * r / centre[2] / l.width.min(l.height) as f64
        };
        let s_close = share(&g.sample(seed, &close).unwrap());
        assert!(
            (0.28 - 1e-4..=0.45 + 1e-4).contains(&s_close),
            "seed {seed}: close framing's share {s_close}"
        );
        small_without += (share(&a) < 0.28) as usize;
    }
    assert!(
        checked_colour >= 6,
        "only {checked_colour} chromatic objects seen"
    );
    assert!(
        small_without >= 4,
        "without close framing only {small_without} small scenes"
    );
}

#[test]
fn egocentric_hands_stay_within_their_spread_of_the_egocentric_orientation() {
    use hopgpu::data::synthetic::{egocentric_orientation, EGOCENTRIC_SPREAD_RAD};
    use hopgpu::kernels::rotations::cpu as rot;
    let g = generator();
    let base = SynthConfig {
        fixed_camera: true,
        ..CFG
    };
    let ego = SynthConfig {
        egocentric_hands: true,
        ..base
    };
    let models = [synthetic_hand(Side::Right), synthetic_hand(Side::Left)];
    let angle = |a: &[f64; 9], b: &[f64; 9]| -> f64 {
        // The angle of aᵀb.
        let tr: f64 = (0..3)
            .map(|i| (0..3).map(|k| a[k * 3 + i] * b[k * 3 + i]).sum::<f64>())
            .sum();
        ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    };
    let (mut near_random, mut near_ego) = (0usize, 0usize);
    for seed in 0..24u64 {
        let a = g.sample(seed, &base).unwrap();
        let e = g.sample(seed, &ego).unwrap();
        // The same class and articulation: the option changes the hands' orientation only.
        assert_eq!(a.labels.object.class, e.labels.object.class, "seed {seed}");
        assert_eq!(a.labels.object.articulation, e.labels.object.articulation);
        // The first hand placed: the right one when present.
        let (h, side) = if e.labels.right.present {
            (&e.labels.right, 0)
        } else {
            (&e.labels.left, 1)
        };
        let (h0, _) = if a.labels.right.present {
            (&a.labels.right, 0)
        } else {
            (&a.labels.left, 1)
        };
        let m = |aa: &[f32]| rot::axis_angle_to_matrix([aa[0] as f64, aa[1] as f64, aa[2] as f64]);
        let target = egocentric_orientation(&models[side], [Side::Right, Side::Left][side]);
        let d = angle(&m(&h.global_orient), &target);
        assert!(
            d <= EGOCENTRIC_SPREAD_RAD + 1e-3,
            "seed {seed}: {:.1}° from the egocentric orientation",
            d.to_degrees()
        );
        near_ego += (d < EGOCENTRIC_SPREAD_RAD) as usize;
        near_random += (angle(&m(&h0.global_orient), &target) < EGOCENTRIC_SPREAD_RAD) as usize;
    }
    // Without the option the orientations are uniform: few fall inside a 45° ball (≈ 5 %).
    assert_eq!(near_ego, 24);
    assert!(
        near_random <= 8,
        "{near_random} of 24 uniform orientations within 45°"
    );
}
