// Cameras.
//   cam_to_translation: weak-perspective (s, tx, ty) of a res-pixel crop with focal f →
//                       t = [tx, ty, 2f / (res · max(s, 0.1))] (ARCTIC/HaMeR convention;
//                       the 0.1 floor keeps a near-zero scale from sending depth to infinity)
//   project:            pinhole, OpenCV convention: u = fx·x/z + cx, v = fy·y/z + cy

struct Params {
    n: u32,
    per_batch: u32,
    _p0: u32,
    _p1: u32,
    // cam_to_translation: (focal, res, -, -); project: (fx, fy, cx, cy)
    k: vec4<f32>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> src: array<f32>;

fn index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 64u + lid;
}

@compute @workgroup_size(64)
fn cam_to_translation(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.n) { return; }
    let s = src[3u * i];
    out[3u * i] = src[3u * i + 1u];
    out[3u * i + 1u] = src[3u * i + 2u];
    out[3u * i + 2u] = 2.0 * p.k.x / (p.k.y * max(s, 0.1));
}

@compute @workgroup_size(64)
fn project(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.n) { return; }
    let x = src[3u * i];
    let y = src[3u * i + 1u];
    let z = src[3u * i + 2u];
    out[2u * i] = p.k.x * x / z + p.k.z;
    out[2u * i + 1u] = p.k.y * y / z + p.k.w;
}

// project_backward: ∂L/∂(x, y, z) from ∂L/∂(u, v):
//   ∂u/∂x = fx/z, ∂v/∂y = fy/z, ∂u/∂z = −fx·x/z², ∂v/∂z = −fy·y/z².
@group(0) @binding(3) var<storage, read> grad_pixels: array<f32>;

@compute @workgroup_size(64)
fn project_backward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.n) { return; }
    let x = src[3u * i];
    let y = src[3u * i + 1u];
    let z = src[3u * i + 2u];
    let gu = grad_pixels[2u * i];
    let gv = grad_pixels[2u * i + 1u];
    out[3u * i] = gu * p.k.x / z;
    out[3u * i + 1u] = gv * p.k.y / z;
    out[3u * i + 2u] = -(gu * p.k.x * x + gv * p.k.y * y) / (z * z);
}
