//! Reading prediction and ground-truth files, with errors that name the file and tensor.

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensors};
use std::path::Path;

use super::names;
use crate::error::{Error, Result};
use crate::metrics::data::{GroundTruth, HandFrames, Prediction, HAND_JOINTS};
use crate::metrics::frames::Frames;

/// A parsed file: its path (for messages) and its tensors.
struct File<'a> {
    path: String,
    st: SafeTensors<'a>,
}

impl<'a> File<'a> {
    fn err(&self, msg: impl Into<String>) -> Error {
        Error::format(self.path.clone(), msg)
    }

    fn get(&self, name: &str) -> Option<TensorView<'a>> {
        self.st.tensor(name).ok()
    }

    fn require(&self, name: &str, expected: &str) -> Result<TensorView<'a>> {
        self.get(name)
            .ok_or_else(|| self.err(format!("missing tensor `{name}` (expected {expected})")))
    }

    /// `[T, N, 3]` points; `points` fixes N when given. Returns the frames.
    fn points(&self, name: &str, frames: Option<usize>, points: Option<usize>) -> Result<Frames> {
        let n_txt = points.map_or("N".to_string(), |n| n.to_string());
        let expected = format!("float [T, {n_txt}, 3], metres");
        let v = self.require(name, &expected)?;
        let s = v.shape();
        let ok = s.len() == 3
            && s[2] == 3
            && points.is_none_or(|n| s[1] == n)
            && frames.is_none_or(|t| s[0] == t);
        if !ok {
            let t_txt = frames.map_or("T".to_string(), |t| t.to_string());
            return Err(self.err(format!(
                "tensor `{name}` has shape {s:?}, expected [{t_txt}, {n_txt}, 3]"
            )));
        }
        let flat = self.floats(name, &v)?;
        Frames::from_flat(name, s[0], s[1], &flat)
    }

    /// A per-frame vector, shape `[T]` or `[T, 1]`.
    fn per_frame_shape(&self, name: &str, v: &TensorView, t: usize) -> Result<()> {
        let s = v.shape();
        if s == [t] || s == [t, 1] {
            return Ok(());
        }
        Err(self.err(format!(
            "tensor `{name}` has shape {s:?}, expected [{t}] (one value per frame)"
        )))
    }

    fn opt_floats_per_frame(&self, name: &str, t: usize) -> Result<Option<Vec<f32>>> {
        let Some(v) = self.get(name) else {
            return Ok(None);
        };
        self.per_frame_shape(name, &v, t)?;
        self.floats(name, &v).map(Some)
    }

    /// Per-frame integers; a scalar (`[]` or `[1]`) is repeated when `broadcast` is set.
    fn opt_ints_per_frame(
        &self,
        name: &str,
        t: usize,
        broadcast: bool,
    ) -> Result<Option<Vec<i64>>> {
        let Some(v) = self.get(name) else {
            return Ok(None);
        };
        let vals = self.ints(name, &v)?;
        if broadcast && (v.shape().is_empty() || v.shape() == [1]) {
            return Ok(Some(vec![vals[0]; t]));
        }
        self.per_frame_shape(name, &v, t)?;
        Ok(Some(vals))
    }

    fn flags(&self, name: &str, t: usize) -> Result<Vec<bool>> {
        let v = self.require(name, &format!("[{t}] flags (1 = valid)"))?;
        self.per_frame_shape(name, &v, t)?;
        let vals = match v.dtype() {
            Dtype::F16 | Dtype::BF16 | Dtype::F32 | Dtype::F64 => {
                let f = self.floats(name, &v)?;
                if let Some(t) = f.iter().position(|x| x.is_nan()) {
                    // A NaN flag would silently drop its frame from every mean.
                    return Err(self.err(format!(
                        "tensor `{name}` holds NaN at frame {t}: a flag is 0 (not valid) or non-zero (valid)"
                    )));
                }
                f.iter().map(|x| *x != 0.0).collect()
            }
            _ => self.ints(name, &v)?.iter().map(|x| *x != 0).collect(),
        };
        Ok(vals)
    }

    /// A scalar (`[]` or `[1]`).
    fn opt_scalar(&self, name: &str) -> Result<Option<TensorView<'a>>> {
        let Some(v) = self.get(name) else {
            return Ok(None);
        };
        if !(v.shape().is_empty() || v.shape() == [1]) {
            return Err(self.err(format!(
                "tensor `{name}` has shape {:?}, expected a scalar",
                v.shape()
            )));
        }
        Ok(Some(v))
    }

    fn floats(&self, name: &str, v: &TensorView) -> Result<Vec<f32>> {
        let d = v.data();
        Ok(match v.dtype() {
            Dtype::F32 => d
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F64 => d
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32)
                .collect(),
            Dtype::F16 => d
                .chunks_exact(2)
                .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                .collect(),
            Dtype::BF16 => d
                .chunks_exact(2)
                .map(|c| f32::from_bits(u32::from(u16::from_le_bytes([c[0], c[1]])) << 16))
                .collect(),
            other => {
                return Err(self.err(format!(
                    "tensor `{name}` has dtype {other:?}, expected a float (F16, BF16, F32, F64)"
                )))
            }
        })
    }

    fn ints(&self, name: &str, v: &TensorView) -> Result<Vec<i64>> {
        let d = v.data();
        let le8 = |c: &[u8]| c.try_into().unwrap_or([0u8; 8]);
        Ok(match v.dtype() {
            Dtype::BOOL | Dtype::U8 => d.iter().map(|b| i64::from(*b)).collect(),
            Dtype::I8 => d.iter().map(|b| i64::from(*b as i8)).collect(),
            Dtype::I16 => d
                .chunks_exact(2)
                .map(|c| i64::from(i16::from_le_bytes([c[0], c[1]])))
                .collect(),
            Dtype::U16 => d
                .chunks_exact(2)
                .map(|c| i64::from(u16::from_le_bytes([c[0], c[1]])))
                .collect(),
            Dtype::I32 => d
                .chunks_exact(4)
                .map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect(),
            Dtype::U32 => d
                .chunks_exact(4)
                .map(|c| i64::from(u32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect(),
            Dtype::I64 => d
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes(le8(c)))
                .collect(),
            Dtype::U64 => d
                .chunks_exact(8)
                .map(|c| u64::from_le_bytes(le8(c)) as i64)
                .collect(),
            other => {
                return Err(self.err(format!(
                    "tensor `{name}` has dtype {other:?}, expected an integer type"
                )))
            }
        })
    }

    fn hand(&self, verts: &str, joints: &str, t: Option<usize>) -> Result<HandFrames> {
        Ok(HandFrames {
            verts: self.points(verts, t, None)?,
            joints: self.points(joints, t, Some(HAND_JOINTS))?,
        })
    }
}

