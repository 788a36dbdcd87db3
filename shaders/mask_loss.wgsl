// Occlusion-aware mask loss (EC-fit), forward and backward in two dispatches:
//   a'  = max(α − hand, 0) · (1 − occ)          (the object's silhouette minus the hand mask)
//   b'  = target · (1 − occ)
//   L_iou = 1 − Σ a'b' / Σ (a' + b' − a'b')      (soft IoU)
//   L_c   = ‖centroid(a') − centroid(b')‖        (pixels; pixel centres at (j + ½, i + ½))
//   `mask_sums`: one workgroup per silhouette reduces the sums; `mask_grad`: per pixel
//   ∂(w L_iou + λ L_c)/∂α, and pixel 0 writes (L_iou, L_c) unweighted at
//   losses[b · stride + slot ..]. α and ∂L/∂α are [B, H, W]; the masks [H, W] are shared.
// `mask_sums_ec_fit` / `mask_grad_ec_fit`: published EC-fit's form (MaskLossForm::EcFit), the
//   same two passes and slots:
//   cur   = max(max(α − hand, 0) − occ, 0)        (target not masked by the occluder)
//   L_iou = 1 − Σ cur·t / Σ clamp(cur + t, 0, 1)
//   L_c   = ‖centroid(t) − centroid(cur)‖ / norm  (integer (row, col); an empty mask's
//           centroid is the constant `empty`); gradients as PyTorch's autograd gives them.

struct Params {
    width: u32,
    height: u32,
    lambda: f32,
    weight: f32,
    stride: u32,
    slot: u32,
    _pad0: u32,
    // EC-fit form only: L_c's divisor and an empty mask's (row, col) centroid.
    norm: f32,
    empty_row: f32,
    empty_col: f32,
    _pad1: u32,
    _pad2: u32,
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
fn mask_sums(@builtin(workgroup_id) wg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    var acc: array<f32, 8>;
    for (var k = 0u; k < 8u; k++) { acc[k] = 0.0; }
    let n = p.width * p.height;
    let base = wg.x * n;
    for (var i = lid; i < n; i += 256u) {
        let keep = 1.0 - occ[i];
        let a = max(alpha[base + i] - hand[i], 0.0) * keep;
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
    if (lid < 8u) { out[wg.x * 8u + lid] = part[0][lid]; }
}

@compute @workgroup_size(64)
fn mask_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    let n = p.width * p.height;
    if (i >= n) { return; }
    let s = wg.z * 8u;
    let inter = sums_in[s];
    let uni = max(sums_in[s + 1u], 1e-12);
    let sa = max(sums_in[s + 2u], 1e-12);
    let ca = vec2<f32>(sums_in[s + 3u], sums_in[s + 4u]) / sa;
    let cb = vec2<f32>(sums_in[s + 6u], sums_in[s + 7u]) / max(sums_in[s + 5u], 1e-12);
    let dc = ca - cb;
    let dist = length(dc);
    if (i == 0u) {
        losses[wg.z * p.stride + p.slot] = 1.0 - inter / uni;
        losses[wg.z * p.stride + p.slot + 1u] = dist;
    }
    let keep = 1.0 - occ[i];
    let b = target_mask[i] * keep;
    let x = vec2<f32>(f32(i % p.width) + 0.5, f32(i / p.width) + 0.5);
    // ∂L_iou/∂a' = −(b U − I (1 − b)) / U²;  ∂L_c/∂a' = (dc / |dc|) · (x − ca) / Σa'.
    var g = -p.weight * (b * uni - inter * (1.0 - b)) / (uni * uni);
    if (dist > 0.0) { g += p.lambda * dot(dc / dist, (x - ca) / sa); }
    let unclamped = alpha[wg.z * n + i] - hand[i] > 0.0;
    out[wg.z * n + i] = select(0.0, g * keep, unclamped);
}

// (I, U, Σcur, Σcur·row, Σcur·col, Σt, Σt·row, Σt·col) of the EC-fit form.
@compute @workgroup_size(256)
fn mask_sums_ec_fit(@builtin(workgroup_id) wg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    var acc: array<f32, 8>;
    for (var k = 0u; k < 8u; k++) { acc[k] = 0.0; }
    let n = p.width * p.height;
    let base = wg.x * n;
    for (var i = lid; i < n; i += 256u) {
        let a = max(max(alpha[base + i] - hand[i], 0.0) - occ[i], 0.0);
        let t = target_mask[i];
        let row = f32(i / p.width);
        let col = f32(i % p.width);
        acc[0] += a * t;
        acc[1] += clamp(a + t, 0.0, 1.0);
        acc[2] += a;
        acc[3] += a * row;
        acc[4] += a * col;
        acc[5] += t;
        acc[6] += t * row;
        acc[7] += t * col;
    }
    for (var k = 0u; k < 8u; k++) { part[lid][k] = acc[k]; }
    workgroupBarrier();
    for (var s = 128u; s > 0u; s >>= 1u) {
        if (lid < s) {
            for (var k = 0u; k < 8u; k++) { part[lid][k] += part[lid + s][k]; }
        }
        workgroupBarrier();
    }
    if (lid < 8u) { out[wg.x * 8u + lid] = part[0][lid]; }
}

@compute @workgroup_size(64)
fn mask_grad_ec_fit(@builtin(workgroup_id) wg: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    let n = p.width * p.height;
    if (i >= n) { return; }
    let s = wg.z * 8u;
    let inter = sums_in[s];
    let uni = max(sums_in[s + 1u], 1e-12);
    let sc = sums_in[s + 2u];
    let st = sums_in[s + 5u];
    // Masks are ≥ 0, so a zero sum is an all-zero mask: the constant centroid.
    let empty = vec2<f32>(p.empty_row, p.empty_col);
    let cc = select(empty, vec2<f32>(sums_in[s + 3u], sums_in[s + 4u]) / sc, sc > 0.0);
    let ct = select(empty, vec2<f32>(sums_in[s + 6u], sums_in[s + 7u]) / st, st > 0.0);
    let dc = ct - cc;
    let len = length(dc);
    if (i == 0u) {
        losses[wg.z * p.stride + p.slot] = 1.0 - inter / uni;
        losses[wg.z * p.stride + p.slot + 1u] = len / p.norm;
    }
    let x1 = alpha[wg.z * n + i] - hand[i];
    let x2 = max(x1, 0.0) - occ[i];
    let cur = max(x2, 0.0);
    let t = target_mask[i];
    // Clamps pass gradient where min ≤ x ≤ max (PyTorch), inclusive at both ends.
    let u = select(0.0, 1.0, cur + t >= 0.0 && cur + t <= 1.0);
    // ∂L_iou/∂cur = −(t U − I u) / U²;  ∂L_c/∂cur = −dc · (x − cc) / (|dc| norm Σcur) on the
    // non-zero pixels of a non-empty cur (the centroid gathers only those).
    var g = -p.weight * (t * uni - inter * u) / (uni * uni);
    if (cur != 0.0 && sc > 0.0 && len > 0.0) {
        let x = vec2<f32>(f32(i / p.width), f32(i % p.width));
        g -= p.lambda * dot(dc, x - cc) / (len * p.norm * sc);
    }
    out[wg.z * n + i] = select(0.0, g, x1 >= 0.0 && x2 >= 0.0);
}
