use crate::common::*;
use hopgpu::kernels::object_pose::{self, Hinge};
use hopgpu::kernels::object_pose_backward::{self, cpu, PoseGrads};
use hopgpu::kernels::rotations::cpu::rot6d_to_matrix;
use hopgpu::kernels::rotations_backward::cpu::rot6d_to_matrix_backward;
use hopgpu::{PlanBuilder, Tensor};

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn hinge(rng: &mut Rng) -> Hinge {
    let a = [rng.uniform(), rng.uniform(), rng.uniform() + 1.5];
    let n = a.iter().map(|x| x * x).sum::<f32>().sqrt();
    Hinge {
        pivot: [
            rng.uniform() * 0.1,
            rng.uniform() * 0.1,
            rng.uniform() * 0.1,
        ],
        axis: a.map(|x| x / n),
    }
}

/// A template of n points, about half of them in the top part.
fn template(rng: &mut Rng, n: usize) -> (Vec<f32>, Vec<f32>) {
    let pts = rng.vec(3 * n, 0.15);
    let top = (0..n).map(|_| (rng.uniform() > 0.0) as u8 as f32).collect();
    (pts, top)
}

/// A rotation matrix from a well-conditioned 6D, as f32.
fn rotation(rng: &mut Rng) -> [f32; 9] {
    let mut d: [f64; 6] = std::array::from_fn(|_| rng.uniform() as f64);
    d[0] += 1.5;
    d[4] += 1.5;
    rot6d_to_matrix(d).map(|x| x as f32)
}

#[test]
fn twin_forward_is_the_forward_twin() {
    let mut rng = Rng::new(1600);
    let h = hinge(&mut rng);
    let (pts, top) = template(&mut rng, 50);
    let r = rotation(&mut rng);
    let t = [0.1, -0.2, 0.6];
    let a = 0.7f32;
    let want = object_pose::cpu::pose(&h, &pts, &top, &r, t, a);
    let got = cpu::pose_f64(
        &h,
        &f64s(&pts),
        &top,
        &r.map(|x| x as f64),
        t.map(|x| x as f64),
        a as f64,
    );
    let got: Vec<f32> = got.iter().map(|&x| x as f32).collect();
    assert_close("pose_f64 vs pose", &got, &want, 1e-6);
}

#[test]
fn twin_matches_central_differences() {
    let mut rng = Rng::new(1601);
    let mut worst = 0.0f64;
    for trial in 0..20 {
        let h = hinge(&mut rng);
        let n = 1 + trial * 3;
        let (pts, top) = template(&mut rng, n);
        let pts = f64s(&pts);
        let g = f64s(&rng.vec(3 * n, 1.0));
        // Parameters: d6 (6), t (3), θ (1), the rotation through rot6d_to_matrix.
        let mut x = [0.0f64; 10];
        for (k, v) in x.iter_mut().enumerate() {
            *v = rng.uniform() as f64 * if k < 6 { 1.0 } else { 1.5 };
        }
        x[0] += 1.5;
        x[4] += 1.5;
        let split = |x: &[f64; 10]| {
            let r = rot6d_to_matrix(x[..6].try_into().unwrap());
            (r, [x[6], x[7], x[8]], x[9])
        };
        let loss = |x: &[f64; 10]| -> f64 {
            let (r, t, a) = split(x);
            let out = cpu::pose_f64(&h, &pts, &top, &r, t, a);
            out.iter().zip(&g).map(|(a, b)| a * b).sum()
        };
        let (r, _, a) = split(&x);
        let (gr, gt, ga) = cpu::pose_backward(&h, &pts, &top, &r, a, &g);
        let gd6 = rot6d_to_matrix_backward(x[..6].try_into().unwrap(), gr);
        let an: Vec<f64> = gd6.iter().chain(&gt).chain(&[ga]).copied().collect();
        let step = 1e-5;
        let fd: Vec<f64> = (0..10)
            .map(|k| {
                let d = |h: f64| {
                    let (mut p, mut m) = (x, x);
                    p[k] += h;
                    m[k] -= h;
                    (loss(&p) - loss(&m)) / (2.0 * h)
                };
                (4.0 * d(step / 2.0) - d(step)) / 3.0
            })
            .collect();
        let norm = fd.iter().map(|v| v * v).sum::<f64>().sqrt();
        let err = fd
            .iter()
            .zip(&an)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt()
            / norm;
        worst = worst.max(err);
        assert!(
            err <= 1e-6,
            "trial {trial}: relative error {err:.2e}\nfd {fd:?}\ntwin {an:?}"
        );
        // ∂L/∂R itself, against differences of the (linear) map R ↦ L.
        for k in 0..9 {
            let mut rp = r;
            rp[k] += 1.0;
            let l1: f64 = cpu::pose_f64(&h, &pts, &top, &rp, [0.0; 3], a)
                .iter()
                .zip(&g)
                .map(|(a, b)| a * b)
                .sum();
            let l0: f64 = cpu::pose_f64(&h, &pts, &top, &r, [0.0; 3], a)
                .iter()
                .zip(&g)
                .map(|(a, b)| a * b)
                .sum();
            assert!(
                ((l1 - l0) - gr[k]).abs() <= 1e-9 * (1.0 + gr[k].abs()),
                "∂L/∂R[{k}]"
            );
        }
    }
    eprintln!("object pose backward twin (through d6) vs central differences: worst {worst:.2e}");
}

