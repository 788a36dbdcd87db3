// Backward of `resize.wgsl`'s plain bicubic path (torch `interpolate(mode="bicubic",
// align_corners=False)`, a = −0.75, taps clamped to the border, no antialias), as a gather:
//   d_src[y, x, c] = Σ_oy Σ_ox Ky(oy, y) · Kx(ox, x) · d_out[oy, ox, c],
// where K(o, y) = Σ_a w_a(o) over the taps a of output o whose clamped index is y (border
// pixels collect every tap clamped onto them). The outputs touching y are a contiguous range
// (the first tap i(o) = floor(scale·(o + 0.5) − 0.5) never decreases with o): found by binary
// search on the forward's own f32 expression, so the border handling is the forward's exactly.
// One invocation per source element, sums in a fixed order: no atomics.

struct Params {
    h_in: u32, w_in: u32, h_out: u32, w_out: u32,
    channels: u32, n: u32, scale_h: f32, scale_w: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> d_src: array<f32>;
@group(0) @binding(2) var<storage, read> d_out: array<f32>;

const A: f32 = -0.75;
// llvmpipe ends any loop after 65535 iterations, so output ranges run in chunks.
const CHUNK: u32 = 16384u;

fn cubic1(x: f32) -> f32 { return ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0; }
fn cubic2(x: f32) -> f32 { return ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A; }

// The forward's source coordinate of output o.
fn real(scale: f32, o: u32) -> f32 { return scale * (f32(o) + 0.5) - 0.5; }

fn first_tap(scale: f32, o: u32) -> i32 { return i32(floor(real(scale, o))) - 1; }

// The first output o in [0, n_out] whose first tap is ≥ bound (n_out when none is).
fn first_at_least(scale: f32, n_out: u32, bound: i32) -> u32 {
    var lo = 0u;
    var hi = n_out;
    for (var it = 0u; it < 34u && lo < hi; it++) {
        let mid = lo + (hi - lo) / 2u;
        if (first_tap(scale, mid) >= bound) { hi = mid; } else { lo = mid + 1u; }
    }
    return lo;
}

// Outputs [start, end) whose clamped taps reach source index y of n_in: taps i … i + 3 clamp
// onto y iff i ≤ y (or y is the last index) and i + 3 ≥ y (or y is the first).
fn range(scale: f32, n_in: u32, n_out: u32, y: u32) -> vec2<u32> {
    let yi = i32(y);
    // One more output on each side: `tap_weight` decides exactly, so a rounding difference
    // between the two evaluations of the coordinate can never drop a contribution.
    let start = select(first_at_least(scale, n_out, yi - 3), 0u, y == 0u);
    let end = select(first_at_least(scale, n_out, yi + 1), n_out, y == n_in - 1u);
    return vec2<u32>(max(start, 1u) - 1u, min(max(start, end) + 1u, n_out));
}

// K(o, y): the forward's weights of output o summed over its taps that clamp onto y.
fn tap_weight(scale: f32, n_in: u32, o: u32, y: u32) -> f32 {
    let r = real(scale, o);
    let f = floor(r);
    let t = r - f;
    let w = vec4<f32>(cubic2(t + 1.0), cubic1(t), cubic1(1.0 - t), cubic2(2.0 - t));
    let i0 = i32(f) - 1;
    var k = 0.0;
    for (var a = 0; a < 4; a++) {
        k += select(0.0, w[a], u32(clamp(i0 + a, 0, i32(n_in) - 1)) == y);
    }
    return k;
}

@compute @workgroup_size(256)
fn bicubic_backward(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 256u + lid;
    if (i >= p.n) { return; }
    let c = i % p.channels;
    let x = (i / p.channels) % p.w_in;
    let y = i / (p.channels * p.w_in);
    let ry = range(p.scale_h, p.h_in, p.h_out, y);
    let rx = range(p.scale_w, p.w_in, p.w_out, x);
    var acc = 0.0;
    for (var oy0 = ry.x; oy0 < ry.y; oy0 += CHUNK) {
        let oy1 = min(ry.y, oy0 + CHUNK);
        for (var oy = oy0; oy < oy1; oy++) {
            let ky = tap_weight(p.scale_h, p.h_in, oy, y);
            var row = 0.0;
            for (var ox0 = rx.x; ox0 < rx.y; ox0 += CHUNK) {
                let ox1 = min(rx.y, ox0 + CHUNK);
                for (var ox = ox0; ox < ox1; ox++) {
                    row += tap_weight(p.scale_w, p.w_in, ox, x)
                        * d_out[(oy * p.w_out + ox) * p.channels + c];
                }
            }
            acc += ky * row;
        }
    }
    d_src[i] = acc;
}
