//! HOPformer's input pre-processing on the GPU: crop an RGB8 image to a box, resample it
//! bilinearly to the network's input size, scale to [0, 1] and normalise per channel, into a
//! channels-first `[1, 3, out_h, out_w]` f32 tensor (torch's `pixel_values`).
//!
//! Resampling, for output pixel (ox, oy) of an `out_w × out_h` output and a crop box
//! (x0, y0, crop_w, crop_h) in continuous source-pixel coordinates (pixel i covers [i, i + 1),
//! so `x0 = 0, crop_w = W` is the whole image, as in torch):
//!
//! ```text
//! src_x = x0 + (ox + 0.5) · crop_w / out_w − 0.5        src_y likewise
//! v     = bilinear interpolation of the image at (src_x, src_y) — src is in pixel-centre
//!         coordinates (pixel i's centre at i) — each of the four taps (floor(src), +1) that
//!         falls outside the image reading 0 (black)
//! out[0, c, oy, ox] = (v / 255 − mean[c]) / std[c]
//! ```
//!
//! This is torch's `F.interpolate(mode="bilinear", align_corners=False)` (no antialias) with its
//! coordinate map carried through the crop box. Two deliberate differences from running
//! `interpolate` on a cut-out crop: taps read the true neighbouring image pixels across the
//! crop's edges (not a copy of the crop's edge pixel), and taps outside the *image* read 0. So a
//! crop that extends past the image border is padded with black — as the usual square
//! hand/object crops around a detection box are — and samples within half a source pixel of the
//! image border blend towards black. It is the sampling that
//! `F.grid_sample(mode="bilinear", padding_mode="zeros", align_corners=False)` and
//! `cv2.warpAffine(INTER_LINEAR, BORDER_CONSTANT, 0)` do with a grid / matrix that sends output
//! pixel (ox, oy) to (src_x, src_y) (cv2 up to its 5-bit fixed-point weights).
//! The padding is black *before* normalisation, so padded outputs are `(0 − mean) / std`.

use super::{check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, DType, KernelSpec, PlanBuilder, Value};

/// `shaders/preprocess.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/preprocess.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "preprocess",
    source: SOURCE,
    entry: "crop_resize_normalize",
    bindings: &[Access::Uniform, Access::ReadWrite, Access::Read],
};

/// ImageNet channel means (R, G, B) of values in [0, 1], as DINOv2 and WiLoR are trained with.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (R, G, B) of values in [0, 1].
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Crop boxes, sizes and coordinates must stay within ±2^24 px: beyond that an f32 no longer
/// holds whole pixels, and the shader's i32 tap arithmetic keeps ample headroom.
const MAX_COORD: f64 = 16_777_216.0;

/// One crop → resize → normalise. Image sizes and the crop box are in source pixels (x right,
/// y down; pixel i covers [i, i + 1)); the box may extend past the image (that
/// part is padded with black) and need not be square or integer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropDesc {
    /// Source image width W (pixels).
    pub width: usize,
    /// Source image height H (pixels).
    pub height: usize,
    /// Left edge of the crop box (pixels; pixel i covers [i, i + 1), so `x0 = 0, crop_w = W`
    /// is the whole width). May be negative or past the image.
    pub x0: f32,
    /// Top edge of the crop box (pixels).
    pub y0: f32,
    /// Crop box width (pixels, > 0).
    pub crop_w: f32,
    /// Crop box height (pixels, > 0).
    pub crop_h: f32,
    /// Output height (pixels, > 0).
    pub out_h: usize,
    /// Output width (pixels, > 0).
    pub out_w: usize,
    /// Per-channel mean (R, G, B) of values in [0, 1].
    pub mean: [f32; 3],
    /// Per-channel standard deviation (R, G, B) of values in [0, 1], each > 0.
    pub std: [f32; 3],
}

