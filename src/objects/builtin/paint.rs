//! Procedural texture primitives: deterministic functions of a position on the surface (in
//! metres) and a seed, so that the same seed paints the same bytes.
//!
//! A [`Panel`] paints one region (a box face, a lathe part): a background fill, then layers
//! (patterns, printed text, barcodes, discs, bands) each confined to a rectangle given in
//! fractions of the region.

use super::shapes::Site;
use crate::geometry::mesh::Texture;

/// A colour, 0..255 per channel (kept in f64 until the final rounding).
pub(super) type Rgb = [f64; 3];

/// 64-bit mix of a seed and two lattice coordinates (splitmix64 finaliser): the source of every
/// "random" detail of a texture, so painting has no hidden state.
pub(super) fn hash(seed: u64, a: i64, b: i64) -> u64 {
    let mut x = seed
        ^ (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (b as u64)
            .wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            .rotate_left(31);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// Uniform in [0, 1) from [`hash`].
pub(super) fn unit(seed: u64, a: i64, b: i64) -> f64 {
    (hash(seed, a, b) >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1] with unit lattice spacing.
pub(super) fn noise(seed: u64, x: f64, y: f64) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i64, yf as i64);
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let (fx, fy) = (smooth(x - xf), smooth(y - yf));
    let top = unit(seed, xi, yi) * (1.0 - fx) + unit(seed, xi + 1, yi) * fx;
    let bottom = unit(seed, xi, yi + 1) * (1.0 - fx) + unit(seed, xi + 1, yi + 1) * fx;
    top * (1.0 - fy) + bottom * fy
}

pub(super) fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    let t = t.clamp(0.0, 1.0);
    [0, 1, 2].map(|k| a[k] + (b[k] - a[k]) * t)
}

/// Brightness scaled by `f`.
pub(super) fn shade(c: Rgb, f: f64) -> Rgb {
    c.map(|v| v * f)
}

/// A region's background.
#[derive(Debug, Clone, Copy)]
pub(super) enum Fill {
    Solid(Rgb),
    /// From the first colour at the bottom to the second at the top.
    Vertical(Rgb, Rgb),
    /// From the first colour at the left to the second at the right.
    Horizontal(Rgb, Rgb),
}

/// What a layer paints inside its rectangle (lengths in metres).
#[derive(Debug, Clone, Copy)]
pub(super) enum Ink {
    /// The whole rectangle.
    Solid,
    /// Parallel stripes `period` apart, `duty` of each period inked, at `angle` (rad) from
    /// vertical.
    Stripes { period: f64, duty: f64, angle: f64 },
    /// A checkerboard of `size` squares.
    Checks { size: f64 },
    /// Dots of `radius` on a staggered grid `spacing` apart.
    Dots { spacing: f64, radius: f64 },
    /// Lines of blocky glyph "text", `height` tall, from the rectangle's top left.
    Text { height: f64, seed: u64 },
    /// An EAN-like barcode filling the rectangle.
    Barcode { seed: u64 },
    /// The ellipse inscribed in the rectangle.
    Disc,
}

/// A layer: `ink` in `color` inside `rect` = [x0, y0, x1, y1] (fractions of the region, y up).
#[derive(Debug, Clone, Copy)]
pub(super) struct Layer {
    pub rect: [f64; 4],
    pub ink: Ink,
    pub color: Rgb,
}

/// How one region is painted.
#[derive(Debug, Clone)]
pub(super) struct Panel {
    pub fill: Fill,
    pub layers: Vec<Layer>,
    /// Amplitude of a fine brightness noise (print and material grain), e.g. 0.04.
    pub grain: f64,
    pub grain_seed: u64,
}

impl Panel {
    pub fn new(fill: Fill) -> Self {
        Panel {
            fill,
            layers: Vec::new(),
            grain: 0.03,
            grain_seed: 0,
        }
    }

    pub fn layer(mut self, rect: [f64; 4], ink: Ink, color: Rgb) -> Self {
        self.layers.push(Layer { rect, ink, color });
        self
    }

    pub fn grain(mut self, amount: f64, seed: u64) -> Self {
        self.grain = amount;
        self.grain_seed = seed;
        self
    }

