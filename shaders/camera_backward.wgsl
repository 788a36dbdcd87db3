// Backward of camera.wgsl's cam_to_translation, t = (tx, ty, 2f / (res · max(s, 0.1))):
//   ∂L/∂s = −gz · 2f / (res · s²) where s ≥ 0.1, 0 below (torch's clamp_min passes the
//   gradient where s ≥ min, the boundary included); ∂L/∂tx = gx, ∂L/∂ty = gy.

struct Params {
    n: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
    // (focal, res, -, -)
    k: vec4<f32>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> cam: array<f32>;
@group(0) @binding(3) var<storage, read> grad_t: array<f32>;

@compute @workgroup_size(64)
fn cam_to_translation_backward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                               @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= p.n) { return; }
    let s = cam[3u * i];
    let gz = grad_t[3u * i + 2u];
    // −2f/(res s²) as (2f/(res s)) / s, so that s² cannot overflow before the division.
    let ds = select(0.0, -gz * (2.0 * p.k.x / (p.k.y * s)) / s, s >= 0.1);
    out[3u * i] = ds;
    out[3u * i + 1u] = grad_t[3u * i];
    out[3u * i + 2u] = grad_t[3u * i + 1u];
}
