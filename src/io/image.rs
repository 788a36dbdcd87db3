//! Input pictures: loading an RGB image (PNG or JPEG) and the pixel bounding boxes that say
//! where to crop it (see `kernels::preprocess` for the crop itself).

use std::path::Path;

use crate::error::{Error, Result};

/// Widest and tallest picture read, in pixels.
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// Most pixels in a picture read (2^28 = 16384²; 768 MiB as 8-bit RGB).
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;

/// Loads a PNG or JPEG as 8-bit RGB. The format is recognised from the file's content, not its
/// name. Grey images are expanded to RGB, 16-bit images are reduced to 8 bits, and an alpha
/// channel is dropped (not composited over any background). Errors name the file: unreadable
/// ([`Error::Io`]), or not a PNG/JPEG, corrupt, or larger than [`MAX_IMAGE_SIDE`] a side or
/// [`MAX_IMAGE_PIXELS`] in all ([`Error::Format`]).
pub fn load_rgb(path: impl AsRef<Path>) -> Result<image::RgbImage> {
    Ok(load_image(path)?.into_rgb8())
}

/// Loads a PNG or JPEG in its own layout (see [`load_rgb`]). The size is read from the header
/// and checked before any pixel is decoded, so an image too large for memory is refused with
/// its size rather than failing as if corrupt.
pub fn load_image(path: impl AsRef<Path>) -> Result<image::DynamicImage> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let bytes = crate::io::read_file(path, crate::io::MAX_IMAGE_FILE_BYTES)?;
    let format = image::guess_format(&bytes).map_err(|_| {
        Error::format(
            &name,
            "not a PNG or JPEG image (unrecognised content)".to_string(),
        )
    })?;
    if !matches!(format, image::ImageFormat::Png | image::ImageFormat::Jpeg) {
        return Err(Error::format(
            &name,
            format!("unsupported image format {format:?}; PNG or JPEG expected"),
        ));
    }
    let corrupt =
        |e: image::ImageError| Error::format(&name, format!("corrupt {format:?} image: {e}"));
    let decoder = image::ImageReader::with_format(std::io::Cursor::new(&bytes[..]), format)
        .into_decoder()
        .map_err(corrupt)?;
    let (w, h) = image::ImageDecoder::dimensions(&decoder);
    check_image_size(&name, w, h)?;
    check_data_size(&name, format, bytes.len(), w, h)?;
    image::DynamicImage::from_decoder(decoder).map_err(corrupt)
}

/// Refuses a header whose size the file cannot hold: a PNG's pixel data is at least one bit a
/// pixel and one filter byte a row, which deflate shrinks at most 1032:1; a (Huffman-coded)
/// JPEG spends at least one bit on each 8×8 block. Found by fuzzing: a 685-byte JPEG claiming
/// 16384×16384 decoded, padded, for seconds into 768 MiB.
fn check_data_size(
    name: &str,
    format: image::ImageFormat,
    file_bytes: usize,
    width: u32,
    height: u32,
) -> Result<()> {
    let (w, h, n) = (u64::from(width), u64::from(height), file_bytes as u64);
    let fits = match format {
        image::ImageFormat::Png => n.saturating_mul(1032) >= h * (1 + w / 8),
        _ => n.saturating_mul(512) >= w * h,
    };
    if fits {
        Ok(())
    } else {
        Err(Error::format(
            name,
            format!(
                "a {width}×{height} {format:?} image cannot fit in {file_bytes} bytes: the file is truncated or corrupt"
            ),
        ))
    }
}

/// Refuses an empty picture, or one over [`MAX_IMAGE_SIDE`] a side or [`MAX_IMAGE_PIXELS`].
pub fn check_image_size(name: &str, width: u32, height: u32) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(Error::format(
            name,
            format!("the image is {width}×{height} pixels: it has no pixels"),
        ));
    }
    if width > MAX_IMAGE_SIDE
        || height > MAX_IMAGE_SIDE
        || u64::from(width) * u64::from(height) > MAX_IMAGE_PIXELS
    {
        return Err(Error::format(
            name,
            format!(
                "the image is {width}×{height} pixels, too large: the limit is {MAX_IMAGE_SIDE} \
                 pixels a side and {MAX_IMAGE_PIXELS} pixels in all"
            ),
        ));
    }
    Ok(())
}

