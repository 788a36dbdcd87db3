//! Writing prediction and ground-truth files (F32 points, I64 integers, U8 flags).

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::TensorView;
use safetensors::Dtype;

use super::{names, FORMAT_TAG};
use crate::error::{Error, Result};
use crate::metrics::data::{GroundTruth, HandFrames, Prediction};
use crate::metrics::frames::Frames;

/// An owned tensor waiting to be written.
pub(super) struct Out {
    pub(super) name: &'static str,
    pub(super) dtype: Dtype,
    pub(super) shape: Vec<usize>,
    pub(super) bytes: Vec<u8>,
}

fn points_out(name: &'static str, f: &Frames) -> Out {
    let flat: Vec<f32> = f.as_slice().iter().flat_map(|p| p.to_array()).collect();
    Out {
        name,
        dtype: Dtype::F32,
        shape: vec![f.num_frames(), f.num_points(), 3],
        bytes: bytemuck::cast_slice(&flat).to_vec(),
    }
}

fn f32_out(name: &'static str, v: &[f32], shape: Vec<usize>) -> Out {
    Out {
        name,
        dtype: Dtype::F32,
        shape,
        bytes: bytemuck::cast_slice(v).to_vec(),
    }
}

fn i64_out(name: &'static str, v: &[i64], shape: Vec<usize>) -> Out {
    Out {
        name,
        dtype: Dtype::I64,
        shape,
        bytes: bytemuck::cast_slice(v).to_vec(),
    }
}

fn flags_out(name: &'static str, v: &[bool]) -> Out {
    Out {
        name,
        dtype: Dtype::U8,
        shape: vec![v.len()],
        bytes: v.iter().map(|b| u8::from(*b)).collect(),
    }
}

fn common_out(
    right: &HandFrames,
    left: &HandFrames,
    object: &Frames,
    radian: &Option<Vec<f32>>,
    class: &Option<Vec<i64>>,
) -> Vec<Out> {
    let mut out = vec![
        points_out(names::RIGHT_VERTS, &right.verts),
        points_out(names::LEFT_VERTS, &left.verts),
        points_out(names::RIGHT_JOINTS, &right.joints),
        points_out(names::LEFT_JOINTS, &left.joints),
        points_out(names::OBJECT_VERTS, object),
    ];
    if let Some(r) = radian {
        out.push(f32_out(names::RADIAN, r, vec![r.len()]));
    }
    if let Some(c) = class {
        out.push(i64_out(names::CLASS, c, vec![c.len()]));
    }
    out
}

pub(super) fn write(path: &Path, tensors: Vec<Out>) -> Result<()> {
    let views = tensors
        .iter()
        .map(|o| TensorView::new(o.dtype, o.shape.clone(), &o.bytes).map(|v| (o.name, v)))
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| {
            Error::format(
                path.display().to_string(),
                format!("cannot build tensor: {e}"),
            )
        })?;
    let meta = HashMap::from([("format".to_string(), FORMAT_TAG.to_string())]);
    safetensors::serialize_to_file(views, Some(meta), path).map_err(|e| match e {
        safetensors::SafeTensorError::IoError(io) => Error::io(path, io),
        other => Error::format(path.display().to_string(), other.to_string()),
    })
}

/// Writes a predictions file (F32 points, I64 classes).
pub fn write_prediction(path: &Path, p: &Prediction) -> Result<()> {
    write(
        path,
        common_out(&p.right, &p.left, &p.object, &p.radian, &p.class),
    )
}

/// Writes a ground-truth file (F32 points, I64 classes and part ids, U8 flags).
pub fn write_ground_truth(path: &Path, g: &GroundTruth) -> Result<()> {
    g.validate()?;
    let mut out = common_out(&g.right, &g.left, &g.object, &g.radian, &g.class);
    out.push(flags_out(names::IS_VALID, &g.is_valid));
    out.push(flags_out(names::RIGHT_VALID, &g.right_valid));
    out.push(flags_out(names::LEFT_VALID, &g.left_valid));
    if let Some(p) = &g.part_ids {
        out.push(i64_out(names::PART_IDS, p, vec![p.len()]));
    }
    if let Some(d) = g.diameter {
        out.push(f32_out(names::DIAMETER, &[d], vec![]));
    }
    out.push(Out {
        name: names::SYMMETRIC,
        dtype: Dtype::U8,
        shape: vec![],
        bytes: vec![u8::from(g.symmetric)],
    });
    write(path, out)
}

#[cfg(test)]
mod tests {
    use super::super::tests::tmp;
    use super::super::{read_ground_truth, read_prediction};
    use super::*;
    use crate::metrics::data::tests::{blank_gt, pred_from};
    use glam::Vec3;

    fn sample() -> GroundTruth {
        let mut gt = blank_gt(3, 5, 4);
        gt.object = Frames::from_fn(3, 4, |t, i| Vec3::new(t as f32, i as f32, 0.5));
        gt.right_valid = vec![true, false, true];
        gt.radian = Some(vec![0.1, 0.2, 0.3]);
        gt.class = Some(vec![7; 3]);
        gt.part_ids = Some(vec![1, 1, 2, 2]);
        gt.diameter = Some(0.25);
        gt.symmetric = true;
        gt
    }

    #[test]
    fn roundtrip_ground_truth_and_prediction() {
        let dir = tmp("roundtrip");
        let gt = sample();
        write_ground_truth(&dir.join("gt.safetensors"), &gt).unwrap();
        assert_eq!(read_ground_truth(&dir.join("gt.safetensors")).unwrap(), gt);
        let pred = pred_from(&gt);
        write_prediction(&dir.join("p.safetensors"), &pred).unwrap();
        assert_eq!(read_prediction(&dir.join("p.safetensors")).unwrap(), pred);
        std::fs::remove_dir_all(dir).ok();
    }
}
