// Backward of L = Σ_pixels g[pixel] · α[pixel] (g = ∂L/∂α) of the soft silhouette, without the
// per-pixel record of all kept faces and without float atomics (after soft_common.wgsl).
//
// soft_grad_prep: per pixel g · Π (1 − p) / σ into the state's last word.
// soft_face_grad: one invocation per (face, mesh) walks the pixels of its candidate box four at
// a time, redoes the candidate test, keeps the face where the forward's state says it was among
// the k nearest (depth key below the k-th, or the k-th itself), and sums ∂L/∂(its projected
// corners) → face_grad [B, F, 3, 2]. With keep = Π_j (1 − p_j) from the forward,
// ∂α/∂d_k = Π_{j≠k} (1 − p_j) · (−p_k (1 − p_k) / σ) = −p_k · keep / σ exactly: no division by
// (1 − p_k), which may be 0.
// soft_vertex_grad: one invocation per (vertex, mesh) sums its corners (CSR lists) and applies
// the projection's Jacobian → ∂L/∂v [B, V, 3].

@group(0) @binding(1) var<storage, read_write> out: array<f32>;
// The forward's state [B, H, W, 4] = (Π (1 − p), depth key and face of the k-th nearest or
// NONE, g · Π (1 − p) / σ — the last word written by soft_grad_prep).
@group(0) @binding(3) var<storage, read_write> state: array<f32>;
@group(0) @binding(4) var<storage, read> g_alpha: array<f32>;
// The same state as vec4: one load per pixel and face (lavapipe loads a vec4 for about half
// of what four scalars cost).
@group(0) @binding(9) var<storage, read> pixel: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> verts: array<f32>;
@group(0) @binding(6) var<storage, read> face_grad: array<f32>;
// CSR: start[v] .. start[v + 1] index `corner_list` of (face · 3 + corner) entries.
@group(0) @binding(7) var<storage, read> csr_start: array<u32>;
@group(0) @binding(8) var<storage, read> corner_list: array<u32>;

// llvmpipe ends any loop after 65535 iterations, so the pixel walk runs in chunks.
const CHUNK: u32 = 16384u;

// Grid folded as kernels::grid does: (x, y) workgroups of 64.
@compute @workgroup_size(64)
fn soft_grad_prep(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let pix = gid.y * nwg.x * 64u + gid.x;
    if (pix < p.batch * p.width * p.height) {
        state[4u * pix + 3u] = g_alpha[pix] * state[4u * pix] / p.sigma;
    }
}

