//! What objects rest on and hit: a table, a bin, a shelf compartment or a plain box, as the
//! boxes they are made of. The cell file describes them ([`crate::config::CellConfig::supports`]);
//! the collision model, the physics and the renderer build on the same boxes.

use std::sync::Arc;

use nalgebra::Isometry3;

use super::Mesh;
use super::primitives::box_mesh;

/// A fixed support: a table top, a bin or a shelf, as boxes in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Support {
    /// A slab whose top face is the surface frame's z = 0 plane.
    Table {
        /// `T_world_surface` (top-centre, z up).
        pose: Isometry3<f64>,
        /// Extent along the surface x and y, m.
        extent: [f64; 2],
        /// Slab thickness, m.
        thickness: f64,
    },
    /// An open-top box: floor at the frame's z = 0, walls around the inner extent.
    Bin {
        /// `T_world_bin` (floor centre, z up).
        pose: Isometry3<f64>,
        /// Inner size x, y, z (wall height), m.
        inner: [f64; 3],
        /// Wall and floor thickness, m.
        wall: f64,
    },
    /// A plain box (the table under the resting area, a wall), centred at `pose`.
    Block {
        /// `T_world_box` (centre).
        pose: Isometry3<f64>,
        /// Full size, m.
        size: [f64; 3],
    },
    /// A shelf compartment: floor at z = 0, back wall at +x, side walls, a top; open at −x.
    Shelf {
        /// `T_world_shelf` (floor centre, z up, opening towards −x).
        pose: Isometry3<f64>,
        /// Inner size x (depth), y (width), z (height), m.
        inner: [f64; 3],
        /// Board thickness, m.
        wall: f64,
    },
}

impl Support {
    /// The boxes this support is made of: (centre pose in world, full size).
    pub fn boxes(&self) -> Vec<(Isometry3<f64>, [f64; 3])> {
        let at =
            |pose: &Isometry3<f64>, x: f64, y: f64, z: f64| pose * Isometry3::translation(x, y, z);
        match self {
            Support::Table {
                pose,
                extent,
                thickness,
            } => {
                vec![(
                    at(pose, 0.0, 0.0, -thickness / 2.0),
                    [extent[0], extent[1], *thickness],
                )]
            }
            Support::Block { pose, size } => vec![(*pose, *size)],
            Support::Bin {
                pose,
                inner: [x, y, z],
                wall: w,
            } => vec![
                (at(pose, 0.0, 0.0, -w / 2.0), [x + 2.0 * w, y + 2.0 * w, *w]),
                (at(pose, (x + w) / 2.0, 0.0, z / 2.0), [*w, y + 2.0 * w, *z]),
                (
                    at(pose, -(x + w) / 2.0, 0.0, z / 2.0),
                    [*w, y + 2.0 * w, *z],
                ),
                (at(pose, 0.0, (y + w) / 2.0, z / 2.0), [*x, *w, *z]),
                (at(pose, 0.0, -(y + w) / 2.0, z / 2.0), [*x, *w, *z]),
            ],
            Support::Shelf {
                pose,
                inner: [x, y, z],
                wall: w,
            } => vec![
                (at(pose, 0.0, 0.0, -w / 2.0), [x + w, y + 2.0 * w, *w]),
                (at(pose, (x + w) / 2.0, 0.0, z / 2.0), [*w, y + 2.0 * w, *z]),
                (at(pose, 0.0, (y + w) / 2.0, z / 2.0), [x + w, *w, *z]),
                (at(pose, 0.0, -(y + w) / 2.0, z / 2.0), [x + w, *w, *z]),
                (at(pose, 0.0, 0.0, z + w / 2.0), [x + w, y + 2.0 * w, *w]),
            ],
        }
    }
}

/// Light wood.
const SUPPORT_COLOR: [u8; 3] = [196, 168, 128];

/// The boxes of `supports` as meshes at `T_world_box`: what the simulated camera renders and
/// what hides objects in rendered labels.
pub fn support_meshes(supports: &[Support]) -> Vec<(Arc<Mesh>, Isometry3<f64>)> {
    supports
        .iter()
        .flat_map(Support::boxes)
        .map(|(pose, size)| (Arc::new(box_mesh(size, SUPPORT_COLOR)), pose))
        .collect()
}
