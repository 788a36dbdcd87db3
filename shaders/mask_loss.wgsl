// Occlusion-aware mask loss (EC-fit), forward and backward in two dispatches:
//   a'  = max(α − hand, 0) · (1 − occ)          (the object's silhouette minus the hand mask)
//   b'  = target · (1 − occ)
//   L_iou = 1 − Σ a'b' / Σ (a' + b' − a'b')      (soft IoU)
//   L_c   = ‖centroid(a') − centroid(b')‖        (pixels; pixel centres at (j + ½, i + ½))
//   `mask_sums`: one workgroup reduces the sums; `mask_grad`: per pixel ∂(L_iou + λ L_c)/∂α,
//   and pixel 0 writes (L_iou, L_c).

struct Params {
    width: u32,
    height: u32,
    lambda: f32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read_write> losses: array<f32>;
@group(0) @binding(3) var<storage, read> alpha: array<f32>;
@group(0) @binding(4) var<storage, read> target_mask: array<f32>;
@group(0) @binding(5) var<storage, read> hand: array<f32>;
@group(0) @binding(6) var<storage, read> occ: array<f32>;
@group(0) @binding(7) var<storage, read> sums_in: array<f32>;

var<workgroup> part: array<array<f32, 8>, 256>;

// (I, U, Σa', Σa'x, Σa'y, Σb', Σb'x, Σb'y)
@compute @workgroup_size(256)
fn mask_sums(@builtin(local_invocation_index) lid: u32) {
    var acc: array<f32, 8>;
    for (var k = 0u; k < 8u; k++) { acc[k] = 0.0; }
    let n = p.width * p.height;
    for (var i = lid; i < n; i += 256u) {
        let keep = 1.0 - occ[i];
        let a = max(alpha[i] - hand[i], 0.0) * keep;
        let b = target_mask[i] * keep;
        let x = f32(i % p.width) + 0.5;
        let y = f32(i / p.width) + 0.5;
        acc[0] += a * b;
        acc[1] += a + b - a * b;
        acc[2] += a;
        acc[3] += a * x;
        acc[4] += a * y;
        acc[5] += b;
        acc[6] += b * x;
        acc[7] += b * y;
    }
    for (var k = 0u; k < 8u; k++) { part[lid][k] = acc[k]; }
    workgroupBarrier();
    for (var s = 128u; s > 0u; s >>= 1u) {
        if (lid < s) {
            for (var k = 0u; k < 8u; k++) { part[lid][k] += part[lid + s][k]; }
        }
        workgroupBarrier();
    }
    if (lid < 8u) { out[lid] = part[0][lid]; }
}

@compute @workgroup_size(64)
fn mask_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    let n = p.width * p.height;
    if (i >= n) { return; }
    let inter = sums_in[0];
    let uni = max(sums_in[1], 1e-12);
    let sa = max(sums_in[2], 1e-12);
    let ca = vec2<f32>(sums_in[3], sums_in[4]) / sa;
    let cb = vec2<f32>(sums_in[6], sums_in[7]) / max(sums_in[5], 1e-12);
    let dc = ca - cb;
    let dist = length(dc);
    if (i == 0u) {
        losses[0] = 1.0 - inter / uni;
        losses[1] = dist;
    }
    let keep = 1.0 - occ[i];
    let b = target_mask[i] * keep;
    let x = vec2<f32>(f32(i % p.width) + 0.5, f32(i / p.width) + 0.5);
    // ∂L_iou/∂a' = −(b U − I (1 − b)) / U²;  ∂L_c/∂a' = (dc / |dc|) · (x − ca) / Σa'.
    var g = -(b * uni - inter * (1.0 - b)) / (uni * uni);
    if (dist > 0.0) { g += p.lambda * dot(dc / dist, (x - ca) / sa); }
    let unclamped = alpha[i] - hand[i] > 0.0;
    out[i] = select(0.0, g * keep, unclamped);
}
