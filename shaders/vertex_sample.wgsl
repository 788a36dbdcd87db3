// WiLoR's camera and its vertex-feature sampling (wilor/models/heads/refinement_net.py):
// a weak-perspective camera (s, tx, ty) of an R-pixel image with focal f becomes the
// translation t = (tx, ty, 2f / (R·s + 1e-9)) and the pinhole focal f / R with the principal
// point at 0:
//   cam_translation: cam [n, 3] → t [n, 3]
//   project_weak:    points [B, N, 3], cam [B, 3] → uv [B, N, 2],
//                    u = (f/R)·(x + tx)/(z + tz), v = (f/R)·(y + ty)/(z + tz)
//   sample_max:      a channels-last map [B, H, W, C] sampled at every point's (u, v) with
//                    R = H — grid_sample(bilinear, zeros, align_corners=True) at
//                    (u/(W−1)·2−1, v/(H−1)·2−1), i.e. at pixel (u, v) — and the maximum over
//                    the N points per channel, into out[b·out_stride + out_off + c].
// One invocation per (b, c) of sample_max: its loop over the points is bounded by the host
// (lavapipe's 65,535-iteration loop limit).

struct Params {
    batch: u32, n: u32, h: u32, w: u32,
    c: u32, out_stride: u32, out_off: u32, total: u32,
    focal: f32, res: f32, _p0: f32, _p1: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> cam: array<f32>;
@group(0) @binding(3) var<storage, read> points: array<f32>;
@group(0) @binding(4) var<storage, read> feat: array<f32>;

fn index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 64u + lid;
}

fn translation(b: u32, res: f32) -> vec3<f32> {
    let s = cam[3u * b];
    return vec3<f32>(cam[3u * b + 1u], cam[3u * b + 2u], 2.0 * p.focal / (res * s + 1e-9));
}

fn project(b: u32, k: u32, t: vec3<f32>, f: f32) -> vec2<f32> {
    let o = 3u * (b * p.n + k);
    let q = vec3<f32>(points[o], points[o + 1u], points[o + 2u]) + t;
    return f * q.xy / q.z;
}

@compute @workgroup_size(64)
fn cam_translation(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.total) { return; }
    let t = translation(i, p.res);
    out[3u * i] = t.x;
    out[3u * i + 1u] = t.y;
    out[3u * i + 2u] = t.z;
}

@compute @workgroup_size(64)
fn project_weak(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.total) { return; }
    let b = i / p.n;
    let uv = project(b, i % p.n, translation(b, p.res), p.focal / p.res);
    out[2u * i] = uv.x;
    out[2u * i + 1u] = uv.y;
}

// Channel c of map b at (x, y), 0 outside the map.
fn tap(b: u32, x: i32, y: i32, c: u32) -> f32 {
    if (x < 0 || y < 0 || x >= i32(p.w) || y >= i32(p.h)) { return 0.0; }
    return feat[((b * p.h + u32(y)) * p.w + u32(x)) * p.c + c];
}

@compute @workgroup_size(64)
fn sample_max(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.total) { return; }
    let c = i % p.c;
    let b = i / p.c;
    let res = f32(p.h);
    let t = translation(b, res);
    let f = p.focal / res;
    let wf = f32(p.w);
    let hf = f32(p.h);
    var m = 0.0;
    for (var k = 0u; k < p.n; k++) {
        let uv = project(b, k, t, f);
        var v = 0.0;
        // Every tap of a point at or beyond one pixel outside reads 0 (NaN fails the test).
        if (uv.x > -1.0 && uv.x < wf && uv.y > -1.0 && uv.y < hf) {
            let x0 = floor(uv.x);
            let y0 = floor(uv.y);
            let fx = uv.x - x0;
            let fy = uv.y - y0;
            let xi = i32(x0);
            let yi = i32(y0);
            v = (1.0 - fy) * ((1.0 - fx) * tap(b, xi, yi, c) + fx * tap(b, xi + 1, yi, c))
              + fy * ((1.0 - fx) * tap(b, xi, yi + 1, c) + fx * tap(b, xi + 1, yi + 1, c));
        }
        if (k == 0u) { m = v; } else { m = max(m, v); }
    }
    out[b * p.out_stride + p.out_off + c] = m;
}
