// Soft silhouette forward with PyTorch3D's semantics (see src/render/soft.rs for units): one
// invocation per pixel in 8 × 8 tiles, faces culled per tile, keeping the `k` nearest
// candidates by depth in registers (insertion sort), then α = 1 − Π (1 − sigmoid(−d/σ)).

struct Params {
    width: u32, height: u32, faces: u32, k: u32,
    fx: f32, fy: f32, cx: f32, cy: f32,
    scale: f32, sigma: f32, blur: f32, _pad: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> alpha: array<f32>;
@group(0) @binding(2) var<storage, read> verts: array<f32>;
@group(0) @binding(3) var<storage, read> faces: array<u32>;

const MAX_K: u32 = 128u;

fn projected(i: u32) -> vec3<f32> {
    let x = verts[3u * i];
    let y = verts[3u * i + 1u];
    let z = verts[3u * i + 2u];
    return vec3<f32>(p.scale * (p.fx * x / z + p.cx), p.scale * (p.fy * y / z + p.cy), z);
}

fn cross2(o: vec2<f32>, a: vec2<f32>, b: vec2<f32>) -> f32 {
    return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
}

fn seg_d2(q: vec2<f32>, a: vec2<f32>, b: vec2<f32>) -> f32 {
    let ab = b - a;
    let l = dot(ab, ab);
    let t = select(clamp(dot(q - a, ab) / l, 0.0, 1.0), 0.0, l < 1e-30);
    let c = a + t * ab;
    return dot(q - c, q - c);
}

// One face's candidacy for pixel centre q: (is a candidate, depth z, signed distance d).
struct Candidate {
    ok: bool,
    z: f32,
    d: f32,
}

fn candidate(q: vec2<f32>, f: u32) -> Candidate {
    var none = Candidate(false, 0.0, 0.0);
    let a3 = projected(faces[3u * f]);
    let b3 = projected(faces[3u * f + 1u]);
    let c3 = projected(faces[3u * f + 2u]);
    let area = cross2(a3.xy, b3.xy, c3.xy);
    if (abs(area) < 1e-20) { return none; }
    let w0 = cross2(b3.xy, c3.xy, q) / area;
    let w1 = cross2(c3.xy, a3.xy, q) / area;
    let w2 = 1.0 - w0 - w1;
    let inside = w0 > 0.0 && w1 > 0.0 && w2 > 0.0;
    let d2 = min(seg_d2(q, a3.xy, b3.xy), min(seg_d2(q, b3.xy, c3.xy), seg_d2(q, c3.xy, a3.xy)));
    if (!inside && d2 > p.blur) { return none; }
    // Perspective-correct barycentrics, clipped to the triangle, give the depth.
    let t0 = w0 * b3.z * c3.z;
    let t1 = a3.z * w1 * c3.z;
    let t2 = a3.z * b3.z * w2;
    let den = t0 + t1 + t2;
    if (abs(den) < 1e-30) { return none; }
    let k0 = max(t0 / den, 0.0);
    let k1 = max(t1 / den, 0.0);
    let k2 = max(t2 / den, 0.0);
    let ksum = k0 + k1 + k2;
    if (ksum <= 0.0) { return none; }
    let z = (k0 * a3.z + k1 * b3.z + k2 * c3.z) / ksum;
    if (z < 0.0) { return none; }
    return Candidate(true, z, select(d2, -d2, inside));
}

// Tiles of 8 × 8 pixels, one workgroup each: faces are tested against the tile's box in
// chunks of 64 (one per invocation, flags in workgroup memory), so each pixel runs the full
// test only for faces whose blur-grown box touches its tile.
const TILE: u32 = 8u;
var<workgroup> touches: array<u32, 64>;

fn tile_flag(f: u32, tile_lo: vec2<f32>, tile_hi: vec2<f32>) -> u32 {
    if (f >= p.faces) { return 0u; }
    let a = projected(faces[3u * f]);
    let b = projected(faces[3u * f + 1u]);
    let c = projected(faces[3u * f + 2u]);
    let grow = sqrt(p.blur);
    let lo = min(a.xy, min(b.xy, c.xy)) - vec2<f32>(grow);
    let hi = max(a.xy, max(b.xy, c.xy)) + vec2<f32>(grow);
    let overlap = all(lo <= tile_hi) && all(hi >= tile_lo);
    return select(0u, 1u, overlap);
}

@compute @workgroup_size(8, 8)
fn soft_silhouette(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) l: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let px = wg.x * TILE + l.x;
    let py = wg.y * TILE + l.y;
    let valid = px < p.width && py < p.height;
    let q = p.scale * vec2<f32>(f32(px) + 0.5, f32(py) + 0.5);
    let tile_lo = p.scale * vec2<f32>(f32(wg.x * TILE), f32(wg.y * TILE));
    let tile_hi = p.scale * vec2<f32>(f32(wg.x * TILE + TILE), f32(wg.y * TILE + TILE));
    var zs: array<f32, 128>;
    var ds: array<f32, 128>;
    var count = 0u;
    for (var f0 = 0u; f0 < p.faces; f0 += 64u) {
        touches[lid] = tile_flag(f0 + lid, tile_lo, tile_hi);
        workgroupBarrier();
        for (var j = 0u; j < 64u; j++) {
            if (touches[j] == 0u || !valid) { continue; }
            let c = candidate(q, f0 + j);
            if (!c.ok) { continue; }
            if (count == p.k && c.z >= zs[count - 1u]) { continue; }
            var at = min(count, p.k - 1u);
            if (count < p.k) { count += 1u; }
            while (at > 0u && zs[at - 1u] > c.z) {
                zs[at] = zs[at - 1u];
                ds[at] = ds[at - 1u];
                at -= 1u;
            }
            zs[at] = c.z;
            ds[at] = c.d;
        }
        workgroupBarrier();
    }
    if (!valid) { return; }
    var keep = 1.0;
    for (var i = 0u; i < count; i++) {
        keep *= 1.0 - 1.0 / (1.0 + exp(ds[i] / p.sigma));
    }
    alpha[py * p.width + px] = 1.0 - keep;
}

