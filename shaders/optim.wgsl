// Adam, PyTorch `torch.optim.Adam` semantics (no weight decay, no amsgrad), one invocation per
// parameter element of B hypotheses × P parameters:
//   t  = step + 1                       (step: completed steps, a u32 on the device)
//   m ← β1 m + (1 − β1) g,   v ← β2 v + (1 − β2) g²
//   θ ← θ − (lr / (1 − β1ᵗ)) · m / (√v / √(1 − β2ᵗ) + ε)
// lr [P] per parameter; lr = 0 leaves θ untouched (the moments still update). The bias
// corrections 1 − βᵗ = −expm1(t ln β) are formed without cancellation (ln β comes from the host
// in f64), so that t = 1 with β2 = 0.999 is as exact as f32 allows.
// `adam_tick` increments step (one invocation); run it after every `adam` of a step.

struct Params {
    n: u32,
    per: u32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    ln_beta1: f32,
    ln_beta2: f32,
    _p0: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> params: array<f32>;
@group(0) @binding(2) var<storage, read_write> moments: array<f32>;
@group(0) @binding(3) var<storage, read> grads: array<f32>;
@group(0) @binding(4) var<storage, read> lr: array<f32>;
// read_write so that `adam_tick` can share the declaration; `adam` only reads it.
@group(0) @binding(5) var<storage, read_write> step: array<u32>;

// 1 − exp(x) for x ≤ 0, relative error ~1 ulp: Taylor series of expm1 near 0, else 1 − exp(x).
fn one_minus_exp(x: f32) -> f32 {
    if (x > -0.5) {
        var r = 1.0;
        for (var k = 10u; k >= 2u; k--) {
            r = 1.0 + x * r / f32(k);
        }
        return -x * r;
    }
    return 1.0 - exp(x);
}

@compute @workgroup_size(64)
fn adam(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= p.n) { return; }
    let t = f32(step[0] + 1u);
    let g = grads[i];
    let m = p.beta1 * moments[2u * i] + (1.0 - p.beta1) * g;
    let v = p.beta2 * moments[2u * i + 1u] + (1.0 - p.beta2) * g * g;
    moments[2u * i] = m;
    moments[2u * i + 1u] = v;
    let rate = lr[i % p.per];
    if (rate != 0.0) {
        let bc1 = one_minus_exp(t * p.ln_beta1);
        let bc2 = one_minus_exp(t * p.ln_beta2);
        let denom = sqrt(v) / sqrt(bc2) + p.eps;
        params[i] = params[i] - (rate / bc1) * (m / denom);
    }
}

@compute @workgroup_size(1)
fn adam_tick() {
    step[0] = step[0] + 1u;
}