/// Largest coordinate (absolute, pixels) of a [`BBox`]: 2^24, where f32 stops resolving pixels.
pub const MAX_BOX_COORDINATE: f32 = 16_777_216.0;

/// An axis-aligned box in image pixels, `[x0, x1) × [y0, y1)` (x right, y down; pixel i covers
/// [i, i + 1), so the whole W×H image is `0, 0, W, H`), as detectors report hands and objects.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BBox {
    /// Left edge, pixels.
    pub x0: f32,
    /// Top edge, pixels.
    pub y0: f32,
    /// Right edge (exclusive), pixels.
    pub x1: f32,
    /// Bottom edge (exclusive), pixels.
    pub y1: f32,
}

impl BBox {
    /// Parses `"x0,y0,x1,y1"` (pixels; spaces around the numbers are allowed). Only the syntax is
    /// checked here; see [`BBox::validate`] for the geometry.
    pub fn parse(text: &str) -> Result<BBox> {
        let bad = |why: String| {
            Err(Error::Invalid(format!(
                "bounding box `{text}`: {why}; expected four comma-separated pixel coordinates x0,y0,x1,y1"
            )))
        };
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != 4 {
            return bad(format!("{} field(s)", parts.len()));
        }
        let mut v = [0f32; 4];
        for (slot, part) in v.iter_mut().zip(&parts) {
            match part.parse::<f32>() {
                Ok(x) => *slot = x,
                Err(_) => return bad(format!("`{part}` is not a number")),
            }
        }
        Ok(BBox {
            x0: v[0],
            y0: v[1],
            x1: v[2],
            y1: v[3],
        })
    }

    /// Box width `x1 − x0` (pixels).
    pub fn width(&self) -> f32 {
        self.x1 - self.x0
    }

    /// Box height `y1 − y0` (pixels).
    pub fn height(&self) -> f32 {
        self.y1 - self.y0
    }

    /// Checks the box against a `width × height` image: every coordinate finite and within
    /// ±2^24 pixels ([`MAX_BOX_COORDINATE`]), `x1 > x0`, `y1 > y0`, some part of the box inside
    /// the image, and no coordinate more than one image size outside it. A box that only
    /// partly overlaps the image is accepted (its crop is padded with black).
    pub fn validate(&self, width: u32, height: u32) -> Result<()> {
        let fail = |why: &str| {
            Err(Error::Invalid(format!(
                "bounding box ({}, {}, {}, {}) for the {width}×{height} image: {why}",
                self.x0, self.y0, self.x1, self.y1
            )))
        };
        if ![self.x0, self.y0, self.x1, self.y1]
            .iter()
            .all(|v| v.is_finite())
        {
            return fail("coordinates must be finite");
        }
        if ![self.x0, self.y0, self.x1, self.y1]
            .iter()
            .all(|v| v.abs() <= MAX_BOX_COORDINATE)
        {
            // Past 2^24 an f32 no longer resolves pixels, and the crop's side overflows.
            return fail("coordinates must be within ±16777216 pixels");
        }
        if self.x1 <= self.x0 || self.y1 <= self.y0 {
            return fail("needs x1 > x0 and y1 > y0");
        }
        if self.x1 <= 0.0 || self.y1 <= 0.0 || self.x0 >= width as f32 || self.y0 >= height as f32 {
            return fail("lies entirely outside the image");
        }
        // A box may stick out of the image, but not by more than the image's own size: past
        // that the square crop around it is mostly padding (and at 3.4e38, infinite).
        let (w, h) = (width as f32, height as f32);
        if self.x0 < -w || self.y0 < -h || self.x1 > 2.0 * w || self.y1 > 2.0 * h {
            return fail("reaches more than one image size outside the image");
        }
        Ok(())
    }

