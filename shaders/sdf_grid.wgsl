// Penetration against a precomputed signed-distance grid, trilinear.
//   grid [nx·ny·nz, 4], x fastest (column 0 = ψ at the node, positive inside; the gradient
//        columns are not read: the gradient is that of the interpolant)
//   node (i, j, k) sits at origin + pitch · (i, j, k); a point's grid coordinate is
//   u = (p − origin) / pitch. Points with any u outside [0, n − 1] (or NaN) have no penetration.
//   ψ̃(p) = trilinear interpolant of ψ over the cell min(⌊u⌋, n − 2), exact gradient ∇ψ̃ / pitch.
// One workgroup of WG lanes per hypothesis b over its N points:
//   grad_out[b, n] = weight / N · [ψ̃ > 0] ∇ψ̃(p_bn)
//   losses[b · loss_stride + loss_slot] = weight / N · Σ_n max(ψ̃(p_bn), 0)

struct Params {
    batch: u32,
    points: u32,
    nx: u32,
    ny: u32,
    nz: u32,
    loss_stride: u32,
    loss_slot: u32,
    _p0: u32,
    origin_x: f32,
    origin_y: f32,
    origin_z: f32,
    pitch: f32,
    weight: f32,
    _p1: u32,
    _p2: u32,
    _p3: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> grad_out: array<f32>;
@group(0) @binding(2) var<storage, read_write> losses: array<f32>;
@group(0) @binding(3) var<storage, read> grid: array<f32>;
@group(0) @binding(4) var<storage, read> pts: array<f32>;

// Lanes per hypothesis (a power of two ≤ 256): 128 on GPUs, 16 on CPU adapters.
override WG: u32 = 64u;
var<workgroup> part: array<f32, 256>;

fn node(x: u32, y: u32, z: u32) -> f32 {
    return grid[4u * ((z * p.ny + y) * p.nx + x)];
}

@compute @workgroup_size(WG)
fn penetration(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let b = wg.y * nwg.x + wg.x;
    let live = b < p.batch;
    // Workgroups past the batch (from folding the grid) run the barriers with an empty loop.
    let n_end = select(0u, p.points, live);
    let origin = vec3<f32>(p.origin_x, p.origin_y, p.origin_z);
    let hi = vec3<f32>(f32(p.nx - 1u), f32(p.ny - 1u), f32(p.nz - 1u));
    let top = vec3<u32>(p.nx - 2u, p.ny - 2u, p.nz - 2u);
    let scale = p.weight / f32(p.points);
    var acc = 0.0;
    for (var n = lid; n < n_end; n += WG) {
        let i = 3u * (b * p.points + n);
        let q = vec3<f32>(pts[i], pts[i + 1u], pts[i + 2u]);
        let u = (q - origin) / p.pitch;
        var psi = 0.0;
        var g = vec3<f32>(0.0);
        if (all(u >= vec3<f32>(0.0)) && all(u <= hi)) {
            let c = min(vec3<u32>(floor(u)), top);
            let f = u - vec3<f32>(c);
            let v000 = node(c.x, c.y, c.z);
            let v100 = node(c.x + 1u, c.y, c.z);
            let v010 = node(c.x, c.y + 1u, c.z);
            let v110 = node(c.x + 1u, c.y + 1u, c.z);
            let v001 = node(c.x, c.y, c.z + 1u);
            let v101 = node(c.x + 1u, c.y, c.z + 1u);
            let v011 = node(c.x, c.y + 1u, c.z + 1u);
            let v111 = node(c.x + 1u, c.y + 1u, c.z + 1u);
            // Along x, then y, then z.
            let x00 = mix(v000, v100, f.x);
            let x10 = mix(v010, v110, f.x);
            let x01 = mix(v001, v101, f.x);
            let x11 = mix(v011, v111, f.x);
            let y0 = mix(x00, x10, f.y);
            let y1 = mix(x01, x11, f.y);
            psi = mix(y0, y1, f.z);
            let dx0 = mix(v100 - v000, v110 - v010, f.y);
            let dx1 = mix(v101 - v001, v111 - v011, f.y);
            g = vec3<f32>(mix(dx0, dx1, f.z), mix(x10 - x00, x11 - x01, f.z), y1 - y0) / p.pitch;
        }
        let on = psi > 0.0;
        acc += select(0.0, psi, on);
        let go = select(vec3<f32>(0.0), g * scale, on);
        grad_out[i] = go.x;
        grad_out[i + 1u] = go.y;
        grad_out[i + 2u] = go.z;
    }
    part[lid] = acc;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) { part[lid] += part[lid + s]; }
        workgroupBarrier();
    }
    if (lid == 0u && live) {
        losses[b * p.loss_stride + p.loss_slot] = part[0] * scale;
    }
}
