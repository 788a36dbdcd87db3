//! Targets: evaluation files (`metrics::format::read_prediction` / `read_ground_truth`) and a
//! prediction / ground-truth pair read and evaluated (`metrics::evaluate_sequence`), checking
//! that no NaN or infinity in the data is silently dropped from a mean and that no metric comes
//! out infinite.

use glam::Vec3;

use super::mutate;
use super::{archive, rejected_naming, unarchive, Ctx, Outcome, Rng, Target};
use hopgpu::metrics::data::HAND_JOINTS;
use hopgpu::metrics::format::{
    names, read_ground_truth, read_pair, read_prediction, write_ground_truth, write_prediction,
    SequencePair,
};
use hopgpu::metrics::{
    evaluate_sequence, EvalConfig, Frames, GroundTruth, HandFrames, Prediction, Side, SymmetryMode,
};

const T: usize = 16;
const HAND_VERTS: usize = 10;
const OBJECT_VERTS: usize = 8;

fn object_point(t: usize, i: usize) -> Vec3 {
    let c = Vec3::new(
        if i & 1 == 0 { -0.03 } else { 0.03 },
        if i & 2 == 0 { 0.0 } else { 0.06 },
        if i & 4 == 0 { -0.03 } else { 0.03 },
    );
    c + Vec3::new(0.002 * t as f32, 0.0, 0.5)
}

fn hand(t: usize, dx: f32) -> HandFrames {
    HandFrames {
        // Vertices 0..4 touch object vertices (2 mm off), the others are a few cm away.
        verts: Frames::from_fn(T, HAND_VERTS, |f, i| {
            let base = object_point(f, i % OBJECT_VERTS);
            if i < 4 {
                base + Vec3::new(dx + 0.002, 0.0, 0.0)
            } else {
                base + Vec3::new(dx + 0.04, 0.01 * i as f32, 0.0)
            }
        }),
        joints: Frames::from_fn(T, HAND_JOINTS, |f, j| {
            object_point(f, 0) + Vec3::new(dx + 0.05, 0.004 * j as f32, 0.001 * t as f32)
        }),
    }
}

fn ground_truth() -> GroundTruth {
    let mut is_valid = vec![true; T];
    is_valid[3] = false;
    let mut left_valid = vec![true; T];
    left_valid[0] = false;
    GroundTruth {
        right: hand(0, 0.0),
        left: hand(1, -0.1),
        object: Frames::from_fn(T, OBJECT_VERTS, object_point),
        radian: Some((0..T).map(|t| 0.05 * t as f32).collect()),
        class: Some(vec![2; T]),
        is_valid,
        right_valid: vec![true; T],
        left_valid,
        part_ids: Some(vec![1, 1, 2, 2, 2, 2, 1, 1]),
        diameter: Some(0.1),
        symmetric: true,
    }
}

fn prediction(gt: &GroundTruth) -> Prediction {
    let shift = |f: &Frames, d: Vec3| {
        Frames::from_fn(f.num_frames(), f.num_points(), |t, i| {
            f.as_slice()[t * f.num_points() + i] + d * (1.0 + 0.1 * t as f32)
        })
    };
    let h = |hf: &HandFrames, d: Vec3| HandFrames {
        verts: shift(&hf.verts, d),
        joints: shift(&hf.joints, d),
    };
    Prediction {
        right: h(&gt.right, Vec3::new(0.003, 0.0, 0.001)),
        left: h(&gt.left, Vec3::new(-0.002, 0.001, 0.0)),
        object: shift(&gt.object, Vec3::new(0.0, 0.002, -0.001)),
        radian: gt
            .radian
            .as_ref()
            .map(|r| r.iter().map(|x| x + 0.02).collect()),
        class: Some((0..T as i64).map(|t| 2 + (t % 5 == 0) as i64).collect()),
    }
}

struct Seeds {
    gt: Vec<Vec<u8>>,
    pred: Vec<Vec<u8>>,
}

fn seed_files() -> Seeds {
    let ctx = Ctx::new("eval-seeds");
    let gt = ground_truth();
    let pred = prediction(&gt);
    let mut minimal = gt.clone();
    minimal.radian = None;
    minimal.class = None;
    minimal.part_ids = None;
    minimal.diameter = None;
    minimal.symmetric = false;
    let mut min_pred = pred.clone();
    min_pred.radian = None;
    min_pred.class = None;
    let mut out = Seeds {
        gt: vec![],
        pred: vec![],
    };
    for (i, (g, p)) in [(gt, pred), (minimal, min_pred)].iter().enumerate() {
        let gp = ctx.dir().join(format!("gt{i}.safetensors"));
        let pp = ctx.dir().join(format!("pred{i}.safetensors"));
        write_ground_truth(&gp, g).expect("writing the seed ground truth");
        write_prediction(&pp, p).expect("writing the seed prediction");
        out.gt.push(std::fs::read(&gp).expect("reading a seed"));
        out.pred.push(std::fs::read(&pp).expect("reading a seed"));
    }
    out
}

const NAMES: [&str; 13] = [
    names::RIGHT_VERTS,
    names::LEFT_VERTS,
    names::RIGHT_JOINTS,
    names::LEFT_JOINTS,
    names::OBJECT_VERTS,
    names::RADIAN,
    names::CLASS,
    names::IS_VALID,
    names::RIGHT_VALID,
    names::LEFT_VALID,
    names::PART_IDS,
    names::DIAMETER,
    names::SYMMETRIC,
];

fn st_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    mutate::safetensors(rng, data, others, &NAMES)
}

fn prediction_seeds() -> Vec<Vec<u8>> {
    seed_files().pred
}