impl CropDesc {
    /// A crop with ImageNet normalisation; `crop` is `[x0, y0, crop_w, crop_h]` in pixels.
    pub fn imagenet(
        width: usize,
        height: usize,
        crop: [f32; 4],
        out_h: usize,
        out_w: usize,
    ) -> CropDesc {
        CropDesc {
            width,
            height,
            x0: crop[0],
            y0: crop[1],
            crop_w: crop[2],
            crop_h: crop[3],
            out_h,
            out_w,
            mean: IMAGENET_MEAN,
            std: IMAGENET_STD,
        }
    }

    /// Checks every field, naming the one at fault.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Invalid(format!("crop_resize_normalize: {m}")));
        for (name, v) in [
            ("width", self.width),
            ("height", self.height),
            ("out_w", self.out_w),
            ("out_h", self.out_h),
        ] {
            if v == 0 {
                return bad(format!("`{name}` is 0; it must be at least 1 pixel"));
            }
            if v as f64 > MAX_COORD {
                return bad(format!(
                    "`{name}` = {v} exceeds the {MAX_COORD} pixels the kernel supports"
                ));
            }
        }
        for (name, v) in [("x0", self.x0), ("y0", self.y0)] {
            if !v.is_finite() || (v as f64).abs() > MAX_COORD {
                return bad(format!(
                    "crop corner `{name}` = {v} must be finite and within ±{MAX_COORD} pixels"
                ));
            }
        }
        for (name, v, start) in [
            ("crop_w", self.crop_w, self.x0),
            ("crop_h", self.crop_h, self.y0),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return bad(format!(
                    "crop size `{name}` = {v} must be positive and finite"
                ));
            }
            if (start as f64 + v as f64).abs() > MAX_COORD {
                return bad(format!(
                    "crop box edge {start} + `{name}` {v} lies beyond ±{MAX_COORD} pixels"
                ));
            }
        }
        for c in 0..3 {
            if !self.mean[c].is_finite() {
                return bad(format!("`mean[{c}]` = {} must be finite", self.mean[c]));
            }
            if !self.std[c].is_finite() || self.std[c] <= 0.0 {
                return bad(format!(
                    "`std[{c}]` = {} must be positive and finite",
                    self.std[c]
                ));
            }
        }
        Ok(())
    }
}

/// One axis of the source-coordinate map `src = start − 0.5 + (o + 0.5) · scale`, split so that
/// the shader never rounds a large coordinate (at x ≈ 256 one f32 rounding is ~1.5e-5 px,
/// enough to miss a 1e-5 tolerance on high-contrast images):
/// `src = int + frac + k · s_hi + k · s_lo` with `k = o + 0.5`, `frac` in [0, 1), `s_hi` on the
/// grid `2^-q` fine enough that `k · s_hi` is exact in f32 for every `k` of the output, and
/// `s_lo = scale − s_hi` small. Only the remainder of magnitude ~1 is then rounded.
#[derive(Clone, Copy, Debug)]
struct Axis {
    int: i32,
    frac: f32,
    s_hi: f32,
    s_lo: f32,
}

fn axis(start: f32, len: f32, out: usize) -> Axis {
    let a = start as f64 - 0.5;
    let ai = a.floor();
    let scale = len as f64 / out as f64;
    // (2o + 1) · m < 2^24 for every o < out keeps k · s_hi = (2o + 1) · m / 2^(q+1) exact.
    let k2_max = (2 * out - 1) as f64;
    let limit = MAX_COORD; // 2^24
    let mut q = ((limit / (k2_max * scale)).log2().floor() as i32).clamp(-60, 60);
    while q > -60 && (scale * 2f64.powi(q)).floor() * k2_max >= limit {
        q -= 1;
    }
    let m = (scale * 2f64.powi(q)).floor();
    let s_hi = m * 2f64.powi(-q);
    Axis {
        int: ai as i32,
        frac: (a - ai) as f32,
        s_hi: s_hi as f32,
        s_lo: (scale - s_hi) as f32,
    }
}

