//! Training state: AdamW checkpoints save and resume bit for bit, and loading refuses files
//! that do not fit the optimiser, naming the file and the tensor or field.

use crate::common::*;
use hopgpu::kernels::elementwise;
use hopgpu::kernels::optim::{AdamWConfig, ParamGroup, Schedule};
use hopgpu::train::{checkpoint, AdamWState, Progress};
use hopgpu::PlanBuilder;

/// A checkpoint's tensors as written: (name, dtype, shape, bytes).
type Tensors = Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>;
type Meta = std::collections::HashMap<String, String>;
type Edit = Box<dyn Fn(&mut Tensors, &mut Meta)>;

const P: usize = 1001;

fn groups() -> Vec<ParamGroup> {
    vec![
        ParamGroup {
            name: "weights".into(),
            len: 700,
            lr_scale: 1.0,
            weight_decay: 0.05,
        },
        ParamGroup {
            name: "norms".into(),
            len: 301,
            lr_scale: 1.0,
            weight_decay: 0.0,
        },
    ]
}

fn config() -> AdamWConfig {
    let mut c = AdamWConfig::new(Schedule {
        lr_start: 1e-3,
        lr_max: 0.05,
        lr_min: 1e-3,
        warmup: 2,
        total: 8,
    });
    c.max_grad_norm = Some(0.5);
    c.grad_scale = 0.5;
    c
}

fn inputs() -> (Vec<f32>, Vec<f32>) {
    let mut rng = Rng::new(900);
    (rng.vec(P, 1.0), rng.vec(P, 1.0))
}

/// Runs `submits` submits of `k` steps on ½‖θ − c‖² (∂ = θ − c, on the GPU).
fn train(state: &AdamWState, neg_target: &hopgpu::Tensor, k: usize, submits: usize) {
    let g = gpu();
    let mut plan = PlanBuilder::new(g);
    let (p, n) = (plan.external(&state.params), plan.external(neg_target));
    for s in 0..k {
        let grads = plan.temp(&format!("grads {s}"), &[P]).unwrap();
        elementwise::add(&mut plan, p, n, grads).unwrap();
        state.record_step(&mut plan, grads).unwrap();
    }
    let plan = plan.build().unwrap();
    for _ in 0..submits {
        plan.run(g).unwrap();
    }
}

fn bits(t: &hopgpu::Tensor) -> Vec<u32> {
    gpu()
        .download(t)
        .unwrap()
        .iter()
        .map(|x| x.to_bits())
        .collect()
}

fn tempdir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hopgpu-train-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn resume_from_a_checkpoint_is_bit_identical_to_not_stopping() {
    let g = gpu();
    let (init, target) = inputs();
    let neg: Vec<f32> = target.iter().map(|x| -x).collect();
    let tn = upload("-c", &[P], &neg);
    // 8 steps straight (2 submits of 4: through the warm-up, the cosine and its end).
    let straight = AdamWState::new(g, config(), groups(), &init).unwrap();
    train(&straight, &tn, 4, 2);
    assert_eq!(straight.read_step(g).unwrap(), 8);

    // 4 steps, save, load into a fresh state and a fresh plan, 4 steps.
    let dir = tempdir("resume");
    let path = dir.join("ckpt.safetensors");
    let first = AdamWState::new(g, config(), groups(), &init).unwrap();
    train(&first, &tn, 4, 1);
    let progress = Progress {
        seed: 0xdead_beef_1234,
        epoch: 3,
        cursor: 4097,
    };
    checkpoint::save(&path, g, &first, &progress).unwrap();
    drop(first);
    let (resumed, got_progress) = checkpoint::load(&path, g, &config(), &groups()).unwrap();
    assert_eq!(got_progress, progress);
    assert_eq!(resumed.read_step(g).unwrap(), 4);
    train(&resumed, &tn, 4, 1);
    assert_eq!(resumed.read_step(g).unwrap(), 8);
    assert!(
        bits(&resumed.params) == bits(&straight.params),
        "parameters differ after resume"
    );
    assert!(
        bits(&resumed.moments) == bits(&straight.moments),
        "moments differ after resume"
    );
    assert!(bits(&straight.params) != init.iter().map(|x| x.to_bits()).collect::<Vec<_>>());
    // Saved atomically: no temporary file is left beside it.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names, vec!["ckpt.safetensors".to_string()]);
    // Saving over an existing checkpoint replaces it.
    checkpoint::save(
        &path,
        g,
        &resumed,
        &Progress {
            epoch: 4,
            ..progress
        },
    )
    .unwrap();
    let (again, p2) = checkpoint::load(&path, g, &config(), &groups()).unwrap();
    assert_eq!(p2.epoch, 4);
    assert_eq!(again.read_step(g).unwrap(), 8);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A checkpoint file written by hand, with `edit` applied to its tensors and metadata.
fn tampered(
    path: &std::path::Path,
    edit: impl FnOnce(
        &mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>,
        &mut std::collections::HashMap<String, String>,
    ),
) {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut md = header.metadata().clone().unwrap();
    let mut t: Vec<_> = st
        .iter()
        .map(|(n, v)| {
            (
                n.to_string(),
                v.dtype(),
                v.shape().to_vec(),
                v.data().to_vec(),
            )
        })
        .collect();
    edit(&mut t, &mut md);
    let views: Vec<_> = t
        .iter()
        .map(|(n, d, s, b)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap(),
            )
        })
        .collect();
    std::fs::write(path, safetensors::serialize(views, Some(md)).unwrap()).unwrap();
}

