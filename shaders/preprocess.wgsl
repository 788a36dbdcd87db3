// HOPformer's input pre-processing: crop an RGB8 image, resample it bilinearly to the network's
// input size, scale to [0, 1] and normalise per channel, channels-first.
//   src (x) = x0 + (ox + 0.5) · crop_w / out_w − 0.5          (same for y)
//   v       = bilinear tap of the image at (src x, src y); taps outside the image read 0
//   out[c, oy, ox] = (v / 255 − mean[c]) / std[c]
// The image is one u32 word per pixel, R in the low byte, then G, then B.
//
// The source coordinate is never formed as one f32: at x ≈ 256 its rounding alone (~1.5e-5 px)
// would move the bilinear weights by as much. The host splits it instead into an exact integer
// part and small fractions, see `src/kernels/preprocess.rs` (`Axis`):
//   src = a_int + a_frac + k · s_hi + k · s_lo,   k = o + 0.5,
// where k · s_hi is exact in f32 (s_hi is on a grid fine enough for every k of the output),
// and only the fractional remainder — of magnitude about 1 — is rounded.

struct Params {
    w: u32, h: u32, out_w: u32, out_h: u32,
    n: u32, ax_int: i32, ay_int: i32, _pad: u32,
    ax_frac: f32, ay_frac: f32, sx_hi: f32, sx_lo: f32,
    sy_hi: f32, sy_lo: f32, mean_r: f32, mean_g: f32,
    mean_b: f32, std_r: f32, std_g: f32, std_b: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<storage, read> img: array<u32>;

// Integer tap index and weight of the upper tap along one axis.
struct Tap { i: i32, t: f32 }

fn tap(o: u32, a_int: i32, a_frac: f32, s_hi: f32, s_lo: f32) -> Tap {
    let k = f32(o) + 0.5;
    let q = k * s_hi;               // exact (see above)
    let qi = floor(q);
    let f = a_frac + (q - qi) + k * s_lo;   // q − qi is exact; f is in [0, 2 + small)
    let fl = floor(f);
    return Tap(a_int + i32(qi) + i32(fl), f - fl);
}

// The pixel word at (x, y), or 0 (black) outside the image.
fn pixel(x: i32, y: i32) -> u32 {
    if (x < 0 || y < 0 || x >= i32(p.w) || y >= i32(p.h)) { return 0u; }
    return img[u32(y) * p.w + u32(x)];
}

fn rgb(word: u32) -> vec3<f32> {
    return vec3<f32>(f32(word & 0xffu), f32((word >> 8u) & 0xffu), f32((word >> 16u) & 0xffu));
}

@compute @workgroup_size(256)
fn crop_resize_normalize(@builtin(workgroup_id) wg: vec3<u32>,
                         @builtin(num_workgroups) nwg: vec3<u32>,
                         @builtin(local_invocation_index) lid: u32) {
    let i = (wg.y * nwg.x + wg.x) * 256u + lid;
    if (i >= p.n) { return; }
    let ox = i % p.out_w;
    let oy = i / p.out_w;
    let tx = tap(ox, p.ax_int, p.ax_frac, p.sx_hi, p.sx_lo);
    let ty = tap(oy, p.ay_int, p.ay_frac, p.sy_hi, p.sy_lo);
    let top = mix(rgb(pixel(tx.i, ty.i)), rgb(pixel(tx.i + 1, ty.i)), tx.t);
    let bot = mix(rgb(pixel(tx.i, ty.i + 1)), rgb(pixel(tx.i + 1, ty.i + 1)), tx.t);
    let v = mix(top, bot, ty.t);
    let mean = vec3<f32>(p.mean_r, p.mean_g, p.mean_b);
    let sd = vec3<f32>(p.std_r, p.std_g, p.std_b);
    let o = (v / 255.0 - mean) / sd;
    // Channels-first [3, out_h, out_w]: one plane per channel.
    out[i] = o.x;
    out[p.n + i] = o.y;
    out[2u * p.n + i] = o.z;
}

// ---------------------------------------------------------------------------------------------
// Batched crops from a runtime box table: `crop_boxes_normalize`.
//   out  [items, 3, out_h, out_w]   item k reads image `image` of its box row
//   imgs [images, h, w]             packed RGB8 words
//   box  [items, 12] words:         ax_int (i32), ay_int (i32), ax_frac, ay_frac, sx_hi, sx_lo,
//                                   sy_hi, sy_lo (f32), flags (u32: 1 = mirror horizontally,
//                                   2 = valid), image index (u32), 2 unused
// A mirrored item reads output column out_w − 1 − ox's source: the mirror image of the crop
// about its box's vertical centre line. An invalid item (no box) writes zeros.

struct BoxParams {
    w: u32, h: u32, out_w: u32, out_h: u32,
    n: u32, items: u32, images: u32, _pad: u32,
    mean_r: f32, mean_g: f32, mean_b: f32, _pad1: f32,
    std_r: f32, std_g: f32, std_b: f32, _pad2: f32,
}

@group(0) @binding(0) var<uniform> bp: BoxParams;
@group(0) @binding(3) var<storage, read> boxes: array<u32>;

fn pixel_of(base: u32, x: i32, y: i32) -> u32 {
    if (x < 0 || y < 0 || x >= i32(bp.w) || y >= i32(bp.h)) { return 0u; }
    return img[base + u32(y) * bp.w + u32(x)];
}

// One output pixel of a box-table crop: which item and pixel, where its values go, the image
// it reads and its two bilinear taps (the column mirrored for a mirrored item).
struct BoxPixel { valid: bool, b: u32, o0: u32, base: u32, tx: Tap, ty: Tap }

fn box_pixel(g: u32) -> BoxPixel {
    let k = g / bp.n;
    let i = g % bp.n;
    let b = k * 12u;
    let flags = boxes[b + 8u];
    let o0 = k * 3u * bp.n + i;
    let base = min(boxes[b + 9u], bp.images - 1u) * bp.w * bp.h;
    var ox = i % bp.out_w;
    if ((flags & 1u) != 0u) { ox = bp.out_w - 1u - ox; }
    let oy = i / bp.out_w;
    let tx = tap(ox, bitcast<i32>(boxes[b]), bitcast<f32>(boxes[b + 2u]),
                 bitcast<f32>(boxes[b + 4u]), bitcast<f32>(boxes[b + 5u]));
    let ty = tap(oy, bitcast<i32>(boxes[b + 1u]), bitcast<f32>(boxes[b + 3u]),
                 bitcast<f32>(boxes[b + 6u]), bitcast<f32>(boxes[b + 7u]));
    return BoxPixel((flags & 2u) != 0u, b, o0, base, tx, ty);
}

// Writes the normalised RGB value `v` (0–255) of a box pixel, or zeros for an item without a box.
fn write_box_pixel(px: BoxPixel, v: vec3<f32>) {
    var o = vec3<f32>(0.0);
    if (px.valid) {
        let mean = vec3<f32>(bp.mean_r, bp.mean_g, bp.mean_b);
        let sd = vec3<f32>(bp.std_r, bp.std_g, bp.std_b);
        o = (v / 255.0 - mean) / sd;
    }
    out[px.o0] = o.x;
    out[px.o0 + bp.n] = o.y;
    out[px.o0 + 2u * bp.n] = o.z;
}

@compute @workgroup_size(256)
fn crop_boxes_normalize(@builtin(workgroup_id) wg: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let g = (wg.y * nwg.x + wg.x) * 256u + lid;
    if (g >= bp.n * bp.items) { return; }
    let px = box_pixel(g);
    if (!px.valid) { write_box_pixel(px, vec3<f32>(0.0)); return; }
    let base = px.base;
    let tx = px.tx;
    let ty = px.ty;
    let top = mix(rgb(pixel_of(base, tx.i, ty.i)), rgb(pixel_of(base, tx.i + 1, ty.i)), tx.t);
    let bot = mix(rgb(pixel_of(base, tx.i, ty.i + 1)), rgb(pixel_of(base, tx.i + 1, ty.i + 1)), tx.t);
    write_box_pixel(px, mix(top, bot, ty.t));
}

// ---------------------------------------------------------------------------------------------
// `crop_boxes_antialias`: `crop_boxes_normalize` of the image blurred first (WiLoR's
// anti-aliasing before large crops: skimage `gaussian`, i.e. scipy's `gaussian_filter` with
// mode 'nearest' and truncate 4, per channel). Box words 10 and 11 hold σ (px, f32) and the
// kernel radius r = ⌊4σ + 0.5⌋ (u32). The blur is evaluated only where the bilinear taps need
// it: each in-image tap is Σ g(a − tap) · image(clamp(a)), so the two taps of an axis combine
// into one weight per source column u(a) = w0 · g(a − i) + w1 · g(a − i − 1) over 2r + 2 columns
// (likewise rows), and a tap outside the image reads 0 (its weight w is 0) as in the plain crop.

fn gauss(d: i32, sigma: f32, r: i32, norm: f32) -> f32 {
    if (d < -r || d > r) { return 0.0; }
    let x = f32(d) / sigma;
    return exp(-0.5 * x * x) / norm;
}

@compute @workgroup_size(256)
fn crop_boxes_antialias(@builtin(workgroup_id) wg: vec3<u32>,
                        @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let g = (wg.y * nwg.x + wg.x) * 256u + lid;
    if (g >= bp.n * bp.items) { return; }
    let px = box_pixel(g);
    if (!px.valid) { write_box_pixel(px, vec3<f32>(0.0)); return; }
    let b = px.b;
    let base = px.base;
    let tx = px.tx;
    let ty = px.ty;
    let sigma = bitcast<f32>(boxes[b + 10u]);
    let r = i32(boxes[b + 11u]);
    // Normalisation of the truncated kernel (r = 0: the identity).
    var norm = 1.0;
    if (r > 0) {
        norm = 0.0;
        for (var d = -r; d <= r; d++) { norm += gauss(d, sigma, r, 1.0); }
    }
    let wi = i32(bp.w);
    let hi = i32(bp.h);
    // Tap weights; a tap outside the image reads 0.
    let wx0 = select(0.0, 1.0 - tx.t, tx.i >= 0 && tx.i < wi);
    let wx1 = select(0.0, tx.t, tx.i + 1 >= 0 && tx.i + 1 < wi);
    let wy0 = select(0.0, 1.0 - ty.t, ty.i >= 0 && ty.i < hi);
    let wy1 = select(0.0, ty.t, ty.i + 1 >= 0 && ty.i + 1 < hi);
    var acc = vec3<f32>(0.0);
    for (var bb = ty.i - r; bb <= ty.i + 1 + r; bb++) {
        var v = 0.0;
        if (r == 0) {
            v = select(0.0, wy0, bb == ty.i) + select(0.0, wy1, bb == ty.i + 1);
        } else {
            v = wy0 * gauss(bb - ty.i, sigma, r, norm) + wy1 * gauss(bb - ty.i - 1, sigma, r, norm);
        }
        if (v == 0.0) { continue; }
        let row = base + u32(clamp(bb, 0, hi - 1)) * bp.w;
        var racc = vec3<f32>(0.0);
        for (var a = tx.i - r; a <= tx.i + 1 + r; a++) {
            var u = 0.0;
            if (r == 0) {
                u = select(0.0, wx0, a == tx.i) + select(0.0, wx1, a == tx.i + 1);
            } else {
                u = wx0 * gauss(a - tx.i, sigma, r, norm) + wx1 * gauss(a - tx.i - 1, sigma, r, norm);
            }
            racc += u * rgb(img[row + u32(clamp(a, 0, wi - 1))]);
        }
        acc += v * racc;
    }
    write_box_pixel(px, acc);
}
