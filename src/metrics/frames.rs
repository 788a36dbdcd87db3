//! Per-frame point sets: the one container every metric reads.

use glam::Vec3;

use crate::error::{Error, Result};

/// A sequence of point sets with the same number of points in every frame, shape `[T, N, 3]`,
/// row-major (frame, point), in metres.
#[derive(Clone, Debug, PartialEq)]
pub struct Frames {
    frames: usize,
    points: usize,
    data: Vec<Vec3>,
}

impl Frames {
    /// Wraps `data` (`frames * points` points, frame-major). `what` names the tensor in errors.
    pub fn new(what: &str, frames: usize, points: usize, data: Vec<Vec3>) -> Result<Self> {
        let expected = frames.checked_mul(points).ok_or_else(|| {
            Error::Invalid(format!(
                "{what}: {frames} frames x {points} points overflows"
            ))
        })?;
        if data.len() != expected {
            return Err(Error::shape(
                what,
                format!("[{frames}, {points}, 3] ({expected} points)"),
                format!("{} points", data.len()),
            ));
        }
        Ok(Self {
            frames,
            points,
            data,
        })
    }

    /// Wraps a flat `[T * N * 3]` float buffer (x, y, z per point).
    pub fn from_flat(what: &str, frames: usize, points: usize, flat: &[f32]) -> Result<Self> {
        if flat.len() % 3 != 0 {
            return Err(Error::shape(
                what,
                format!("[{frames}, {points}, 3]"),
                format!("{} floats (not a multiple of 3)", flat.len()),
            ));
        }
        let data = flat
            .chunks_exact(3)
            .map(|c| Vec3::new(c[0], c[1], c[2]))
            .collect();
        Self::new(what, frames, points, data)
    }

    /// Builds `[frames, points]` by calling `f(frame, point)`.
    pub fn from_fn(frames: usize, points: usize, mut f: impl FnMut(usize, usize) -> Vec3) -> Self {
        let mut data = Vec::with_capacity(frames * points);
        for t in 0..frames {
            for i in 0..points {
                data.push(f(t, i));
            }
        }
        Self {
            frames,
            points,
            data,
        }
    }

    /// Number of frames `T`.
    pub fn num_frames(&self) -> usize {
        self.frames
    }

    /// Number of points per frame `N`.
    pub fn num_points(&self) -> usize {
        self.points
    }

    /// The points of frame `t`, or `None` when `t >= T`.
    pub fn get_frame(&self, t: usize) -> Option<&[Vec3]> {
        (t < self.frames).then(|| &self.data[t * self.points..(t + 1) * self.points])
    }

    /// The points of frame `t`; callers inside the module have checked `t < T`.
    pub(crate) fn frame(&self, t: usize) -> &[Vec3] {
        &self.data[t * self.points..(t + 1) * self.points]
    }

    /// Point `i` of frame `t`; callers inside the module have checked the indices.
    pub(crate) fn at(&self, t: usize, i: usize) -> Vec3 {
        self.data[t * self.points + i]
    }

    /// All points, frame-major.
    pub fn as_slice(&self) -> &[Vec3] {
        &self.data
    }

    /// The same points with `offset[t]` subtracted from every point of frame `t`.
    pub fn relative_to(&self, what: &str, offset: &[Vec3]) -> Result<Frames> {
        check_len(what, offset.len(), self.frames)?;
        let mut data = Vec::with_capacity(self.data.len());
        for (t, o) in offset.iter().enumerate() {
            data.extend(self.frame(t).iter().map(|p| *p - *o));
        }
        Ok(Frames {
            frames: self.frames,
            points: self.points,
            data,
        })
    }
}

/// Checks that a per-frame array has `expected` entries.
pub fn check_len(what: &str, len: usize, expected: usize) -> Result<()> {
    if len != expected {
        return Err(Error::shape(
            what,
            format!("{expected} entries"),
            format!("{len} entries"),
        ));
    }
    Ok(())
}

/// Checks that two point sequences have the same `[T, N]`.
pub fn check_same_shape(what: &str, a: &Frames, b: &Frames) -> Result<()> {
    if a.frames != b.frames || a.points != b.points {
        return Err(Error::shape(
            what,
            format!("[{}, {}, 3] (as the ground truth)", b.frames, b.points),
            format!("[{}, {}, 3]", a.frames, a.points),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_rejects_wrong_count_and_names_tensor() {
        let err = Frames::new("object.v.cam", 2, 3, vec![Vec3::ZERO; 5]).unwrap_err();
        assert!(err.to_string().contains("object.v.cam"), "{err}");
    }

    #[test]
    fn from_flat_and_frame_access() {
        let flat: Vec<f32> = (0..12).map(|x| x as f32).collect();
        let f = Frames::from_flat("x", 2, 2, &flat).unwrap();
        assert_eq!(f.get_frame(1).unwrap()[0], Vec3::new(6.0, 7.0, 8.0));
        assert!(f.get_frame(2).is_none());
        assert!(Frames::from_flat("x", 2, 2, &flat[..11]).is_err());
    }

    #[test]
    fn relative_to_subtracts_per_frame_offset() {
        let f = Frames::from_fn(2, 2, |t, i| Vec3::splat((t * 10 + i) as f32));
        let r = f
            .relative_to("x", &[Vec3::ZERO, Vec3::splat(10.0)])
            .unwrap();
        assert_eq!(r.at(1, 1), Vec3::splat(1.0));
        assert!(f.relative_to("x", &[Vec3::ZERO]).is_err());
    }
}
