//! Wall-clock seconds of each stage of an image's estimate, and their mean and 95th
//! percentile over many images: what `estimate --json`, `bench estimate`, the daemon's
//! published estimates, its status and its recordings report, so that a slow cell says which
//! stage is slow.

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

/// Seconds spent in each stage of one image's estimate (wall clock; stages run one after
/// another, each using every core it can).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes {
    /// The detector (filled by whoever ran it; the pipeline starts from detections).
    pub detect: f64,
    /// The resting surface (plane fits or the calibration).
    pub surface: f64,
    /// One segment per detection.
    pub segments: f64,
    /// Pose hypotheses (Super4PCS and clustering, the peeled second matches; for `single`,
    /// the matching and ICP).
    pub hypotheses: f64,
    /// The scene search, without its polish.
    pub search: f64,
    /// The polish of each tree's best scene.
    pub polish: f64,
}

impl StageTimes {
    /// Stage names, in pipeline order, as outputs spell them.
    pub const NAMES: [&'static str; 6] = [
        "detect",
        "surface",
        "segments",
        "hypotheses",
        "search",
        "polish",
    ];

    /// The stages' seconds in [`StageTimes::NAMES`] order.
    pub fn values(&self) -> [f64; 6] {
        [
            self.detect,
            self.surface,
            self.segments,
            self.hypotheses,
            self.search,
            self.polish,
        ]
    }

    /// `(name, seconds)` of each stage, in pipeline order.
    pub fn named(&self) -> impl Iterator<Item = (&'static str, f64)> {
        Self::NAMES.into_iter().zip(self.values())
    }

    /// Seconds over all stages.
    pub fn total(&self) -> f64 {
        self.values().iter().sum()
    }

    /// `{"detect": s, …}`.
    pub fn to_json(&self) -> Value {
        Value::Object(
            Self::NAMES
                .iter()
                .zip(self.values())
                .map(|(name, v)| (name.to_string(), json!(v)))
                .collect(),
        )
    }
}

/// Stage times of many images, for their mean and 95th percentile.
#[derive(Debug, Clone, Default)]
pub struct StageSummary {
    images: Vec<StageTimes>,
}

impl StageSummary {
    /// Adds one image's times.
    pub fn add(&mut self, times: StageTimes) {
        self.images.push(times);
    }

    /// `{"detect": {"mean": s, "p95": s}, …, "total": {…}}` (zeros without images).
    pub fn to_json(&self) -> Value {
        let column = |f: &dyn Fn(&StageTimes) -> f64| {
            let values: Vec<f64> = self.images.iter().map(f).collect();
            json!({"mean": mean(&values), "p95": percentile(&values, 0.95)})
        };
        let mut out = serde_json::Map::new();
        for (k, name) in StageTimes::NAMES.iter().enumerate() {
            out.insert(name.to_string(), column(&|t| t.values()[k]));
        }
        out.insert("total".into(), column(&|t| t.total()));
        Value::Object(out)
    }
}

/// The mean; 0 without values.
pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

/// The `q`-quantile by the nearest-rank rule (the smallest value with at least `q` of the
/// values at or below it); 0 without values.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = (q * sorted.len() as f64).ceil().max(1.0) as usize;
    sorted[rank.min(sorted.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.95), 19.0);
        assert_eq!(percentile(&v, 0.5), 10.0);
        assert_eq!(percentile(&v, 1.0), 20.0);
        assert_eq!(percentile(&[3.0], 0.95), 3.0);
        assert_eq!(percentile(&[], 0.95), 0.0);
    }

    #[test]
    fn the_summary_has_every_stage_and_the_total() {
        let mut s = StageSummary::default();
        for k in 0..4 {
            s.add(StageTimes {
                hypotheses: f64::from(k),
                search: 1.0,
                ..StageTimes::default()
            });
        }
        let j = s.to_json();
        assert_eq!(j["hypotheses"]["mean"], 1.5);
        assert_eq!(j["hypotheses"]["p95"], 3.0);
        assert_eq!(j["search"]["mean"], 1.0);
        assert_eq!(j["total"]["p95"], 4.0);
        assert_eq!(j["detect"]["mean"], 0.0);
    }
}
