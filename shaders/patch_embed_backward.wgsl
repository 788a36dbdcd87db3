// Backward of the patch embedding (`patch_embed.wgsl`'s im2col + one Linear): a convolution
// with stride = kernel = p and zero padding `pad`, weight [D, C, p, p], tokens [B, gh·gw, D].
// Given d_tokens [B, gh·gw, D]:
//   weight_grad: dW[o, (c·p + ky)·p + kx] = Σ_{b, py, px} d_tokens[b, py·gw + px, o]
//                                           · image[b, c, py·p + ky − pad, px·p + kx − pad]
//                (= d_tokensᵀ · im2col(image); padded positions contribute nothing, so the
//                 patch rows and columns that read the image are looped over directly),
//   bias_grad:   db[o] = Σ_rows d_tokens[row, o],
//   image_grad:  d_image[b, c, y, x] = Σ_o d_tokens[b, tok, o] · W[o, c, ky, kx] where
//                (y + pad, x + pad) lies in patch tok at offset (ky, kx): stride = kernel, so
//                at most one patch reads a pixel (col2im as a gather); pixels past the last
//                whole patch, which Conv2d drops, get 0.
// One invocation per output element, sums in a fixed order: no atomics, bit-identical runs.

struct Params {
    batch: u32, channels: u32, height: u32, width: u32,
    patch_size: u32, grid_h: u32, grid_w: u32, dim: u32,
    pad: u32, n: u32, _p0: u32, _p1: u32,   // n = output elements of the entry point
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> d_tokens: array<f32>;
@group(0) @binding(3) var<storage, read> image: array<f32>;
@group(0) @binding(4) var<storage, read> weight: array<f32>;

// llvmpipe ends any loop after 65535 iterations, so row and channel loops run in chunks.
const CHUNK: u32 = 16384u;

fn flat(wg: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wg.y * nwg.x + wg.x) * 256u + lid;
}

// Patch indices q in [0, g) whose offset k reads inside the image: pad ≤ q·p + k < pad + size.
fn valid_range(k: u32, g: u32, size: u32) -> vec2<u32> {
    let ps = p.patch_size;
    let lo = select(0u, (p.pad - k + ps - 1u) / ps, p.pad > k);
    let hi = select(0u, min(g, (p.pad + size - k + ps - 1u) / ps), p.pad + size > k);
    return vec2<u32>(lo, max(lo, hi));
}

@compute @workgroup_size(256)
fn weight_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = flat(wg, nwg, lid);
    if (i >= p.n) { return; }
    let ps = p.patch_size;
    let kk = p.channels * ps * ps;
    let col = i % kk;
    let o = i / kk;
    let kx = col % ps;
    let ky = (col / ps) % ps;
    let c = col / (ps * ps);
    let ry = valid_range(ky, p.grid_h, p.height);
    let rx = valid_range(kx, p.grid_w, p.width);
    let tokens = p.grid_h * p.grid_w;
    var acc = 0.0;
    for (var b = 0u; b < p.batch; b++) {
        for (var py = ry.x; py < ry.y; py++) {
            let y = py * ps + ky - p.pad;
            let img_row = ((b * p.channels + c) * p.height + y) * p.width + kx - p.pad;
            let tok_row = (b * tokens + py * p.grid_w) * p.dim + o;
            for (var px = rx.x; px < rx.y; px++) {
                acc += d_tokens[tok_row + px * p.dim] * image[img_row + px * ps];
            }
        }
    }
    out[i] = acc;
}

@compute @workgroup_size(256)
fn bias_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let o = flat(wg, nwg, lid);
    if (o >= p.n) { return; }
    let rows = p.batch * p.grid_h * p.grid_w;
    var acc = 0.0;
    for (var r0 = 0u; r0 < rows; r0 += CHUNK) {
        let r1 = min(rows, r0 + CHUNK);
        for (var r = r0; r < r1; r++) {
            acc += d_tokens[r * p.dim + o];
        }
    }
    out[o] = acc;
}

@compute @workgroup_size(256)
fn image_grad(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = flat(wg, nwg, lid);
    if (i >= p.n) { return; }
    let ps = p.patch_size;
    let x = i % p.width;
    let y = (i / p.width) % p.height;
    let c = (i / (p.width * p.height)) % p.channels;
    let b = i / (p.width * p.height * p.channels);
    let yp = y + p.pad;
    let xp = x + p.pad;
    let py = yp / ps;
    let px = xp / ps;
    let ky = yp % ps;
    let kx = xp % ps;
    // A pixel in no whole patch sums over no channels (no `if`: its body would cost anyway).
    let count = select(0u, p.dim, py < p.grid_h && px < p.grid_w);
    let tok = (b * p.grid_h + min(py, p.grid_h - 1u)) * p.grid_w + min(px, p.grid_w - 1u);
    let wstride = p.channels * ps * ps;
    let w0 = (c * ps + ky) * ps + kx;
    var acc = 0.0;
    for (var o0 = 0u; o0 < count; o0 += CHUNK) {
        let o1 = min(count, o0 + CHUNK);
        for (var o = o0; o < o1; o++) {
            acc += d_tokens[tok * p.dim + o] * weight[o * wstride + w0];
        }
    }
    out[i] = acc;
}