/// Converts an IEEE half to f32.
pub(crate) fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h >> 15) << 31;
    let exp = u32::from((h >> 10) & 0x1f);
    let man = u32::from(h & 0x3ff);
    if exp == 0 {
        let magnitude = man as f32 * (-24f32).exp2();
        return if sign != 0 { -magnitude } else { magnitude };
    }
    let bits = if exp == 31 {
        sign | 0x7f80_0000 | (man << 13)
    } else {
        sign | ((exp + 112) << 23) | (man << 13)
    };
    f32::from_bits(bits)
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    crate::io::read_file(path, u64::MAX)
}

fn parse<'a>(path: &Path, bytes: &'a [u8]) -> Result<File<'a>> {
    let st = SafeTensors::deserialize(bytes).map_err(|e| {
        Error::format(
            path.display().to_string(),
            format!("not a safetensors file: {e}"),
        )
    })?;
    Ok(File {
        path: path.display().to_string(),
        st,
    })
}

/// The common part of both files: hands, object, articulation, class.
struct Common {
    right: HandFrames,
    left: HandFrames,
    object: Frames,
    radian: Option<Vec<f32>>,
    class: Option<Vec<i64>>,
}

fn read_common(f: &File, class_broadcast: bool) -> Result<Common> {
    let object = f.points(names::OBJECT_VERTS, None, None)?;
    let t = object.num_frames();
    Ok(Common {
        right: f.hand(names::RIGHT_VERTS, names::RIGHT_JOINTS, Some(t))?,
        left: f.hand(names::LEFT_VERTS, names::LEFT_JOINTS, Some(t))?,
        radian: f.opt_floats_per_frame(names::RADIAN, t)?,
        class: f.opt_ints_per_frame(names::CLASS, t, class_broadcast)?,
        object,
    })
}