fn ground_truth_seeds() -> Vec<Vec<u8>> {
    seed_files().gt
}

fn prediction_run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let p = ctx.file("fuzz-pred.safetensors", input);
    match read_prediction(&p) {
        Ok(_) => Outcome::Accepted,
        Err(e) => rejected_naming(&e, "fuzz-pred.safetensors"),
    }
}

fn ground_truth_run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let p = ctx.file("fuzz-gt.safetensors", input);
    match read_ground_truth(&p) {
        Ok(_) => Outcome::Accepted,
        Err(e) => rejected_naming(&e, "fuzz-gt.safetensors"),
    }
}

pub static PREDICTION: Target = Target {
    name: "eval_prediction",
    about: "evaluation prediction files: metrics::format::read_prediction",
    seeds: prediction_seeds,
    mutate: st_mutate,
    run: prediction_run,
    max_len: 1 << 17,
    alloc_limit: 64 << 20,
    test_iterations: 4000,
};

pub static GROUND_TRUTH: Target = Target {
    name: "eval_ground_truth",
    about: "evaluation ground-truth files: metrics::format::read_ground_truth",
    seeds: ground_truth_seeds,
    mutate: st_mutate,
    run: ground_truth_run,
    max_len: 1 << 17,
    alloc_limit: 64 << 20,
    test_iterations: 4000,
};

// ------------------------------------------------------------------------------------------

fn pair_seeds() -> Vec<Vec<u8>> {
    let s = seed_files();
    s.gt.into_iter()
        .zip(s.pred)
        .map(|(g, p)| {
            archive(&[
                ("pred.safetensors".to_string(), p),
                ("gt.safetensors".to_string(), g),
            ])
        })
        .collect()
}

fn pair_by_name(_: &str, rng: &mut Rng, data: &[u8], donors: &[Vec<u8>]) -> Vec<u8> {
    st_mutate(rng, data, donors)
}

fn pair_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    mutate::archive_mutate(rng, data, others, pair_by_name)
}

/// The first point of `f` in a frame where `used[t]` that is not finite.
fn first_non_finite(f: &Frames, used: &[bool]) -> Option<(usize, usize)> {
    let n = f.num_points();
    (0..f.num_frames())
        .filter(|&t| used.get(t) == Some(&true))
        .find_map(|t| {
            (0..n)
                .find(|&i| !f.as_slice()[t * n + i].is_finite())
                .map(|i| (t, i))
        })
}

/// A value that enters a metric and is not finite: (tensor, frame, point).
fn non_finite_input(p: &Prediction, g: &GroundTruth) -> Option<String> {
    let (rv, lv) = (g.hand_valid(Side::Right), g.hand_valid(Side::Left));
    let checks: [(&str, &Frames, &[bool]); 10] = [
        ("pred object", &p.object, &g.is_valid),
        ("gt object", &g.object, &g.is_valid),
        ("pred right verts", &p.right.verts, &rv),
        ("gt right verts", &g.right.verts, &rv),
        ("pred right joints", &p.right.joints, &rv),
        ("gt right joints", &g.right.joints, &rv),
        ("pred left verts", &p.left.verts, &lv),
        ("gt left verts", &g.left.verts, &lv),
        ("pred left joints", &p.left.joints, &lv),
        ("gt left joints", &g.left.joints, &lv),
    ];
    for (what, f, used) in checks {
        if let Some((t, i)) = first_non_finite(f, used) {
            return Some(format!("{what} frame {t} point {i}"));
        }
    }
    if let (Some(pr), Some(gr)) = (&p.radian, &g.radian) {
        for (t, g_r) in gr.iter().enumerate() {
            let valid = g.is_valid.get(t) == Some(&true);
            if valid && !(pr.get(t).is_some_and(|x| x.is_finite()) && g_r.is_finite()) {
                return Some(format!("radian frame {t}"));
            }
        }
    }
    None
}

fn pair_run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let Some(files) = unarchive(input) else {
        return Outcome::Rejected("not an archive".into());
    };
    let dir = ctx.case_dir(&files);
    let pair = SequencePair {
        name: "fuzz".into(),
        pred: dir.join("pred.safetensors"),
        gt: dir.join("gt.safetensors"),
    };
    let (pred, gt) = match read_pair(&pair) {
        Ok(x) => x,
        Err(e) => {
            let msg = e.to_string();
            if msg.contains("pred.safetensors") || msg.contains("gt.safetensors") {
                return Outcome::Rejected(msg);
            }
            return Outcome::Bug(format!(
                "the error names neither file: {}",
                super::first_line(&msg)
            ));
        }
    };
    let cfg = EvalConfig {
        symmetry: SymmetryMode::Always,
        ..Default::default()
    };
    match evaluate_sequence("fuzz", &pred, &gt, &cfg) {
        Ok(m) => {
            if let Some(what) = non_finite_input(&pred, &gt) {
                return Outcome::Bug(format!(
                    "evaluated although a value entering a metric is not finite ({what})"
                ));
            }
            for (k, v) in m.means() {
                if v.is_infinite() {
                    return Outcome::Bug(format!("metric `{k}` is {v}"));
                }
            }
            Outcome::Accepted
        }
        Err(e) => Outcome::Rejected(e.to_string()),
    }
}

pub static EVAL_PAIR: Target = Target {
    name: "eval_pair",
    about: "a prediction / ground-truth pair read and evaluated (metrics::evaluate_sequence): nothing non-finite may enter or leave a mean",
    seeds: pair_seeds,
    mutate: pair_mutate,
    run: pair_run,
    max_len: 1 << 18,
    alloc_limit: 64 << 20,
    test_iterations: 2500,
};
