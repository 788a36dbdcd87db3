// im2col for a convolution whose stride equals its kernel (ViT patch embedding), with zero
// padding of `pad` pixels on every side (Conv2d's `padding`, padding_mode='zeros'):
//   cols[b, py·gw + px, (c·p + ky)·p + kx] = image[b, c, py·p + ky − pad, px·p + kx − pad]
// and 0 where that pixel lies outside the image. The column order matches torch's Conv2d
// weight [D, C, p, p] flattened to [D, C·p·p], so the embedding is then one Linear. Pixels past
// the last whole patch of the padded image are dropped, as Conv2d does.

struct Params {
    batch: u32, channels: u32, height: u32, width: u32,
    patch_size: u32, grid_h: u32, grid_w: u32, n: u32,   // n = total output elements
    pad: u32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> cols: array<f32>;
@group(0) @binding(2) var<storage, read> image: array<f32>;

@compute @workgroup_size(256)
fn im2col(@builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 256u + lid;
    if (i >= p.n) { return; }
    let kk = p.channels * p.patch_size * p.patch_size;
    let tokens = p.grid_h * p.grid_w;
    let col = i % kk;
    let row = i / kk;
    let tok = row % tokens;
    let b = row / tokens;
    let kx = col % p.patch_size;
    let ky = (col / p.patch_size) % p.patch_size;
    let c = col / (p.patch_size * p.patch_size);
    let px = tok % p.grid_w;
    let py = tok / p.grid_w;
    // Coordinates in the padded image; unsigned, so "before the image" is `< pad`.
    let yp = py * p.patch_size + ky;
    let xp = px * p.patch_size + kx;
    var v = 0.0;
    if (yp >= p.pad && xp >= p.pad && yp - p.pad < p.height && xp - p.pad < p.width) {
        v = image[((b * p.channels + c) * p.height + yp - p.pad) * p.width + xp - p.pad];
    }
    cols[i] = v;
}