struct Case {
    h: Hinge,
    b: usize,
    n: usize,
    pts: Vec<f32>,
    top: Vec<f32>,
    rot: Vec<f32>,
    angle: Vec<f32>,
    grads: Vec<f32>,
}

impl Case {
    fn new(rng: &mut Rng, b: usize, n: usize) -> Case {
        let h = hinge(rng);
        let (pts, top) = template(rng, n);
        let rot = (0..b).flat_map(|_| rotation(rng)).collect();
        let angle = rng.vec(b, 1.5);
        let grads = rng.vec(3 * n * b, 1.0);
        Case {
            h,
            b,
            n,
            pts,
            top,
            rot,
            angle,
            grads,
        }
    }
    /// The twin on the values the GPU sees: [B·9 | B·3 | B].
    fn twin(&self) -> Vec<f32> {
        let (mut r, mut t, mut a) = (vec![], vec![], vec![]);
        for k in 0..self.b {
            let rot: [f64; 9] = f64s(&self.rot[9 * k..9 * k + 9]).try_into().unwrap();
            let g = f64s(&self.grads[3 * self.n * k..3 * self.n * (k + 1)]);
            let (gr, gt, ga) = cpu::pose_backward(
                &self.h,
                &f64s(&self.pts),
                &self.top,
                &rot,
                self.angle[k] as f64,
                &g,
            );
            r.extend(gr);
            t.extend(gt);
            a.push(ga);
        }
        r.iter().chain(&t).chain(&a).map(|&x| x as f32).collect()
    }
    fn tensors(&self) -> [Tensor; 5] {
        let (b, n) = (self.b, self.n);
        [
            upload("points", &[n, 3], &self.pts),
            upload("top", &[n], &self.top),
            upload("rot", &[b, 9], &self.rot),
            upload("angle", &[b], &self.angle),
            upload("grads", &[b, n, 3], &self.grads),
        ]
    }
}

/// Runs the backward (optionally twice into the same outputs, the second accumulating) and
/// downloads [∂R | ∂t | ∂θ].
fn run(
    c: &Case,
    inputs: &[Tensor; 5],
    chunk: Option<usize>,
    twice: Option<&[Tensor; 5]>,
) -> Vec<f32> {
    let g = gpu();
    let outs = [
        poisoned("grad_rot", &[c.b, 9]),
        poisoned("grad_transl", &[c.b, 3]),
        poisoned("grad_angle", &[c.b]),
    ];
    let mut plan = PlanBuilder::new(g);
    let o = PoseGrads {
        rot: plan.external(&outs[0]),
        transl: plan.external(&outs[1]),
        angle: plan.external(&outs[2]),
    };
    let record = |plan: &mut PlanBuilder, t: &[Tensor; 5], acc: bool| {
        let v: Vec<_> = t.iter().map(|t| plan.external(t)).collect();
        match chunk {
            Some(ch) => object_pose_backward::pose_backward_with_chunk(
                plan, &c.h, c.b, v[0], v[1], v[2], v[3], v[4], o, acc, ch,
            ),
            None => object_pose_backward::pose_backward(
                plan, &c.h, c.b, v[0], v[1], v[2], v[3], v[4], o, acc,
            ),
        }
        .expect("record")
    };
    record(&mut plan, inputs, false);
    if let Some(t2) = twice {
        record(&mut plan, t2, true);
    }
    let plan = plan.build().expect("build");
    plan.run(g).expect("run");
    outs.iter()
        .flat_map(|t| g.download(t).expect("download"))
        .collect()
}