/// `image` (W·H packed RGB8 words, see [`pack_rgb8`]; any shape with that many elements) →
/// `out` [1, 3, out_h, out_w] f32 (any shape with 3·out_h·out_w elements), channels-first.
pub fn crop_resize_normalize(
    plan: &mut PlanBuilder,
    d: &CropDesc,
    image: Value,
    out: Value,
) -> Result<()> {
    d.validate()?;
    if plan.dtype(image) != DType::F32 {
        return Err(Error::Invalid(format!(
            "packed image `{}` must be 32-bit words (an f32-typed tensor from pack_rgb8), it is {:?}",
            plan.name(image),
            plan.dtype(image)
        )));
    }
    let u = check_u32;
    let w = u("image width", d.width)?;
    let h = u("image height", d.height)?;
    let pixels = d.width.checked_mul(d.height).ok_or_else(|| {
        Error::Invalid(format!(
            "crop_resize_normalize: image {}×{} overflows",
            d.width, d.height
        ))
    })?;
    u("image pixels (width · height)", pixels)?;
    check_numel(
        plan,
        image,
        &format!("packed image ({}×{} words)", d.width, d.height),
        pixels,
    )?;
    let n = d.out_h.saturating_mul(d.out_w);
    u("output elements (3 · out_h · out_w)", n.saturating_mul(3))?;
    check_numel(
        plan,
        out,
        &format!("pre-processed output [1, 3, {}, {}]", d.out_h, d.out_w),
        3 * n,
    )?;
    let ax = axis(d.x0, d.crop_w, d.out_w);
    let ay = axis(d.y0, d.crop_h, d.out_h);
    let f = f32::to_bits;
    let p = words(&[
        w,
        h,
        u("out_w", d.out_w)?,
        u("out_h", d.out_h)?,
        u("output pixels", n)?,
        ax.int as u32,
        ay.int as u32,
        0,
        f(ax.frac),
        f(ay.frac),
        f(ax.s_hi),
        f(ax.s_lo),
        f(ay.s_hi),
        f(ay.s_lo),
        f(d.mean[0]),
        f(d.mean[1]),
        f(d.mean[2]),
        f(d.std[0]),
        f(d.std[1]),
        f(d.std[2]),
    ]);
    let g = grid(plan, n, 256)?;
    plan.dispatch(&SPEC, &[], &p, &[out, image], g)
}

const BOX_SPEC: KernelSpec = KernelSpec {
    family: "preprocess",
    source: SOURCE,
    entry: "crop_boxes_normalize",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
    ],
};

const BOX_BLUR_SPEC: KernelSpec = KernelSpec {
    entry: "crop_boxes_antialias",
    ..BOX_SPEC
};

/// Words per row of a box table ([`pack_boxes`]).
pub const BOX_WORDS: usize = 12;

/// One item of a batched crop: a box in one of the batch's images, optionally mirrored, or no
/// box at all (the item's output is then all zeros, e.g. HOPformer's crop of a missing hand).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxCrop {
    /// Index of the image in the batch the box is in.
    pub image: usize,
    /// `[x0, y0, w, h]` in pixels (pixel i covers [i, i + 1)), or `None` for an all-zero item.
    pub rect: Option<[f32; 4]>,
    /// Mirror the crop horizontally (output column ox shows what column out_w − 1 − ox
    /// would): WiLoR's and HOPformer's left-hand crops.
    pub mirror: bool,
    /// Gaussian blur σ (source pixels) applied to the image before this crop, read by
    /// [`crop_boxes_antialias`] only (0: none; at most [`MAX_BLUR_SIGMA`]).
    pub blur_sigma: f32,
}

/// The largest blur σ a box may ask for (radius 64 px: the kernel's loops stay far below
/// lavapipe's 65,535-iteration limit).
pub const MAX_BLUR_SIGMA: f32 = 16.0;