#[test]
fn loading_refuses_what_does_not_fit_naming_file_and_tensor() {
    let g = gpu();
    let (init, _) = inputs();
    let state = AdamWState::new(g, config(), groups(), &init).unwrap();
    let dir = tempdir("refuse");
    let good = dir.join("good.safetensors");
    checkpoint::save(&good, g, &state, &Progress::default()).unwrap();
    let err = |path: &std::path::Path, cfg: &AdamWConfig, gr: &[ParamGroup]| -> String {
        let e = checkpoint::load(path, g, cfg, gr).unwrap_err().to_string();
        assert!(e.contains(&path.display().to_string()), "{e}");
        e
    };
    // A different config or groups.
    let mut other = config();
    other.grad_scale = 0.25;
    assert!(err(&good, &other, &groups()).contains("grad_scale"));
    let mut other = config();
    other.schedule.total = 9;
    assert!(err(&good, &other, &groups()).contains("schedule"));
    let mut gr = groups();
    gr[1].weight_decay = 0.01;
    assert!(err(&good, &config(), &gr).contains("groups"));
    // Tensors mis-shaped, of the wrong dtype, missing, unexpected, non-finite.
    let cases: Vec<(&str, Edit)> = vec![
        (
            "adamw.moments",
            Box::new(
                |t: &mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>, _: &mut _| {
                    let m = t.iter_mut().find(|x| x.0 == "adamw.moments").unwrap();
                    m.2 = vec![2 * P];
                },
            ),
        ),
        (
            "adamw.step",
            Box::new(
                |t: &mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>, _: &mut _| {
                    let m = t.iter_mut().find(|x| x.0 == "adamw.step").unwrap();
                    m.1 = safetensors::Dtype::F32;
                },
            ),
        ),
        (
            "missing tensor `params`",
            Box::new(
                |t: &mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>, _: &mut _| {
                    t.retain(|x| x.0 != "params");
                },
            ),
        ),
        (
            "unexpected tensor `extra`",
            Box::new(
                |t: &mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>, _: &mut _| {
                    t.push(("extra".into(), safetensors::Dtype::F32, vec![1], vec![0; 4]));
                },
            ),
        ),
        (
            "`params` holds 1 NaN",
            Box::new(
                |t: &mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>, _: &mut _| {
                    let m = t.iter_mut().find(|x| x.0 == "params").unwrap();
                    m.3[8..12].copy_from_slice(&f32::NAN.to_le_bytes());
                },
            ),
        ),
        (
            "the metadata says 0",
            Box::new(
                |t: &mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>, _: &mut _| {
                    let m = t.iter_mut().find(|x| x.0 == "adamw.step").unwrap();
                    m.3 = 5u32.to_le_bytes().to_vec();
                },
            ),
        ),
        (
            "`format`",
            Box::new(
                |_: &mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>,
                 md: &mut std::collections::HashMap<String, String>| {
                    md.insert("format".into(), "something else".into());
                },
            ),
        ),
        (
            "`training`",
            Box::new(
                |_: &mut Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)>,
                 md: &mut std::collections::HashMap<String, String>| {
                    md.insert("training".into(), "{ not json".into());
                },
            ),
        ),
    ];
    for (i, (want, edit)) in cases.iter().enumerate() {
        let path = dir.join(format!("bad{i}.safetensors"));
        std::fs::copy(&good, &path).unwrap();
        tampered(&path, |t, md| edit(t, md));
        let e = err(&path, &config(), &groups());
        assert!(e.contains(want), "case {i}: `{e}` does not name {want}");
    }
    // Not a safetensors file at all; a missing file.
    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"not a checkpoint").unwrap();
    err(&junk, &config(), &groups());
    err(&dir.join("absent.safetensors"), &config(), &groups());
    // The good file still loads.
    checkpoint::load(&good, g, &config(), &groups()).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}
