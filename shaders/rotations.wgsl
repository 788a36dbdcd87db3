// Rotation conversions, one rotation per invocation. Matrices are row-major 3×3 (9 floats).
//   axis_angle_to_matrix: Rodrigues, R = I + sin θ K + (1 − cos θ) K², K = [axis]×; a
//                         first-order form below 1e-6 rad so the zero rotation stays exact.
//   rot6d_to_matrix:      PyTorch3D's rotation_6d_to_matrix: the 6 numbers are the first two
//                         ROWS before Gram–Schmidt; row 3 = row 1 × row 2.
//   matrix_to_rot6d:      the first two rows.

struct Params {
    n: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> src: array<f32>;

fn index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 64u + lid;
}

fn store_rows(i: u32, r0: vec3<f32>, r1: vec3<f32>, r2: vec3<f32>) {
    let o = i * 9u;
    out[o] = r0.x; out[o + 1u] = r0.y; out[o + 2u] = r0.z;
    out[o + 3u] = r1.x; out[o + 4u] = r1.y; out[o + 5u] = r1.z;
    out[o + 6u] = r2.x; out[o + 7u] = r2.y; out[o + 8u] = r2.z;
}

@compute @workgroup_size(64)
fn axis_angle_to_matrix(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.n) { return; }
    let v = vec3<f32>(src[3u * i], src[3u * i + 1u], src[3u * i + 2u]);
    let theta = length(v);
    var s: f32;
    var c1: f32;   // (1 − cos θ) / θ²
    if (theta < 1e-6) {
        s = 1.0;
        c1 = 0.5;
    } else {
        s = sin(theta) / theta;
        c1 = (1.0 - cos(theta)) / (theta * theta);
    }
    // R = I + s [v]× + c1 [v]×², with [v]×² = v vᵀ − |v|² I.
    let t2 = theta * theta;
    let r0 = vec3<f32>(1.0 + c1 * (v.x * v.x - t2), c1 * v.x * v.y - s * v.z, c1 * v.x * v.z + s * v.y);
    let r1 = vec3<f32>(c1 * v.y * v.x + s * v.z, 1.0 + c1 * (v.y * v.y - t2), c1 * v.y * v.z - s * v.x);
    let r2 = vec3<f32>(c1 * v.z * v.x - s * v.y, c1 * v.z * v.y + s * v.x, 1.0 + c1 * (v.z * v.z - t2));
    store_rows(i, r0, r1, r2);
}

@compute @workgroup_size(64)
fn rot6d_to_matrix(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.n) { return; }
    let a1 = vec3<f32>(src[6u * i], src[6u * i + 1u], src[6u * i + 2u]);
    let a2 = vec3<f32>(src[6u * i + 3u], src[6u * i + 4u], src[6u * i + 5u]);
    // torch's F.normalize divides by max(‖x‖, 1e-12).
    let b1 = a1 / max(length(a1), 1e-12);
    let u = a2 - dot(b1, a2) * b1;
    let b2 = u / max(length(u), 1e-12);
    store_rows(i, b1, b2, cross(b1, b2));
}

@compute @workgroup_size(64)
fn matrix_to_rot6d(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.n) { return; }
    for (var k = 0u; k < 6u; k++) { out[6u * i + k] = src[9u * i + k]; }
}

// Matrix → axis-angle through a unit quaternion (Shepperd's method: divide by the largest of
// the four candidates, so angles near 0 and near π stay accurate), then θ = 2·atan2(|v|, w)
// with w ≥ 0, axis = v / |v|. Zero rotation → zero vector.
@compute @workgroup_size(64)
fn matrix_to_axis_angle(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.n) { return; }
    let o = i * 9u;
    let m00 = src[o]; let m01 = src[o + 1u]; let m02 = src[o + 2u];
    let m10 = src[o + 3u]; let m11 = src[o + 4u]; let m12 = src[o + 5u];
    let m20 = src[o + 6u]; let m21 = src[o + 7u]; let m22 = src[o + 8u];
    let tr = m00 + m11 + m22;
    var q: vec4<f32>;   // (w, x, y, z)
    if (tr >= m00 && tr >= m11 && tr >= m22) {
        let s = 2.0 * sqrt(max(1.0 + tr, 1e-30));
        q = vec4<f32>(0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s);
    } else if (m00 >= m11 && m00 >= m22) {
        let s = 2.0 * sqrt(max(1.0 + m00 - m11 - m22, 1e-30));
        q = vec4<f32>((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s);
    } else if (m11 >= m22) {
        let s = 2.0 * sqrt(max(1.0 + m11 - m00 - m22, 1e-30));
        q = vec4<f32>((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s);
    } else {
        let s = 2.0 * sqrt(max(1.0 + m22 - m00 - m11, 1e-30));
        q = vec4<f32>((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s);
    }
    if (q.x < 0.0) { q = -q; }
    let v = q.yzw;
    let sin_half = length(v);
    let theta = 2.0 * atan2(sin_half, q.x);
    // θ / sin(θ/2) → 2 as θ → 0.
    let scale = select(theta / sin_half, 2.0, sin_half < 1e-7);
    out[3u * i] = v.x * scale;
    out[3u * i + 1u] = v.y * scale;
    out[3u * i + 2u] = v.z * scale;
}