/// scipy's `gaussian_filter` radius for `sigma` at truncate 4: ⌊4σ + 0.5⌋.
pub fn blur_radius(sigma: f32) -> usize {
    (4.0 * sigma as f64 + 0.5).floor() as usize
}

/// What [`crop_boxes_normalize`] is compiled for; the boxes themselves are a runtime tensor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoxCropDesc {
    /// Width W of every image (pixels).
    pub width: usize,
    /// Height H of every image (pixels).
    pub height: usize,
    /// Images in the batch.
    pub images: usize,
    /// Crops (rows of the box table).
    pub items: usize,
    /// Output height (pixels).
    pub out_h: usize,
    /// Output width (pixels).
    pub out_w: usize,
    /// Per-channel mean (R, G, B) of values in [0, 1].
    pub mean: [f32; 3],
    /// Per-channel standard deviation (R, G, B), each > 0.
    pub std: [f32; 3],
}

impl BoxCropDesc {
    /// `items` crops of `images` images of `width × height`, ImageNet-normalised, at
    /// `out_h × out_w`.
    pub fn imagenet(
        width: usize,
        height: usize,
        images: usize,
        items: usize,
        out_h: usize,
        out_w: usize,
    ) -> BoxCropDesc {
        BoxCropDesc {
            width,
            height,
            images,
            items,
            out_h,
            out_w,
            mean: IMAGENET_MEAN,
            std: IMAGENET_STD,
        }
    }

    /// Checks sizes and normalisation (through the single-crop checks, on a unit box).
    pub fn validate(&self) -> Result<()> {
        self.single([0.0, 0.0, 1.0, 1.0]).validate()?;
        for (name, v) in [("images", self.images), ("items", self.items)] {
            if v == 0 {
                return Err(Error::Invalid(format!(
                    "crop_boxes_normalize: `{name}` is 0; it must be at least 1"
                )));
            }
        }
        Ok(())
    }

    /// The single-crop description of one box (for its checks and the twin).
    pub fn single(&self, rect: [f32; 4]) -> CropDesc {
        CropDesc {
            width: self.width,
            height: self.height,
            x0: rect[0],
            y0: rect[1],
            crop_w: rect[2],
            crop_h: rect[3],
            out_h: self.out_h,
            out_w: self.out_w,
            mean: self.mean,
            std: self.std,
        }
    }
}

/// The box table of `crops` for `d` ([`BOX_WORDS`] words per crop, as f32 bit patterns;
/// upload with shape `[items, 12]`). Every box is checked like a single crop
/// ([`CropDesc::validate`]); an error names the item. Image indices must be below
/// `d.images`, and there must be exactly `d.items` crops.
pub fn pack_boxes(d: &BoxCropDesc, crops: &[BoxCrop]) -> Result<Vec<f32>> {
    if crops.len() != d.items {
        return Err(Error::shape(
            "crop boxes",
            format!("{} boxes (the plan's crops)", d.items),
            format!("{}", crops.len()),
        ));
    }
    let mut w = Vec::with_capacity(crops.len() * BOX_WORDS);
    for (k, c) in crops.iter().enumerate() {
        if c.image >= d.images {
            return Err(Error::Invalid(format!(
                "crop {k}: image index {} but the batch has {} image(s)",
                c.image, d.images
            )));
        }
        let mut row = [0u32; BOX_WORDS];
        if !(c.blur_sigma.is_finite() && (0.0..=MAX_BLUR_SIGMA).contains(&c.blur_sigma)) {
            return Err(Error::Invalid(format!(
                "crop {k}: blur σ {} must lie in [0, {MAX_BLUR_SIGMA}] pixels",
                c.blur_sigma
            )));
        }
        if let Some(r) = c.rect {
            d.single(r)
                .validate()
                .map_err(|e| Error::Invalid(format!("crop {k}: {e}")))?;
            let ax = axis(r[0], r[2], d.out_w);
            let ay = axis(r[1], r[3], d.out_h);
            row = [
                ax.int as u32,
                ay.int as u32,
                ax.frac.to_bits(),
                ay.frac.to_bits(),
                ax.s_hi.to_bits(),
                ax.s_lo.to_bits(),
                ay.s_hi.to_bits(),
                ay.s_lo.to_bits(),
                2 | c.mirror as u32,
                c.image as u32,
                c.blur_sigma.to_bits(),
                blur_radius(c.blur_sigma) as u32,
            ];
        }
        w.extend(row.iter().map(|&x| f32::from_bits(x)));
    }
    Ok(w)
}

