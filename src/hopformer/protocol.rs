//! How HOPformer's inputs are cut from a frame, and which camera turns its weak-perspective
//! outputs into translations: the geometry of [`super::model::Hopformer::plan_with`], on the
//! host (the crops themselves are `kernels::preprocess::crop_boxes_normalize`).
//!
//! Two protocols:
//!
//! * [`Protocol::SharedCrop`] — hopgpu's first one: both views come from one square crop
//!   `(x0, y0, side)`; the object view is the square at `object_input`², the hand view its
//!   central `img_w` columns at `img_h` rows; the cameras use the config's `focal_length`
//!   in object-view pixels.
//! * [`Protocol::Hopformer`] — the input protocol of HOPformer's authors: the object view is
//!   the **centre square** of the full frame (side = the shorter image side) resized to
//!   `object_input`; **one crop per hand** from its own box, letterboxed (the square of side
//!   `hand_box_scale` × the box's longer side around its centre, padded with black where it
//!   leaves the frame), the left crop mirrored horizontally, a missing hand an all-zero crop;
//!   the hand tokens of the two crops are concatenated (right's then left's) as the decoder's
//!   memory. Translations come from the frame's intrinsics K rescaled to the object view:
//!   `K' = K · object_input / side` with the principal point moved by the square's corner,
//!   and ARCTIC's `tz = 2 f' / (object_input · max(s, 0.1))` with `f' = (fx' + fy') / 2`. Without
//!   K the frame's implied camera is the config's `focal_length` in object-view pixels at the
//!   square's centre, which gives the same translations as the shared crop.

use crate::error::{Error, Result};
use crate::kernels::preprocess::BoxCrop;

/// Pinhole intrinsics in pixels (OpenCV convention: x right, y down).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x (pixels).
    pub fx: f32,
    /// Focal length along y (pixels).
    pub fy: f32,
    /// Principal point x (pixels).
    pub cx: f32,
    /// Principal point y (pixels).
    pub cy: f32,
}

impl Intrinsics {
    /// `[fx, fy, cx, cy]`.
    pub fn array(&self) -> [f32; 4] {
        [self.fx, self.fy, self.cx, self.cy]
    }

    /// The 3 × 3 matrix, row-major.
    pub fn matrix(&self) -> [[f32; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Checks that every entry is finite and the focal lengths positive; `what` names the
    /// source in the error.
    pub fn check(&self, what: &str) -> Result<()> {
        let ok = |v: f32| v.is_finite() && v.abs() < 1e7;
        if !(ok(self.fx) && ok(self.fy) && ok(self.cx) && ok(self.cy))
            || self.fx <= 0.0
            || self.fy <= 0.0
        {
            return Err(Error::Invalid(format!(
                "{what}: intrinsics fx {}, fy {}, cx {}, cy {} must be finite (|v| < 1e7) with \
                 positive focal lengths",
                self.fx, self.fy, self.cx, self.cy
            )));
        }
        Ok(())
    }

    /// These intrinsics seen in a square `(x0, y0, side)` of the frame resampled to `res`
    /// pixels: `K' = S · K` with `S` the crop-and-scale map.
    pub fn rescaled(&self, square: (f32, f32, f32), res: usize) -> Intrinsics {
        let (x0, y0, side) = square;
        let k = res as f32 / side;
        Intrinsics {
            fx: self.fx * k,
            fy: self.fy * k,
            cx: (self.cx - x0) * k,
            cy: (self.cy - y0) * k,
        }
    }
}

/// How a plan takes its inputs from a frame (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Protocol {
    /// One square crop `(x0, y0, side)` (pixels) for both views, fixed for the plan.
    SharedCrop {
        /// The square: left, top, side (pixels).
        crop: (f32, f32, f32),
    },
    /// HOPformer's: the frame's centre square, one crop per hand from per-frame boxes.
    Hopformer {
        /// The frame's intrinsics; `None`: the config's `focal_length` at the object view.
        intrinsics: Option<Intrinsics>,
        /// Side of a hand crop / the hand box's longer side (1 = the letterboxed box).
        hand_box_scale: f32,
    },
}

/// What a plan is compiled for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanSpec {
    /// Frame width (pixels).
    pub width: usize,
    /// Frame height (pixels).
    pub height: usize,
    /// Frames per run.
    pub batch: usize,
    /// How the views are cut.
    pub protocol: Protocol,
}

/// A hand box `[x0, y0, x1, y1]` in pixels.
pub type HandBox = [f32; 4];

/// One frame of a batch: the image and, for [`Protocol::Hopformer`], each hand's box (right,
/// left; `None` = the hand is not in the frame).
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    /// The RGB image, of the plan's size.
    pub image: &'a image::RgbImage,
    /// Right, left hand boxes.
    pub hands: [Option<HandBox>; 2],
}

