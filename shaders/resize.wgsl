// Bicubic resize of a channels-last grid [H_in, W_in, C] → [H_out, W_out, C] with torch's
// `interpolate(mode="bicubic", align_corners=False)` semantics: source coordinate
// (dst + 0.5) · scale − 0.5 (scale = in/out, or 1/scale_factor when one is given), Keys cubic
// with a = −0.75, the 4×4 taps clamped to the border. No antialias.

struct Params {
    h_in: u32, w_in: u32, h_out: u32, w_out: u32,
    channels: u32, n: u32, scale_h: f32, scale_w: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> src: array<f32>;

const A: f32 = -0.75;

fn cubic1(x: f32) -> f32 { return ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0; }
fn cubic2(x: f32) -> f32 { return ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A; }

fn weights(t: f32) -> vec4<f32> {
    return vec4<f32>(cubic2(t + 1.0), cubic1(t), cubic1(1.0 - t), cubic2(2.0 - t));
}

@compute @workgroup_size(256)
fn bicubic(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 256u + lid;
    if (i >= p.n) { return; }
    let c = i % p.channels;
    let ox = (i / p.channels) % p.w_out;
    let oy = i / (p.channels * p.w_out);
    let ry = p.scale_h * (f32(oy) + 0.5) - 0.5;
    let rx = p.scale_w * (f32(ox) + 0.5) - 0.5;
    let fy = floor(ry);
    let fx = floor(rx);
    let wy = weights(ry - fy);
    let wx = weights(rx - fx);
    let iy = i32(fy);
    let ix = i32(fx);
    var acc = 0.0;
    for (var a = 0; a < 4; a++) {
        let yy = u32(clamp(iy - 1 + a, 0, i32(p.h_in) - 1));
        var row = 0.0;
        for (var bb = 0; bb < 4; bb++) {
            let xx = u32(clamp(ix - 1 + bb, 0, i32(p.w_in) - 1));
            row += wx[bb] * src[(yy * p.w_in + xx) * p.channels + c];
        }
        acc += wy[a] * row;
    }
    out[i] = acc;
}

// torch's antialiased bicubic (`antialias=True`, the PIL-style filter): Keys cubic with
// a = −0.5, support 2 (times the scale when downsampling), taps truncated at the border and
// the weights renormalised — unlike the plain path, which clamps taps and uses a = −0.75.
fn aa_filter(x: f32) -> f32 {
    let ax = abs(x);
    let a = -0.5;
    if (ax < 1.0) { return ((a + 2.0) * ax - (a + 3.0)) * ax * ax + 1.0; }
    if (ax < 2.0) { return ((a * ax - 5.0 * a) * ax + 8.0 * a) * ax - 4.0 * a; }
    return 0.0;
}

// Window [first, first + count) and the filter's argument scale of output index i.
fn aa_window(scale: f32, i: u32, size: u32) -> vec3<f32> {
    let support = select(2.0, 2.0 * scale, scale >= 1.0);
    let center = scale * (f32(i) + 0.5);
    let first = max(i32(center - support + 0.5), 0);
    let last = min(i32(center + support + 0.5), i32(size));
    return vec3<f32>(f32(first), f32(max(last - first, 0)), center);
}

@compute @workgroup_size(256)
fn bicubic_aa(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 256u + lid;
    if (i >= p.n) { return; }
    let c = i % p.channels;
    let ox = (i / p.channels) % p.w_out;
    let oy = i / (p.channels * p.w_out);
    let wy = aa_window(p.scale_h, oy, p.h_in);
    let wx = aa_window(p.scale_w, ox, p.w_in);
    let inv_y = select(1.0, 1.0 / p.scale_h, p.scale_h >= 1.0);
    let inv_x = select(1.0, 1.0 / p.scale_w, p.scale_w >= 1.0);
    var acc = 0.0;
    var sum_y = 0.0;
    var sum_x = 0.0;
    for (var jx = 0u; jx < u32(wx.y); jx++) {
        sum_x += aa_filter((f32(jx) + wx.x - wx.z + 0.5) * inv_x);
    }
    for (var jy = 0u; jy < u32(wy.y); jy++) {
        let fy = aa_filter((f32(jy) + wy.x - wy.z + 0.5) * inv_y);
        sum_y += fy;
        let yy = u32(wy.x) + jy;
        var row = 0.0;
        for (var jx = 0u; jx < u32(wx.y); jx++) {
            let fx = aa_filter((f32(jx) + wx.x - wx.z + 0.5) * inv_x);
            row += fx * src[(yy * p.w_in + u32(wx.x) + jx) * p.channels + c];
        }
        acc += fy * row;
    }
    let norm = sum_y * sum_x;
    out[i] = select(acc, acc / norm, norm != 0.0);
}
