// Prelude of the soft rasteriser families (soft_bin, soft, soft_grad; src/kernels/soft.rs puts
// it in front of each): the parameter block, the face records, and PyTorch3D's per-pixel
// candidate test (units in src/render/soft.rs). No storage is written here.
//
// Written for lavapipe as much as for GPUs: there every storage load is a loop over the lanes
// and an `if` costs its whole body whatever the condition, so the tests below are branch-free
// and evaluate four pixels at once (vec4 lanes), reusing one face's loads for all four.

struct Params {
    width: u32, height: u32, faces: u32, k: u32,
    fx: f32, fy: f32, cx: f32, cy: f32,
    scale: f32, sigma: f32, blur: f32, verts: u32,
    // Screen tiles of TILE × TILE pixels, list entries per mesh, meshes.
    tiles_x: u32, tiles_y: u32, capacity: u32, batch: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
// Face records [B, F, REC]: the projected corners a, b, c (NDC-scaled pixels, `scale · pixel`),
// the corners' camera depths (metres), then the face's tile range as u32 bits, columns
// tx0 | tx1 << 16 and rows ty0 | ty1 << 16 (empty: first > last), and a spare word. Written
// by soft_bin_count; stored so that every pass agrees on the range to the bit.
// Read as vec4 (three per face): lavapipe loads a vec4 for about half of what four scalars cost.
@group(0) @binding(2) var<storage, read> recs: array<vec4<f32>>;

const REC: u32 = 12u;
const TILE: u32 = 8u;
const NONE: u32 = 0xffffffffu;

// A face with what every pixel test needs precomputed once (per face, not per pixel).
struct Tri {
    a: vec2<f32>, b: vec2<f32>, c: vec2<f32>,
    z: vec3<f32>,
    // Products of the other two depths (perspective-correct barycentrics).
    zz: vec3<f32>,
    inv_area: f32,
    // 1 / |edge|² of ab, bc, ca (0 for an edge shorter than 1e-15, whose nearest point is its start).
    il: vec3<f32>,
    valid: bool,
}

fn finite(x: f32) -> bool {
    return abs(x) <= 3.4e38;
}

fn make_tri(a: vec2<f32>, b: vec2<f32>, c: vec2<f32>, z: vec3<f32>) -> Tri {
    let area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
    let l = vec3<f32>(dot(b - a, b - a), dot(c - b, c - b), dot(a - c, a - c));
    let il = select(1.0 / l, vec3<f32>(0.0), l < vec3<f32>(1e-30));
    let ok = abs(area) >= 1e-20 && finite(a.x) && finite(a.y) && finite(b.x) && finite(b.y)
        && finite(c.x) && finite(c.y);
    return Tri(a, b, c, z, vec3<f32>(z.y * z.z, z.x * z.z, z.x * z.y), 1.0 / area, il, ok);
}

// Face `f` of mesh `m` from the records.
fn tri(m: u32, f: u32) -> Tri {
    let o = (m * p.faces + f) * (REC / 4u);
    let r0 = recs[o];
    let r1 = recs[o + 1u];
    let z2 = recs[o + 2u].x;
    return make_tri(r0.xy, r0.zw, r1.xy, vec3<f32>(r1.zw, z2));
}

// Camera point (metres) → (NDC-scaled pixel x, y, depth z).
fn project(v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(p.scale * (p.fx * v.x / v.z + p.cx), p.scale * (p.fy * v.y / v.z + p.cy), v.z);
}

// Inclusive pixel range (x0, y0, x1, y1), clamped to the image, of the pixels whose centres
// (x + ½, y + ½) lie within the blur radius of `t`'s box, with 0.05 px to spare for rounding:
// every pixel where `t` can be a candidate. Empty (x0 > x1) for a face that can never be one
// (degenerate, or not finite).
fn pixel_box(t: Tri) -> vec4<i32> {
    let r = sqrt(p.blur) / p.scale + 0.05;
    let lo = min(t.a, min(t.b, t.c)) / p.scale - vec2<f32>(r + 0.5);
    let hi = max(t.a, max(t.b, t.c)) / p.scale + vec2<f32>(r - 0.5);
    let size = vec2<f32>(f32(p.width), f32(p.height));
    let l = vec2<i32>(clamp(ceil(lo), vec2<f32>(0.0), size));
    let h = vec2<i32>(clamp(floor(hi), vec2<f32>(-1.0), size - 1.0));
    if (!t.valid) { return vec4<i32>(1, 1, 0, 0); }
    return vec4<i32>(l, h);
}

// Four pixel centres tested against one face (PyTorch3D's rasteriser with blur): a candidate
// when inside the projected triangle or within the blur radius of it, at a non-negative depth
// from perspective-correct barycentrics clipped to the triangle. d is the squared distance to
// the nearest edge, negative inside; e holds the squared distance to each edge (ab, bc, ca).
struct Cand4 {
    ok: vec4<bool>,
    inside: vec4<bool>,
    z: vec4<f32>,
    d: vec4<f32>,
    e0: vec4<f32>, e1: vec4<f32>, e2: vec4<f32>,
}

fn seg_d2(qx: vec4<f32>, qy: vec4<f32>, a: vec2<f32>, b: vec2<f32>, il: f32) -> vec4<f32> {
    let dx = qx - a.x;
    let dy = qy - a.y;
    let t = clamp((dx * (b.x - a.x) + dy * (b.y - a.y)) * il, vec4<f32>(0.0), vec4<f32>(1.0));
    let rx = dx - t * (b.x - a.x);
    let ry = dy - t * (b.y - a.y);
    return rx * rx + ry * ry;
}

fn candidate4(qx: vec4<f32>, qy: vec4<f32>, t: Tri) -> Cand4 {
    let w0 = ((t.c.x - t.b.x) * (qy - t.b.y) - (t.c.y - t.b.y) * (qx - t.b.x)) * t.inv_area;
    let w1 = ((t.a.x - t.c.x) * (qy - t.c.y) - (t.a.y - t.c.y) * (qx - t.c.x)) * t.inv_area;
    let w2 = 1.0 - w0 - w1;
    let zero = vec4<f32>(0.0);
    let inside = (w0 > zero) & (w1 > zero) & (w2 > zero);
    let e0 = seg_d2(qx, qy, t.a, t.b, t.il.x);
    let e1 = seg_d2(qx, qy, t.b, t.c, t.il.y);
    let e2 = seg_d2(qx, qy, t.c, t.a, t.il.z);
    let d2 = min(e0, min(e1, e2));
    // Clipped perspective-correct barycentrics: max(t_i / den, 0) normalised, so den cancels
    // up to its sign.
    let t0 = w0 * t.zz.x;
    let t1 = w1 * t.zz.y;
    let t2 = w2 * t.zz.z;
    let den = t0 + t1 + t2;
    let s = select(vec4<f32>(-1.0), vec4<f32>(1.0), den > zero);
    let u0 = max(s * t0, zero);
    let u1 = max(s * t1, zero);
    let u2 = max(s * t2, zero);
    let usum = u0 + u1 + u2;
    let num = u0 * t.z.x + u1 * t.z.y + u2 * t.z.z;
    // z ≥ 0 tested on the numerator (usum > 0), so callers that never read z skip the division.
    let ok = (inside | (d2 <= vec4<f32>(p.blur))) & (abs(den) >= vec4<f32>(1e-30))
        & (usum > zero) & (num >= zero) & vec4<bool>(t.valid);
    return Cand4(ok, inside, num / usum, select(d2, -d2, inside), e0, e1, e2);
}

// The depth-order key of a candidate: its depth's bits (monotonic for z ≥ 0), ties broken by
// the face index, as a stable sort of faces by depth does.
fn zkey(z: vec4<f32>) -> vec4<u32> {
    return bitcast<vec4<u32>>(z) & vec4<u32>(0x7fffffffu);
}
