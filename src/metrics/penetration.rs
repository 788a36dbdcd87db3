//! Hook for the hand-object penetration metrics (supplementary, "Hand-object penetration
//! values", following Jiang et al. 2021): per-frame maximum penetration depth and penetration
//! volume.
//!
//! **The computation itself is pending**: it will come from the GPU kernels of the rendering
//! work (signed distances / voxelisation of the hand inside the object). This module only
//! takes the per-frame values those kernels produce and turns them into series that aggregate
//! like every other metric (NaN-mean over the valid frames of all sequences).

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