@compute @workgroup_size(64)
fn soft_face_grad(@builtin(global_invocation_id) gid: vec3<u32>) {
    let f = gid.x;
    let m = gid.z;
    if (f >= p.faces) { return; }
    let t = tri(m, f);
    let box = pixel_box(t);
    let quads = u32(max(box.z - box.x + 4, 0) / 4);
    let n = quads * u32(max(box.w - box.y + 1, 0));
    // Running sums of ∂L/∂a, ∂L/∂b, ∂L/∂c, one lane per pixel of the quad.
    var gax = vec4<f32>(0.0);
    var gay = vec4<f32>(0.0);
    var gbx = vec4<f32>(0.0);
    var gby = vec4<f32>(0.0);
    var gcx = vec4<f32>(0.0);
    var gcy = vec4<f32>(0.0);
    var x = box.x;
    var y = box.y;
    let zero = vec4<f32>(0.0);
    let inv_sigma = 1.0 / p.sigma;
    for (var c0 = 0u; c0 < n; c0 += CHUNK) {
        for (var i = c0; i < min(n, c0 + CHUNK); i++) {
            let xs = vec4<i32>(x) + vec4<i32>(0, 1, 2, 3);
            let in_box = xs <= vec4<i32>(box.z);
            let pix = (m * p.height + u32(y)) * p.width + vec4<u32>(min(xs, vec4<i32>(box.z)));
            let s0 = pixel[pix.x];
            let s1 = pixel[pix.y];
            let s2 = pixel[pix.z];
            let s3 = pixel[pix.w];
            let gk = vec4<f32>(s0.w, s1.w, s2.w, s3.w);
            let kz = bitcast<vec4<u32>>(vec4<f32>(s0.y, s1.y, s2.y, s3.y));
            let kf = bitcast<vec4<u32>>(vec4<f32>(s0.z, s1.z, s2.z, s3.z));
            let qx = p.scale * (vec4<f32>(xs) + 0.5);
            let qy = vec4<f32>(p.scale * (f32(y) + 0.5));
            let c = candidate4(qx, qy, t);
            let key = zkey(c.z);
            let fv = vec4<u32>(f);
            let kept = c.ok & in_box & ((key < kz) | ((key == kz) & (fv < kf)) | (fv == kf));
            let pk = 1.0 / (1.0 + exp(c.d * inv_sigma));
            // ∂L/∂(d²) = ±∂L/∂d (d = −d² inside).
            let dd = select(zero, -gk * pk, kept);
            let s = select(dd, -dd, c.inside);
            // The nearest edge, the first of ab, bc, ca at the minimum (as the twin picks it),
            // as (u, v) with 1/|uv|².
            let is1 = (c.e1 < c.e0) & (c.e1 <= c.e2);
            let is2 = (c.e2 < c.e0) & (c.e2 < c.e1);
            let is0 = !(is1 | is2);
            let ux = select(select(vec4<f32>(t.a.x), vec4<f32>(t.b.x), is1), vec4<f32>(t.c.x), is2);
            let uy = select(select(vec4<f32>(t.a.y), vec4<f32>(t.b.y), is1), vec4<f32>(t.c.y), is2);
            let vx = select(select(vec4<f32>(t.b.x), vec4<f32>(t.c.x), is1), vec4<f32>(t.a.x), is2);
            let vy = select(select(vec4<f32>(t.b.y), vec4<f32>(t.c.y), is1), vec4<f32>(t.a.y), is2);
            let il = select(select(vec4<f32>(t.il.x), vec4<f32>(t.il.y), is1), vec4<f32>(t.il.z), is2);
            let tt = clamp(((qx - ux) * (vx - ux) + (qy - uy) * (vy - uy)) * il, zero, vec4<f32>(1.0));
            let rx = qx - ux - tt * (vx - ux);
            let ry = qy - uy - tt * (vy - uy);
            // d² = |q − (u + tt (v − u))|²: ∂/∂u = −2 r (1 − tt), ∂/∂v = −2 r tt.
            let gux = s * (-2.0 * rx * (1.0 - tt));
            let guy = s * (-2.0 * ry * (1.0 - tt));
            let gvx = s * (-2.0 * rx * tt);
            let gvy = s * (-2.0 * ry * tt);
            gax += select(zero, gux, is0) + select(zero, gvx, is2);
            gay += select(zero, guy, is0) + select(zero, gvy, is2);
            gbx += select(zero, gvx, is0) + select(zero, gux, is1);
            gby += select(zero, gvy, is0) + select(zero, guy, is1);
            gcx += select(zero, gvx, is1) + select(zero, gux, is2);
            gcy += select(zero, gvy, is1) + select(zero, guy, is2);
            let wrap = x + 4 > box.z;
            x = select(x + 4, box.x, wrap);
            y = select(y, y + 1, wrap);
        }
    }
    let one = vec4<f32>(1.0);
    let o = (m * p.faces + f) * 6u;
    out[o] = dot(gax, one);
    out[o + 1u] = dot(gay, one);
    out[o + 2u] = dot(gbx, one);
    out[o + 3u] = dot(gby, one);
    out[o + 4u] = dot(gcx, one);
    out[o + 5u] = dot(gcy, one);
}

@compute @workgroup_size(64)
fn soft_vertex_grad(@builtin(global_invocation_id) gid: vec3<u32>) {
    let v = gid.x;
    let m = gid.z;
    if (v >= p.verts) { return; }
    var g2 = vec2<f32>(0.0);
    let base = m * p.faces * 3u;
    for (var e = csr_start[v]; e < csr_start[v + 1u]; e++) {
        let fc = base + corner_list[e];
        g2 += vec2<f32>(face_grad[2u * fc], face_grad[2u * fc + 1u]);
    }
    let o = 3u * (m * p.verts + v);
    let x = verts[o];
    let y = verts[o + 1u];
    let z = verts[o + 2u];
    let fx = p.scale * p.fx;
    let fy = p.scale * p.fy;
    out[o] = g2.x * fx / z;
    out[o + 1u] = g2.y * fy / z;
    out[o + 2u] = -(g2.x * fx * x + g2.y * fy * y) / (z * z);
}
