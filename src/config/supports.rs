//! What the objects of a cell rest on and hit, from its description: the resting surface
//! (table, bin or shelf) and the static obstacles, as [`Support`]s.

use super::{CellConfig, SurfaceKind};
use crate::geometry::Support;

impl CellConfig {
    /// Everything objects of a cell file can rest on or hit: the resting surface and the static
    /// obstacles .
    pub fn supports(&self) -> Vec<Support> {
        std::iter::once(self.surface_support())
            .chain(self.obstacles.iter().map(|o| Support::Block {
                pose: o.pose(),
                size: o.size,
            }))
            .collect()
    }

    /// The configured resting surface as boxes of a support.
    pub fn surface_support(&self) -> Support {
        let s = &self.surface;
        let (pose, [x, y], wall) = (self.surface_pose, s.extent, s.thickness);
        let height = s.wall_height.unwrap_or(0.0);
        match s.kind {
            SurfaceKind::Table => Support::Table {
                pose,
                extent: s.extent,
                thickness: wall,
            },
            SurfaceKind::Bin => Support::Bin {
                pose,
                inner: [x, y, height],
                wall,
            },
            SurfaceKind::Shelf => Support::Shelf {
                pose,
                inner: [x, y, height],
                wall,
            },
        }
    }
}
