//! Held-out evaluation (`train::evaluate`): label predictions score perfectly, a known
//! perturbation gives the expected numbers, the mean-pose predictor is finite with the
//! majority-class accuracy, and the model path runs on random tiny weights.

use crate::common::*;
use hopgpu::data::{Generator, Labels, SynthConfig, SynthSample};
use hopgpu::gpu::DType;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::hopformer::model::{Hopformer, HopformerConfig};
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::nn::WeightStore;
use hopgpu::object::TemplatePool;
use hopgpu::train::evaluate::{
    evaluate_model, evaluate_predictions, label_prediction, markdown, mean_pose_predictions,
    pool_classes, EvalSample, EvalTable,
};

const CFG: SynthConfig = SynthConfig {
    width: 64,
    height: 64,
    fixed_camera: true,

    plain_background: false,
    class_colours: false,
    close_framing: false,
    egocentric_hands: false,
};

/// Six samples of seeds 0..6 and the first articulated one of seeds 100.., so that AAE has a
/// sample.
fn held_out(g: &Generator) -> Vec<SynthSample> {
    let mut v: Vec<SynthSample> = (0..6).map(|s| g.sample(s, &CFG).unwrap()).collect();
    let art = (100..400)
        .map(|s| g.sample(s, &CFG).unwrap())
        .find(|s| s.labels.object.articulated)
        .expect("an articulated sample");
    v.push(art);
    v
}

fn eval_samples(v: &[SynthSample]) -> Vec<EvalSample<'_>> {
    v.iter()
        .map(|s| EvalSample {
            image: &s.image,
            labels: &s.labels,
        })
        .collect()
}

fn close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a}, expected {b}");
}

#[test]
fn label_predictions_score_perfectly_and_a_shift_gives_known_errors() {
    let g = Generator::synthetic().unwrap();
    let pool = TemplatePool::procedural().unwrap();
    let classes = pool_classes(&pool);
    let data = held_out(&g);
    let samples = eval_samples(&data);
    let n = samples.len();
    let preds: Vec<_> = samples
        .iter()
        .map(|s| label_prediction(s.labels, &classes).unwrap())
        .collect();
    let t: EvalTable = evaluate_predictions(&preds, &samples, &classes).unwrap();
    eprintln!("{}", markdown(&[("labels", &t)]));
    assert_eq!(t.samples, n);
    assert!(
        t.right_hands > 0 && t.left_hands > 0 && t.articulated > 0,
        "{t:?}"
    );
    assert_eq!(t.class_accuracy, 1.0);
    for (v, what) in [
        (t.mpjpe_mm, "MPJPE"),
        (t.mrrpe_ro_mm, "MRRPE r→o"),
        (t.mrrpe_lo_mm, "MRRPE l→o"),
        (t.object_translation_mm, "object translation"),
        (t.pose_l2_mm, "pose L2"),
        (t.aae_deg, "AAE"),
    ] {
        close(v, 0.0, 1e-3, what);
    }
    if t.hand_pairs > 0 {
        close(t.mrrpe_mm, 0.0, 1e-3, "MRRPE r→l");
    } else {
        assert!(t.mrrpe_mm.is_nan());
    }
    assert_eq!((t.sr_005, t.sr_010), (1.0, 1.0));
    assert_eq!((t.sr_005_symaware, t.sr_010_symaware), (1.0, 1.0));
    assert!(
        t.cdev_mm.is_finite() && (0.0..=3.0).contains(&t.cdev_mm),
        "CDev of the labels is their own contact distance (≤ 3 mm): {}",
        t.cdev_mm
    );

    // Every hand 10 mm along x, the object 10 mm along y, articulation + 0.1 rad, sample 0's
    // class wrong.
    let shifted: Vec<_> = preds
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut p = p.clone();
            for h in &mut p.hands {
                for v in h
                    .vertices
                    .chunks_exact_mut(3)
                    .chain(h.keypoints.chunks_exact_mut(3))
                {
                    v[0] += 0.01;
                }
                h.translation[0] += 0.01;
            }
            for c in &mut p.object_vertices {
                for v in c.chunks_exact_mut(3) {
                    v[1] += 0.01;
                }
            }
            p.object_translation[1] += 0.01;
            p.articulation += 0.1;
            if i == 0 {
                let k = p.class_probs.len();
                let c = (samples[0].labels.object.class + 1) % k;
                p.class_probs = vec![0.0; k];
                p.class_probs[c] = 1.0;
            }
            p
        })
        .collect();
    let s = evaluate_predictions(&shifted, &samples, &classes).unwrap();
    eprintln!("{}", markdown(&[("shifted", &s)]));
    close(s.mpjpe_mm, 0.0, 1e-3, "root-aligned MPJPE is unchanged");
    if s.hand_pairs > 0 {
        close(s.mrrpe_mm, 0.0, 1e-3, "both hands moved together");
    }
    let diag = 10.0 * 2f64.sqrt();
    close(s.mrrpe_ro_mm, diag, 1e-3, "MRRPE r→o");
    close(s.mrrpe_lo_mm, diag, 1e-3, "MRRPE l→o");
    close(s.object_translation_mm, 10.0, 1e-3, "object translation");
    close(s.pose_l2_mm, 10.0, 1e-3, "pose L2");
    close(s.aae_deg, 0.1f64.to_degrees(), 1e-4, "AAE");
    assert_eq!((s.sr_005, s.sr_010), (1.0, 1.0), "SR is root-relative");
    close(s.class_accuracy, (n - 1) as f64 / n as f64, 1e-12, "Cls");
    assert!(s.cdev_mm.is_finite() && s.cdev_mm > t.cdev_mm);

    // Mismatches are errors.
    assert!(evaluate_predictions(&preds[1..], &samples, &classes).is_err());
}