    /// The colour at `local` in a region of `size` (both metres).
    pub fn color(&self, local: [f64; 2], size: [f64; 2]) -> Rgb {
        let fx = if size[0] > 0.0 {
            local[0] / size[0]
        } else {
            0.0
        };
        let fy = if size[1] > 0.0 {
            local[1] / size[1]
        } else {
            0.0
        };
        let mut c = match self.fill {
            Fill::Solid(c) => c,
            Fill::Vertical(a, b) => mix(a, b, fy),
            Fill::Horizontal(a, b) => mix(a, b, fx),
        };
        for layer in &self.layers {
            let [x0, y0, x1, y1] = layer.rect;
            if !(fx >= x0 && fx <= x1 && fy >= y0 && fy <= y1) {
                continue;
            }
            // Layer coordinates, metres: from the rectangle's lower-left corner.
            let (w, h) = ((x1 - x0) * size[0], (y1 - y0) * size[1]);
            let (x, y) = (local[0] - x0 * size[0], local[1] - y0 * size[1]);
            if inked(&layer.ink, x, y, w, h) {
                c = layer.color;
            }
        }
        if self.grain > 0.0 {
            let g = noise(self.grain_seed, local[0] / 0.0015, local[1] / 0.0015) - 0.5;
            c = shade(c, 1.0 + self.grain * g * 2.0);
        }
        c
    }
}

fn inked(ink: &Ink, x: f64, y: f64, w: f64, h: f64) -> bool {
    match *ink {
        Ink::Solid => true,
        Ink::Stripes {
            period,
            duty,
            angle,
        } => {
            let (s, c) = angle.sin_cos();
            ((x * c + y * s) / period).rem_euclid(1.0) < duty
        }
        Ink::Checks { size } => {
            ((x / size).floor() as i64 + (y / size).floor() as i64).rem_euclid(2) == 0
        }
        Ink::Dots { spacing, radius } => {
            let row = (y / spacing).round();
            let shift = if (row as i64).rem_euclid(2) == 1 {
                0.5
            } else {
                0.0
            };
            let col = (x / spacing - shift).round() + shift;
            (x - col * spacing).hypot(y - row * spacing) < radius
        }
        Ink::Text { height, seed } => text_ink(seed, x, h - y, w, h, height),
        Ink::Barcode { seed } => barcode_ink(seed, x, w),
        Ink::Disc => {
            let (dx, dy) = (x / w - 0.5, y / h - 0.5);
            dx * dx + dy * dy < 0.25
        }
    }
}

/// Glyph strokes on a 5 × 7 grid (column range, row range): a glyph is 2 to 4 of them, which
/// reads as capitals (E, H, L, T, П, ...) at a distance, without needing a font.
const STROKES: [([usize; 2], [usize; 2]); 9] = [
    ([0, 1], [0, 7]), // left stem
    ([4, 5], [0, 7]), // right stem
    ([2, 3], [0, 7]), // middle stem
    ([0, 5], [0, 1]), // top bar
    ([0, 5], [3, 4]), // middle bar
    ([0, 5], [6, 7]), // bottom bar
    ([0, 1], [0, 4]), // upper left
    ([4, 5], [3, 7]), // lower right
    ([1, 4], [2, 5]), // centre block
];

/// Bit `row * 5 + col` set where glyph `code` has ink.
fn glyph_bits(code: u64) -> u64 {
    let strokes = 2 + (code % 3) as usize;
    let mut bits = 0u64;
    let mut pick = code / 3;
    for _ in 0..strokes {
        let ([c0, c1], [r0, r1]) = STROKES[(pick % 9) as usize];
        pick /= 9;
        for r in r0..r1 {
            for c in c0..c1 {
                bits |= 1 << (r * 5 + c);
            }
        }
    }
    bits
}

/// Whether blocky text covers (`x`, `y_down`) in a `w` × `h` block (y measured down from the
/// block's top), glyphs `height` tall, lines 1.5 heights apart, words of 2 to 7 letters,
/// ragged right ends: enough structure to look printed and to differ per seed.
pub(super) fn text_ink(seed: u64, x: f64, y_down: f64, w: f64, h: f64, height: f64) -> bool {
    if x < 0.0 || y_down < 0.0 || x >= w || y_down >= h || height <= 0.0 {
        return false;
    }
    let pitch = height * 1.5;
    let line = (y_down / pitch).floor();
    let y_in = y_down - line * pitch;
    if y_in >= height || (line + 1.0) * pitch - (pitch - height) > h {
        return false;
    }
    let advance = height * 6.0 / 7.0;
    let slot = (x / advance).floor();
    let slots = (w / advance).floor();
    let line_i = line as i64;
    // Ragged right: each line ends somewhere in its last third (the first line of a block is
    // its title and may be short).
    let length = (slots * (0.67 + 0.33 * unit(seed, line_i, -1))).floor();
    if slot >= length {
        return false;
    }
    // Word breaks: a space after 2..7 letters, decided per slot.
    let slot_i = slot as i64;
    if unit(seed, line_i, slot_i) < 0.17 && slot > 1.0 {
        return false;
    }
    let col = (((x - slot * advance) / advance) * 6.0).floor() as usize;
    let row = ((y_in / height) * 7.0).floor() as usize;
    if col >= 5 || row >= 7 {
        return false;
    }
    glyph_bits(hash(seed, line_i, slot_i)) & (1 << (row * 5 + col)) != 0
}