/// Batched crop → resize → normalise with the boxes in a runtime tensor, so one plan serves
/// every frame of a video: `images` [images · H · W] packed words ([`pack_rgb8`] per image,
/// concatenated), `boxes` [items, 12] from [`pack_boxes`] → `out` [items, 3, out_h, out_w].
/// Item k is exactly [`crop_resize_normalize`] of its box in its image (mirrored if asked),
/// or zeros when it has no box.
pub fn crop_boxes_normalize(
    plan: &mut PlanBuilder,
    d: &BoxCropDesc,
    images: Value,
    boxes: Value,
    out: Value,
) -> Result<()> {
    crop_boxes(plan, d, images, boxes, out, &BOX_SPEC)
}

/// [`crop_boxes_normalize`] of each item's image blurred first with its box's `blur_sigma`
/// (WiLoR's anti-aliasing before large crops: skimage's `gaussian` = scipy's
/// `gaussian_filter`, mode 'nearest', truncate 4, per channel). Only the taps the crop reads
/// are blurred; σ = 0 is the plain crop (up to rounding).
pub fn crop_boxes_antialias(
    plan: &mut PlanBuilder,
    d: &BoxCropDesc,
    images: Value,
    boxes: Value,
    out: Value,
) -> Result<()> {
    crop_boxes(plan, d, images, boxes, out, &BOX_BLUR_SPEC)
}

fn crop_boxes(
    plan: &mut PlanBuilder,
    d: &BoxCropDesc,
    images: Value,
    boxes: Value,
    out: Value,
    spec: &KernelSpec,
) -> Result<()> {
    d.validate()?;
    for (v, what) in [(images, "packed images"), (boxes, "crop boxes")] {
        if plan.dtype(v) != DType::F32 {
            return Err(Error::Invalid(format!(
                "{what} `{}` must be a 32-bit (f32-typed) tensor, it is {:?}",
                plan.name(v),
                plan.dtype(v)
            )));
        }
    }
    let u = check_u32;
    let pixels = d
        .width
        .checked_mul(d.height)
        .and_then(|p| p.checked_mul(d.images))
        .ok_or_else(|| Error::Invalid("crop_boxes_normalize: image batch overflows".into()))?;
    u("image words (images · width · height)", pixels)?;
    check_numel(
        plan,
        images,
        &format!(
            "packed images ({} × {}×{} words)",
            d.images, d.width, d.height
        ),
        pixels,
    )?;
    let table = d.items.saturating_mul(BOX_WORDS);
    check_numel(plan, boxes, &format!("crop boxes [{}, 12]", d.items), table)?;
    let n = d.out_h.saturating_mul(d.out_w);
    let total = u(
        "output elements (items · 3 · out_h · out_w)",
        n.saturating_mul(3).saturating_mul(d.items),
    )?;
    check_numel(
        plan,
        out,
        &format!("crops [{}, 3, {}, {}]", d.items, d.out_h, d.out_w),
        total as usize,
    )?;
    let f = f32::to_bits;
    let p = words(&[
        u("image width", d.width)?,
        u("image height", d.height)?,
        u("out_w", d.out_w)?,
        u("out_h", d.out_h)?,
        u("output pixels", n)?,
        u("items", d.items)?,
        u("images", d.images)?,
        0,
        f(d.mean[0]),
        f(d.mean[1]),
        f(d.mean[2]),
        0,
        f(d.std[0]),
        f(d.std[1]),
        f(d.std[2]),
        0,
    ]);
    let g = grid(plan, n * d.items, 256)?;
    plan.dispatch(spec, &[], &p, &[out, images, boxes], g)
}

