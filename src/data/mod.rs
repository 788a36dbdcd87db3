//! Training data: the synthetic labelled-image generator ([`synthetic`]) and its dataset
//! folder (written by [`write_dataset`], read by [`read_index`] / [`read_sample`]); the
//! format is documented in `src/data/DATA.md`. Labels of real data: from EC-fit results
//! ([`fit_results`]) and from ARCTIC's raw sequences ([`arctic`]).

pub mod arctic;
pub mod fit_results;
pub mod synthetic;

use std::path::Path;

use image::{GrayImage, RgbImage};

use crate::error::{Error, Result};
pub use synthetic::{Generator, Labels, SynthConfig, SynthSample};

/// The `format` tag of `index.json`.
pub const INDEX_FORMAT: &str = "hopgpu-synth-dataset-v1";

/// `index.json` of a dataset folder.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DatasetIndex {
    /// [`INDEX_FORMAT`].
    pub format: String,
    /// The dataset seed (sample `i`'s seed is [`synthetic::sample_seed`]`(seed, i)`).
    pub seed: u64,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// The sample names, in order (`images/<name>.png`, `masks/<name>.png`,
    /// `labels/<name>.json`).
    pub samples: Vec<String>,
    /// Class names of the pool, by class index.
    pub classes: Vec<String>,
}

fn check_name(name: &str, what: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if !ok {
        return Err(Error::Invalid(format!(
            "{what}: sample name `{name}` must be 1–64 characters of [A-Za-z0-9_-]"
        )));
    }
    Ok(())
}

fn png_bytes(img: &image::DynamicImage, path: &Path) -> Result<Vec<u8>> {
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| Error::format(path.display().to_string(), format!("PNG encoding: {e}")))?;
    Ok(buf.into_inner())
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}

fn mkdir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))
}

/// Writes one sample's image, mask and labels under `dir` (whose `images/`, `masks/`,
/// `labels/` are created when missing).
pub fn write_sample(dir: &Path, name: &str, s: &SynthSample) -> Result<()> {
    check_name(name, &dir.display().to_string())?;
    s.labels.check(name)?;
    let (w, h) = (s.labels.width, s.labels.height);
    if s.image.dimensions() != (w as u32, h as u32) || s.segmentation.len() != w * h {
        return Err(Error::Invalid(format!(
            "sample {name}: image {:?} / segmentation of {} pixels do not match the labels' \
             {w}×{h}",
            s.image.dimensions(),
            s.segmentation.len()
        )));
    }
    for sub in ["images", "masks", "labels"] {
        mkdir(&dir.join(sub))?;
    }
    let ip = dir.join("images").join(format!("{name}.png"));
    write(
        &ip,
        &png_bytes(&image::DynamicImage::ImageRgb8(s.image.clone()), &ip)?,
    )?;
    let mp = dir.join("masks").join(format!("{name}.png"));
    let mask = GrayImage::from_raw(w as u32, h as u32, s.segmentation.clone())
        .ok_or_else(|| Error::Invalid(format!("sample {name}: segmentation size")))?;
    write(
        &mp,
        &png_bytes(&image::DynamicImage::ImageLuma8(mask), &mp)?,
    )?;
    let lp = dir.join("labels").join(format!("{name}.json"));
    let json = serde_json::to_string(&s.labels)
        .map_err(|e| Error::format(lp.display().to_string(), e.to_string()))?;
    write(&lp, json.as_bytes())
}