#[test]
fn gpu_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(1602);
    for &b in &[1usize, 3, 7] {
        for &n in AWKWARD.iter().chain(&[2001usize]) {
            let c = Case::new(&mut rng, b, n);
            let t = c.tensors();
            let want = c.twin();
            for chunk in [Some(64), Some(192), None] {
                let got = run(&c, &t, chunk, None);
                // ∂θ on its own too, so that the larger ∂R cannot hide it.
                let what = format!("∂θ B={b} N={n} chunk {chunk:?}");
                assert_close(&what, &got[12 * b..], &want[12 * b..], 1e-4);
                assert_close(
                    &format!("object pose backward B={b} N={n} chunk {chunk:?}"),
                    &got,
                    &want,
                    1e-4,
                );
            }
        }
    }
}

#[test]
fn gpu_reduces_past_the_loop_limit_deterministically() {
    let mut rng = Rng::new(1603);
    let c = Case::new(&mut rng, 2, 70_000);
    let t = c.tensors();
    let want = c.twin();
    // Default chunks (18 per hypothesis on CPUs), and 64-point chunks: 1,094 of them.
    for chunk in [None, Some(64)] {
        let got = run(&c, &t, chunk, None);
        let e = rel_err(&got, &want);
        eprintln!("object pose backward B=2 N=70000 chunk {chunk:?}: relative error {e:.2e}");
        assert!(e <= 1e-4, "chunk {chunk:?}: {e:.2e}");
        let again = run(&c, &t, chunk, None);
        assert!(
            got.iter()
                .zip(&again)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "two runs differ"
        );
    }
}

#[test]
fn gpu_accumulates_a_second_point_set() {
    let mut rng = Rng::new(1604);
    let c = Case::new(&mut rng, 3, 257);
    let mut k = Case::new(&mut rng, 3, 21);
    // The keypoints are posed with the same hinge and parameters.
    (k.h, k.rot, k.angle) = (c.h, c.rot.clone(), c.angle.clone());
    let (tc, tk) = (c.tensors(), k.tensors());
    let got = run(&c, &tc, None, Some(&tk));
    let want: Vec<f32> = c.twin().iter().zip(k.twin()).map(|(a, b)| a + b).collect();
    assert_close("object pose backward, accumulated", &got, &want, 1e-4);
}

#[test]
fn bad_shapes_name_the_tensor() {
    let mut rng = Rng::new(1605);
    let c = Case::new(&mut rng, 2, 10);
    let t = c.tensors();
    let g = gpu();
    let bad_grads = upload("my_bad_grads", &[2, 9, 3], &vec![0.0; 54]);
    let bad_top = upload("my_bad_top", &[9], &[0.0; 9]);
    let outs = [
        upload("gr", &[2, 9], &[0.0; 18]),
        upload("gt", &[2, 3], &[0.0; 6]),
        upload("my_bad_ga", &[3], &[0.0; 3]),
    ];
    for (which, name) in [(0, "my_bad_grads"), (1, "my_bad_top"), (2, "my_bad_ga")] {
        let mut plan = PlanBuilder::new(g);
        let v: Vec<_> = t.iter().map(|t| plan.external(t)).collect();
        let (mut top, mut grads) = (v[1], v[4]);
        let ga = if which == 2 {
            plan.external(&outs[2])
        } else {
            plan.external(&t[3])
        };
        if which == 0 {
            grads = plan.external(&bad_grads);
        }
        if which == 1 {
            top = plan.external(&bad_top);
        }
        let o = PoseGrads {
            rot: plan.external(&outs[0]),
            transl: plan.external(&outs[1]),
            angle: ga,
        };
        let e = object_pose_backward::pose_backward(
            &mut plan, &c.h, 2, v[0], top, v[2], v[3], grads, o, false,
        )
        .unwrap_err();
        assert!(e.to_string().contains(name), "{e}");
    }
}