/// Packs interleaved RGB8 bytes (row-major, `R G B R G B ...`) into the kernel's words: one u32
/// per pixel, R in the low byte, then G, then B, stored as f32 bit patterns (tensors are
/// f32-typed; upload the result with shape `[H, W]`). A trailing partial pixel is packed with
/// its missing bytes as 0 rather than dropped, so a wrong byte count shows up as a wrong word
/// count when the kernel is launched.
pub fn pack_rgb8(img: &[u8]) -> Vec<f32> {
    img.chunks(3)
        .map(|px| {
            let b = |i: usize| px.get(i).copied().unwrap_or(0) as u32;
            f32::from_bits(b(0) | (b(1) << 8) | (b(2) << 16))
        })
        .collect()
}

/// CPU twin (f64).
pub mod cpu {
    use super::CropDesc;

    /// Twin of [`super::crop_boxes_normalize`]: `images` holds every image's interleaved RGB8
    /// bytes one after the other; each crop is [`crop_resize_normalize`] of its box, its
    /// columns reversed when mirrored, or zeros without a box.
    pub fn crop_boxes_normalize(
        d: &super::BoxCropDesc,
        images: &[u8],
        crops: &[super::BoxCrop],
    ) -> Vec<f32> {
        let bytes = d.width * d.height * 3;
        let n = d.out_h * d.out_w;
        let mut out = Vec::with_capacity(crops.len() * 3 * n);
        for c in crops {
            let Some(r) = c.rect else {
                out.extend(std::iter::repeat_n(0.0, 3 * n));
                continue;
            };
            let img = images.get(c.image * bytes..).unwrap_or(&[]);
            let img = &img[..bytes.min(img.len())];
            let x = crop_resize_normalize(&d.single(r), img);
            if c.mirror {
                for row in x.chunks_exact(d.out_w) {
                    out.extend(row.iter().rev());
                }
            } else {
                out.extend(x);
            }
        }
        out
    }

    /// Crop → bilinear resize → normalise of `rgb` (interleaved RGB8, W·H·3 bytes, row-major)
    /// → [1, 3, out_h, out_w] channels-first. Taps outside the image (or past the end of a short
    /// `rgb`) read 0. `d` is assumed valid ([`CropDesc::validate`]).
    pub fn crop_resize_normalize(d: &CropDesc, rgb: &[u8]) -> Vec<f32> {
        sample(d, &|x, y, c| {
            let i = (y * d.width + x) * 3 + c;
            rgb.get(i).copied().unwrap_or(0) as f64
        })
    }

    /// scipy's `gaussian_filter1d` weights for `sigma` (truncate 4), normalised, index
    /// `d + r` for offset d in −r..=r.
    pub fn gaussian_weights(sigma: f64) -> Vec<f64> {
        let r = super::blur_radius(sigma as f32) as i64;
        if r == 0 {
            return vec![1.0];
        }
        let w: Vec<f64> = (-r..=r)
            .map(|d| (-0.5 * (d as f64 / sigma).powi(2)).exp())
            .collect();
        let s: f64 = w.iter().sum();
        w.iter().map(|x| x / s).collect()
    }

