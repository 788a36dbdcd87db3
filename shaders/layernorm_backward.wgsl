// Backward of LayerNorm over the last axis (torch semantics: biased variance, eps inside the
// root). With x̂ = (x − μ)·r, r = 1/√(var + eps), g = dy·γ:
//   dx = r · (g − mean(g) − x̂ · mean(g · x̂))          per row   (layernorm_backward[_rows])
//   dγ = Σ_rows dy · x̂,  dβ = Σ_rows dy                  per column, in two deterministic steps:
//   layernorm_backward_partial sums CHUNK consecutive rows per (column, chunk) into
//   partial[chunk, 2, C], layernorm_backward_finish sums the chunks in order. No atomics.
// The row entries also write each row's (μ, r) into stats[R, 2] for the column sums.

struct Params {
    rows: u32,
    cols: u32,
    eps: f32,
    chunk_rows: u32,
    chunks: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> dx: array<f32>;
@group(0) @binding(2) var<storage, read_write> stats: array<f32>;
@group(0) @binding(3) var<storage, read_write> partial: array<f32>;
@group(0) @binding(4) var<storage, read_write> dgamma: array<f32>;
@group(0) @binding(5) var<storage, read_write> dbeta: array<f32>;
@group(0) @binding(6) var<storage, read> x: array<f32>;
@group(0) @binding(7) var<storage, read> gamma: array<f32>;
@group(0) @binding(8) var<storage, read> dy: array<f32>;
@group(0) @binding(9) var<storage, read> stats_in: array<f32>;
@group(0) @binding(10) var<storage, read> partial_in: array<f32>;

// Lanes per row (a power of two ≤ 256) for `layernorm_backward`: 256 on GPUs; CPU adapters
// use `layernorm_backward_rows` (one row per invocation), as the forward does.
override WG: u32 = 256u;
var<workgroup> red: array<f32, 256>;
var<workgroup> red2: array<f32, 256>;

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

fn reduce_sum2(lid: u32, a: f32, b: f32) -> vec2<f32> {
    red[lid] = a;
    red2[lid] = b;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) {
            red[lid] = red[lid] + red[lid + s];
            red2[lid] = red2[lid] + red2[lid + s];
        }
        workgroupBarrier();
    }
    let total = vec2<f32>(red[0], red2[0]);
    workgroupBarrier();
    return total;
}

@compute @workgroup_size(WG)
fn layernorm_backward(@builtin(workgroup_id) wg: vec3<u32>,
                      @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let row = wg.y * nwg.x + wg.x;
    // `row` is uniform across the workgroup, so this early return keeps barriers uniform.
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    let n = f32(p.cols);
    var s = 0.0;
    for (var c = lid; c < p.cols; c += WG) { s += x[base + c]; }
    let mean = reduce_sum(lid, s) / n;
    var q = 0.0;
    for (var c = lid; c < p.cols; c += WG) {
        let d = x[base + c] - mean;
        q += d * d;
    }
    let r = inverseSqrt(reduce_sum(lid, q) / n + p.eps);
    var sg = 0.0;
    var sgx = 0.0;
    for (var c = lid; c < p.cols; c += WG) {
        let g = dy[base + c] * gamma[c];
        sg += g;
        sgx += g * (x[base + c] - mean) * r;
    }
    let t = reduce_sum2(lid, sg, sgx) / n;
    for (var c = lid; c < p.cols; c += WG) {
        let xh = (x[base + c] - mean) * r;
        dx[base + c] = r * (dy[base + c] * gamma[c] - t.x - xh * t.y);
    }
    if (lid == 0u) {
        stats[2u * row] = mean;
        stats[2u * row + 1u] = r;
    }
}

// One invocation per row, 64 rows per workgroup, no barriers (CPU adapters).
@compute @workgroup_size(64)
fn layernorm_backward_rows(@builtin(workgroup_id) wg: vec3<u32>,
                           @builtin(num_workgroups) nwg: vec3<u32>,
                           @builtin(local_invocation_index) lid: u32) {
    let row = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (row >= p.rows) { return; }
    let base = row * p.cols;
    let n = f32(p.cols);
    var s = 0.0;
    for (var c = 0u; c < p.cols; c++) { s += x[base + c]; }
    let mean = s / n;
    var q = 0.0;
    for (var c = 0u; c < p.cols; c++) {
        let d = x[base + c] - mean;
        q += d * d;
    }
    let r = inverseSqrt(q / n + p.eps);
    var sg = 0.0;
    var sgx = 0.0;
    for (var c = 0u; c < p.cols; c++) {
        let g = dy[base + c] * gamma[c];
        sg += g;
        sgx += g * (x[base + c] - mean) * r;
    }
    let mg = sg / n;
    let mgx = sgx / n;
    for (var c = 0u; c < p.cols; c++) {
        let xh = (x[base + c] - mean) * r;
        dx[base + c] = r * (dy[base + c] * gamma[c] - mg - xh * mgx);
    }
    stats[2u * row] = mean;
    stats[2u * row + 1u] = r;
}

// One invocation per (column, chunk of chunk_rows rows): neighbouring invocations read
// neighbouring columns. partial[(chunk · 2 + 0) · C + c] = Σ dy·x̂, [.. + 1 ..] = Σ dy.
@compute @workgroup_size(64)
fn layernorm_backward_partial(@builtin(workgroup_id) wg: vec3<u32>,
                              @builtin(num_workgroups) nwg: vec3<u32>,
                              @builtin(local_invocation_index) lid: u32) {
    let idx = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (idx >= p.cols * p.chunks) { return; }
    let c = idx % p.cols;
    let chunk = idx / p.cols;
    let r0 = chunk * p.chunk_rows;
    let r1 = min(p.rows, r0 + p.chunk_rows);
    var sgx = 0.0;
    var sg = 0.0;
    for (var r = r0; r < r1; r++) {
        let g = dy[r * p.cols + c];
        sgx += g * (x[r * p.cols + c] - stats_in[2u * r]) * stats_in[2u * r + 1u];
        sg += g;
    }
    partial[(2u * chunk) * p.cols + c] = sgx;
    partial[(2u * chunk + 1u) * p.cols + c] = sg;
}

// One invocation per column: the chunks' sums in chunk order.
@compute @workgroup_size(64)
fn layernorm_backward_finish(@builtin(workgroup_id) wg: vec3<u32>,
                             @builtin(num_workgroups) nwg: vec3<u32>,
                             @builtin(local_invocation_index) lid: u32) {
    let c = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (c >= p.cols) { return; }
    var sgx = 0.0;
    var sg = 0.0;
    for (var j = 0u; j < p.chunks; j++) {
        sgx += partial_in[(2u * j) * p.cols + c];
        sg += partial_in[(2u * j + 1u) * p.cols + c];
    }
    dgamma[c] = sgx;
    dbeta[c] = sg;
}
