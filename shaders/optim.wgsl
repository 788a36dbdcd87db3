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

// ---------------------------------------------------------------------------------------------
// AdamW, PyTorch `torch.optim.AdamW` semantics, over one flat parameter tensor [P] (f32 master
// weights), with a device-side learning-rate schedule, gradient scaling and optional global-norm
// clipping. Its entry points declare their own parameter blocks at binding 0 and their own
// views of bindings 1 and 4 (each entry point uses one of them); the numbering is the file's:
//   0 uniform · 1 params (or the buffer `zero_grads` clears) · 2 moments [P, 2] · 3 grads ·
//   4 groups [P, 2] = (lr multiplier, weight decay λ) · 5 step · 6 clip [2] = (‖g‖, coef) ·
//   7 partial sums of squares.
// With s = step (completed steps), t = s + 1, lr = schedule(s) · multiplier:
//   g ← grads · grad_scale · coef            (coef = 1 without clipping)
//   θ ← θ − lr λ θ,   m ← β1 m + (1 − β1) g,   v ← β2 v + (1 − β2) g²
//   θ ← θ − (lr / (1 − β1ᵗ)) · m / (√v / √(1 − β2ᵗ) + ε)
// schedule(s) = lr_start + (lr_max − lr_start) s / W            for s < W,
//             = lr_min + (lr_max − lr_min) sin²(π (T − s) / (2 (T − W)))   for W ≤ s < T
//               (= lr_min + ½ (lr_max − lr_min)(1 + cos(π (s − W) / (T − W))), formed without
//               the hardware cos, whose error Vulkan allows to be 2⁻¹¹),
//             = lr_min                                           for s ≥ T.

struct AdamWParams {
    n: u32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    ln_beta1: f32,
    ln_beta2: f32,
    lr_start: f32,
    lr_max: f32,
    lr_min: f32,
    warmup: u32,
    total: u32,
    grad_scale: f32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
    _p3: u32,
}

// Gradient norm and zeroing: n elements, scale applied to each gradient before squaring,
// max_norm of the clip, parts = number of partial sums.
struct NormParams {
    n: u32,
    scale: f32,
    max_norm: f32,
    parts: u32,
}

@group(0) @binding(0) var<uniform> pw: AdamWParams;
@group(0) @binding(0) var<uniform> pn: NormParams;
@group(0) @binding(1) var<storage, read_write> zeroed: array<f32>;
@group(0) @binding(4) var<storage, read> groups: array<f32>;
@group(0) @binding(6) var<storage, read_write> clip: array<f32>;
@group(0) @binding(7) var<storage, read_write> partials: array<f32>;

// sin(x) for 0 ≤ x ≤ π/2 by its Taylor series (terms to x¹⁵; remainder < 1e-9 relative).
fn sin_series(x: f32) -> f32 {
    let x2 = x * x;
    var r = 1.0;
    for (var k = 15u; k >= 3u; k -= 2u) {
        r = 1.0 - x2 * r / f32(k * (k - 1u));
    }
    return x * r;
}

fn scheduled_lr(s: u32) -> f32 {
    if (s < pw.warmup) {
        return pw.lr_start + (pw.lr_max - pw.lr_start) * (f32(s) / f32(pw.warmup));
    }
    if (s < pw.total) {
        let h = sin_series(1.5707963267948966 * (f32(pw.total - s) / f32(pw.total - pw.warmup)));
        return pw.lr_min + (pw.lr_max - pw.lr_min) * (h * h);
    }
    return pw.lr_min;
}

fn adamw_update(i: u32, coef: f32) {
    let s = step[0];
    let t = f32(s + 1u);
    let g = grads[i] * pw.grad_scale * coef;
    let m = pw.beta1 * moments[2u * i] + (1.0 - pw.beta1) * g;
    let v = pw.beta2 * moments[2u * i + 1u] + (1.0 - pw.beta2) * g * g;
    moments[2u * i] = m;
    moments[2u * i + 1u] = v;
    let rate = scheduled_lr(s) * groups[2u * i];
    let decay = groups[2u * i + 1u];
    let bc1 = one_minus_exp(t * pw.ln_beta1);
    let bc2 = one_minus_exp(t * pw.ln_beta2);
    let denom = sqrt(v) / sqrt(bc2) + pw.eps;
    let theta = params[i] * (1.0 - rate * decay);
    params[i] = theta - (rate / bc1) * (m / denom);
}

@compute @workgroup_size(64)
fn adamw(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= pw.n) { return; }
    adamw_update(i, 1.0);
}

@compute @workgroup_size(64)
fn adamw_clipped(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= pw.n) { return; }
    adamw_update(i, clip[1]);
}

// Global-norm clipping, pass 1: workgroup w sums (scale · g)² over elements
// [w·16384, (w + 1)·16384), lane l over l, l + 256, … (64 each), then a fixed tree over lanes.
const NORM_LANES: u32 = 256u;
const NORM_CHUNK: u32 = 16384u;
var<workgroup> sq: array<f32, 256>;

@compute @workgroup_size(256)
fn grad_norm_partial(@builtin(workgroup_id) wg: vec3<u32>,
                     @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let w = wg.y * nwg.x + wg.x;
    let base = w * NORM_CHUNK;
    var acc = 0.0;
    if (w < pn.parts) {
        for (var k = 0u; k < NORM_CHUNK / NORM_LANES; k++) {
            let i = base + k * NORM_LANES + lid;
            if (i < pn.n) {
                let g = grads[i] * pn.scale;
                acc += g * g;
            }
        }
    }
    sq[lid] = acc;
    workgroupBarrier();
    for (var h = NORM_LANES / 2u; h > 0u; h >>= 1u) {
        if (lid < h) { sq[lid] = sq[lid] + sq[lid + h]; }
        workgroupBarrier();
    }
    if (lid == 0u && w < pn.parts) { partials[w] = sq[0]; }
}

// Pass 2 (one workgroup): lane l sums partials l, l + 256, … in order, the same tree, then
// clip = (‖g‖, min(max_norm / (‖g‖ + 1e-6), 1)) as torch.nn.utils.clip_grad_norm_.
@compute @workgroup_size(256)
fn grad_norm_final(@builtin(local_invocation_index) lid: u32) {
    var acc = 0.0;
    for (var k = lid; k < pn.parts; k += NORM_LANES) {
        acc += partials[k];
    }
    sq[lid] = acc;
    workgroupBarrier();
    for (var h = NORM_LANES / 2u; h > 0u; h >>= 1u) {
        if (lid < h) { sq[lid] = sq[lid] + sq[lid + h]; }
        workgroupBarrier();
    }
    if (lid == 0u) {
        let norm = sqrt(sq[0]);
        clip[0] = norm;
        clip[1] = min(pn.max_norm / (norm + 1e-6), 1.0);
    }
}

@compute @workgroup_size(64)
fn zero_grads(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= pn.n) { return; }
    zeroed[i] = 0.0;
}