/// Generates and writes `count` samples (`000000`, `000001`, …) of `seed` into `dir`, then
/// `index.json` and `hand_boxes.json` (the form `infer --hand-boxes` reads, by image name).
/// `progress(done, count)` is called after each sample.
pub fn write_dataset(
    dir: &Path,
    generator: &Generator,
    cfg: &SynthConfig,
    seed: u64,
    count: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<DatasetIndex> {
    cfg.check()?;
    if count == 0 || count > 10_000_000 {
        return Err(Error::Invalid(format!(
            "synthetic dataset: count {count} must lie in 1..=10000000"
        )));
    }
    mkdir(dir)?;
    let mut names = Vec::with_capacity(count);
    let mut boxes = serde_json::Map::new();
    for i in 0..count {
        let name = format!("{i:06}");
        let s = generator.sample(synthetic::sample_seed(seed, i as u64), cfg)?;
        write_sample(dir, &name, &s)?;
        let [r, l] = s.labels.hand_boxes();
        boxes.insert(
            format!("{name}.png"),
            serde_json::json!({ "right": r, "left": l }),
        );
        names.push(name);
        progress(i + 1, count);
    }
    let index = DatasetIndex {
        format: INDEX_FORMAT.into(),
        seed,
        width: cfg.width,
        height: cfg.height,
        samples: names,
        classes: generator
            .pool
            .templates
            .iter()
            .map(|t| t.category.name().to_string())
            .collect(),
    };
    let ip = dir.join("index.json");
    let json = serde_json::to_string_pretty(&index)
        .map_err(|e| Error::format(ip.display().to_string(), e.to_string()))?;
    write(&ip, json.as_bytes())?;
    let bp = dir.join("hand_boxes.json");
    let json = serde_json::to_string_pretty(&serde_json::json!({ "frames": boxes }))
        .map_err(|e| Error::format(bp.display().to_string(), e.to_string()))?;
    write(&bp, json.as_bytes())?;
    Ok(index)
}

/// Reads and checks `index.json` (format tag, sizes, names).
pub fn read_index(dir: &Path) -> Result<DatasetIndex> {
    let p = dir.join("index.json");
    let text = crate::io::read_text(&p, crate::io::MAX_JSON_FILE_BYTES)?;
    let what = p.display().to_string();
    let index: DatasetIndex =
        serde_json::from_str(&text).map_err(|e| Error::format(&what, e.to_string()))?;
    if index.format != INDEX_FORMAT {
        return Err(Error::format(
            &what,
            format!("format: `{}`, expected `{INDEX_FORMAT}`", index.format),
        ));
    }
    SynthConfig {
        width: index.width,
        height: index.height,
        fixed_camera: false,

        plain_background: false,
        class_colours: false,
        close_framing: false,
        egocentric_hands: false,
    }
    .check()
    .map_err(|e| Error::format(&what, e.to_string()))?;
    for (i, n) in index.samples.iter().enumerate() {
        check_name(n, &format!("{what}: samples[{i}]"))?;
    }
    Ok(index)
}

/// Reads and checks one sample: labels (every field, see [`Labels::check`]), the image and
/// mask sizes against the labels, and mask values in 0..=3.
pub fn read_sample(dir: &Path, name: &str) -> Result<SynthSample> {
    check_name(name, &dir.display().to_string())?;
    let lp = dir.join("labels").join(format!("{name}.json"));
    let what = lp.display().to_string();
    let text = crate::io::read_text(&lp, crate::io::MAX_JSON_FILE_BYTES)?;
    let labels: Labels =
        serde_json::from_str(&text).map_err(|e| Error::format(&what, e.to_string()))?;
    labels.check(&what)?;
    let (w, h) = (labels.width as u32, labels.height as u32);
    let ip = dir.join("images").join(format!("{name}.png"));
    let image: RgbImage = crate::io::image::load_rgb(&ip)?;
    if image.dimensions() != (w, h) {
        return Err(Error::format(
            ip.display().to_string(),
            format!(
                "{:?} pixels, the labels' width × height say {w}×{h}",
                image.dimensions()
            ),
        ));
    }
    let mp = dir.join("masks").join(format!("{name}.png"));
    let mask = crate::io::image::load_image(&mp)?.into_luma8();
    if mask.dimensions() != (w, h) {
        return Err(Error::format(
            mp.display().to_string(),
            format!(
                "{:?} pixels, the labels' width × height say {w}×{h}",
                mask.dimensions()
            ),
        ));
    }
    let segmentation = mask.into_raw();
    if let Some(v) = segmentation.iter().find(|&&v| v > synthetic::SEG_LEFT) {
        return Err(Error::format(
            mp.display().to_string(),
            format!("mask value {v} outside 0..=3"),
        ));
    }
    Ok(SynthSample {
        image,
        segmentation,
        labels,
    })
}
