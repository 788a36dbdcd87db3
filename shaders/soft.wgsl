// Soft silhouette forward with PyTorch3D's semantics (see src/render/soft.rs for units): one
// invocation per pixel, brute force over the faces, keeping the `k` nearest candidates by
// depth in registers (insertion sort), then α = 1 − Π (1 − sigmoid(−d/σ)).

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

@compute @workgroup_size(64)
fn soft_silhouette(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let pix = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (pix >= p.width * p.height) { return; }
    let q = p.scale * vec2<f32>(f32(pix % p.width) + 0.5, f32(pix / p.width) + 0.5);
    var zs: array<f32, 128>;
    var ds: array<f32, 128>;
    var count = 0u;
    for (var f = 0u; f < p.faces; f++) {
        let a3 = projected(faces[3u * f]);
        let b3 = projected(faces[3u * f + 1u]);
        let c3 = projected(faces[3u * f + 2u]);
        let a = a3.xy;
        let b = b3.xy;
        let c = c3.xy;
        let area = cross2(a, b, c);
        if (abs(area) < 1e-20) { continue; }
        let w0 = cross2(b, c, q) / area;
        let w1 = cross2(c, a, q) / area;
        let w2 = 1.0 - w0 - w1;
        let inside = w0 > 0.0 && w1 > 0.0 && w2 > 0.0;
        let d2 = min(seg_d2(q, a, b), min(seg_d2(q, b, c), seg_d2(q, c, a)));
        if (!inside && d2 > p.blur) { continue; }
        // Perspective-correct barycentrics, clipped to the triangle, give the depth.
        let t0 = w0 * b3.z * c3.z;
        let t1 = a3.z * w1 * c3.z;
        let t2 = a3.z * b3.z * w2;
        let den = t0 + t1 + t2;
        if (abs(den) < 1e-30) { continue; }
        let k0 = max(t0 / den, 0.0);
        let k1 = max(t1 / den, 0.0);
        let k2 = max(t2 / den, 0.0);
        let ksum = k0 + k1 + k2;
        if (ksum <= 0.0) { continue; }
        let z = (k0 * a3.z + k1 * b3.z + k2 * c3.z) / ksum;
        if (z < 0.0) { continue; }
        let d = select(d2, -d2, inside);
        // Insert by depth, keeping the k nearest.
        if (count == p.k && z >= zs[count - 1u]) { continue; }
        var at = min(count, p.k - 1u);
        if (count < p.k) { count += 1u; }
        while (at > 0u && zs[at - 1u] > z) {
            zs[at] = zs[at - 1u];
            ds[at] = ds[at - 1u];
            at -= 1u;
        }
        zs[at] = z;
        ds[at] = d;
    }
    var keep = 1.0;
    for (var i = 0u; i < count; i++) {
        keep *= 1.0 - 1.0 / (1.0 + exp(ds[i] / p.sigma));
    }
    alpha[pix] = 1.0 - keep;
}
