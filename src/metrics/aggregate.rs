//! ARCTIC-style aggregation: every sequence yields one series per metric (per frame, or per
//! MDev window); the series of all sequences are concatenated and NaN-meaned
//! (`scripts_method/evaluate_metrics.py`: `cat_dl(ld2dl(...))` then `np.nanmean`). A sequence
//! therefore weighs as many frames (windows) as it has valid ones, not one.

use std::collections::BTreeMap;

use serde::Serialize;

/// Metric keys, named as ARCTIC names them where ARCTIC has the metric. Values are in the
/// units shown (the report units).
pub mod keys {
    /// Contact deviation, both hands, mm.
    pub const CDEV: &str = "cdev/ho";
    /// MRRPE right wrist -> left wrist, mm.
    pub const MRRPE_RL: &str = "mrrpe/r/l";
    /// MRRPE right wrist -> object root, mm.
    pub const MRRPE_RO: &str = "mrrpe/r/o";
    /// MRRPE left wrist -> object root, mm (not in ARCTIC; for one-hand left sequences).
    pub const MRRPE_LO: &str = "mrrpe/l/o";
    /// Motion deviation, one value per window of either hand, mm.
    pub const MDEV: &str = "mdev/h";
    /// Hand acceleration error, m/s².
    pub const ACC_H: &str = "acc/h";
    /// Object acceleration error, m/s².
    pub const ACC_O: &str = "acc/o";
    /// Root-aligned MPJPE, both hands, mm.
    pub const MPJPE: &str = "mpjpe/ra/h";
    /// Articulation error, degrees.
    pub const AAE: &str = "aae";
    /// Success rate at 5 % of the diameter, %.
    pub const SR_05: &str = "success_rate/0.05";
    /// Success rate at 10 % of the diameter, %.
    pub const SR_10: &str = "success_rate/0.10";
    /// Classification accuracy, %.
    pub const CLS: &str = "cls";
    /// Mean object vertex error without alignment ("Pose L2 error"), mm.
    pub const POSE_L2: &str = "pose_l2/o";
    /// Per-frame maximum penetration depth, mm (from precomputed values; see `penetration`).
    pub const PEN_DEPTH: &str = "pen/depth";
    /// Per-frame penetration volume, cm³ (from precomputed values; see `penetration`).
    pub const PEN_VOLUME: &str = "pen/volume";
    /// Suffix of the symmetry-aware protocol's series (EPIC-Contact): the symmetric variant
    /// for a sequence evaluated as symmetric, the standard one otherwise.
    pub const SYMMETRY_AWARE_SUFFIX: &str = "/symaware";
}

/// NaN-mean: the mean of the non-NaN values, NaN when there are none.
pub fn nanmean(values: &[f64]) -> f64 {
    let (sum, n) = values
        .iter()
        .filter(|v| !v.is_nan())
        .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Element-wise NaN-mean of two equally long series (ARCTIC's mean over the two hands).
/// Series of different lengths are a caller error: the shorter length is used.
pub fn nanmean_pairwise(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| nanmean(&[*x, *y])).collect()
}

/// Every metric series of one sequence, in report units (see [`keys`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SequenceMetrics {
    /// The sequence's name, for reports.
    pub name: String,
    /// Frames T of the sequence.
    pub num_frames: usize,
    /// Whether the symmetry-aware variants were used for the `…/symaware` series.
    pub symmetric: bool,
    /// Key -> per-frame series (`[T]`), or per-window series for MDev.
    pub series: BTreeMap<String, Vec<f64>>,
}

impl SequenceMetrics {
    /// The NaN-mean of each series of this sequence alone.
    pub fn means(&self) -> BTreeMap<String, f64> {
        self.series
            .iter()
            .map(|(k, v)| (k.clone(), nanmean(v)))
            .collect()
    }

    /// Inserts (or replaces) a series scaled by `scale` (e.g. 1000 for metres -> mm).
    pub fn insert_scaled(&mut self, key: &str, values: &[f64], scale: f64) {
        self.series
            .insert(key.to_string(), values.iter().map(|v| v * scale).collect());
    }
}

/// Collects sequences and aggregates them as ARCTIC does.
#[derive(Clone, Debug, Default)]
pub struct Aggregator {
    series: BTreeMap<String, Vec<f64>>,
    sequences: usize,
    frames: usize,
}

impl Aggregator {
    /// An empty aggregator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends a sequence's series.
    pub fn add(&mut self, m: &SequenceMetrics) {
        for (k, v) in &m.series {
            self.series
                .entry(k.clone())
                .or_default()
                .extend_from_slice(v);
        }
        self.sequences += 1;
        self.frames += m.num_frames;
    }

    /// Number of sequences added.
    pub fn num_sequences(&self) -> usize {
        self.sequences
    }

    /// Number of frames added.
    pub fn num_frames(&self) -> usize {
        self.frames
    }

    /// Key -> NaN-mean over the concatenation of every sequence's series.
    pub fn finish(&self) -> BTreeMap<String, f64> {
        self.series
            .iter()
            .map(|(k, v)| (k.clone(), nanmean(v)))
            .collect()
    }

    /// Key -> how many non-NaN values entered the mean (frames, or windows for MDev).
    pub fn counts(&self) -> BTreeMap<String, usize> {
        self.series
            .iter()
            .map(|(k, v)| (k.clone(), v.iter().filter(|x| !x.is_nan()).count()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nanmean_skips_nan_and_is_nan_when_empty() {
        assert_eq!(nanmean(&[1.0, f64::NAN, 3.0]), 2.0);
        assert!(nanmean(&[f64::NAN, f64::NAN]).is_nan());
        assert!(nanmean(&[]).is_nan());
        let hands = nanmean_pairwise(&[1.0, f64::NAN, f64::NAN], &[3.0, 5.0, f64::NAN]);
        assert_eq!(&hands[..2], &[2.0, 5.0], "an absent hand leaves the other");
        assert!(hands[2].is_nan());
    }

    #[test]
    fn aggregation_weighs_frames_not_sequences() {
        let mut a = SequenceMetrics {
            name: "a".into(),
            num_frames: 1,
            ..Default::default()
        };
        a.insert_scaled("x", &[0.010], 1000.0);
        let mut b = SequenceMetrics {
            name: "b".into(),
            num_frames: 4,
            ..Default::default()
        };
        b.insert_scaled("x", &[0.0, 0.0, 0.0, f64::NAN], 1000.0);
        b.insert_scaled("only_b", &[f64::NAN], 1.0);
        let mut agg = Aggregator::new();
        agg.add(&a);
        agg.add(&b);
        let out = agg.finish();
        assert!(
            (out["x"] - 2.5).abs() < 1e-12,
            "10 mm once and 0 three times: 2.5, not 5"
        );
        assert!(out["only_b"].is_nan());
        assert_eq!(agg.counts()["x"], 4);
        assert_eq!((agg.num_sequences(), agg.num_frames()), (2, 5));
        assert!((a.means()["x"] - 10.0).abs() < 1e-12);
    }
}