#[test]
fn mean_pose_predictor_is_finite_with_majority_class_accuracy() {
    let g = Generator::synthetic().unwrap();
    let classes = pool_classes(&TemplatePool::procedural().unwrap());
    let train: Vec<Labels> = (1000..1012)
        .map(|s| g.sample(s, &CFG).unwrap().labels)
        .collect();
    let train_refs: Vec<&Labels> = train.iter().collect();
    let data = held_out(&g);
    let samples = eval_samples(&data);
    let hands = [synthetic_hand(Side::Right), synthetic_hand(Side::Left)];
    let preds =
        mean_pose_predictions(&train_refs, &samples, [&hands[0], &hands[1]], &classes).unwrap();
    assert_eq!(preds.len(), samples.len());
    let mut votes = vec![0usize; classes.len()];
    for l in &train {
        votes[l.object.class] += 1;
    }
    let best = *votes.iter().max().unwrap();
    let majority = votes.iter().position(|&v| v == best).unwrap();
    assert!(preds.iter().all(|p| p.class() == majority));
    let t = evaluate_predictions(&preds, &samples, &classes).unwrap();
    eprintln!("{}", markdown(&[("mean pose", &t)]));
    let share = samples
        .iter()
        .filter(|s| s.labels.object.class == majority)
        .count() as f64
        / samples.len() as f64;
    close(
        t.class_accuracy,
        share,
        1e-12,
        "Cls = the majority class's share",
    );
    for (v, what) in [
        (t.mpjpe_mm, "MPJPE"),
        (t.mrrpe_ro_mm, "MRRPE r→o"),
        (t.mrrpe_lo_mm, "MRRPE l→o"),
        (t.object_translation_mm, "object translation"),
        (t.pose_l2_mm, "pose L2"),
        (t.aae_deg, "AAE"),
        (t.sr_005, "SR@0.05"),
        (t.sr_010, "SR@0.1"),
        (t.cdev_mm, "CDev"),
    ] {
        assert!(v.is_finite(), "{what}: {v}");
    }
    assert!(t.mpjpe_mm > 0.0 && t.object_translation_mm > 0.0);
    assert!((0.0..=1.0).contains(&t.sr_010) && t.sr_005 <= t.sr_010);

    // The mean of one label is that label: the CPU posing reproduces its hands and object.
    let one = samples
        .iter()
        .find(|s| s.labels.right.present && s.labels.left.present)
        .or(samples.first())
        .unwrap();
    let p =
        mean_pose_predictions(&[one.labels], &[*one], [&hands[0], &hands[1]], &classes).unwrap();
    let t = evaluate_predictions(&p, &[*one], &classes).unwrap();
    assert_eq!(t.class_accuracy, 1.0);
    for (v, what) in [
        (t.mpjpe_mm, "MPJPE"),
        (t.mrrpe_ro_mm, "MRRPE r→o"),
        (t.object_translation_mm, "object translation"),
        (t.pose_l2_mm, "pose L2"),
    ] {
        close(v, 0.0, 0.01, what);
    }
}

#[test]
fn model_evaluation_runs_on_random_tiny_weights() {
    let c = HopformerConfig::tiny();
    let store =
        WeightStore::from_bytes("tiny", &random_checkpoint(&c, DType::F32, 11).unwrap()).unwrap();
    let hands = [synthetic_hand(Side::Right), synthetic_hand(Side::Left)];
    let pool = TemplatePool::procedural().unwrap();
    let gp = gpu();
    let model = Hopformer::load(gp, &store, None, [&hands[0], &hands[1]], &pool).unwrap();
    let g = Generator::synthetic().unwrap();
    let data: Vec<SynthSample> = (0..3).map(|s| g.sample(s, &CFG).unwrap()).collect();
    let samples = eval_samples(&data);
    // Batches of 2: one full, one padded.
    let t = evaluate_model(gp, &model, &samples, 2).unwrap();
    eprintln!("{}", markdown(&[("random tiny", &t)]));
    assert_eq!(t.samples, 3);
    assert!((0.0..=1.0).contains(&t.class_accuracy));
    for (v, what) in [
        (t.mpjpe_mm, "MPJPE"),
        (t.object_translation_mm, "object translation"),
        (t.pose_l2_mm, "pose L2"),
        (t.sr_010, "SR@0.1"),
    ] {
        assert!(v.is_finite(), "{what}: {v}");
    }
}
