// Backward of the fused multi-head attention (shaders/attention.wgsl), recomputing the
// probabilities as FlashAttention does. Per batch b and head h, with S = scale · Q Kᵀ,
// P = softmax_rows(S), O = P V and dO = ∂L/∂O:
//   dP = dO Vᵀ,  D_t = Σ_s P_ts dP_ts,  dS = P ⊙ (dP − D),
//   dQ = scale · dS K,  dK = scale · dSᵀ Q,  dV = Pᵀ dO.
// attention_backward_q: one workgroup per (query row, head, batch): the row's max, Σexp and D
//   in two sweeps over the keys, then dQ over chunks of CHUNK keys; writes (max + ln Σexp, D)
//   per row into stats[b, h, t, 2].
// attention_backward_kv: one workgroup per (key row, head, batch): dK and dV over chunks of
//   CHUNK queries, from stats. No atomics: every sum has one fixed order.
// Rows are addressed as in the forward (offset, batch stride, row stride); dO is laid out as
// the forward's output (no offset).

struct Params {
    t: u32, s: u32, heads: u32, dh: u32,
    q_off: u32, q_bs: u32, q_rs: u32, k_off: u32,
    k_bs: u32, k_rs: u32, v_off: u32, v_bs: u32,
    v_rs: u32, o_bs: u32, o_rs: u32, scale: f32,
    dq_off: u32, dq_bs: u32, dq_rs: u32, dk_off: u32,
    dk_bs: u32, dk_rs: u32, dv_off: u32, dv_bs: u32,
    dv_rs: u32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> dq: array<f32>;
@group(0) @binding(2) var<storage, read_write> stats: array<f32>;
@group(0) @binding(3) var<storage, read_write> dk: array<f32>;
@group(0) @binding(4) var<storage, read_write> dv: array<f32>;
@group(0) @binding(5) var<storage, read> q: array<f32>;
@group(0) @binding(6) var<storage, read> k: array<f32>;
@group(0) @binding(7) var<storage, read> v: array<f32>;
@group(0) @binding(8) var<storage, read> d_out: array<f32>;
@group(0) @binding(9) var<storage, read> stats_in: array<f32>;

const WG: u32 = 64u;
const CHUNK: u32 = 512u;
const MAX_PER_THREAD: u32 = 4u;

var<workgroup> row_a: array<f32, 256>;
var<workgroup> row_b: array<f32, 256>;
var<workgroup> coef_a: array<f32, 512>;
var<workgroup> coef_b: array<f32, 512>;
var<workgroup> red: array<f32, 64>;
var<workgroup> red2: array<f32, 64>;

fn reduce(lid: u32, x: f32, is_max: bool) -> f32 {
    red[lid] = x;
    workgroupBarrier();
    for (var st = WG / 2u; st > 0u; st >>= 1u) {
        if (lid < st) {
            red[lid] = select(red[lid] + red[lid + st], max(red[lid], red[lid + st]), is_max);
        }
        workgroupBarrier();
    }
    let r = red[0];
    workgroupBarrier();
    return r;
}

fn reduce2(lid: u32, a: f32, b: f32) -> vec2<f32> {
    red[lid] = a;
    red2[lid] = b;
    workgroupBarrier();
    for (var st = WG / 2u; st > 0u; st >>= 1u) {
        if (lid < st) {
            red[lid] = red[lid] + red[lid + st];
            red2[lid] = red2[lid] + red2[lid + st];
        }
        workgroupBarrier();
    }
    let r = vec2<f32>(red[0], red2[0]);
    workgroupBarrier();
    return r;
}

@compute @workgroup_size(64)
fn attention_backward_q(@builtin(workgroup_id) wg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let t = wg.x;
    let h = wg.y;
    let b = wg.z;
    let q_base = p.q_off + b * p.q_bs + t * p.q_rs + h * p.dh;
    let o_base = b * p.o_bs + t * p.o_rs + h * p.dh;
    let k_base = p.k_off + b * p.k_bs + h * p.dh;
    let v_base = p.v_off + b * p.v_bs + h * p.dh;
    // row_a = q_t, row_b = dO_t.
    for (var d = lid; d < p.dh; d += WG) {
        row_a[d] = q[q_base + d];
        row_b[d] = d_out[o_base + d];
    }
    workgroupBarrier();
    var m = -3.402823e38;
    for (var s = lid; s < p.s; s += WG) {
        let kr = k_base + s * p.k_rs;
        var dot = 0.0;
        for (var d = 0u; d < p.dh; d++) { dot += row_a[d] * k[kr + d]; }
        m = max(m, dot * p.scale);
    }
    let row_max = reduce(lid, m, true);
    var z = 0.0;
    var zd = 0.0;
    for (var s = lid; s < p.s; s += WG) {
        let kr = k_base + s * p.k_rs;
        let vr = v_base + s * p.v_rs;
        var dot = 0.0;
        var dp = 0.0;
        for (var d = 0u; d < p.dh; d++) {
            dot += row_a[d] * k[kr + d];
            dp += row_b[d] * v[vr + d];
        }
        let e = exp(dot * p.scale - row_max);
        z += e;
        zd += e * dp;
    }
    let sums = reduce2(lid, z, zd);
    let inv_z = 1.0 / sums.x;
    let dd = sums.y * inv_z;
    var acc: array<f32, 4>;
    for (var j = 0u; j < MAX_PER_THREAD; j++) { acc[j] = 0.0; }
    for (var c0 = 0u; c0 < p.s; c0 += CHUNK) {
        let c1 = min(p.s, c0 + CHUNK);
        for (var s = c0 + lid; s < c1; s += WG) {
            let kr = k_base + s * p.k_rs;
            let vr = v_base + s * p.v_rs;
            var dot = 0.0;
            var dp = 0.0;
            for (var d = 0u; d < p.dh; d++) {
                dot += row_a[d] * k[kr + d];
                dp += row_b[d] * v[vr + d];
            }
            let pr = exp(dot * p.scale - row_max) * inv_z;
            coef_a[s - c0] = pr * (dp - dd);
        }
        workgroupBarrier();
        for (var j = 0u; j < MAX_PER_THREAD; j++) {
            let d = lid + j * WG;
            if (d < p.dh) {
                var a = acc[j];
                for (var s = c0; s < c1; s++) { a += coef_a[s - c0] * k[k_base + s * p.k_rs + d]; }
                acc[j] = a;
            }
        }
        workgroupBarrier();
    }
    let dq_base = p.dq_off + b * p.dq_bs + t * p.dq_rs + h * p.dh;
    for (var j = 0u; j < MAX_PER_THREAD; j++) {
        let d = lid + j * WG;
        if (d < p.dh) { dq[dq_base + d] = acc[j] * p.scale; }
    }
    if (lid == 0u) {
        let st = 2u * ((b * p.heads + h) * p.t + t);
        stats[st] = row_max + log(sums.x);
        stats[st + 1u] = dd;
    }
}

@compute @workgroup_size(64)
fn attention_backward_kv(@builtin(workgroup_id) wg: vec3<u32>,
                         @builtin(local_invocation_index) lid: u32) {
    let s = wg.x;
    let h = wg.y;
    let b = wg.z;
    let k_base = p.k_off + b * p.k_bs + s * p.k_rs + h * p.dh;
    let v_base = p.v_off + b * p.v_bs + s * p.v_rs + h * p.dh;
    let q_base = p.q_off + b * p.q_bs + h * p.dh;
    let o_base = b * p.o_bs + h * p.dh;
    let st_base = 2u * (b * p.heads + h) * p.t;
    // row_a = k_s, row_b = v_s.
    for (var d = lid; d < p.dh; d += WG) {
        row_a[d] = k[k_base + d];
        row_b[d] = v[v_base + d];
    }
    workgroupBarrier();
    var acc_k: array<f32, 4>;
    var acc_v: array<f32, 4>;
    for (var j = 0u; j < MAX_PER_THREAD; j++) {
        acc_k[j] = 0.0;
        acc_v[j] = 0.0;
    }
    for (var c0 = 0u; c0 < p.t; c0 += CHUNK) {
        let c1 = min(p.t, c0 + CHUNK);
        for (var t = c0 + lid; t < c1; t += WG) {
            let qr = q_base + t * p.q_rs;
            let orow = o_base + t * p.o_rs;
            var dot = 0.0;
            var dp = 0.0;
            for (var d = 0u; d < p.dh; d++) {
                dot += q[qr + d] * row_a[d];
                dp += d_out[orow + d] * row_b[d];
            }
            let pr = exp(dot * p.scale - stats_in[st_base + 2u * t]);
            coef_a[t - c0] = pr;
            coef_b[t - c0] = pr * (dp - stats_in[st_base + 2u * t + 1u]);
        }
        workgroupBarrier();
        for (var j = 0u; j < MAX_PER_THREAD; j++) {
            let d = lid + j * WG;
            if (d < p.dh) {
                var ak = acc_k[j];
                var av = acc_v[j];
                for (var t = c0; t < c1; t++) {
                    ak += coef_b[t - c0] * q[q_base + t * p.q_rs + d];
                    av += coef_a[t - c0] * d_out[o_base + t * p.o_rs + d];
                }
                acc_k[j] = ak;
                acc_v[j] = av;
            }
        }
        workgroupBarrier();
    }
    let dk_base = p.dk_off + b * p.dk_bs + s * p.dk_rs + h * p.dh;
    let dv_base = p.dv_off + b * p.dv_bs + s * p.dv_rs + h * p.dh;
    for (var j = 0u; j < MAX_PER_THREAD; j++) {
        let d = lid + j * WG;
        if (d < p.dh) {
            dk[dk_base + d] = acc_k[j] * p.scale;
            dv[dv_base + d] = acc_v[j];
        }
    }
}
