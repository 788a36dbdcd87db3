// Similarity transform of one point set for B hypotheses, and its backward.
//   params [B, 10] = (d6[0..6], t[6..9], log_scale[9]); d6 is PyTorch3D's 6D rotation, the
//     first two ROWS of R before Gram–Schmidt: b1 = normalise(a1), b2 = normalise(a2 − (b1·a2) b1),
//     rows b1, b2, b1 × b2; normalise divides by max(‖x‖, 1e-12) like torch's F.normalize.
//   forward:  out[b, n] = s R p_n + t, s = exp(log_scale). Workgroups (⌈N / chunk⌉, B) of 64
//     lanes striding over `chunk` points: 64 on GPUs, 2048 on CPU adapters (llvmpipe pays a
//     fixed cost per workgroup).
//   backward: one workgroup of WG lanes per b reduces A = Σ_n g_n p_nᵀ (9) and Σ_n g_n (3),
//     then one invocation forms ∂L/∂R = s A, ∂L/∂t = Σ g, ∂L/∂log_s = s Σ_ij R_ij A_ij and runs
//     the Gram–Schmidt backward to ∂L/∂d6. `accumulate` ≠ 0 adds into the output.
//   linear_scale ≠ 0: s = params[9] itself and ∂L/∂s = Σ_ij R_ij A_ij (published EC-fit's
//     parametrisation). per_hypothesis ≠ 0: pts is [B, N, 3], hypothesis b reads row b; else
//     [N, 3] shared. With both 0 every value computed is the original kernel's, bit for bit.

struct Params {
    batch: u32,
    points: u32,
    accumulate: u32,
    chunk: u32,
    linear_scale: u32,
    per_hypothesis: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> prm: array<f32>;
@group(0) @binding(3) var<storage, read> pts: array<f32>;
@group(0) @binding(4) var<storage, read> grads: array<f32>;

const EPS: f32 = 1e-12;

struct Frame {
    a1: vec3<f32>,
    a2: vec3<f32>,
    n1: f32,
    n2: f32,
    u: vec3<f32>,
    b1: vec3<f32>,
    b2: vec3<f32>,
    b3: vec3<f32>,
}

fn frame(b: u32) -> Frame {
    let o = 10u * b;
    var f: Frame;
    f.a1 = vec3<f32>(prm[o], prm[o + 1u], prm[o + 2u]);
    f.a2 = vec3<f32>(prm[o + 3u], prm[o + 4u], prm[o + 5u]);
    f.n1 = length(f.a1);
    f.b1 = f.a1 / max(f.n1, EPS);
    f.u = f.a2 - dot(f.b1, f.a2) * f.b1;
    f.n2 = length(f.u);
    f.b2 = f.u / max(f.n2, EPS);
    f.b3 = cross(f.b1, f.b2);
    return f;
}

// The scale s of hypothesis b.
fn scale_of(b: u32) -> f32 {
    let l = prm[10u * b + 9u];
    return select(exp(l), l, p.linear_scale != 0u);
}

// Index of hypothesis b's first point in pts.
fn point_base(b: u32) -> u32 {
    return select(0u, b * p.points, p.per_hypothesis != 0u);
}

// Every invocation of a workgroup shares b, so the hypothesis' loads and its Gram–Schmidt are
// uniform across the workgroup.
@compute @workgroup_size(64)
fn rigid_forward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let b = wg.y;
    if (b >= p.batch) { return; }
    let f = frame(b);
    let o = 10u * b;
    let t = vec3<f32>(prm[o + 6u], prm[o + 7u], prm[o + 8u]);
    let s = scale_of(b);
    let base = point_base(b);
    let start = wg.x * p.chunk;
    let end = min(p.points, start + p.chunk);
    for (var n = start + lid; n < end; n += 64u) {
        let j = 3u * (base + n);
        let q = vec3<f32>(pts[j], pts[j + 1u], pts[j + 2u]);
        let r = s * vec3<f32>(dot(f.b1, q), dot(f.b2, q), dot(f.b3, q)) + t;
        let i = 3u * (b * p.points + n);
        out[i] = r.x;
        out[i + 1u] = r.y;
        out[i + 2u] = r.z;
    }
}

