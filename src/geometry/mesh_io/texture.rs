//! PNG textures: decoding with limits, encoding, and packing several textures into one atlas
//! (a [`Mesh`](crate::geometry::mesh::Mesh) carries a single texture).

use std::path::Path;

use image::ImageEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};

use crate::geometry::mesh::Texture;

/// Why a texture could not be used. The loaders turn these into warnings and fall back to a
/// flat colour: a mesh without its texture is still a correct shape.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TextureError {
    /// The file does not exist.
    #[error("not found")]
    NotFound,
    /// The file exists but is not a decodable PNG (or is too large to decode).
    #[error("cannot decode: {0}")]
    Undecodable(String),
}

/// Decodes a PNG (any bit depth or colour type; alpha is dropped) into an RGB8 [`Texture`],
/// refusing images wider or taller than `max_side` before decoding them.
pub fn load_png(path: &Path, max_side: u32) -> Result<Texture, TextureError> {
    let reader = image::ImageReader::open(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => TextureError::NotFound,
        _ => TextureError::Undecodable(e.to_string()),
    })?;
    let mut reader = reader
        .with_guessed_format()
        .map_err(|e| TextureError::Undecodable(e.to_string()))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(max_side);
    limits.max_image_height = Some(max_side);
    reader.limits(limits);
    let image = reader
        .decode()
        .map_err(|e| TextureError::Undecodable(e.to_string()))?
        .into_rgb8();
    if image.width() == 0 || image.height() == 0 {
        return Err(TextureError::Undecodable("the image has no pixels".into()));
    }
    Ok(Texture {
        width: image.width(),
        height: image.height(),
        rgb: image.into_raw(),
    })
}

/// Encodes a texture as an RGB8 PNG with maximum compression and adaptive filtering. The bytes
/// depend only on the pixels (and the pinned `png` version), so generated data is reproducible.
pub fn encode_png(texture: &Texture) -> Result<Vec<u8>, image::ImageError> {
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Best, FilterType::Adaptive)
        .write_image(
            &texture.rgb,
            texture.width,
            texture.height,
            image::ExtendedColorType::Rgb8,
        )?;
    Ok(out)
}

/// One tile of an atlas: a texture, or a flat colour for parts of a mesh that have none.
pub(super) enum Tile<'a> {
    Image(&'a Texture),
    Flat([u8; 3]),
}

/// Where a tile landed in the atlas: maps its own uv to atlas uv.
#[derive(Debug, Clone, Copy)]
pub(super) struct Placement {
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
    atlas_w: f64,
    atlas_h: f64,
}

impl Placement {
    /// Atlas uv for the tile's own `uv` (wrapped into [0, 1] first: tiles cannot repeat).
    pub(super) fn map(&self, uv: [f32; 2]) -> [f32; 2] {
        let wrap = |t: f32| {
            if (0.0..=1.0).contains(&t) {
                t as f64
            } else {
                (t - t.floor()) as f64
            }
        };
        let (u, v) = (wrap(uv[0]), wrap(uv[1]));
        let x = self.x0 + u * self.w;
        let y = self.y0 + (1.0 - v) * self.h;
        [(x / self.atlas_w) as f32, (1.0 - y / self.atlas_h) as f32]
    }
}

/// Pixels of edge replicated around each tile, so bilinear sampling at a tile's border never
/// reads its neighbour.
const GUTTER: u32 = 2;
/// Side of the square a flat colour occupies.
const FLAT_SIDE: u32 = 4;

/// Packs tiles side by side in one row (meshes with several textures have few, so a row is
/// enough), each surrounded by a [`GUTTER`]. Returns `None` when the row would be wider than
/// `max_side`.
pub(super) fn build_atlas(tiles: &[Tile], max_side: u32) -> Option<(Texture, Vec<Placement>)> {
    let size = |t: &Tile| match t {
        Tile::Image(tex) => (tex.width, tex.height),
        Tile::Flat(_) => (FLAT_SIDE, FLAT_SIDE),
    };
    let width: u64 = tiles.iter().map(|t| (size(t).0 + 2 * GUTTER) as u64).sum();
    let height: u64 = tiles
        .iter()
        .map(|t| (size(t).1 + 2 * GUTTER) as u64)
        .max()?;
    if width > max_side as u64 || height > max_side as u64 {
        return None;
    }
    let (width, height) = (width as u32, height as u32);
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    let mut placements = Vec::with_capacity(tiles.len());
    let mut x_start = 0u32;
    for tile in tiles {
        let (w, h) = size(tile);
        let texel = |x: i64, y: i64| -> [u8; 3] {
            match tile {
                Tile::Image(tex) => {
                    let xc = x.clamp(0, w as i64 - 1) as usize;
                    let yc = y.clamp(0, h as i64 - 1) as usize;
                    let o = (yc * w as usize + xc) * 3;
                    [tex.rgb[o], tex.rgb[o + 1], tex.rgb[o + 2]]
                }
                Tile::Flat(c) => *c,
            }
        };
        for ty in 0..h + 2 * GUTTER {
            for tx in 0..w + 2 * GUTTER {
                let c = texel(tx as i64 - GUTTER as i64, ty as i64 - GUTTER as i64);
                let o = ((ty as usize) * width as usize + (x_start + tx) as usize) * 3;
                rgb[o..o + 3].copy_from_slice(&c);
            }
        }
        placements.push(Placement {
            x0: (x_start + GUTTER) as f64,
            y0: GUTTER as f64,
            w: w as f64,
            h: h as f64,
            atlas_w: width as f64,
            atlas_h: height as f64,
        });
        x_start += w + 2 * GUTTER;
    }
    Some((Texture { width, height, rgb }, placements))
}
