// Activations, elementwise:
//   gelu:   x · Φ(x) = 0.5 x (1 + erf(x / √2))   (torch's default, exact erf form)
//   relu:   max(x, 0)
//   silu:   x · sigmoid(x)
//   swiglu: out[r, j] = silu(x[r, j]) · x[r, h + j] for x [rows, 2h] → out [rows, h]
//           (DINOv2's SwiGLU: the fused projection holds [gate; up] along the feature axis)

struct Params {
    n: u32,     // output elements
    h: u32,     // swiglu: output width
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> x: array<f32>;

const WG: u32 = 256u;

fn linear_index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * WG + lid;
}

// erfc(z) for z ≥ 0 in its Chebyshev-fitted form (fractional error < 1.2e-7 everywhere).
// GELU is written with erfc so that negative inputs, where 1 + erf(x) = erfc(|x|) is tiny,
// keep their relative precision instead of cancelling.
fn erfc_pos(z: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 +
        t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 +
        t * (-0.82215223 + t * 0.17087277))))))));
    return t * exp(-z * z + poly);
}

fn gelu_f(v: f32) -> f32 {
    let c = erfc_pos(abs(v) * 0.70710678118654752);
    // 1 + erf(v) = 2 − erfc(v) for v ≥ 0, erfc(|v|) for v < 0.
    return 0.5 * v * select(c, 2.0 - c, v >= 0.0);
}

fn silu_f(v: f32) -> f32 {
    return v / (1.0 + exp(-v));
}

@compute @workgroup_size(256)
fn gelu(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) { out[i] = gelu_f(x[i]); }
}

@compute @workgroup_size(256)
fn relu(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) { out[i] = max(x[i], 0.0); }
}

@compute @workgroup_size(256)
fn silu(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) { out[i] = silu_f(x[i]); }
}

@compute @workgroup_size(256)
fn swiglu(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) {
        let r = i / p.h;
        let j = i - r * p.h;
        let base = r * 2u * p.h;
        out[i] = silu_f(x[base + j]) * x[base + p.h + j];
    }
}