// ---- Backward of L = Σ_pixels g[pixel] · α[pixel] (g = ∂L/∂α), without float atomics ----
// Pass 1 `soft_record`: per pixel, the same top-k selection as the forward; stores each kept
// face id and ∂L/∂d_k = g · Π_{j≠k}(1 − p_j) · (−p_k (1 − p_k) / σ) (prefix/suffix products,
// so p_k → 1 stays exact). Layout: rec[(pixel·k_max + slot)·2] = (face bits, ∂L/∂d).
// Pass 2 `soft_face_grad`: per face, over the pixels of its blur-expanded box, finds itself in
// each pixel's record and accumulates ∂L/∂(projected vertex) of its 3 corners → face_grad
// [F, 3, 2]. Pass 3 `soft_vertex_grad`: per vertex, sums its faces' corners (CSR lists) and
// applies the projection Jacobian → ∂L/∂v [V, 3].

@group(0) @binding(4) var<storage, read> g_alpha: array<f32>;
@group(0) @binding(5) var<storage, read_write> rec: array<f32>;

@compute @workgroup_size(64)
fn soft_record(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let pix = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (pix >= p.width * p.height) { return; }
    let q = p.scale * vec2<f32>(f32(pix % p.width) + 0.5, f32(pix / p.width) + 0.5);
    var zs: array<f32, 128>;
    var ds: array<f32, 128>;
    var fs: array<u32, 128>;
    var count = 0u;
    for (var f = 0u; f < p.faces; f++) {
        let c = candidate(q, f);
        if (!c.ok) { continue; }
        if (count == p.k && c.z >= zs[count - 1u]) { continue; }
        var at = min(count, p.k - 1u);
        if (count < p.k) { count += 1u; }
        while (at > 0u && zs[at - 1u] > c.z) {
            zs[at] = zs[at - 1u];
            ds[at] = ds[at - 1u];
            fs[at] = fs[at - 1u];
            at -= 1u;
        }
        zs[at] = c.z;
        ds[at] = c.d;
        fs[at] = f;
    }
    // q_k = 1 − p_k; prefix products in `zs` (reused), suffix on the fly.
    var pre = 1.0;
    for (var i = 0u; i < count; i++) {
        zs[i] = pre;
        pre *= 1.0 - 1.0 / (1.0 + exp(ds[i] / p.sigma));
    }
    var suf = 1.0;
    let g = g_alpha[pix];
    for (var j = 0u; j < count; j++) {
        let i = count - 1u - j;
        let pk = 1.0 / (1.0 + exp(ds[i] / p.sigma));
        let dd = g * zs[i] * suf * (-pk * (1.0 - pk) / p.sigma);
        suf *= 1.0 - pk;
        rec[(pix * p.k + i) * 2u] = bitcast<f32>(fs[i]);
        rec[(pix * p.k + i) * 2u + 1u] = dd;
    }
    for (var i = count; i < p.k; i++) {
        rec[(pix * p.k + i) * 2u] = bitcast<f32>(0xffffffffu);
        rec[(pix * p.k + i) * 2u + 1u] = 0.0;
    }
}

