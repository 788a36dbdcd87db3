// Fused multi-head scaled dot-product attention, one workgroup per (query row, head, batch):
//   out[b, t, h·dh + d] = Σ_s softmax_s(scale · q·k_s) v_s[d]
// Keys are processed in chunks of CHUNK with an online softmax (running max and sum), so any
// number of keys fits in workgroup memory. Head dim up to 4 · WG = 256.
// q, k and v are addressed by element offset, batch stride and row stride, so they may be
// separate tensors or slices of one packed projection (torch's in_proj layout [q | k | v]).

struct Params {
    t: u32, s: u32, heads: u32, dh: u32,
    q_off: u32, q_bs: u32, q_rs: u32, k_off: u32,
    k_bs: u32, k_rs: u32, v_off: u32, v_bs: u32,
    v_rs: u32, o_bs: u32, o_rs: u32, scale: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> q: array<f32>;
@group(0) @binding(3) var<storage, read> k: array<f32>;
@group(0) @binding(4) var<storage, read> v: array<f32>;

const WG: u32 = 64u;
const CHUNK: u32 = 512u;
const MAX_PER_THREAD: u32 = 4u;

var<workgroup> q_row: array<f32, 256>;
var<workgroup> scores: array<f32, 512>;
var<workgroup> red: array<f32, 64>;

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

@compute @workgroup_size(64)
fn attention(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let t = wg.x;
    let h = wg.y;
    let b = wg.z;
    let q_base = p.q_off + b * p.q_bs + t * p.q_rs + h * p.dh;
    let k_base = p.k_off + b * p.k_bs + h * p.dh;
    let v_base = p.v_off + b * p.v_bs + h * p.dh;
    for (var d = lid; d < p.dh; d += WG) { q_row[d] = q[q_base + d]; }
    workgroupBarrier();

    var acc: array<f32, 4>;
    for (var j = 0u; j < MAX_PER_THREAD; j++) { acc[j] = 0.0; }
    var run_max = -3.402823e38;
    var run_sum = 0.0;
    for (var c0 = 0u; c0 < p.s; c0 += CHUNK) {
        let c1 = min(p.s, c0 + CHUNK);
        var local_max = -3.402823e38;
        for (var s = c0 + lid; s < c1; s += WG) {
            let kr = k_base + s * p.k_rs;
            var dot = 0.0;
            for (var d = 0u; d < p.dh; d++) { dot += q_row[d] * k[kr + d]; }
            let sc = dot * p.scale;
            scores[s - c0] = sc;
            local_max = max(local_max, sc);
        }
        let new_max = max(run_max, reduce(lid, local_max, true));
        var local_sum = 0.0;
        for (var s = c0 + lid; s < c1; s += WG) {
            let e = exp(scores[s - c0] - new_max);
            scores[s - c0] = e;
            local_sum += e;
        }
        // reduce() ends with a barrier, so every thread's exp() scores are visible below.
        let chunk_sum = reduce(lid, local_sum, false);
        let alpha = exp(run_max - new_max);
        run_sum = run_sum * alpha + chunk_sum;
        run_max = new_max;
        for (var j = 0u; j < MAX_PER_THREAD; j++) {
            let d = lid + j * WG;
            if (d < p.dh) {
                var a = acc[j] * alpha;
                for (var s = c0; s < c1; s++) { a += scores[s - c0] * v[v_base + s * p.v_rs + d]; }
                acc[j] = a;
            }
        }
        workgroupBarrier();
    }
    let o_base = b * p.o_bs + t * p.o_rs + h * p.dh;
    let inv = 1.0 / run_sum;
    for (var j = 0u; j < MAX_PER_THREAD; j++) {
        let d = lid + j * WG;
        if (d < p.dh) { out[o_base + d] = acc[j] * inv; }
    }
}
