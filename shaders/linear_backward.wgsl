// Backward of torch Linear, y = x · Wᵀ + b with x [M, K], W [N, K], b [N], given dy [M, N]:
//   weight_grad:  dW[n, k] = Σ_m dy[m, n] · x[m, k]        [N, K]
//   bias_grad:    db[n]    = Σ_m dy[m, n]                  [N]
//   sum_partials: out[i]   = Σ_s part[s · len + i]         (in split order)
// dx = dy · W is `matmul.wgsl` with W read as a [K, N]-addressed operand (see
// src/kernels/linear_backward.rs); it has no entry here.
//
// The row reduction runs over `splits` row ranges of at most `chunk` rows each, one workgroup
// layer (z for weight_grad) per range: llvmpipe ends an invocation's loops after 65,535
// iterations in all, and GPUs get parallelism over M. With several splits the partials go to a
// scratch tensor [splits, len] and `sum_partials` adds them in split order; with one split the
// partial pass writes the result itself. No atomics: every sum has a fixed order.
// flags bit 0: accumulate (out = out + result), set only on the pass that writes the result.

struct Params {
    m: u32,       // rows
    n: u32,       // columns of dy
    k: u32,       // columns of x
    flags: u32,
    chunk: u32,   // rows per split
    splits: u32,
    len: u32,     // sum_partials: elements of the result
    _p0: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> dy: array<f32>;
@group(0) @binding(3) var<storage, read> x: array<f32>;
@group(0) @binding(4) var<storage, read> part: array<f32>;

const WG: u32 = 256u;

fn linear_index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * WG + lid;
}

// 8 × 8 invocations, 4 × 4 outputs each (rows n, columns k of dW), interleaved by 8 so that
// neighbouring lanes read neighbouring columns of x. Out-of-range n / k are clamped for the
// loads and dropped at the store; the row loop has no inner loop (llvmpipe counts every
// iteration of every loop towards its limit).
@compute @workgroup_size(8, 8)
fn weight_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) l: vec3<u32>) {
    let s = wg.z;
    let r0 = s * p.chunk;
    let r1 = min(p.m, r0 + p.chunk);
    let n0 = min(wg.y * 32u + l.y, p.n - 1u);
    let n1 = min(wg.y * 32u + l.y + 8u, p.n - 1u);
    let n2 = min(wg.y * 32u + l.y + 16u, p.n - 1u);
    let n3 = min(wg.y * 32u + l.y + 24u, p.n - 1u);
    let k0 = min(wg.x * 32u + l.x, p.k - 1u);
    let k1 = min(wg.x * 32u + l.x + 8u, p.k - 1u);
    let k2 = min(wg.x * 32u + l.x + 16u, p.k - 1u);
    let k3 = min(wg.x * 32u + l.x + 24u, p.k - 1u);
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    for (var r = r0; r < r1; r++) {
        let db = r * p.n;
        let xb = r * p.k;
        let xv = vec4<f32>(x[xb + k0], x[xb + k1], x[xb + k2], x[xb + k3]);
        a0 += dy[db + n0] * xv;
        a1 += dy[db + n1] * xv;
        a2 += dy[db + n2] * xv;
        a3 += dy[db + n3] * xv;
    }
    var acc: array<vec4<f32>, 4>;
    acc[0] = a0;
    acc[1] = a1;
    acc[2] = a2;
    acc[3] = a3;
    let accumulate = (p.flags & 1u) != 0u;
    let base = s * p.n * p.k;
    for (var i = 0u; i < 4u; i++) {
        let row = wg.y * 32u + l.y + 8u * i;
        if (row >= p.n) { continue; }
        for (var j = 0u; j < 4u; j++) {
            let col = wg.x * 32u + l.x + 8u * j;
            if (col >= p.k) { continue; }
            let o = base + row * p.k + col;
            var v = acc[i][j];
            if (accumulate) { v = out[o] + v; }
            out[o] = v;
        }
    }
}

// One invocation per (split, column): consecutive lanes read consecutive columns of a row.
@compute @workgroup_size(256)
fn bias_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i >= p.splits * p.n) { return; }
    let s = i / p.n;
    let c = i - s * p.n;
    let r0 = s * p.chunk;
    let r1 = min(p.m, r0 + p.chunk);
    var acc = 0.0;
    for (var r = r0; r < r1; r++) {
        acc += dy[r * p.n + c];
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
