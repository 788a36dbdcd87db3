// Signed distance of points to a closed triangle mesh, brute force over the faces:
//   inside  ⇔ generalised winding number w(p) = Σ_f Ω_f(p) / 4π > ½ (Van Oosterom–Strackee
//             solid angles, robust to small holes and self-intersections)
//   ψ(p)    = +d(p) inside, −d(p) outside, d = distance to the nearest triangle (Ericson's
//             closest-point regions)
//   ∇ψ(p)   = sign · (p − c) / |p − c|, c the closest surface point (exact wherever the closest
//             point is unique; the winding number is piecewise constant)
// Output per point: (ψ, ∂ψ/∂x, ∂ψ/∂y, ∂ψ/∂z). Faces are u32 triples stored as 32-bit words.

struct Params {
    points: u32,
    faces: u32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> pts: array<f32>;
@group(0) @binding(3) var<storage, read> verts: array<f32>;
@group(0) @binding(4) var<storage, read> faces: array<u32>;

fn vert(i: u32) -> vec3<f32> {
    return vec3<f32>(verts[3u * i], verts[3u * i + 1u], verts[3u * i + 2u]);
}

// Closest point on triangle (a, b, c) to q (Ericson, Real-Time Collision Detection §5.1.5).
fn closest_on_triangle(q: vec3<f32>, a: vec3<f32>, b: vec3<f32>, c: vec3<f32>) -> vec3<f32> {
    let ab = b - a;
    let ac = c - a;
    let ap = q - a;
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if (d1 <= 0.0 && d2 <= 0.0) { return a; }
    let bp = q - b;
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if (d3 >= 0.0 && d4 <= d3) { return b; }
    let vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) { return a + ab * (d1 / (d1 - d3)); }
    let cp = q - c;
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if (d6 >= 0.0 && d5 <= d6) { return c; }
    let vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) { return a + ac * (d2 / (d2 - d6)); }
    let va = d3 * d6 - d5 * d4;
    if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    return a + ab * (vb * denom) + ac * (vc * denom);
}

// Solid angle of triangle (a, b, c) seen from q.
fn solid_angle(q: vec3<f32>, a0: vec3<f32>, b0: vec3<f32>, c0: vec3<f32>) -> f32 {
    let a = a0 - q;
    let b = b0 - q;
    let c = c0 - q;
    let la = length(a);
    let lb = length(b);
    let lc = length(c);
    let num = dot(a, cross(b, c));
    let den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la;
    return 2.0 * atan2(num, den);
}

// Running nearest point and solid angle over the faces seen so far.
struct Nearest {
    best: f32,
    best_c: vec3<f32>,
    omega: f32,
}

fn visit(q: vec3<f32>, f: u32, acc: ptr<function, Nearest>) {
    let a = vert(faces[3u * f]);
    let b = vert(faces[3u * f + 1u]);
    let c = vert(faces[3u * f + 2u]);
    (*acc).omega += solid_angle(q, a, b, c);
    let cp = closest_on_triangle(q, a, b, c);
    let d = dot(q - cp, q - cp);
    if (d < (*acc).best) {
        (*acc).best = d;
        (*acc).best_c = cp;
    }
}

@compute @workgroup_size(64)
fn signed_distance(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= p.points) { return; }
    let q = vec3<f32>(pts[3u * i], pts[3u * i + 1u], pts[3u * i + 2u]);
    // Four faces per iteration: llvmpipe silently ends a loop after 65535 iterations (measured:
    // splitting the loop into nested chunks does not help); the host refuses meshes beyond
    // 4 × 65535 faces on CPU adapters.
    var acc = Nearest(3.402823e38, q, 0.0);
    let quads = p.faces / 4u;
    for (var k = 0u; k < quads; k++) {
        visit(q, 4u * k, &acc);
        visit(q, 4u * k + 1u, &acc);
        visit(q, 4u * k + 2u, &acc);
        visit(q, 4u * k + 3u, &acc);
    }
    for (var f = 4u * quads; f < p.faces; f++) { visit(q, f, &acc); }
    let omega = acc.omega;
    let best = acc.best;
    let best_c = acc.best_c;
    let inside = omega / (4.0 * 3.14159265358979) > 0.5;
    let s = select(-1.0, 1.0, inside);
    let dist = sqrt(best);
    let g = select(vec3<f32>(0.0), (q - best_c) / dist, dist > 0.0);
    out[4u * i] = s * dist;
    out[4u * i + 1u] = s * g.x;
    out[4u * i + 2u] = s * g.y;
    out[4u * i + 3u] = s * g.z;
}

// Penetration terms from `signed_distance` output sd [N, 4]: the loss mean(max(ψ, 0)) is
// Σ_i out[i].x, and out[i].yzw = ∂loss/∂p_i = [ψ_i > 0] ∇ψ_i / N. (`points` = N here.)
@compute @workgroup_size(64)
fn penetration_terms(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= p.points) { return; }
    let psi = pts[4u * i];
    let inv_n = 1.0 / f32(p.points);
    let on = psi > 0.0;
    out[4u * i] = select(0.0, psi * inv_n, on);
    out[4u * i + 1u] = select(0.0, pts[4u * i + 1u] * inv_n, on);
    out[4u * i + 2u] = select(0.0, pts[4u * i + 2u] * inv_n, on);
    out[4u * i + 3u] = select(0.0, pts[4u * i + 3u] * inv_n, on);
}
