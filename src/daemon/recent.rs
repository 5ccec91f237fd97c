//! The estimates a pick may use without estimating again: the last few, each with the frame
//! it was made from (the pick's occupancy comes from it) and the scene generation it saw
//! (anything that may have moved an object since makes it stale).

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::camera::RgbdFrame;
use crate::record::EstimateRecord;

/// Estimates kept: a client naming an estimate by id names one of the last few.
pub const KEPT: usize = 8;

/// One estimate as a pick uses it.
#[derive(Debug)]
pub struct RecentEstimate {
    /// What was estimated (world poses, scores).
    pub record: EstimateRecord,
    /// The frame it was made from.
    pub frame: Arc<RgbdFrame>,
    /// When its frame was captured.
    pub captured: Instant,
    /// The scene generation when its frame was captured (see [`super::Shared::scene_changed`]).
    pub generation: u64,
}

impl RecentEstimate {
    /// Whether it still describes the scene: younger than `max_age`, and nothing has moved
    /// since (the generation is still `now`).
    pub fn is_current(&self, max_age: Duration, generation: u64) -> bool {
        self.generation == generation && self.captured.elapsed() <= max_age
    }
}

/// The last [`KEPT`] estimates, newest last.
#[derive(Debug, Default)]
pub struct RecentEstimates {
    kept: VecDeque<Arc<RecentEstimate>>,
}

impl RecentEstimates {
    /// Keeps `estimate`, forgetting the oldest past [`KEPT`].
    pub fn push(&mut self, estimate: RecentEstimate) -> Arc<RecentEstimate> {
        let estimate = Arc::new(estimate);
        if self.kept.len() == KEPT {
            self.kept.pop_front();
        }
        self.kept.push_back(estimate.clone());
        estimate
    }

    /// The newest.
    pub fn latest(&self) -> Option<Arc<RecentEstimate>> {
        self.kept.back().cloned()
    }

    /// The one with id `estimate_id`, if still kept.
    pub fn find(&self, estimate_id: u64) -> Option<Arc<RecentEstimate>> {
        self.kept
            .iter()
            .find(|e| e.record.estimate_id == estimate_id)
            .cloned()
    }

    /// Newest first.
    pub fn newest_first(&self) -> impl Iterator<Item = &Arc<RecentEstimate>> {
        self.kept.iter().rev()
    }
}