/// The largest centred square of a `width × height` frame: `(x0, y0, side)`.
pub fn centre_square(width: usize, height: usize) -> (f32, f32, f32) {
    let side = width.min(height) as f32;
    (
        (width as f32 - side) / 2.0,
        (height as f32 - side) / 2.0,
        side,
    )
}

impl PlanSpec {
    /// Checks sizes, the crop or intrinsics and the hand scale.
    pub fn check(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.batch == 0 {
            return Err(Error::Invalid(format!(
                "inference plan: frame {}×{} and batch {} must all be at least 1",
                self.width, self.height, self.batch
            )));
        }
        match self.protocol {
            Protocol::SharedCrop {
                crop: (x0, y0, side),
            } => {
                if !(x0.is_finite() && y0.is_finite() && side.is_finite() && side > 0.0) {
                    return Err(Error::Invalid(format!(
                        "crop ({x0}, {y0}, side {side}) must be finite with a positive side"
                    )));
                }
            }
            Protocol::Hopformer {
                intrinsics,
                hand_box_scale,
            } => {
                if let Some(k) = intrinsics {
                    k.check("HOPformer protocol")?;
                }
                if !(hand_box_scale.is_finite() && (0.01..=100.0).contains(&hand_box_scale)) {
                    return Err(Error::Invalid(format!(
                        "hand box scale {hand_box_scale} must lie in [0.01, 100]"
                    )));
                }
            }
        }
        Ok(())
    }

    /// The object view's square in frame pixels.
    pub fn object_square(&self) -> (f32, f32, f32) {
        match self.protocol {
            Protocol::SharedCrop { crop } => crop,
            Protocol::Hopformer { .. } => centre_square(self.width, self.height),
        }
    }

    /// The frame's camera: the given intrinsics, or the one implied by `focal_length` (in
    /// object-view pixels at `res`) centred on the object square.
    pub fn frame_intrinsics(&self, focal_length: f32, res: usize) -> Intrinsics {
        if let Protocol::Hopformer {
            intrinsics: Some(k),
            ..
        } = self.protocol
        {
            return k;
        }
        let (x0, y0, side) = self.object_square();
        let f = focal_length * side / res as f32;
        Intrinsics {
            fx: f,
            fy: f,
            cx: x0 + side / 2.0,
            cy: y0 + side / 2.0,
        }
    }

    /// Hand crops per frame: 1 (the shared crop) or 2 (right, left).
    pub fn hand_crops(&self) -> usize {
        match self.protocol {
            Protocol::SharedCrop { .. } => 1,
            Protocol::Hopformer { .. } => 2,
        }
    }
}

/// The `img_h`-square crop of a hand box: `(x0, y0, side)` of the square of side
/// `scale · max(w, h)` around the box's centre. Errors name the side and the box.
pub fn hand_square(b: HandBox, scale: f32, side_name: &str) -> Result<(f32, f32, f32)> {
    let [x0, y0, x1, y1] = b;
    if !b.iter().all(|v| v.is_finite()) || x1 <= x0 || y1 <= y0 {
        return Err(Error::Invalid(format!(
            "{side_name} hand box {b:?} must be finite [x0, y0, x1, y1] with x1 > x0, y1 > y0"
        )));
    }
    let side = scale * (x1 - x0).max(y1 - y0);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    Ok((cx - side / 2.0, cy - side / 2.0, side))
}

/// The hand views of frames under [`Protocol::Hopformer`]: for frame `t`'s right then left
/// hand, the crop of [`hand_view_rect`] of its [`hand_square`] (the left mirrored; a missing
/// hand `rect: None`, an all-zero view) — `2 · hands.len()` crops in (frame, side) order, the
/// order whose hand tokens are each frame's right tokens then its left tokens.
pub fn hand_view_crops(
    hands: &[[Option<HandBox>; 2]],
    scale: f32,
    img_h: usize,
    img_w: usize,
) -> Result<Vec<BoxCrop>> {
    let mut crops = Vec::with_capacity(2 * hands.len());
    for (t, pair) in hands.iter().enumerate() {
        for (side, name) in ["right", "left"].iter().enumerate() {
            let rect = match pair[side] {
                Some(b) => {
                    let sq = hand_square(b, scale, &format!("frame {t}: {name}"))?;
                    Some(hand_view_rect(sq, img_h, img_w))
                }
                None => None,
            };
            crops.push(BoxCrop {
                image: t,
                rect,
                mirror: side == 1,
                blur_sigma: 0.0,
            });
        }
    }
    Ok(crops)
}

/// The hand backbone's view of a square crop: its central `img_w` of `img_h` columns, as a
/// rect `[x0, y0, w, h]` in frame pixels (mirroring the view is mirroring the square).
pub fn hand_view_rect(square: (f32, f32, f32), img_h: usize, img_w: usize) -> [f32; 4] {
    let (x0, y0, side) = square;
    let cut = (img_h - img_w) as f32 / 2.0 * side / img_h as f32;
    [x0 + cut, y0, side * img_w as f32 / img_h as f32, side]
}