/// Reads a predictions file.
pub fn read_prediction(path: &Path) -> Result<Prediction> {
    let bytes = read_bytes(path)?;
    let f = parse(path, &bytes)?;
    let c = read_common(&f, false)?;
    Ok(Prediction {
        right: c.right,
        left: c.left,
        object: c.object,
        radian: c.radian,
        class: c.class,
    })
}

/// Reads a ground-truth file and checks it (see [`GroundTruth::validate`]).
pub fn read_ground_truth(path: &Path) -> Result<GroundTruth> {
    let bytes = read_bytes(path)?;
    let f = parse(path, &bytes)?;
    let c = read_common(&f, true)?;
    let t = c.object.num_frames();
    let v = c.object.num_points();
    let part_ids = match f.get(names::PART_IDS) {
        None => None,
        Some(view) => {
            if view.shape() != [v] {
                return Err(f.err(format!(
                    "tensor `{}` has shape {:?}, expected [{v}] (one part id per object vertex)",
                    names::PART_IDS,
                    view.shape()
                )));
            }
            Some(f.ints(names::PART_IDS, &view)?)
        }
    };
    let diameter = match f.opt_scalar(names::DIAMETER)? {
        None => None,
        Some(view) => Some(f.floats(names::DIAMETER, &view)?[0]),
    };
    let symmetric = match f.opt_scalar(names::SYMMETRIC)? {
        None => false,
        Some(view) => f.ints(names::SYMMETRIC, &view)?[0] != 0,
    };
    let gt = GroundTruth {
        right: c.right,
        left: c.left,
        object: c.object,
        radian: c.radian,
        class: c.class,
        is_valid: f.flags(names::IS_VALID, t)?,
        right_valid: f.flags(names::RIGHT_VALID, t)?,
        left_valid: f.flags(names::LEFT_VALID, t)?,
        part_ids,
        diameter,
        symmetric,
    };
    gt.validate().map_err(|e| f.err(e.to_string()))?;
    Ok(gt)
}

#[cfg(test)]
mod tests {
    use super::super::tests::tmp;
    use super::super::write::{write, Out};
    use super::*;
    use glam::Vec3;