    /// The square crop around the box: side `scale · max(w, h)`, centred on the box's centre,
    /// as `(x0, y0, side)` in pixels — the usual hand/object crop convention (a square keeps the
    /// aspect ratio when resized to the network's square input; `scale` > 1 adds context
    /// around the box). The square may extend past the image; the crop pads it with black.
    /// Feed it to the crop kernel as `x0, y0, crop_w = crop_h = side`.
    pub fn square_crop(&self, scale: f32) -> (f32, f32, f32) {
        let side = scale * self.width().max(self.height());
        let cx = 0.5 * (self.x0 + self.x1);
        let cy = 0.5 * (self.y0 + self.y1);
        (cx - 0.5 * side, cy - 0.5 * side, side)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("hopgpu-image-{}-{name}", std::process::id()))
    }

    #[test]
    fn png_round_trips_and_grey_becomes_rgb() {
        let p = temp("ok.png");
        let img = image::RgbImage::from_fn(5, 3, |x, y| image::Rgb([x as u8 * 40, y as u8, 7]));
        img.save(&p).unwrap();
        let back = load_rgb(&p).unwrap();
        assert_eq!(back, img);
        let g = temp("grey.png");
        image::GrayImage::from_pixel(2, 2, image::Luma([99]))
            .save(&g)
            .unwrap();
        assert_eq!(load_rgb(&g).unwrap().get_pixel(1, 1).0, [99, 99, 99]);
        let _ = std::fs::remove_file(p);
        let _ = std::fs::remove_file(g);
    }

    #[test]
    fn jpeg_loads_whatever_its_name() {
        let p = temp("photo.png"); // a JPEG with the wrong extension: content decides
        let img = image::RgbImage::from_pixel(16, 8, image::Rgb([200, 120, 40]));
        let mut bytes = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 95)
            .encode_image(&img)
            .unwrap();
        std::fs::write(&p, &bytes).unwrap();
        let back = load_rgb(&p).unwrap();
        assert_eq!(back.dimensions(), (16, 8));
        let px = back.get_pixel(8, 4).0;
        for (got, want) in px.iter().zip([200u8, 120, 40]) {
            assert!(got.abs_diff(want) <= 4, "{px:?}");
        }
        let _ = std::fs::remove_file(p);
    }

    #[test]
    fn corrupt_missing_and_unsupported_files_are_errors_naming_the_file() {
        // A PNG signature followed by garbage: recognised as PNG, fails to decode.
        let p = temp("corrupt.png");
        let mut bytes = b"\x89PNG\r\n\x1a\n".to_vec();
        bytes.extend_from_slice(&[0x13; 40]);
        std::fs::write(&p, &bytes).unwrap();
        let e = load_rgb(&p).unwrap_err();
        assert!(matches!(e, Error::Format { .. }), "{e:?}");
        let msg = e.to_string();
        assert!(
            msg.contains("corrupt.png") && msg.contains("corrupt"),
            "{msg}"
        );

        // A truncated real PNG.
        let t = temp("truncated.png");
        image::RgbImage::from_pixel(9, 9, image::Rgb([1, 2, 3]))
            .save(&t)
            .unwrap();
        let full = std::fs::read(&t).unwrap();
        std::fs::write(&t, &full[..full.len() / 2]).unwrap();
        let msg = load_rgb(&t).unwrap_err().to_string();
        assert!(msg.contains("truncated.png"), "{msg}");

        // Text, and a format the build does not decode (GIF).
        let txt = temp("notes.jpg");
        std::fs::write(&txt, "hello, not an image").unwrap();
        let msg = load_rgb(&txt).unwrap_err().to_string();
        assert!(
            msg.contains("notes.jpg") && msg.contains("PNG or JPEG"),
            "{msg}"
        );
        let gif = temp("anim.gif");
        std::fs::write(&gif, b"GIF89a\x01\x00\x01\x00\x00\x00\x00;").unwrap();
        let msg = load_rgb(&gif).unwrap_err().to_string();
        assert!(msg.contains("anim.gif") && msg.contains("Gif"), "{msg}");

        let missing = temp("does-not-exist.png");
        let e = load_rgb(&missing).unwrap_err();
        assert!(matches!(e, Error::Io { .. }), "{e:?}");
        assert!(e.to_string().contains("does-not-exist.png"), "{e}");

        for f in [p, t, txt, gif] {
            let _ = std::fs::remove_file(f);
        }
    }

    /// A PNG whose header says `w`×`h` (8-bit RGB) followed by a tiny, truncated IDAT.
    pub(crate) fn png_header_only(w: u32, h: u32) -> Vec<u8> {
        fn crc(data: &[u8]) -> u32 {
            let mut c = 0xffff_ffffu32;
            for &b in data {
                c ^= u32::from(b);
                for _ in 0..8 {
                    c = if c & 1 != 0 {
                        0xedb8_8320 ^ (c >> 1)
                    } else {
                        c >> 1
                    };
                }
            }
            !c
        }
        let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut chunk = |ty: &[u8; 4], d: &[u8]| {
            out.extend((d.len() as u32).to_be_bytes());
            let mut td = ty.to_vec();
            td.extend_from_slice(d);
            out.extend_from_slice(&td);
            out.extend(crc(&td).to_be_bytes());
        };
        let mut ihdr = w.to_be_bytes().to_vec();
        ihdr.extend(h.to_be_bytes());
        ihdr.extend([8, 2, 0, 0, 0]);
        chunk(b"IHDR", &ihdr);
        chunk(b"IDAT", &[0x78, 0x9c, 0x63, 0x00, 0x00]);
        chunk(b"IEND", &[]);
        out
    }

    #[test]
    fn images_too_large_for_memory_are_refused_with_their_size_before_decoding() {
        let p = temp("huge.png");
        std::fs::write(&p, png_header_only(20000, 20000)).unwrap();
        let msg = load_rgb(&p).unwrap_err().to_string();
        assert!(
            msg.contains("huge.png")
                && msg.contains("20000×20000")
                && msg.contains("too large")
                && msg.contains("16384"),
            "{msg}"
        );
        // Within the side limit but over the pixel limit is impossible (16384² = 2^28); a
        // long strip is over the side limit.
        std::fs::write(&p, png_header_only(16385, 1)).unwrap();
        let msg = load_rgb(&p).unwrap_err().to_string();
        assert!(
            msg.contains("16385×1") && msg.contains("too large"),
            "{msg}"
        );
        // At the limit the header passes and the truncated data is the error.
        std::fs::write(&p, png_header_only(16384, 2)).unwrap();
        let msg = load_rgb(&p).unwrap_err().to_string();
        assert!(
            msg.contains("corrupt") && !msg.contains("too large"),
            "{msg}"
        );
        // A header the file is far too small for is refused before decoding.
        std::fs::write(&p, png_header_only(16384, 16384)).unwrap();
        let msg = load_rgb(&p).unwrap_err().to_string();
        assert!(
            msg.contains("cannot fit in") && msg.contains("truncated"),
            "{msg}"
        );
        assert!(check_image_size("x", 0, 5)
            .unwrap_err()
            .to_string()
            .contains("no pixels"));
        let _ = std::fs::remove_file(p);
    }

    #[test]
    fn a_tiny_jpeg_claiming_a_huge_size_is_refused_without_decoding() {
        // Found by fuzzing: 685 bytes decoded, padded, into a 16384² image for seconds.
        let img = image::RgbImage::from_pixel(16, 8, image::Rgb([200, 120, 40]));
        let mut bytes = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 90)
            .encode_image(&img)
            .unwrap();
        let sof = (0..bytes.len() - 9)
            .find(|&i| bytes[i] == 0xff && bytes[i + 1] == 0xc0)
            .unwrap();
        bytes[sof + 5..sof + 9].copy_from_slice(&[0x40, 0x00, 0x40, 0x00]);
        let p = temp("tiny-huge.jpg");
        std::fs::write(&p, &bytes).unwrap();
        let start = std::time::Instant::now();
        let msg = load_rgb(&p).unwrap_err().to_string();
        assert!(
            msg.contains("tiny-huge.jpg")
                && msg.contains("16384×16384")
                && msg.contains("cannot fit"),
            "{msg}"
        );
        assert!(start.elapsed().as_secs_f64() < 1.0);
        let _ = std::fs::remove_file(p);
    }

    #[test]
    fn bbox_parse_accepts_four_numbers_and_names_bad_text() {
        assert_eq!(
            BBox::parse("10, 20.5,30,-4e1").unwrap(),
            BBox {
                x0: 10.0,
                y0: 20.5,
                x1: 30.0,
                y1: -40.0
            }
        );
        for bad in ["1,2,3", "1,2,3,4,5", "1,2,x,4", "", "1;2;3;4", "1,,3,4"] {
            let msg = BBox::parse(bad).unwrap_err().to_string();
            assert!(msg.contains(&format!("`{bad}`")), "{bad}: {msg}");
        }
        assert!(BBox::parse("1,2,x,4")
            .unwrap_err()
            .to_string()
            .contains("`x` is not a number"));
    }

    #[test]
    fn bbox_validate_rejects_empty_flipped_non_finite_and_outside_boxes() {
        let b = |x0, y0, x1, y1| BBox { x0, y0, x1, y1 };
        // Inside, partly outside (padded crop) and touching one pixel: accepted.
        for ok in [
            b(1.0, 1.0, 5.0, 4.0),
            b(-10.0, -3.0, 2.0, 1.0),
            b(639.5, 479.5, 700.0, 500.0),
        ] {
            ok.validate(640, 480).unwrap();
        }
        let cases = [
            (b(5.0, 1.0, 5.0, 4.0), "x1 > x0"),
            (b(1.0, 4.0, 5.0, 2.0), "y1 > y0"),
            (b(f32::NAN, 1.0, 5.0, 4.0), "finite"),
            (b(1.0, 1.0, f32::INFINITY, 4.0), "finite"),
            (b(640.0, 10.0, 700.0, 20.0), "entirely outside"),
            (b(10.0, -20.0, 20.0, 0.0), "entirely outside"),
            (b(-50.0, 10.0, -1.0, 20.0), "entirely outside"),
            (b(10.0, 480.0, 20.0, 490.0), "entirely outside"),
            (
                b(10.0, 10.0, 1281.0, 20.0),
                "more than one image size outside",
            ),
            // Found by fuzzing: a finite but huge edge made the crop infinite.
            (b(10.0, 20.5, 31.0, 3.4e38), "within ±16777216"),
            (b(-3.4e38, 1.0, 2.0, 4.0), "within ±16777216"),
        ];
        for (bx, why) in cases {
            let msg = bx.validate(640, 480).unwrap_err().to_string();
            assert!(
                msg.contains(why) && msg.contains("640×480"),
                "{bx:?}: {msg}"
            );
            assert!(msg.contains(&format!("{}", bx.x1)), "{msg}");
        }
    }

    #[test]
    fn square_crop_is_centred_on_the_box_with_side_scale_times_longer_edge() {
        let bx = BBox {
            x0: 10.0,
            y0: 20.0,
            x1: 30.0,
            y1: 60.0,
        };
        // Centre (20, 40), longer edge 40 → side 50 at scale 1.25.
        assert_eq!(bx.square_crop(1.25), (-5.0, 15.0, 50.0));
        assert_eq!(bx.square_crop(1.0), (0.0, 20.0, 40.0));
    }
}