    /// The image `rgb` (interleaved RGB8, `width × height`) blurred per channel as scipy's
    /// `gaussian_filter(mode="nearest", truncate=4)` with σ on both image axes: f64,
    /// interleaved.
    pub fn gaussian_blur(rgb: &[u8], width: usize, height: usize, sigma: f64) -> Vec<f64> {
        let w = gaussian_weights(sigma);
        let r = (w.len() / 2) as i64;
        let px = |x: i64, y: i64, c: usize| -> f64 {
            let x = x.clamp(0, width as i64 - 1) as usize;
            let y = y.clamp(0, height as i64 - 1) as usize;
            rgb.get((y * width + x) * 3 + c).copied().unwrap_or(0) as f64
        };
        let mut rows = vec![0.0; width * height * 3];
        for y in 0..height as i64 {
            for x in 0..width as i64 {
                for c in 0..3 {
                    rows[(y as usize * width + x as usize) * 3 + c] = (-r..=r)
                        .map(|d| w[(d + r) as usize] * px(x + d, y, c))
                        .sum();
                }
            }
        }
        let mut out = vec![0.0; width * height * 3];
        for y in 0..height as i64 {
            for x in 0..width {
                for c in 0..3 {
                    out[(y as usize * width + x) * 3 + c] = (-r..=r)
                        .map(|d| {
                            let yy = (y + d).clamp(0, height as i64 - 1) as usize;
                            w[(d + r) as usize] * rows[(yy * width + x) * 3 + c]
                        })
                        .sum();
                }
            }
        }
        out
    }

    /// Twin of [`super::crop_boxes_antialias`]: each item's image blurred whole
    /// ([`gaussian_blur`]), then cropped as [`crop_resize_normalize`] (taps outside the image
    /// read 0), mirrored or zero as in [`crop_boxes_normalize`].
    pub fn crop_boxes_antialias(
        d: &super::BoxCropDesc,
        images: &[u8],
        crops: &[super::BoxCrop],
    ) -> Vec<f32> {
        let bytes = d.width * d.height * 3;
        let n = d.out_h * d.out_w;
        let mut out = Vec::with_capacity(crops.len() * 3 * n);
        for c in crops {
            let Some(r) = c.rect else {
                out.extend(std::iter::repeat_n(0.0, 3 * n));
                continue;
            };
            let img = images.get(c.image * bytes..).unwrap_or(&[]);
            let img = &img[..bytes.min(img.len())];
            let blurred = gaussian_blur(img, d.width, d.height, c.blur_sigma as f64);
            let x = sample(&d.single(r), &|x, y, ch| {
                blurred[(y * d.width + x) * 3 + ch]
            });
            if c.mirror {
                for row in x.chunks_exact(d.out_w) {
                    out.extend(row.iter().rev());
                }
            } else {
                out.extend(x);
            }
        }
        out
    }

    /// Bilinear crop → normalise of the image whose in-image pixels `pixel(x, y, c)` gives.
    fn sample(d: &CropDesc, pixel: &dyn Fn(usize, usize, usize) -> f64) -> Vec<f32> {
        let n = d.out_h * d.out_w;
        let mut out = vec![0.0; 3 * n];
        let px = |x: i64, y: i64, c: usize| -> f64 {
            if x < 0 || y < 0 || x >= d.width as i64 || y >= d.height as i64 {
                return 0.0;
            }
            pixel(x as usize, y as usize, c)
        };
        for oy in 0..d.out_h {
            let sy = d.y0 as f64 + (oy as f64 + 0.5) * d.crop_h as f64 / d.out_h as f64 - 0.5;
            let iy = sy.floor();
            let ty = sy - iy;
            let iy = iy as i64;
            for ox in 0..d.out_w {
                let sx = d.x0 as f64 + (ox as f64 + 0.5) * d.crop_w as f64 / d.out_w as f64 - 0.5;
                let ix = sx.floor();
                let tx = sx - ix;
                let ix = ix as i64;
                for c in 0..3 {
                    let top = (1.0 - tx) * px(ix, iy, c) + tx * px(ix + 1, iy, c);
                    let bot = (1.0 - tx) * px(ix, iy + 1, c) + tx * px(ix + 1, iy + 1, c);
                    let v = (1.0 - ty) * top + ty * bot;
                    out[c * n + oy * d.out_w + ox] =
                        ((v / 255.0 - d.mean[c] as f64) / d.std[c] as f64) as f32;
                }
            }
        }
        out
    }
}
