// Backward of rotations.wgsl's rot6d_to_matrix (PyTorch3D rotation_6d_to_matrix, rows):
//   b1 = a1 / max(‖a1‖, ε), u = a2 − (b1·a2) b1, b2 = u / max(‖u‖, ε), b3 = b1 × b2, ε = 1e-12.
// From G = ∂L/∂R (rows g1, g2, g3), one rotation per invocation:
//   ∂b1 = g1 + b2 × g3,  ∂b2 = g2 + g3 × b1
//   ∂u  = (∂b2 − b2 (b2·∂b2)) / ‖u‖          (∂b2 / ε where ‖u‖ ≤ ε, the clamped region)
//   ∂a2 = ∂u − b1 (b1·∂u),  ∂b1 −= (b1·a2) ∂u + (b1·∂u) a2
//   ∂a1 = (∂b1 − b1 (b1·∂b1)) / ‖a1‖         (∂b1 / ε where ‖a1‖ ≤ ε)
// In the clamped region the forward is x / ε (a zero row stays zero), and this is its exact
// derivative (torch's too: clamp_min passes no gradient to the norm). Near-parallel a1, a2 give
// large but finite gradients — the forward's own derivative, ∝ 1 / ‖u‖.

struct Params {
    n: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> d6: array<f32>;
@group(0) @binding(3) var<storage, read> grad_r: array<f32>;

const EPS: f32 = 1e-12;

fn normalize_back(n: f32, y: vec3<f32>, g: vec3<f32>) -> vec3<f32> {
    if (n > EPS) {
        return (g - y * dot(y, g)) / n;
    }
    return g / EPS;
}

@compute @workgroup_size(64)
fn rot6d_to_matrix_backward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                            @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= p.n) { return; }
    let a1 = vec3<f32>(d6[6u * i], d6[6u * i + 1u], d6[6u * i + 2u]);
    let a2 = vec3<f32>(d6[6u * i + 3u], d6[6u * i + 4u], d6[6u * i + 5u]);
    let o = 9u * i;
    let g1 = vec3<f32>(grad_r[o], grad_r[o + 1u], grad_r[o + 2u]);
    let g2 = vec3<f32>(grad_r[o + 3u], grad_r[o + 4u], grad_r[o + 5u]);
    let g3 = vec3<f32>(grad_r[o + 6u], grad_r[o + 7u], grad_r[o + 8u]);
    let n1 = length(a1);
    let b1 = a1 / max(n1, EPS);
    let u = a2 - dot(b1, a2) * b1;
    let n2 = length(u);
    let b2 = u / max(n2, EPS);
    var gb1 = g1 + cross(b2, g3);
    let gb2 = g2 + cross(g3, b1);
    let gu = normalize_back(n2, b2, gb2);
    let ga2 = gu - b1 * dot(b1, gu);
    gb1 = gb1 - dot(b1, a2) * gu - dot(b1, gu) * a2;
    let ga1 = normalize_back(n1, b1, gb1);
    out[6u * i] = ga1.x; out[6u * i + 1u] = ga1.y; out[6u * i + 2u] = ga1.z;
    out[6u * i + 3u] = ga2.x; out[6u * i + 4u] = ga2.y; out[6u * i + 5u] = ga2.z;
}
