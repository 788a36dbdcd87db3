// Numerically stable softmax over the last axis: out[r, :] = softmax(scale · x[r, :]).
// One workgroup per row (rows fold into a 2-D grid); three sweeps: max, Σexp, write.

struct Params {
    rows: u32,
    cols: u32,
    scale: f32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> x: array<f32>;

// Lanes per row (a power of two ≤ 256) for this entry point: 256 on GPUs. CPU adapters use
// the `*_rows` entry point below instead: llvmpipe pays per workgroup and runs barriers as
// software switches between a workgroup's SIMD groups, so one row per invocation wins there.
override WG: u32 = 256u;
var<workgroup> red: array<f32, 256>;

@compute @workgroup_size(WG)
fn softmax(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let row = wg.y * nwg.x + wg.x;
    // `row` is uniform across the workgroup, so this early return keeps barriers uniform.
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    var m = -3.402823e38;
    for (var c = lid; c < p.cols; c += WG) {
        m = max(m, p.scale * x[base + c]);
    }
    red[lid] = m;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) { red[lid] = max(red[lid], red[lid + s]); }
        workgroupBarrier();
    }
    let row_max = red[0];
    workgroupBarrier();
    var sum = 0.0;
    for (var c = lid; c < p.cols; c += WG) {
        sum += exp(p.scale * x[base + c] - row_max);
    }
    red[lid] = sum;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) { red[lid] = red[lid] + red[lid + s]; }
        workgroupBarrier();
    }
    let inv = 1.0 / red[0];
    for (var c = lid; c < p.cols; c += WG) {
        out[base + c] = exp(p.scale * x[base + c] - row_max) * inv;
    }
}

// One invocation per row, 64 rows per workgroup, no barriers (CPU adapters).
@compute @workgroup_size(64)
fn softmax_rows(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let row = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    var m = -3.402823e38;
    for (var c = 0u; c < p.cols; c++) { m = max(m, p.scale * x[base + c]); }
    var sum = 0.0;
    for (var c = 0u; c < p.cols; c++) { sum += exp(p.scale * x[base + c] - m); }
    let inv = 1.0 / sum;
    for (var c = 0u; c < p.cols; c++) { out[base + c] = exp(p.scale * x[base + c] - m) * inv; }
}
