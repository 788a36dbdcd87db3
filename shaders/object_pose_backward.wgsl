// Backward of object_pose.wgsl's pose. Forward, hypothesis b, template point k:
//   d = v_k − pivot; v'_k = pivot + Rot(a, θ_b) d if top[k] != 0, else v_k
//   (Rot by Rodrigues: d cos θ + (a × d) sin θ + a (a·d)(1 − cos θ)); out = R_b v'_k + t_b.
// With g_k = ∂L/∂out[b, k]:
//   ∂L/∂R_b = Σ_k g_k v'_kᵀ,  ∂L/∂t_b = Σ_k g_k,
//   ∂L/∂θ_b = Σ_{k: top} g_k · R_b w_k,  w_k = ∂v'_k/∂θ = −d sin θ + (a × d) cos θ + a (a·d) sin θ.
// Deterministic two-pass reduction, no atomics:
//   object_pose_backward_partial: workgroup (c, b), 64 lanes striding over points
//     [c·chunk, min(V, (c + 1)·chunk)) (chunk/64 iterations per lane, far below lavapipe's
//     65,535), a fixed tree over the lanes, 16 floats per (b, c) into partial[B, C, 16]:
//     rows of Σ g v'ᵀ with ∂θ in lane 3 of the first, Σ g.
//   object_pose_backward_finish: one invocation per b sums its C chunks in order (C ≤ 65,535)
//     and writes (or adds into, accumulate ≠ 0) ∂L/∂R [B, 9], ∂L/∂t [B, 3], ∂L/∂θ [B].

struct Params {
    batch: u32,
    points: u32,
    chunk: u32,
    chunks: u32,
    pivot: vec4<f32>,
    axis: vec4<f32>,
    accumulate: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> partial: array<f32>;
@group(0) @binding(2) var<storage, read_write> grad_rot: array<f32>;
@group(0) @binding(3) var<storage, read_write> grad_transl: array<f32>;
@group(0) @binding(4) var<storage, read_write> grad_angle: array<f32>;
@group(0) @binding(5) var<storage, read> points: array<f32>;
@group(0) @binding(6) var<storage, read> top: array<f32>;
@group(0) @binding(7) var<storage, read> rot: array<f32>;
@group(0) @binding(8) var<storage, read> angle: array<f32>;
@group(0) @binding(9) var<storage, read> grads: array<f32>;
@group(0) @binding(10) var<storage, read> partial_in: array<f32>;

var<workgroup> red: array<array<vec4<f32>, 4>, 64>;

@compute @workgroup_size(64)
fn object_pose_backward_partial(@builtin(workgroup_id) wg: vec3<u32>,
                                @builtin(local_invocation_index) lid: u32) {
    let c = wg.x;
    let b = wg.y;
    let r = b * 9u;
    let m0 = vec3<f32>(rot[r], rot[r + 1u], rot[r + 2u]);
    let m1 = vec3<f32>(rot[r + 3u], rot[r + 4u], rot[r + 5u]);
    let m2 = vec3<f32>(rot[r + 6u], rot[r + 7u], rot[r + 8u]);
    let th = angle[b];
    let cs = cos(th);
    let sn = sin(th);
    let a = p.axis.xyz;
    let start = c * p.chunk;
    let end = min(p.points, start + p.chunk);
    var r0 = vec3<f32>(0.0);
    var r1 = vec3<f32>(0.0);
    var r2 = vec3<f32>(0.0);
    var sg = vec3<f32>(0.0);
    var st = 0.0;
    for (var k = start + lid; k < end; k += 64u) {
        var v = vec3<f32>(points[3u * k], points[3u * k + 1u], points[3u * k + 2u]);
        let gi = 3u * (b * p.points + k);
        let g = vec3<f32>(grads[gi], grads[gi + 1u], grads[gi + 2u]);
        if (top[k] != 0.0) {
            let d = v - p.pivot.xyz;
            let ad = dot(a, d);
            let ax = cross(a, d);
            v = p.pivot.xyz + d * cs + ax * sn + a * ad * (1.0 - cs);
            let w = -d * sn + ax * cs + a * ad * sn;
            st += dot(g, vec3<f32>(dot(m0, w), dot(m1, w), dot(m2, w)));
        }
        r0 += g.x * v;
        r1 += g.y * v;
        r2 += g.z * v;
        sg += g;
    }
    red[lid][0] = vec4<f32>(r0, st);
    red[lid][1] = vec4<f32>(r1, 0.0);
    red[lid][2] = vec4<f32>(r2, 0.0);
    red[lid][3] = vec4<f32>(sg, 0.0);
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if (lid < s) {
            red[lid][0] += red[lid + s][0];
            red[lid][1] += red[lid + s][1];
            red[lid][2] += red[lid + s][2];
            red[lid][3] += red[lid + s][3];
        }
        workgroupBarrier();
    }
    if (lid < 16u) {
        partial[(b * p.chunks + c) * 16u + lid] = red[0][lid / 4u][lid % 4u];
    }
}

@compute @workgroup_size(64)
fn object_pose_backward_finish(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                               @builtin(local_invocation_index) lid: u32) {
    let b = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (b >= p.batch) { return; }
    var acc: array<vec4<f32>, 4>;
    for (var j = 0u; j < 4u; j++) { acc[j] = vec4<f32>(0.0); }
    for (var c = 0u; c < p.chunks; c++) {
        let o = (b * p.chunks + c) * 16u;
        for (var j = 0u; j < 4u; j++) {
            acc[j] += vec4<f32>(partial_in[o + 4u * j], partial_in[o + 4u * j + 1u],
                                partial_in[o + 4u * j + 2u], partial_in[o + 4u * j + 3u]);
        }
    }
    let keep = p.accumulate != 0u;
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            let q = b * 9u + 3u * i + j;
            grad_rot[q] = select(0.0, grad_rot[q], keep) + acc[i][j];
        }
        let q = b * 3u + i;
        grad_transl[q] = select(0.0, grad_transl[q], keep) + acc[3][i];
    }
    grad_angle[b] = select(0.0, grad_angle[b], keep) + acc[0].w;
}