@group(0) @binding(6) var<storage, read> rec_in: array<f32>;

// Squared distance gradient of the nearest edge: returns (∂d²/∂a, ∂d²/∂b) packed, and which
// edge (0: ab, 1: bc, 2: ca) in `edge`.
fn accumulate_face(q: vec2<f32>, a: vec2<f32>, b: vec2<f32>, c: vec2<f32>, dd: f32, inside: bool,
                   ga: ptr<function, vec2<f32>>, gb: ptr<function, vec2<f32>>, gc: ptr<function, vec2<f32>>) {
    let e0 = seg_d2(q, a, b);
    let e1 = seg_d2(q, b, c);
    let e2 = seg_d2(q, c, a);
    var u = a;
    var v = b;
    var which = 0u;
    if (e1 < e0 && e1 <= e2) { u = b; v = c; which = 1u; }
    if (e2 < e0 && e2 < e1) { u = c; v = a; which = 2u; }
    let uv = v - u;
    let l = dot(uv, uv);
    let t = select(clamp(dot(q - u, uv) / l, 0.0, 1.0), 0.0, l < 1e-30);
    let r = q - (u + t * uv);
    let s = select(1.0, -1.0, inside) * dd;
    let gu = s * (-2.0 * r * (1.0 - t));
    let gv = s * (-2.0 * r * t);
    if (which == 0u) { *ga += gu; *gb += gv; }
    if (which == 1u) { *gb += gu; *gc += gv; }
    if (which == 2u) { *gc += gu; *ga += gv; }
}

@compute @workgroup_size(64)
fn soft_face_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let f = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (f >= p.faces) { return; }
    let a3 = projected(faces[3u * f]);
    let b3 = projected(faces[3u * f + 1u]);
    let c3 = projected(faces[3u * f + 2u]);
    let area = cross2(a3.xy, b3.xy, c3.xy);
    var ga = vec2<f32>(0.0);
    var gb = vec2<f32>(0.0);
    var gc = vec2<f32>(0.0);
    if (abs(area) >= 1e-20) {
        // Pixel box of the face grown by the blur distance (pixel coordinates).
        let grow = sqrt(p.blur) / p.scale + 1.0;
        let lo = min(a3.xy, min(b3.xy, c3.xy)) / p.scale - vec2<f32>(grow);
        let hi = max(a3.xy, max(b3.xy, c3.xy)) / p.scale + vec2<f32>(grow);
        let x0 = u32(clamp(floor(lo.x), 0.0, f32(p.width)));
        let x1 = u32(clamp(ceil(hi.x), 0.0, f32(p.width)));
        let y0 = u32(clamp(floor(lo.y), 0.0, f32(p.height)));
        let y1 = u32(clamp(ceil(hi.y), 0.0, f32(p.height)));
        for (var y = y0; y < y1; y++) {
            for (var x = x0; x < x1; x++) {
                let pix = y * p.width + x;
                for (var i = 0u; i < p.k; i++) {
                    let id = bitcast<u32>(rec_in[(pix * p.k + i) * 2u]);
                    if (id == 0xffffffffu) { break; }
                    if (id != f) { continue; }
                    let q = p.scale * vec2<f32>(f32(x) + 0.5, f32(y) + 0.5);
                    let w0 = cross2(b3.xy, c3.xy, q) / area;
                    let w1 = cross2(c3.xy, a3.xy, q) / area;
                    let inside = w0 > 0.0 && w1 > 0.0 && (1.0 - w0 - w1) > 0.0;
                    accumulate_face(q, a3.xy, b3.xy, c3.xy, rec_in[(pix * p.k + i) * 2u + 1u], inside, &ga, &gb, &gc);
                    break;
                }
            }
        }
    }
    alpha[6u * f] = ga.x;
    alpha[6u * f + 1u] = ga.y;
    alpha[6u * f + 2u] = gb.x;
    alpha[6u * f + 3u] = gb.y;
    alpha[6u * f + 4u] = gc.x;
    alpha[6u * f + 5u] = gc.y;
}

