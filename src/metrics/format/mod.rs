//! Per-sequence prediction and ground-truth files (safetensors), documented for users in
//! `examples/eval/FORMAT.md`.
//!
//! Tensor names are ARCTIC's keys without their `pred.` / `targets.` prefix. Floats may be
//! F16, BF16, F32 or F64 (read as f32, metres); integers any integer type; flags BOOL, any
//! integer or float type (non-zero = true; a NaN flag is an error). Values that enter a metric
//! must be finite (see [`read_pair`]); frames whose flags are 0 may hold anything.
//!
//! [`read_prediction`] / [`read_ground_truth`] parse and check files, [`write_prediction`] /
//! [`write_ground_truth`] write them, [`read_pair`] reads and checks a pair together, and
//! [`pair_files`] matches the
//! files of a predictions directory with those of a ground-truth directory.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::metrics::data::{check_finite, check_shapes, GroundTruth, Prediction};

mod read;
mod write;

pub use read::{read_ground_truth, read_prediction};
pub use write::{write_ground_truth, write_prediction};

/// Tensor names.
pub mod names {
    /// Right-hand MANO vertices `[T, 778, 3]`, metres.
    pub const RIGHT_VERTS: &str = "mano.v3d.cam.r";
    /// Left-hand MANO vertices `[T, 778, 3]`, metres.
    pub const LEFT_VERTS: &str = "mano.v3d.cam.l";
    /// Right-hand keypoints `[T, 21, 3]`, metres, joint 0 = wrist.
    pub const RIGHT_JOINTS: &str = "mano.j3d.cam.r";
    /// Left-hand keypoints `[T, 21, 3]`, metres, joint 0 = wrist.
    pub const LEFT_JOINTS: &str = "mano.j3d.cam.l";
    /// Posed object vertices `[T, V, 3]`, metres.
    pub const OBJECT_VERTS: &str = "object.v.cam";
    /// Optional articulation angle `[T]` or `[T, 1]`, radians (AAE).
    pub const RADIAN: &str = "object.radian";
    /// Optional object class index `[T]` or `[T, 1]` (Cls).
    pub const CLASS: &str = "object.class";
    /// Ground truth: frame (and object) validity flags `[T]`.
    pub const IS_VALID: &str = "is_valid";
    /// Ground truth: right hand present `[T]`.
    pub const RIGHT_VALID: &str = "right_valid";
    /// Ground truth: left hand present `[T]`.
    pub const LEFT_VALID: &str = "left_valid";
    /// Ground truth, optional: part id per object vertex `[V]` (1 = top, 2 = bottom/root).
    pub const PART_IDS: &str = "object.parts_ids";
    /// Ground truth, optional: object diameter `[]` or `[1]`, metres (SR thresholds).
    pub const DIAMETER: &str = "object.diameter";
    /// Ground truth, optional: rotationally symmetric object flag `[]` or `[1]`.
    pub const SYMMETRIC: &str = "object.symmetric";
}

/// The value written to the `format` metadata entry (not required when reading).
pub const FORMAT_TAG: &str = "hopgpu-eval-v1";

/// One sequence to evaluate.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SequencePair {
    /// The ground-truth file's name without `.safetensors`.
    pub name: String,
    /// The predictions file.
    pub pred: PathBuf,
    /// The ground-truth file.
    pub gt: PathBuf,
}

/// Reads a pair's two files and checks them together: shapes (see
/// [`crate::metrics::data::check_pair`]), then every value that enters a metric finite and
/// plausible ([`crate::metrics::data::check_finite`]); errors name the file at fault (both
/// for a mismatch between them), the tensor and the first frame and point affected.
pub fn read_pair(pair: &SequencePair) -> Result<(Prediction, GroundTruth)> {
    let gt = read_ground_truth(&pair.gt)?;
    let pred = read_prediction(&pair.pred)?;
    check_shapes(&pred, &gt).map_err(|e| {
        Error::Invalid(format!(
            "{} does not fit {}: {e}",
            pair.pred.display(),
            pair.gt.display()
        ))
    })?;
    if let Err(b) = check_finite(&pred, &gt) {
        let file = if b.in_prediction {
            &pair.pred
        } else {
            &pair.gt
        };
        return Err(Error::format(file.display().to_string(), b.to_string()));
    }
    Ok((pred, gt))
}