// Backward of y = x / max(‖x‖, ε) (y given): (g − y (y·g)) / ‖x‖, or g / ε in the clamped region.
fn normalize_back(n: f32, y: vec3<f32>, g: vec3<f32>) -> vec3<f32> {
    if (n > EPS) {
        return (g - y * dot(y, g)) / n;
    }
    return g / EPS;
}

// Lanes per hypothesis in the backward (a power of two ≤ 128): 128 on GPUs, 16 on CPU adapters.
override WG: u32 = 64u;
// Per lane: the rows of A = Σ g pᵀ, and Σ g.
var<workgroup> part: array<array<vec3<f32>, 4>, 128>;

@compute @workgroup_size(WG)
fn rigid_backward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let b = wg.y * nwg.x + wg.x;
    let live = b < p.batch;
    // Workgroups past the batch (from folding the grid) run the barriers with an empty loop.
    let n_end = select(0u, p.points, live);
    var r0 = vec3<f32>(0.0);
    var r1 = vec3<f32>(0.0);
    var r2 = vec3<f32>(0.0);
    var sg = vec3<f32>(0.0);
    let base = point_base(b);
    for (var n = lid; n < n_end; n += WG) {
        let j = 3u * (base + n);
        let q = vec3<f32>(pts[j], pts[j + 1u], pts[j + 2u]);
        let gi = 3u * (b * p.points + n);
        let g = vec3<f32>(grads[gi], grads[gi + 1u], grads[gi + 2u]);
        r0 += g.x * q;
        r1 += g.y * q;
        r2 += g.z * q;
        sg += g;
    }
    part[lid][0] = r0;
    part[lid][1] = r1;
    part[lid][2] = r2;
    part[lid][3] = sg;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) {
            part[lid][0] += part[lid + s][0];
            part[lid][1] += part[lid + s][1];
            part[lid][2] += part[lid + s][2];
            part[lid][3] += part[lid + s][3];
        }
        workgroupBarrier();
    }
    if (lid != 0u || !live) { return; }
    let a0 = part[0][0];
    let a1 = part[0][1];
    let a2 = part[0][2];
    let f = frame(b);
    let o = 10u * b;
    let s = scale_of(b);
    // ∂L/∂R rows.
    let g1 = s * a0;
    let g2 = s * a1;
    let g3 = s * a2;
    // ∂L/∂s = Σ_ij R_ij A_ij; per unit of log s (the default), times s.
    let g_s = dot(f.b1, a0) + dot(f.b2, a1) + dot(f.b3, a2);
    let g_log = select(s * g_s, g_s, p.linear_scale != 0u);
    // b3 = b1 × b2.
    var gb1 = g1 + cross(f.b2, g3);
    let gb2 = g2 + cross(g3, f.b1);
    // b2 = normalise(u), u = a2 − (b1·a2) b1.
    let gu = normalize_back(f.n2, f.b2, gb2);
    let ga2 = gu - f.b1 * dot(f.b1, gu);
    gb1 = gb1 - dot(f.b1, f.a2) * gu - dot(f.b1, gu) * f.a2;
    // b1 = normalise(a1).
    let ga1 = normalize_back(f.n1, f.b1, gb1);
    var r: array<f32, 10>;
    r[0] = ga1.x; r[1] = ga1.y; r[2] = ga1.z;
    r[3] = ga2.x; r[4] = ga2.y; r[5] = ga2.z;
    let gt = part[0][3];
    r[6] = gt.x; r[7] = gt.y; r[8] = gt.z;
    r[9] = g_log;
    for (var k = 0u; k < 10u; k++) {
        let prev = select(0.0, out[o + k], p.accumulate != 0u);
        out[o + k] = prev + r[k];
    }
}