    /// Writes raw tensors (name, dtype, shape, bytes).
    fn write_raw(path: &Path, t: &[(&'static str, Dtype, Vec<usize>, Vec<u8>)]) {
        let outs = t
            .iter()
            .map(|(n, d, s, b)| Out {
                name: n,
                dtype: *d,
                shape: s.clone(),
                bytes: b.clone(),
            })
            .collect();
        write(path, outs).unwrap();
    }

    fn zeros_f32(shape: &[usize]) -> (Dtype, Vec<usize>, Vec<u8>) {
        (
            Dtype::F32,
            shape.to_vec(),
            vec![0u8; 4 * shape.iter().product::<usize>()],
        )
    }

    #[test]
    fn missing_and_misshapen_tensors_are_named() {
        let dir = tmp("errors");
        let p = dir.join("bad.safetensors");
        let (d, s, b) = zeros_f32(&[2, 10, 3]);
        write_raw(&p, &[(names::OBJECT_VERTS, d, s, b)]);
        let e = read_prediction(&p).unwrap_err().to_string();
        assert!(
            e.contains("mano.v3d.cam.r") && e.contains("bad.safetensors"),
            "{e}"
        );
        let mut t = vec![];
        for (n, shape) in [
            (names::OBJECT_VERTS, vec![2, 10, 3]),
            (names::RIGHT_VERTS, vec![2, 778, 3]),
            (names::LEFT_VERTS, vec![2, 778, 3]),
            (names::RIGHT_JOINTS, vec![2, 21, 3]),
            (names::LEFT_JOINTS, vec![2, 16, 3]),
        ] {
            let (d, s, b) = zeros_f32(&shape);
            t.push((n, d, s, b));
        }
        write_raw(&p, &t);
        let e = read_prediction(&p).unwrap_err().to_string();
        assert!(
            e.contains("mano.j3d.cam.l") && e.contains("[2, 16, 3]"),
            "{e}"
        );
        t[4] = {
            let (d, s, b) = zeros_f32(&[3, 21, 3]);
            (names::LEFT_JOINTS, d, s, b)
        };
        write_raw(&p, &t);
        let e = read_prediction(&p).unwrap_err().to_string();
        assert!(e.contains("mano.j3d.cam.l"), "frame count differs: {e}");
        t[4] = {
            let (d, s, b) = zeros_f32(&[2, 21, 3]);
            (names::LEFT_JOINTS, d, s, b)
        };
        write_raw(&p, &t);
        assert!(read_prediction(&p).is_ok());
        let e = read_ground_truth(&p).unwrap_err().to_string();
        assert!(e.contains("is_valid"), "{e}");
        t.push((names::CLASS, Dtype::F32, vec![2], vec![0; 8]));
        write_raw(&p, &t);
        let e = read_prediction(&p).unwrap_err().to_string();
        assert!(e.contains("object.class") && e.contains("integer"), "{e}");
        assert!(read_prediction(&dir.join("nope.safetensors"))
            .unwrap_err()
            .to_string()
            .contains("nope"));
        std::fs::write(&p, b"garbage").unwrap();
        assert!(read_prediction(&p)
            .unwrap_err()
            .to_string()
            .contains("safetensors"));
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_nan_flag_is_an_error_naming_the_tensor_and_frame() {
        let dir = tmp("nanflag");
        let p = dir.join("gt.safetensors");
        let mut t = vec![];
        for (n, shape) in [
            (names::OBJECT_VERTS, vec![2, 1, 3]),
            (names::RIGHT_VERTS, vec![2, 4, 3]),
            (names::LEFT_VERTS, vec![2, 4, 3]),
            (names::RIGHT_JOINTS, vec![2, 21, 3]),
            (names::LEFT_JOINTS, vec![2, 21, 3]),
        ] {
            let (d, s, b) = zeros_f32(&shape);
            t.push((n, d, s, b));
        }
        t.push((names::IS_VALID, Dtype::U8, vec![2], vec![1, 1]));
        t.push((names::RIGHT_VALID, Dtype::U8, vec![2], vec![1, 1]));
        let flags = [1.0f32, f32::NAN]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        t.push((names::LEFT_VALID, Dtype::F32, vec![2], flags));
        write_raw(&p, &t);
        let e = read_ground_truth(&p).unwrap_err().to_string();
        assert!(
            e.contains("gt.safetensors") && e.contains("left_valid") && e.contains("frame 1"),
            "{e}"
        );
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn other_dtypes_are_converted() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), (-24f32).exp2());
        assert_eq!(f16_to_f32(0x7c00), f32::INFINITY);
        assert!(f16_to_f32(0x7e00).is_nan());
        let dir = tmp("dtypes");
        let p = dir.join("gt.safetensors");
        let half_one = 0x3c00u16.to_le_bytes();
        let mut t = vec![];
        // Object as F16 ones, hands as F64 zeros, flags as BOOL, class as scalar I32.
        t.push((
            names::OBJECT_VERTS,
            Dtype::F16,
            vec![2, 1, 3],
            half_one.repeat(6),
        ));
        for (n, pts) in [
            (names::RIGHT_VERTS, 4),
            (names::LEFT_VERTS, 4),
            (names::RIGHT_JOINTS, 21),
            (names::LEFT_JOINTS, 21),
        ] {
            t.push((n, Dtype::F64, vec![2, pts, 3], vec![0u8; 8 * 2 * pts * 3]));
        }
        t.push((names::IS_VALID, Dtype::BOOL, vec![2], vec![1, 0]));
        t.push((
            names::RIGHT_VALID,
            Dtype::F32,
            vec![2, 1],
            [1.0f32, 0.0].iter().flat_map(|x| x.to_le_bytes()).collect(),
        ));
        t.push((
            names::LEFT_VALID,
            Dtype::I64,
            vec![2],
            [0i64, 5].iter().flat_map(|x| x.to_le_bytes()).collect(),
        ));
        t.push((
            names::CLASS,
            Dtype::I32,
            vec![],
            4i32.to_le_bytes().to_vec(),
        ));
        write_raw(&p, &t);
        let gt = read_ground_truth(&p).unwrap();
        assert_eq!(gt.object.as_slice()[0], Vec3::ONE);
        assert_eq!(gt.is_valid, vec![true, false]);
        assert_eq!(gt.right_valid, vec![true, false]);
        assert_eq!(gt.left_valid, vec![false, true]);
        assert_eq!(
            gt.class,
            Some(vec![4, 4]),
            "scalar class repeated per frame"
        );
        assert_eq!(
            (gt.part_ids.clone(), gt.diameter, gt.symmetric),
            (None, None, false)
        );
        std::fs::remove_dir_all(dir).ok();
    }
}
