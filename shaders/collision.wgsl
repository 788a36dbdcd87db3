// Published EC-fit's SDF collision loss (sdf_loss.py, sdf_cuda_kernel.cu) against a fixed mesh M.
//   cube: centre c, half-side h (metres); u = (p − c) / h; grid φ [G³], x fastest, normalised
//     units, value i computed at −1 + (i + ½) dx but sampled (grid_sample, align_corners=True)
//     at index x = (u + 1)(G − 1) / 2, trilinear over the cell ⌊x⌋ with zero padding: corners
//     outside [0, G − 1] read 0, points with x ∉ [−1, G) (or NaN) sample nothing.
//   ρ = φ² / (φ² + 1) (robustifier 1), S_b = Σ_n ρ(φ(p_bn)); overlap_b = the box of b's finite
//     points meets M's box [lo, hi] (touching counts).
// collision_grid: out[i] = max(ψ_i, 0) / h from the signed distances inp [G³, 4] (column 0).
// collision_loss: one workgroup of WG lanes per hypothesis b:
//   pass 1 sums S and the point box; pass 2, with S known,
//   out[b, n] = overlap · weight · 2 S ρ'(φ) ∇φ (per metre: ∇_x φ · (G − 1) / (2h))
//   losses[b · loss_stride + loss_slot] = overlap · weight · S²

struct Params {
    batch: u32,
    points: u32,
    size: u32,
    loss_stride: u32,
    loss_slot: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
    cx: f32,
    cy: f32,
    cz: f32,
    half: f32,
    lo_x: f32,
    lo_y: f32,
    lo_z: f32,
    weight: f32,
    hi_x: f32,
    hi_y: f32,
    hi_z: f32,
    _p3: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read_write> losses: array<f32>;
@group(0) @binding(3) var<storage, read> grid: array<f32>;
@group(0) @binding(4) var<storage, read> inp: array<f32>;

@compute @workgroup_size(64)
fn collision_grid(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= p.points) { return; }
    out[i] = max(inp[4u * i], 0.0) / p.half;
}

// Grid value at integer index c, 0 outside the grid (zero padding).
fn node(c: vec3<i32>) -> f32 {
    let n = i32(p.size);
    let ok = all(c >= vec3<i32>(0)) && all(c < vec3<i32>(n));
    let k = clamp(c, vec3<i32>(0), vec3<i32>(n - 1));
    let v = grid[u32((k.z * n + k.y) * n + k.x)];
    return select(0.0, v, ok);
}

// (φ, ∂φ/∂x) at grid index coordinates x (not yet per metre).
fn sample(x: vec3<f32>) -> vec4<f32> {
    let n = f32(p.size);
    if (!(all(x >= vec3<f32>(-1.0)) && all(x < vec3<f32>(n)))) { return vec4<f32>(0.0); }
    let x0 = floor(x);
    let f = x - x0;
    let c = vec3<i32>(x0);
    let v000 = node(c);
    let v100 = node(c + vec3<i32>(1, 0, 0));
    let v010 = node(c + vec3<i32>(0, 1, 0));
    let v110 = node(c + vec3<i32>(1, 1, 0));
    let v001 = node(c + vec3<i32>(0, 0, 1));
    let v101 = node(c + vec3<i32>(1, 0, 1));
    let v011 = node(c + vec3<i32>(0, 1, 1));
    let v111 = node(c + vec3<i32>(1, 1, 1));
    // Along x, then y, then z.
    let x00 = mix(v000, v100, f.x);
    let x10 = mix(v010, v110, f.x);
    let x01 = mix(v001, v101, f.x);
    let x11 = mix(v011, v111, f.x);
    let y0 = mix(x00, x10, f.y);
    let y1 = mix(x01, x11, f.y);
    let dx0 = mix(v100 - v000, v110 - v010, f.y);
    let dx1 = mix(v101 - v001, v111 - v011, f.y);
    return vec4<f32>(mix(y0, y1, f.z), mix(dx0, dx1, f.z), mix(x10 - x00, x11 - x01, f.z), y1 - y0);
}

// The point whose x coordinate is inp[i].
fn point(i: u32) -> vec3<f32> {
    return vec3<f32>(inp[i], inp[i + 1u], inp[i + 2u]);
}

// Grid index coordinates of a point (metres).
fn index_coords(q: vec3<f32>) -> vec3<f32> {
    let u = (q - vec3<f32>(p.cx, p.cy, p.cz)) / p.half;
    return (u + 1.0) * 0.5 * f32(p.size - 1u);
}

// Lanes per hypothesis (a power of two ≤ 256): 128 on GPUs, 16 on CPU adapters.
override WG: u32 = 64u;
// Per lane: (Σρ, box lo) and (box hi, unused).
var<workgroup> part_a: array<vec4<f32>, 256>;
var<workgroup> part_b: array<vec4<f32>, 256>;

@compute @workgroup_size(WG)
fn collision_loss(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let b = wg.y * nwg.x + wg.x;
    let live = b < p.batch;
    // Workgroups past the batch (from folding the grid) run the barriers with empty loops.
    let n_end = select(0u, p.points, live);
    let big = 3.402823e38;
    var s = 0.0;
    var lo = vec3<f32>(big);
    var hi = vec3<f32>(-big);
    for (var n = lid; n < n_end; n += WG) {
        let q = point(3u * (b * p.points + n));
        let phi = sample(index_coords(q)).x;
        let f = phi * phi;
        s += f / (f + 1.0);
        // Non-finite points stay out of the box (NaN fails both comparisons, ±∞ the second).
        let finite = all(q == q) && all(abs(q) <= vec3<f32>(big));
        lo = select(lo, min(lo, q), finite);
        hi = select(hi, max(hi, q), finite);
    }
    part_a[lid] = vec4<f32>(s, lo);
    part_b[lid] = vec4<f32>(hi, 0.0);
    workgroupBarrier();
    for (var k = WG / 2u; k > 0u; k >>= 1u) {
        if (lid < k) {
            let a = part_a[lid];
            let c = part_a[lid + k];
            part_a[lid] = vec4<f32>(a.x + c.x, min(a.yzw, c.yzw));
            part_b[lid] = vec4<f32>(max(part_b[lid].xyz, part_b[lid + k].xyz), 0.0);
        }
        workgroupBarrier();
    }
    let total = part_a[0];
    let sum = total.x;
    let plo = total.yzw;
    let phi_box = part_b[0].xyz;
    let mlo = vec3<f32>(p.lo_x, p.lo_y, p.lo_z);
    let mhi = vec3<f32>(p.hi_x, p.hi_y, p.hi_z);
    let overlap = !(any(plo > mhi) || any(mlo > phi_box));
    // ∂(weight S²)/∂p = weight · 2 S ρ'(φ) ∇φ; ρ' = 2φ / (φ² + 1)²; ∂x/∂p = (G − 1) / (2h).
    let k = select(0.0, p.weight * 2.0 * sum, overlap) * f32(p.size - 1u) / (2.0 * p.half);
    for (var n = lid; n < n_end; n += WG) {
        let i = 3u * (b * p.points + n);
        let v = sample(index_coords(point(i)));
        let f1 = v.x * v.x + 1.0;
        let go = (k * 2.0 * v.x / (f1 * f1)) * v.yzw;
        out[i] = go.x;
        out[i + 1u] = go.y;
        out[i + 2u] = go.z;
    }
    if (lid == 0u && live) {
        losses[b * p.loss_stride + p.loss_slot] = select(0.0, p.weight * sum * sum, overlap);
    }
}
