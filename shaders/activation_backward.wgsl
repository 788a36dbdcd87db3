// Backward of the activations of activation.wgsl and of layer-scale, given dy = ∂L/∂y:
//   gelu_backward:   dx = dy · (Φ(x) + x φ(x))                (exact erf GELU)
//   relu_backward:   dx = dy · [x > 0]                         (torch: 0 at x = 0)
//   silu_backward:   dx = dy · s (1 + x (1 − s)), s = sigmoid(x)
//   swiglu_backward: x [rows, 2h] = [gate | up], dy [rows, h] → dx [rows, 2h]:
//                    dx[r, j] = dy[r, j] · up · silu'(gate), dx[r, h + j] = dy[r, j] · silu(gate)
//   scale_grad:      dγ[c] = Σ_r x[r, c] · dy[r, c]  (layer-scale y = γ ⊙ x; its dx = γ ⊙ dy is
//                    elementwise.wgsl's `mul`), over row splits of at most `chunk` rows
//                    (llvmpipe's 65,535-iteration limit), partials summed in split order by
//   sum_partials:    out[i] = Σ_s part[s · len + i]. No atomics.
// flags bit 0: accumulate (out = out + result), set only on the pass that writes the result.

struct Params {
    n: u32,       // elementwise: elements of dy; scale_grad: channels
    h: u32,       // swiglu: output width
    rows: u32,    // scale_grad
    flags: u32,
    chunk: u32,   // scale_grad: rows per split
    splits: u32,
    len: u32,     // sum_partials: elements of the result
    _p0: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> x: array<f32>;
@group(0) @binding(3) var<storage, read> dy: array<f32>;
@group(0) @binding(4) var<storage, read> part: array<f32>;

const WG: u32 = 256u;

fn linear_index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * WG + lid;
}

// erfc(z) for z ≥ 0 (the form of activation.wgsl, fractional error < 1.2e-7).
fn erfc_pos(z: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 +
        t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 +
        t * (-0.82215223 + t * 0.17087277))))))));
    return t * exp(-z * z + poly);
}

fn gelu_grad(v: f32) -> f32 {
    let c = erfc_pos(abs(v) * 0.70710678118654752);
    // Φ(v) = 1 − erfc(v/√2)/2 for v ≥ 0, erfc(|v|/√2)/2 for v < 0 (no cancellation for v < 0).
    let cdf = select(0.5 * c, 1.0 - 0.5 * c, v >= 0.0);
    let pdf = 0.3989422804014327 * exp(-0.5 * v * v);
    return cdf + v * pdf;
}

fn sigmoid(v: f32) -> f32 {
    return 1.0 / (1.0 + exp(-v));
}

@compute @workgroup_size(256)
fn gelu_backward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) { out[i] = dy[i] * gelu_grad(x[i]); }
}

@compute @workgroup_size(256)
fn relu_backward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) { out[i] = select(0.0, dy[i], x[i] > 0.0); }
}

@compute @workgroup_size(256)
fn silu_backward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) {
        let v = x[i];
        let s = sigmoid(v);
        out[i] = dy[i] * s * (1.0 + v * (1.0 - s));
    }
}

// One invocation per element of dy; it writes both halves of dx.
@compute @workgroup_size(256)
fn swiglu_backward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) {
        let r = i / p.h;
        let j = i - r * p.h;
        let base = r * 2u * p.h;
        let g = x[base + j];
        let u = x[base + p.h + j];
        let s = sigmoid(g);
        let d = dy[i];
        out[base + j] = d * u * s * (1.0 + g * (1.0 - s));
        out[base + p.h + j] = d * g * s;
    }
}

// One invocation per (split, channel).
@compute @workgroup_size(256)
fn scale_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i >= p.splits * p.n) { return; }
    let s = i / p.n;
    let c = i - s * p.n;
    let r0 = s * p.chunk;
    let r1 = min(p.rows, r0 + p.chunk);
    var acc = 0.0;
    for (var r = r0; r < r1; r++) {
        let e = r * p.n + c;
        acc += x[e] * dy[e];
    }
    if ((p.flags & 1u) != 0u) { acc = out[i] + acc; }
    out[i] = acc;
}

@compute @workgroup_size(256)
fn sum_partials(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i >= p.len) { return; }
    var acc = 0.0;
    for (var s = 0u; s < p.splits; s++) {
        acc += part[s * p.len + i];
    }
    if ((p.flags & 1u) != 0u) { acc = out[i] + acc; }
    out[i] = acc;
}
