use crate::common::*;
use hopgpu::kernels::attention::{self, cpu, AttentionDesc, AttentionPath, Rows};
use hopgpu::kernels::linear::LinearVariant;

/// Every path this adapter can run.
fn paths() -> Vec<AttentionPath> {
    let mut v = vec![AttentionPath::Fused];
    for lv in [
        LinearVariant::Tiled,
        LinearVariant::RegisterBlocked,
        LinearVariant::Subgroup8,
    ] {
        if lv.supported(gpu()) {
            v.push(AttentionPath::Matmul(lv));
        }
    }
    v
}

fn check(bsz: usize, t: usize, s: usize, heads: usize, dh: usize, packed: bool, seed: u64) {
    let mut rng = Rng::new(seed);
    let w = heads * dh;
    let scale = 1.0 / (dh as f32).sqrt();
    let (q, k, v, desc);
    if packed {
        // Self-attention over one [B, T, 3w] projection: q | k | v side by side.
        let qkv = rng.vec(bsz * t * 3 * w, 2.0);
        q = qkv.clone();
        k = qkv.clone();
        v = qkv;
        desc = AttentionDesc {
            batch: bsz,
            t,
            s: t,
            heads,
            head_dim: dh,
            scale,
            q: Rows::packed(0, t, 3 * w),
            k: Rows::packed(w, t, 3 * w),
            v: Rows::packed(2 * w, t, 3 * w),
            out: Rows::packed(0, t, w),
        };
    } else {
        q = rng.vec(bsz * t * w, 2.0);
        k = rng.vec(bsz * s * w, 2.0);
        v = rng.vec(bsz * s * w, 2.0);
        desc = AttentionDesc {
            batch: bsz,
            t,
            s,
            heads,
            head_dim: dh,
            scale,
            q: Rows::packed(0, t, w),
            k: Rows::packed(0, s, w),
            v: Rows::packed(0, s, w),
            out: Rows::packed(0, t, w),
        };
    }
    let (tq, tk, tv) = (
        upload("q", &[q.len()], &q),
        upload("k", &[k.len()], &k),
        upload("v", &[v.len()], &v),
    );
    let mut want = vec![0.0; bsz * t * w];
    cpu::attention(&desc, &q, &k, &v, &mut want);
    for path in paths() {
        let out = poisoned("out", &[bsz, t, w]);
        let got = run_one(&out, |p, o| {
            let (qv, kv, vv) = (p.external(&tq), p.external(&tk), p.external(&tv));
            attention::attention_with(p, path, &desc, qv, kv, vv, o)
        });
        assert_close(
            &format!(
                "attention {path:?} b{bsz} t{t} s{} h{heads} dh{dh} packed={packed}",
                desc.s
            ),
            &got,
            &want,
            1e-4,
        );
    }
}

#[test]
fn cross_attention_any_token_counts_and_head_dims() {
    let mut seed = 20;
    for &(t, s) in &[(1usize, 1usize), (7, 33), (33, 7), (257, 5), (3, 1100)] {
        for &dh in &[1usize, 7, 33, 80] {
            seed += 1;
            check(2, t, s, 3, dh, false, seed);
        }
    }
}

#[test]
fn self_attention_with_packed_in_projection() {
    check(1, 257, 257, 2, 64, true, 40);
    check(3, 7, 7, 4, 8, true, 41);
    check(1, 1, 1, 1, 256, true, 42);
}

#[test]
fn head_dim_over_the_maximum_is_an_error() {
    let tq = upload("q", &[257], &[0.0; 257]);
    let out = poisoned("out", &[257]);
    let mut plan = hopgpu::PlanBuilder::new(gpu());
    let (q, o) = (plan.external(&tq), plan.external(&out));
    let desc = AttentionDesc {
        batch: 1,
        t: 1,
        s: 1,
        heads: 1,
        head_dim: 257,
        scale: 1.0,
        q: Rows::packed(0, 1, 257),
        k: Rows::packed(0, 1, 257),
        v: Rows::packed(0, 1, 257),
        out: Rows::packed(0, 1, 257),
    };
    let e = attention::attention(&mut plan, &desc, q, q, q, o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("257"), "{e}");
}
