// Posing object templates, batched: for hypothesis b and template point i,
//   v = points[i]
//   if top[i] != 0: v = Rot(axis, angle[b]) · (v − pivot) + pivot     (the articulated part)
//   out[b, i] = R[b] · v + t[b]                                        (global pose)
// R[b] row-major 3×3, Rot(axis, θ) by Rodrigues about the unit hinge axis (ARCTIC: [0,0,−1]).

struct Params {
    batch: u32,
    points: u32,
    _p0: u32,
    _p1: u32,
    pivot: vec4<f32>,
    axis: vec4<f32>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> points: array<f32>;
@group(0) @binding(3) var<storage, read> top: array<f32>;
@group(0) @binding(4) var<storage, read> rot: array<f32>;
@group(0) @binding(5) var<storage, read> transl: array<f32>;
@group(0) @binding(6) var<storage, read> angle: array<f32>;

@compute @workgroup_size(64)
fn pose(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= p.batch * p.points) { return; }
    let b = i / p.points;
    let k = i % p.points;
    var v = vec3<f32>(points[k * 3u], points[k * 3u + 1u], points[k * 3u + 2u]);
    if (top[k] != 0.0) {
        let th = angle[b];
        let a = p.axis.xyz;
        let d = v - p.pivot.xyz;
        // Rodrigues: d cos θ + (a × d) sin θ + a (a·d)(1 − cos θ).
        let c = cos(th);
        let s = sin(th);
        v = p.pivot.xyz + d * c + cross(a, d) * s + a * dot(a, d) * (1.0 - c);
    }
    let r = b * 9u;
    let x = rot[r] * v.x + rot[r + 1u] * v.y + rot[r + 2u] * v.z + transl[b * 3u];
    let y = rot[r + 3u] * v.x + rot[r + 4u] * v.y + rot[r + 5u] * v.z + transl[b * 3u + 1u];
    let z = rot[r + 6u] * v.x + rot[r + 7u] * v.y + rot[r + 8u] * v.z + transl[b * 3u + 2u];
    out[i * 3u] = x;
    out[i * 3u + 1u] = y;
    out[i * 3u + 2u] = z;
}
