//! The calibration target as the simulated world holds it: a flat board textured with the
//! AprilGrid's print, lying on the resting surface, so that every step of a calibration runs
//! against a known truth.

use nalgebra::{Isometry3, Translation3};

use crate::calib::tags::{TAG_BLACK_CELLS, Tag36h11};
use crate::calib::target::AprilGrid;
use crate::geometry::mesh::{Mesh, Texture};

/// Texels per code cell of the board's texture: the default board's 4 mm cells span 8 pixels
/// at 0.3 m, so 10 texels keep the texture at least as sharp as the image.
const TEXELS_PER_CELL: f64 = 10.0;
/// The print's black and white as albedo (a matte laser print is neither 0 nor 1).
const INK: u8 = 20;
const PAPER: u8 = 220;
/// How far the board's face is above the surface it lies on: a board on foam-core.
pub const BOARD_THICKNESS: f64 = 0.003;

/// The board's mesh in the target frame: one textured quad at z = 0 facing +z, its extent
/// exactly the texture's (so a texel is where the print puts it).
pub fn board_mesh(grid: &AprilGrid) -> Mesh {
    let family = Tag36h11::new();
    let pixels_per_m = TEXELS_PER_CELL * TAG_BLACK_CELLS as f64 / grid.tag_size;
    let (width, height, grey) = grid.raster(&family, pixels_per_m);
    let (lo, _) = grid.bounds();
    let hi = [
        lo[0] + width as f64 / pixels_per_m,
        lo[1] + height as f64 / pixels_per_m,
    ];
    let rgb = grey
        .iter()
        .flat_map(|&g| [if g < 128 { INK } else { PAPER }; 3])
        .collect();
    let corner = |x: f64, y: f64| [x as f32, y as f32, 0.0];
    Mesh {
        positions: vec![
            corner(lo[0], lo[1]),
            corner(hi[0], lo[1]),
            corner(hi[0], hi[1]),
            corner(lo[0], hi[1]),
        ],
        normals: vec![[0.0, 0.0, 1.0]; 4],
        uvs: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
        colors: None,
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        texture: Some(Texture {
            width: width as u32,
            height: height as u32,
            rgb,
        }),
        base_color: [PAPER; 3],
    }
}

/// `T_world_target` of a board lying face up on the surface at `T_world_surface`, its centre
/// at the surface's centre turned by `yaw` (rad) about the surface normal.
pub fn board_on_surface(grid: &AprilGrid, surface: &Isometry3<f64>, yaw: f64) -> Isometry3<f64> {
    let centre = grid.centre();
    surface
        * Isometry3::new(
            nalgebra::Vector3::new(0.0, 0.0, BOARD_THICKNESS),
            nalgebra::Vector3::z() * yaw,
        )
        * Translation3::new(-centre.x, -centre.y, 0.0)
}