/// Pairs predictions with ground truth: two files make one pair; two directories pair each
/// `NAME.safetensors` of the ground-truth directory with the file of the same name in the
/// predictions directory (sorted by name; predictions without ground truth are not evaluated).
pub fn pair_files(pred: &Path, gt: &Path) -> Result<Vec<SequencePair>> {
    let stem = |p: &Path| {
        let n = p
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        n.strip_suffix(".safetensors")
            .map(str::to_string)
            .unwrap_or(n)
    };
    for p in [pred, gt] {
        if !p.exists() {
            let e = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or directory");
            return Err(Error::io(p, e));
        }
    }
    match (pred.is_dir(), gt.is_dir()) {
        (false, false) => Ok(vec![SequencePair {
            name: stem(gt),
            pred: pred.into(),
            gt: gt.into(),
        }]),
        (true, true) => {
            let entries = std::fs::read_dir(gt).map_err(|e| Error::io(gt, e))?;
            let mut files = Vec::new();
            for e in entries {
                let p = e.map_err(|e| Error::io(gt, e))?.path();
                if p.is_file() && p.extension().is_some_and(|x| x == "safetensors") {
                    files.push(p);
                }
            }
            files.sort();
            if files.is_empty() {
                return Err(Error::Invalid(format!(
                    "{}: no .safetensors ground-truth files",
                    gt.display()
                )));
            }
            let mut missing = Vec::new();
            let mut pairs = Vec::new();
            for g in files {
                let p = pred.join(g.file_name().unwrap_or_default());
                if p.is_file() {
                    pairs.push(SequencePair {
                        name: stem(&g),
                        pred: p,
                        gt: g,
                    });
                } else {
                    missing.push(p.display().to_string());
                }
            }
            if !missing.is_empty() {
                return Err(Error::Invalid(format!(
                    "missing prediction file(s): {}",
                    missing.join(", ")
                )));
            }
            Ok(pairs)
        }
        _ => Err(Error::Invalid(format!(
            "--pred {} and --gt {} must both be files or both be directories",
            pred.display(),
            gt.display()
        ))),
    }
}
#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hopgpu-format-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn read_pair_names_the_file_tensor_and_frame_of_a_nan() {
        use crate::metrics::data::tests::{blank_gt, pred_from};
        use crate::metrics::Frames;
        use glam::Vec3;
        let dir = tmp("nanpair");
        let (pp, gp) = (dir.join("p.safetensors"), dir.join("g.safetensors"));
        let mut gt = blank_gt(3, 4, 5);
        gt.left_valid = vec![true, false, true];
        write_ground_truth(&gp, &gt).unwrap();
        let mut pred = pred_from(&gt);
        // NaN in the left hand's frame 1 (not valid): allowed.
        pred.left.verts = Frames::from_fn(3, 4, |t, _| if t == 1 { Vec3::NAN } else { Vec3::ZERO });
        write_prediction(&pp, &pred).unwrap();
        let pair = SequencePair {
            name: "x".into(),
            pred: pp.clone(),
            gt: gp.clone(),
        };
        read_pair(&pair).unwrap();
        // In frame 2 (valid): an error naming the prediction file, the tensor and the frame.
        pred.left.verts = Frames::from_fn(3, 4, |t, i| {
            if (t, i) == (2, 3) {
                Vec3::NAN
            } else {
                Vec3::ZERO
            }
        });
        write_prediction(&pp, &pred).unwrap();
        let e = read_pair(&pair).unwrap_err().to_string();
        assert!(
            e.contains("p.safetensors")
                && e.contains("mano.v3d.cam.l")
                && e.contains("frame 2, point 3"),
            "{e}"
        );
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn pairs_directories_by_file_name() {
        let dir = tmp("pairs");
        let (pd, gd) = (dir.join("pred"), dir.join("gt"));
        std::fs::create_dir_all(&pd).unwrap();
        std::fs::create_dir_all(&gd).unwrap();
        for n in ["b", "a"] {
            std::fs::write(gd.join(format!("{n}.safetensors")), b"x").unwrap();
            std::fs::write(pd.join(format!("{n}.safetensors")), b"x").unwrap();
        }
        std::fs::write(pd.join("extra.safetensors"), b"x").unwrap();
        let pairs = pair_files(&pd, &gd).unwrap();
        assert_eq!(
            pairs.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(),
            vec!["a", "b"]
        );
        std::fs::write(gd.join("c.safetensors"), b"x").unwrap();
        let e = pair_files(&pd, &gd).unwrap_err().to_string();
        assert!(e.contains("c.safetensors"), "{e}");
        assert!(pair_files(&pd.join("a.safetensors"), &gd).is_err());
        let one = pair_files(&pd.join("a.safetensors"), &gd.join("b.safetensors")).unwrap();
        assert_eq!(one[0].name, "b");
        std::fs::remove_dir_all(dir).ok();
    }
}