// CSR: start[v] .. start[v + 1] index `corner_list` of (face · 3 + corner) entries.
@group(0) @binding(7) var<storage, read> csr_start: array<u32>;
@group(0) @binding(8) var<storage, read> corner_list: array<u32>;

@compute @workgroup_size(64)
fn soft_vertex_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let v = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (v >= p.faces) { return; }   // `faces` holds the vertex count for this entry point
    var g2 = vec2<f32>(0.0);
    for (var e = csr_start[v]; e < csr_start[v + 1u]; e++) {
        let fc = corner_list[e];
        g2 += vec2<f32>(rec_in[2u * fc], rec_in[2u * fc + 1u]);
    }
    let x = verts[3u * v];
    let y = verts[3u * v + 1u];
    let z = verts[3u * v + 2u];
    let fx = p.scale * p.fx;
    let fy = p.scale * p.fy;
    alpha[3u * v] = g2.x * fx / z;
    alpha[3u * v + 1u] = g2.y * fy / z;
    alpha[3u * v + 2u] = -(g2.x * fx * x + g2.y * fy * y) / (z * z);
}

// ---- Hard mask: per pixel the nearest face (perspective depth) whose projected triangle
// contains the pixel centre; out[pixel] = (covered, face id bits or 0xffffffff, depth). ----
@compute @workgroup_size(64)
fn hard_mask(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let pix = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (pix >= p.width * p.height) { return; }
    let q = p.scale * vec2<f32>(f32(pix % p.width) + 0.5, f32(pix / p.width) + 0.5);
    var best_z = 3.402823e38;
    var best_f = 0xffffffffu;
    for (var f = 0u; f < p.faces; f++) {
        let a3 = projected(faces[3u * f]);
        let b3 = projected(faces[3u * f + 1u]);
        let c3 = projected(faces[3u * f + 2u]);
        let area = cross2(a3.xy, b3.xy, c3.xy);
        if (abs(area) < 1e-20) { continue; }
        let w0 = cross2(b3.xy, c3.xy, q) / area;
        let w1 = cross2(c3.xy, a3.xy, q) / area;
        let w2 = 1.0 - w0 - w1;
        if (!(w0 > 0.0 && w1 > 0.0 && w2 > 0.0)) { continue; }
        // Perspective-correct depth: 1/z interpolates linearly in screen space.
        let z = 1.0 / (w0 / a3.z + w1 / b3.z + w2 / c3.z);
        if (z > 0.0 && z < best_z) {
            best_z = z;
            best_f = f;
        }
    }
    let covered = best_f != 0xffffffffu;
    alpha[3u * pix] = select(0.0, 1.0, covered);
    alpha[3u * pix + 1u] = bitcast<f32>(best_f);
    alpha[3u * pix + 2u] = select(0.0, best_z, covered);
}
