//! Targets: pictures (`io::image::load_rgb`), PNG masks (`fit::sample::Mask::load`) and
//! bounding boxes (`io::image::BBox::parse` → `validate` → `square_crop`).

use super::mutate;
use super::{rejected_naming, Ctx, Outcome, Rng, Target};
use hopgpu::fit::sample::Mask;
use hopgpu::io::image::{load_rgb, BBox};

fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .expect("encoding a seed PNG");
    out.into_inner()
}

fn jpeg(img: &image::DynamicImage) -> Vec<u8> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode_image(img)
        .expect("encoding a seed JPEG");
    out
}

fn picture_seeds() -> Vec<Vec<u8>> {
    use image::{DynamicImage, GrayImage, ImageBuffer, Luma, LumaA, Rgb, RgbImage, Rgba};
    let rgb = RgbImage::from_fn(5, 3, |x, y| Rgb([x as u8 * 40, y as u8 * 60, 7]));
    let grey = GrayImage::from_fn(6, 4, |x, y| Luma([if (x + y) % 3 == 0 { 255 } else { 0 }]));
    let rgba: ImageBuffer<Rgba<u8>, Vec<u8>> =
        ImageBuffer::from_fn(3, 3, |x, y| Rgba([x as u8 * 80, 0, y as u8 * 80, 128]));
    let grey16: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_fn(4, 2, |x, _| Luma([x as u16 * 20000]));
    let la: ImageBuffer<LumaA<u8>, Vec<u8>> =
        ImageBuffer::from_fn(2, 2, |x, _| LumaA([x as u8 * 200, 255]));
    let photo = DynamicImage::ImageRgb8(RgbImage::from_fn(16, 8, |x, y| {
        Rgb([(x * 15) as u8, (y * 30) as u8, 128])
    }));
    vec![
        png(DynamicImage::ImageRgb8(rgb)),
        png(DynamicImage::ImageLuma8(grey.clone())),
        png(DynamicImage::ImageRgba8(rgba)),
        png(DynamicImage::ImageLuma16(grey16)),
        png(DynamicImage::ImageLumaA8(la)),
        jpeg(&photo),
        jpeg(&DynamicImage::ImageLuma8(grey)),
    ]
}

fn picture_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    mutate::picture(rng, data, others)
}

/// The image crate's decoders may allocate what a header declares (up to the size limit):
/// the allocation bound of the picture targets is above that.
const PICTURE_ALLOC_LIMIT: usize = 3 << 30;

fn image_run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let p = ctx.file("fuzz-image.png", input);
    match load_rgb(&p) {
        Ok(img) => {
            let (w, h) = img.dimensions();
            if w == 0 || h == 0 || img.as_raw().len() != w as usize * h as usize * 3 {
                return Outcome::Bug(format!("a {w}×{h} image with {} bytes", img.as_raw().len()));
            }
            Outcome::Accepted
        }
        Err(e) => rejected_naming(&e, "fuzz-image.png"),
    }
}

pub static IMAGE: Target = Target {
    name: "image",
    about: "pictures: io::image::load_rgb (PNG and JPEG, content-sniffed)",
    seeds: picture_seeds,
    mutate: picture_mutate,
    run: image_run,
    max_len: 1 << 16,
    alloc_limit: PICTURE_ALLOC_LIMIT,
    test_iterations: 5000,
};

fn mask_run(ctx: &mut Ctx, input: &[u8]) -> Outcome {
    let p = ctx.file("fuzz-mask.png", input);
    match Mask::load(&p) {
        Ok(m) => {
            if m.data.len() != m.width * m.height || m.data.iter().any(|&v| v != 0.0 && v != 1.0) {
                return Outcome::Bug(format!(
                    "a {}×{} mask with {} values",
                    m.width,
                    m.height,
                    m.data.len()
                ));
            }
            Outcome::Accepted
        }
        Err(e) => rejected_naming(&e, "fuzz-mask.png"),
    }
}

pub static MASK: Target = Target {
    name: "mask",
    about: "PNG masks: fit::sample::Mask::load",
    seeds: picture_seeds,
    mutate: picture_mutate,
    run: mask_run,
    max_len: 1 << 16,
    alloc_limit: PICTURE_ALLOC_LIMIT,
    test_iterations: 5000,
};

// ------------------------------------------------------------------------------------------

fn bbox_seeds() -> Vec<Vec<u8>> {
    [
        "10, 20.5,30,40e1",
        "0,0,640,480",
        "100,120,220,260",
        " 1 , 2 , 3 , 4 ",
    ]
    .iter()
    .map(|s| s.as_bytes().to_vec())
    .collect()
}

fn bbox_mutate(rng: &mut Rng, data: &[u8], others: &[Vec<u8>]) -> Vec<u8> {
    mutate::text(rng, data, others, &[])
}

fn bbox_run(_: &mut Ctx, input: &[u8]) -> Outcome {
    let Ok(text) = std::str::from_utf8(input) else {
        return Outcome::Rejected("not UTF-8".into());
    };
    let b = match BBox::parse(text) {
        Ok(b) => b,
        Err(e) => return rejected_naming(&e, text),
    };
    match b.validate(640, 480) {
        Ok(()) => {
            for scale in [1.0, 1.25, 2.0] {
                let (x0, y0, side) = b.square_crop(scale);
                if !(x0.is_finite() && y0.is_finite() && side.is_finite() && side > 0.0) {
                    return Outcome::Bug(format!(
                        "valid box {b:?} gives the crop ({x0}, {y0}, {side}) at scale {scale}"
                    ));
                }
            }
            Outcome::Accepted
        }
        Err(e) => Outcome::Rejected(e.to_string()),
    }
}

pub static BBOX: Target = Target {
    name: "bbox",
    about: "bounding boxes: io::image::BBox::parse, validate (640×480) and square_crop",
    seeds: bbox_seeds,
    mutate: bbox_mutate,
    run: bbox_run,
    max_len: 1 << 12,
    alloc_limit: 64 << 20,
    test_iterations: 100000,
};
