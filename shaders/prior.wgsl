// Parameter priors of EC-fit, per hypothesis b (one workgroup each) over params [B, P]:
//   L_quad = Σ_j q_j (θ_j − r_j)²          (e.g. the scale term on log-scale)
//   L_norm = sqrt(Σ_j n_j (θ_j − r_j)²)    (e.g. ‖Θ − Θ₀‖₂ on the hand pose)
// Both are added into grads [B, P]; the losses go to losses[b · stride + slot], [… + 1].
// The reference is [P] (shared) or [B, P].

struct Params {
    count: u32,
    ref_per_batch: u32,
    stride: u32,
    slot: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> grads: array<f32>;
@group(0) @binding(2) var<storage, read_write> losses: array<f32>;
@group(0) @binding(3) var<storage, read> params: array<f32>;
@group(0) @binding(4) var<storage, read> reference: array<f32>;
@group(0) @binding(5) var<storage, read> quad_w: array<f32>;
@group(0) @binding(6) var<storage, read> norm_w: array<f32>;

var<workgroup> part: array<vec2<f32>, 64>;

@compute @workgroup_size(64)
fn param_prior(@builtin(workgroup_id) wg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let b = wg.x;
    var acc = vec2<f32>(0.0);
    for (var j = lid; j < p.count; j += 64u) {
        let d = params[b * p.count + j] - reference[b * p.ref_per_batch * p.count + j];
        acc += vec2<f32>(quad_w[j] * d * d, norm_w[j] * d * d);
    }
    part[lid] = acc;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if (lid < s) { part[lid] += part[lid + s]; }
        workgroupBarrier();
    }
    let total = part[0];
    let norm = sqrt(total.y);
    for (var j = lid; j < p.count; j += 64u) {
        let d = params[b * p.count + j] - reference[b * p.ref_per_batch * p.count + j];
        var g = 2.0 * quad_w[j] * d;
        if (norm > 0.0) { g += norm_w[j] * d / norm; }
        grads[b * p.count + j] += g;
    }
    if (lid == 0u) {
        losses[b * p.stride + p.slot] = total.x;
        losses[b * p.stride + p.slot + 1u] = norm;
    }
}
