//! Overlay images: the estimated models drawn over the colour image, one tint per instance with
//! a solid outline, so that a person can see at a glance which estimates are off and how.

use std::path::Path;

use crate::camera::RgbdFrame;

use crate::dataset::bop::{BopError, encode_png_u8, write_atomic};
use crate::render::{Instance, RenderError, Renderer};

/// Instance colours, cycled: distinct hues that stay visible on grey and brown clutter (also
/// the class colours of [`crate::eval::draw_detections`]).
pub(crate) const PALETTE: [[u8; 3]; 8] = [
    [230, 25, 75],
    [60, 180, 75],
    [255, 225, 25],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
];

/// How much of the tint replaces the image inside a silhouette.
const TINT: u16 = 128;

/// The frame's colour image with `instances` drawn over it (their ids are replaced by their
/// position in the slice, so any ids may be passed): each silhouette tinted half-way to its
/// palette colour, its outline (pixels next to another id) in the full colour. Returns RGB8,
/// row-major.
///
/// # Errors
/// An instance cannot be rendered (bad pose or mesh).
pub fn draw_overlay(
    renderer: &mut Renderer,
    frame: &RgbdFrame,
    instances: &[Instance<'_>],
) -> Result<Vec<u8>, RenderError> {
    let k = frame.intrinsics;
    // Id 0 is background; ids past u16 are not drawn (no image shows 65535 estimates).
    let numbered: Vec<Instance<'_>> = instances
        .iter()
        .zip(1..=u16::MAX)
        .map(|(inst, id)| Instance { id, ..*inst })
        .collect();
    renderer.render_depth(&k, &numbered, None)?;
    let ids = renderer.ids();
    let (w, h) = (k.width as usize, k.height as usize);
    let mut out = frame.rgb.clone();
    for y in 0..h {
        for x in 0..w {
            let id = ids[y * w + x];
            if id == 0 {
                continue;
            }
            let colour = PALETTE[(id as usize - 1) % PALETTE.len()];
            let differs = |nx: usize, ny: usize| ids[ny * w + nx] != id;
            let edge = x == 0
                || y == 0
                || x + 1 == w
                || y + 1 == h
                || differs(x - 1, y)
                || differs(x + 1, y)
                || differs(x, y - 1)
                || differs(x, y + 1);
            let px = &mut out[(y * w + x) * 3..(y * w + x) * 3 + 3];
            for (c, &tint) in px.iter_mut().zip(&colour) {
                *c = if edge {
                    tint
                } else {
                    ((u16::from(*c) * (256 - TINT) + u16::from(tint) * TINT) >> 8) as u8
                };
            }
        }
    }
    Ok(out)
}

/// Writes an overlay as a PNG, atomically.
///
/// # Errors
/// The file cannot be written.
pub fn write_overlay(path: &Path, frame: &RgbdFrame, rgb: &[u8]) -> Result<(), BopError> {
    let k = &frame.intrinsics;
    write_atomic(path, &encode_png_u8(k.width, k.height, 3, rgb))
}
