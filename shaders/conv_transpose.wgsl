// ConvTranspose2d (torch semantics: no groups, no dilation, output_padding 0), channels-last,
// with an optional per-channel bias and ReLU fused (a BatchNorm in eval mode folded into the
// weights and the bias on the host):
//   out[b, oy, ox, co] = act(bias[co] + Σ_{ky, kx, ci} in[b, iy, ix, ci] · w[ky, kx, ci, co])
//   where oy = iy · stride − pad + ky and ox = ix · stride − pad + kx
// The weight is packed [kh, kw, cin, cout] (torch stores [cin, cout, kh, kw]) so that the
// neighbouring lanes of a workgroup — neighbouring output channels — read neighbouring words.
// One invocation per output element; its loop over cin is bounded by the host (lavapipe's
// 65,535-iteration loop limit).

struct Params {
    batch: u32, in_h: u32, in_w: u32, cin: u32,
    out_h: u32, out_w: u32, cout: u32, kh: u32,
    kw: u32, stride: u32, pad: u32, relu: u32,
    has_bias: u32, n: u32, _p0: u32, _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> src: array<f32>;
@group(0) @binding(3) var<storage, read> weight: array<f32>;
@group(0) @binding(4) var<storage, read> bias: array<f32>;

@compute @workgroup_size(64)
fn conv_transpose2d(@builtin(workgroup_id) wg: vec3<u32>,
                    @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 64u + lid;
    if (i >= p.n) { return; }
    let co = i % p.cout;
    let pix = i / p.cout;
    let ox = i32(pix % p.out_w);
    let oy = i32((pix / p.out_w) % p.out_h);
    let b = pix / (p.out_w * p.out_h);
    let s = i32(p.stride);
    var acc = 0.0;
    for (var ky = 0u; ky < p.kh; ky++) {
        let ty = oy + i32(p.pad) - i32(ky);
        if (ty < 0 || ty % s != 0) { continue; }
        let iy = u32(ty / s);
        if (iy >= p.in_h) { continue; }
        for (var kx = 0u; kx < p.kw; kx++) {
            let tx = ox + i32(p.pad) - i32(kx);
            if (tx < 0 || tx % s != 0) { continue; }
            let ix = u32(tx / s);
            if (ix >= p.in_w) { continue; }
            let x0 = ((b * p.in_h + iy) * p.in_w + ix) * p.cin;
            let w0 = (ky * p.kw + kx) * p.cin * p.cout + co;
            for (var ci = 0u; ci < p.cin; ci++) {
                acc += src[x0 + ci] * weight[w0 + ci * p.cout];
            }
        }
    }
    if (p.has_bias != 0u) { acc += bias[co]; }
    if (p.relu != 0u) { acc = max(acc, 0.0); }
    out[i] = acc;
}
