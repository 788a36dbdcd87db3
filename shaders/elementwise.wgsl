// Elementwise arithmetic with a periodic second operand (broadcast over leading dims):
//   add:         out[i] = a[i] + b[i % b_len]
//   mul:         out[i] = a[i] * b[i % b_len]          (per-channel scale when b_len = C)
//   add_scaled:  out[i] = a[i] + b[i] * s[i % s_len]   (residual with layer-scale)
// Binding convention of every family: 0 = params, 1 = output, 2.. = inputs.

struct Params {
    n: u32,
    b_len: u32,
    s_len: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> a: array<f32>;
@group(0) @binding(3) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<storage, read> s: array<f32>;

const WG: u32 = 256u;

fn linear_index(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * WG + lid;
}

@compute @workgroup_size(256)
fn add(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
       @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) {
        out[i] = a[i] + b[i % p.b_len];
    }
}

@compute @workgroup_size(256)
fn mul(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
       @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) {
        out[i] = a[i] * b[i % p.b_len];
    }
}

@compute @workgroup_size(256)
fn add_scaled(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wg, nwg, lid);
    if (i < p.n) {
        out[i] = a[i] + b[i] * s[i % p.s_len];
    }
}
