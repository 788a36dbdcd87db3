//! Hook for the hand-object penetration metrics (supplementary, "Hand-object penetration
//! values", following Jiang et al. 2021): per-frame maximum penetration depth and penetration
//! volume.
//!
//! [`add_penetration_from_meshes`] measures both on the GPU from posed meshes
//! (`render::penetration`: signed distances by the winding number, the object voxelised at
//! 5 mm); [`add_penetration`] takes per-frame values measured elsewhere. Either way the series
//! aggregate like every other metric (NaN-mean over the valid frames of all sequences).

use super::aggregate::{keys, SequenceMetrics};
use super::frames::check_len;
use crate::error::{Error, Result};

/// Adds the penetration series to a sequence's metrics.
///
/// `max_depth_m`: `[T]` deepest penetration of the hand into the object per frame, metres
/// (0 when not penetrating); `volume_m3`: `[T]` penetration volume per frame, cubic metres;
/// `valid`: `[T]` frames to count (NaN elsewhere). Reported as mm ([`keys::PEN_DEPTH`]) and cm³
/// ([`keys::PEN_VOLUME`]); the paper's table shows the depth in cm (divide by 10).
pub fn add_penetration(
    metrics: &mut SequenceMetrics,
    max_depth_m: &[f64],
    volume_m3: &[f64],
    valid: &[bool],
) -> Result<()> {
    let t = metrics.num_frames;
    check_len("penetration depth", max_depth_m.len(), t)?;
    check_len("penetration volume", volume_m3.len(), t)?;
    check_len("penetration validity", valid.len(), t)?;
    if let Some(v) = max_depth_m.iter().chain(volume_m3).find(|v| **v < 0.0) {
        return Err(Error::Invalid(format!(
            "penetration values must not be negative, got {v}"
        )));
    }
    let mask = |v: &[f64], scale: f64| -> Vec<f64> {
        v.iter()
            .zip(valid)
            .map(|(x, ok)| if *ok { x * scale } else { f64::NAN })
            .collect()
    };
    metrics
        .series
        .insert(keys::PEN_DEPTH.into(), mask(max_depth_m, 1e3));
    metrics
        .series
        .insert(keys::PEN_VOLUME.into(), mask(volume_m3, 1e6));
    Ok(())
}

/// Measures the penetration of each valid frame's posed hand into its posed object (both
/// closed meshes, camera or world frame, metres) and adds the series. `hands[t]` and
/// `objects[t]` are [V × 3] vertex arrays; invalid frames are not measured.
pub fn add_penetration_from_meshes(
    gpu: &crate::gpu::Gpu,
    metrics: &mut SequenceMetrics,
    hand_faces: &[[u32; 3]],
    object_faces: &[[u32; 3]],
    hands: &[Vec<f32>],
    objects: &[Vec<f32>],
    valid: &[bool],
) -> Result<()> {
    use crate::render::penetration::{max_depth, volume_cm3, MeshRef};
    let t = metrics.num_frames;
    check_len("posed hands", hands.len(), t)?;
    check_len("posed objects", objects.len(), t)?;
    check_len("penetration validity", valid.len(), t)?;
    let (mut depth, mut volume) = (vec![0.0; t], vec![0.0; t]);
    for f in (0..t).filter(|&f| valid[f]) {
        let hand = MeshRef {
            vertices: &hands[f],
            faces: hand_faces,
        };
        let object = MeshRef {
            vertices: &objects[f],
            faces: object_faces,
        };
        depth[f] = max_depth(gpu, &hands[f], object)? as f64;
        volume[f] = volume_cm3(gpu, hand, object)? * 1e-6;
    }
    add_penetration(metrics, &depth, &volume, valid)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converts_units_and_masks_invalid_frames() {
        let mut m = SequenceMetrics {
            name: "s".into(),
            num_frames: 3,
            ..Default::default()
        };
        add_penetration(
            &mut m,
            &[0.008, 0.0, 1.0],
            &[2e-5, 0.0, 1.0],
            &[true, true, false],
        )
        .unwrap();
        let means = m.means();
        assert!((means[keys::PEN_DEPTH] - 4.0).abs() < 1e-9, "8 mm and 0 mm");
        assert!(
            (means[keys::PEN_VOLUME] - 10.0).abs() < 1e-9,
            "20 cm3 and 0 cm3"
        );
        assert!(add_penetration(&mut m, &[0.0; 2], &[0.0; 3], &[true; 3]).is_err());
        assert!(add_penetration(&mut m, &[-1.0, 0.0, 0.0], &[0.0; 3], &[true; 3]).is_err());
    }
}
