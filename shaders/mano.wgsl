// MANO forward pieces (smplx semantics). Shape blend, pose blend and joint regression are
// matmuls (see src/hand/mano.rs); this family holds the rest:
//   assemble_pose:   full pose [B, 48] = [global_orient | hand_pose + mean·use_mean] (axis-angle)
//   pose_features:   [B, 135] = (R_j − I) for joints 1..15, row-major
//   kinematic_chain: per hand, along the tree: G_j = G_parent · [R_j | J_j − J_parent];
//                    A_j = G_j with translation G_j.t − G_j.R · J_j (3×4, row-major) and the
//                    posed joints G_j.t
//   skin:            v = Σ_j w_vj A_j [v_posed; 1] + transl (linear blend skinning)
//   finish_joints:   joints + transl
//   keypoints:       21 keypoints: joints and fingertip vertices in OpenPose order

struct Params {
    batch: u32,
    use_mean: u32,
    verts: u32,
    _pad: u32,
    // parents[j] (root: 0, unused); order[k] < 16 → joint, else fingertip order[k] − 16;
    // tips[t] = fingertip vertex ids.
    parents: array<vec4<u32>, 4>,
    order: array<vec4<u32>, 6>,
    tips: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read_write> out2: array<f32>;
@group(0) @binding(3) var<storage, read> in0: array<f32>;
@group(0) @binding(4) var<storage, read> in1: array<f32>;
@group(0) @binding(5) var<storage, read> in2: array<f32>;
@group(0) @binding(6) var<storage, read> in3: array<f32>;

fn u4(a: array<vec4<u32>, 4>, i: u32) -> u32 { return a[i / 4u][i % 4u]; }

fn index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 64u + lid;
}

// in0 = global_orient [B,3], in1 = hand_pose [B,45], in2 = mean [45].
@compute @workgroup_size(64)
fn assemble_pose(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.batch * 48u) { return; }
    let b = i / 48u;
    let k = i % 48u;
    if (k < 3u) {
        out[i] = in0[b * 3u + k];
    } else {
        out[i] = in1[b * 45u + k - 3u] + select(0.0, in2[k - 3u], p.use_mean != 0u);
    }
}

// in0 = rotations [B,16,9] → out [B,135].
@compute @workgroup_size(64)
fn pose_features(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.batch * 135u) { return; }
    let b = i / 135u;
    let e = i % 135u;
    let identity = select(0.0, 1.0, (e % 9u) % 4u == 0u);
    out[i] = in0[b * 144u + 9u + e] - identity;
}

fn rot_of(b: u32, j: u32) -> mat3x3<f32> {
    let o = b * 144u + j * 9u;
    // Stored row-major; WGSL matrices are column-major, so build from rows and transpose.
    return transpose(mat3x3<f32>(
        vec3<f32>(in0[o], in0[o + 1u], in0[o + 2u]),
        vec3<f32>(in0[o + 3u], in0[o + 4u], in0[o + 5u]),
        vec3<f32>(in0[o + 6u], in0[o + 7u], in0[o + 8u])));
}

fn joint_of(b: u32, j: u32) -> vec3<f32> {
    let o = b * 48u + j * 3u;
    return vec3<f32>(in1[o], in1[o + 1u], in1[o + 2u]);
}

// in0 = rotations [B,16,9], in1 = rest joints [B,16,3]; out = A [B,16,12], out2 = posed joints [B,16,3].
@compute @workgroup_size(64)
fn kinematic_chain(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let b = index(wg, nwg, lid);
    if (b >= p.batch) { return; }
    var g_rot: array<mat3x3<f32>, 16>;
    var g_t: array<vec3<f32>, 16>;
    for (var j = 0u; j < 16u; j++) {
        let r = rot_of(b, j);
        let jj = joint_of(b, j);
        if (j == 0u) {
            g_rot[0] = r;
            g_t[0] = jj;
        } else {
            let par = u4(p.parents, j);
            let rel = jj - joint_of(b, par);
            g_rot[j] = g_rot[par] * r;
            g_t[j] = g_rot[par] * rel + g_t[par];
        }
        let t = g_t[j] - g_rot[j] * jj;
        let o = (b * 16u + j) * 12u;
        let m = transpose(g_rot[j]);   // rows of G_j.R
        for (var r2 = 0u; r2 < 3u; r2++) {
            out[o + r2 * 4u] = m[r2].x;
            out[o + r2 * 4u + 1u] = m[r2].y;
            out[o + r2 * 4u + 2u] = m[r2].z;
            out[o + r2 * 4u + 3u] = t[r2];
        }
        let oj = (b * 16u + j) * 3u;
        out2[oj] = g_t[j].x;
        out2[oj + 1u] = g_t[j].y;
        out2[oj + 2u] = g_t[j].z;
    }
}

// in0 = A [B,16,12], in1 = v_posed [B,V,3], in2 = packed skinning weights [V, 33] (word 0:
// the count n of non-zero weights as u32 bits, words 1..=16: their joints as u32 bits, words
// 17..=32: the weights), in3 = transl [B,3]. Only non-zero weights are visited: skinning
// weights are sparse (a few joints per vertex), and each visit costs 13 gathers.
@compute @workgroup_size(64)
fn skin(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.batch * p.verts) { return; }
    let b = i / p.verts;
    let v = i % p.verts;
    let x = vec4<f32>(in1[i * 3u], in1[i * 3u + 1u], in1[i * 3u + 2u], 1.0);
    var acc = vec3<f32>(0.0);
    let base = v * 33u;
    let n = min(bitcast<u32>(in2[base]), 16u);
    for (var k = 0u; k < n; k++) {
        let j = min(bitcast<u32>(in2[base + 1u + k]), 15u);
        let w = in2[base + 17u + k];
        let o = (b * 16u + j) * 12u;
        let r0 = vec4<f32>(in0[o], in0[o + 1u], in0[o + 2u], in0[o + 3u]);
        let r1 = vec4<f32>(in0[o + 4u], in0[o + 5u], in0[o + 6u], in0[o + 7u]);
        let r2 = vec4<f32>(in0[o + 8u], in0[o + 9u], in0[o + 10u], in0[o + 11u]);
        acc += w * vec3<f32>(dot(r0, x), dot(r1, x), dot(r2, x));
    }
    let t = vec3<f32>(in3[b * 3u], in3[b * 3u + 1u], in3[b * 3u + 2u]);
    out[i * 3u] = acc.x + t.x;
    out[i * 3u + 1u] = acc.y + t.y;
    out[i * 3u + 2u] = acc.z + t.z;
}

// in0 = posed joints [B,16,3], in1 = transl [B,3] → out [B,16,3].
@compute @workgroup_size(64)
fn finish_joints(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.batch * 48u) { return; }
    let b = i / 48u;
    out[i] = in0[i] + in1[b * 3u + i % 3u];
}

// in0 = joints with transl [B,16,3], in1 = vertices [B,V,3] → out [B,21,3].
@compute @workgroup_size(64)
fn keypoints(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = index(wg, nwg, lid);
    if (i >= p.batch * 63u) { return; }
    let b = i / 63u;
    let k = (i % 63u) / 3u;
    let c = i % 3u;
    let src = p.order[k / 4u][k % 4u];
    if (src < 16u) {
        out[i] = in0[(b * 16u + src) * 3u + c];
    } else {
        let t = src - 16u;
        let v = p.tips[t / 4u][t % 4u];
        out[i] = in1[(b * p.verts + v) * 3u + c];
    }
}
