//! Named presets of the whole estimate: what the matcher and the pipeline do, chosen once so
//! that the daemon, replay and `physcell estimate` agree on what "the default" is.

use std::time::Duration;

use super::pipeline::{EstimateOptions, Method};
use crate::config::CellConfig;
use crate::pose::super4pcs::Super4pcsOptions;
use crate::pose::surface::{CalibratedSurface, SurfaceMode};

/// The matcher's base count of the deterministic preset.
pub const DETERMINISTIC_BASES: usize = 200;

/// The smallest LCP a candidate needs in the deterministic preset.
pub const DETERMINISTIC_MIN_LCP: f64 = 0.25;

/// Everything an estimate is configured by.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The matcher of every object's model (δ is rescaled per object).
    pub matcher: Super4pcsOptions,
    /// The pipeline.
    pub estimate: EstimateOptions,
}

impl Settings {
    /// The deterministic preset: a fixed amount of matching and search work (no wall-clock
    /// budget anywhere), so that the same frame and seed give the same poses on every
    /// machine and on replay. `expansions` per dependency tree, the search seeded by `seed`.
    pub fn deterministic(
        surface: SurfaceMode,
        method: Method,
        expansions: usize,
        seed: u64,
    ) -> Self {
        let mut estimate = EstimateOptions {
            method,
            surface,
            ..EstimateOptions::default()
        };
        estimate.search.max_expansions = Some(expansions);
        estimate.search.seed = seed;
        Settings {
            matcher: Super4pcsOptions {
                time_budget: None,
                max_bases: Some(DETERMINISTIC_BASES),
                min_lcp: DETERMINISTIC_MIN_LCP,
                ..Super4pcsOptions::default()
            },
            estimate,
        }
    }

    /// The deterministic preset on a cell: the resting surface and its colliders from the
    /// cell's calibration (`config`), not from the depth.
    pub fn for_cell(config: &CellConfig, method: Method, expansions: usize, seed: u64) -> Self {
        let colliders = config.supports().iter().flat_map(|s| s.boxes()).collect();
        let surface = SurfaceMode::Calibrated(CalibratedSurface {
            surface_pose: config.surface_pose,
            colliders,
        });
        Self::deterministic(surface, method, expansions, seed)
    }

    /// The anytime mode of this preset: each estimate returns the best scene found within
    /// `budget` of the frame's arrival (see [`EstimateOptions::budget`]).
    pub fn anytime(mut self, budget: Duration) -> Self {
        self.estimate.budget = Some(budget);
        self
    }
}