/// An EAN-13-like barcode across a block `w` wide: 95 modules with guard bars at both ends
/// and the middle, the rest from the seed.
pub(super) fn barcode_ink(seed: u64, x: f64, w: f64) -> bool {
    if x < 0.0 || x >= w {
        return false;
    }
    let module = ((x / w) * 95.0).floor() as i64;
    match module {
        0..=2 | 92..=94 => module % 2 == 0,
        45..=49 => module % 2 == 1,
        _ => hash(seed, module, 7) & 1 == 1,
    }
}

/// Renders a texture by painting every texel at the surface point its centre maps to.
pub(super) fn render(
    side: u32,
    site_of: impl Fn(f64, f64) -> Site,
    paint: impl Fn(&Site) -> Rgb,
) -> Texture {
    let mut rgb = Vec::with_capacity(side as usize * side as usize * 3);
    for py in 0..side {
        for px in 0..side {
            let u = (px as f64 + 0.5) / side as f64;
            let v = 1.0 - (py as f64 + 0.5) / side as f64;
            let c = paint(&site_of(u, v));
            rgb.extend(c.map(|x| x.round().clamp(0.0, 255.0) as u8));
        }
    }
    Texture {
        width: side,
        height: side,
        rgb,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash_and_noise_are_deterministic_and_spread() {
        assert_eq!(hash(1, 2, 3), hash(1, 2, 3));
        assert_ne!(hash(1, 2, 3), hash(2, 2, 3));
        assert_ne!(hash(1, 2, 3), hash(1, 3, 2));
        let mean: f64 = (0..10_000).map(|i| unit(9, i, 0)).sum::<f64>() / 10_000.0;
        assert!((mean - 0.5).abs() < 0.01, "{mean}");
        for i in 0..100 {
            let v = noise(4, i as f64 * 0.37, i as f64 * 0.11);
            assert!((0.0..=1.0).contains(&v));
        }
        // Continuous: tiny steps change it little.
        assert!((noise(4, 3.2, 1.1) - noise(4, 3.2001, 1.1)).abs() < 1e-3);
    }

    #[test]
    fn text_looks_like_lines_of_glyphs_and_depends_on_the_seed() {
        let (w, h, height) = (0.06, 0.02, 0.003);
        let grid = |seed| -> Vec<bool> {
            (0..120)
                .flat_map(|j| (0..360).map(move |i| (i, j)))
                .map(|(i, j)| {
                    text_ink(
                        seed,
                        i as f64 * w / 360.0,
                        j as f64 * h / 120.0,
                        w,
                        h,
                        height,
                    )
                })
                .collect()
        };
        let a = grid(1);
        let ink = a.iter().filter(|&&b| b).count() as f64 / a.len() as f64;
        assert!((0.1..0.5).contains(&ink), "ink fraction {ink}");
        // Gaps between lines: the rows just below each line's glyphs are empty.
        let row_empty = |j: usize| (0..360).all(|i| !a[j * 360 + i]);
        let gap_row = ((height * 1.25) / h * 120.0) as usize;
        assert!(row_empty(gap_row));
        let b = grid(2);
        let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count() as f64 / a.len() as f64;
        assert!(differ > 0.1, "{differ}");
    }

    #[test]
    fn barcode_has_guards_and_panel_layers_stack() {
        let w = 0.095;
        assert!(barcode_ink(3, 0.0, w) && !barcode_ink(3, 0.0015, w) && barcode_ink(3, 0.0025, w));
        let panel = Panel::new(Fill::Solid([255.0, 255.0, 255.0]))
            .layer([0.0, 0.0, 0.5, 1.0], Ink::Solid, [255.0, 0.0, 0.0])
            .layer([0.25, 0.0, 0.5, 1.0], Ink::Solid, [0.0, 0.0, 255.0])
            .grain(0.0, 0);
        let size = [0.1, 0.1];
        assert_eq!(panel.color([0.01, 0.05], size), [255.0, 0.0, 0.0]);
        assert_eq!(panel.color([0.03, 0.05], size), [0.0, 0.0, 255.0]);
        assert_eq!(panel.color([0.08, 0.05], size), [255.0, 255.0, 255.0]);
    }
}
