// LayerNorm over the last axis with affine weight and bias (torch semantics: biased variance,
// eps inside the square root). One workgroup per row; mean and variance in two sweeps so that
// rows with a large mean keep their precision.

struct Params {
    rows: u32,
    cols: u32,
    eps: f32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> x: array<f32>;
@group(0) @binding(3) var<storage, read> gamma: array<f32>;
@group(0) @binding(4) var<storage, read> beta: array<f32>;

// Lanes per row (a power of two ≤ 256) for this entry point: 256 on GPUs. CPU adapters use
// the `*_rows` entry point below instead: llvmpipe pays per workgroup and runs barriers as
// software switches between a workgroup's SIMD groups, so one row per invocation wins there.
override WG: u32 = 256u;
var<workgroup> red: array<f32, 256>;

fn reduce_sum(lid: u32, v: f32) -> f32 {
    red[lid] = v;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) { red[lid] = red[lid] + red[lid + s]; }
        workgroupBarrier();
    }
    let total = red[0];
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(WG)
fn layernorm(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let row = wg.y * nwg.x + wg.x;
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    var s = 0.0;
    for (var c = lid; c < p.cols; c += WG) { s += x[base + c]; }
    let mean = reduce_sum(lid, s) / f32(p.cols);
    var q = 0.0;
    for (var c = lid; c < p.cols; c += WG) {
        let d = x[base + c] - mean;
        q += d * d;
    }
    let inv_std = inverseSqrt(reduce_sum(lid, q) / f32(p.cols) + p.eps);
    for (var c = lid; c < p.cols; c += WG) {
        out[base + c] = (x[base + c] - mean) * inv_std * gamma[c] + beta[c];
    }
}

// One invocation per row, 64 rows per workgroup, no barriers: for CPU adapters, where each
// workgroup has a fixed launch cost and cross-lane reductions go through memory.
@compute @workgroup_size(64)
fn layernorm_rows(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let row = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    var s = 0.0;
    for (var c = 0u; c < p.cols; c++) { s += x[base + c]; }
    let mean = s / f32(p.cols);
    var q = 0.0;
    for (var c = 0u; c < p.cols; c++) {
        let d = x[base + c] - mean;
        q += d * d;
    }
    let inv_std = inverseSqrt(q / f32(p.cols) + p.eps);
    for (var c = 0u; c < p.cols; c++) {
        out[base + c] = (x[base + c] - mean) * inv_std * gamma[c] + beta[c];
    }
}
