// Contact terms of EC-fit.
//   `sparse_gather`: out[b, r] = Σ_{e ∈ row r} w_e · x[b, col_e] over 3-vectors — contact points
//     from mesh vertices (rows = contacts) and the transpose, gradients back onto vertices
//     (rows = vertices), both as CSR built once on the host; no atomics.
//   `contact_loss`: L_con = mean_c ‖h_c − o_c‖ per hypothesis b (one workgroup each), with
//     ∂(w L_con)/∂o and ∂(w L_con)/∂h; the subgradient at h = o is 0.
//   `contact_loss_squared`: published EC-fit's mse_loss(h, o) = (1/3C) Σ_c ‖h_c − o_c‖², the
//     same bindings, slots and gradients (ContactForm::MeanSquared).

struct GatherParams {
    rows: u32,
    cols: u32,
    batch: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> gp: GatherParams;
@group(0) @binding(1) var<storage, read_write> gathered: array<f32>;
@group(0) @binding(2) var<storage, read> row_start: array<u32>;
@group(0) @binding(3) var<storage, read> col_index: array<u32>;
@group(0) @binding(4) var<storage, read> col_weight: array<f32>;
@group(0) @binding(5) var<storage, read> source: array<f32>;

@compute @workgroup_size(64)
fn sparse_gather(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let r = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (r >= gp.rows) { return; }
    let b = wg.z;
    var acc = vec3<f32>(0.0);
    for (var e = row_start[r]; e < row_start[r + 1u]; e++) {
        let s = 3u * (b * gp.cols + col_index[e]);
        acc += col_weight[e] * vec3<f32>(source[s], source[s + 1u], source[s + 2u]);
    }
    let o = 3u * (b * gp.rows + r);
    gathered[o] = acc.x;
    gathered[o + 1u] = acc.y;
    gathered[o + 2u] = acc.z;
}

struct LossParams {
    count: u32,
    // 1: one hand point set per hypothesis; 0: one shared by all.
    hand_per_batch: u32,
    stride: u32,
    slot: u32,
    weight: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> lp: LossParams;
@group(0) @binding(1) var<storage, read_write> grad_object: array<f32>;
@group(0) @binding(2) var<storage, read_write> grad_hand: array<f32>;
@group(0) @binding(3) var<storage, read_write> losses: array<f32>;
@group(0) @binding(4) var<storage, read> hand_points: array<f32>;
@group(0) @binding(5) var<storage, read> object_points: array<f32>;

var<workgroup> partial: array<f32, 64>;

@compute @workgroup_size(64)
fn contact_loss(@builtin(workgroup_id) wg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let b = wg.x;
    let hb = b * lp.hand_per_batch;
    let scale = lp.weight / f32(lp.count);
    var acc = 0.0;
    for (var c = lid; c < lp.count; c += 64u) {
        let o = 3u * (b * lp.count + c);
        let h = 3u * (hb * lp.count + c);
        let d = vec3<f32>(object_points[o] - hand_points[h],
                          object_points[o + 1u] - hand_points[h + 1u],
                          object_points[o + 2u] - hand_points[h + 2u]);
        let n = length(d);
        acc += n;
        let g = select(vec3<f32>(0.0), d * (scale / n), n > 0.0);
        grad_object[o] = g.x;
        grad_object[o + 1u] = g.y;
        grad_object[o + 2u] = g.z;
        grad_hand[o] = -g.x;
        grad_hand[o + 1u] = -g.y;
        grad_hand[o + 2u] = -g.z;
    }
    partial[lid] = acc;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if (lid < s) { partial[lid] += partial[lid + s]; }
        workgroupBarrier();
    }
    if (lid == 0u) { losses[b * lp.stride + lp.slot] = partial[0] / f32(lp.count); }
}

@compute @workgroup_size(64)
fn contact_loss_squared(@builtin(workgroup_id) wg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let b = wg.x;
    let hb = b * lp.hand_per_batch;
    let m = 3.0 * f32(lp.count);
    let scale = 2.0 * lp.weight / m;
    var acc = 0.0;
    for (var c = lid; c < lp.count; c += 64u) {
        let o = 3u * (b * lp.count + c);
        let h = 3u * (hb * lp.count + c);
        let d = vec3<f32>(object_points[o] - hand_points[h],
                          object_points[o + 1u] - hand_points[h + 1u],
                          object_points[o + 2u] - hand_points[h + 2u]);
        acc += dot(d, d);
        let g = d * scale;
        grad_object[o] = g.x;
        grad_object[o + 1u] = g.y;
        grad_object[o + 2u] = g.z;
        grad_hand[o] = -g.x;
        grad_hand[o + 1u] = -g.y;
        grad_hand[o + 2u] = -g.z;
    }
    partial[lid] = acc;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if (lid < s) { partial[lid] += partial[lid + s]; }
        workgroupBarrier();
    }
    if (lid == 0u) { losses[b * lp.stride + lp.slot] = partial[0] / m; }
}
