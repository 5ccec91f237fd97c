//! Training-time augmentation of a stored sample, drawn from a seeded generator: a random
//! crop (scale 0.8–1 of the stored view, reduced to the network's input), colour gain and
//! offset per channel, and depth noise with dropped returns — the variation between
//! rendered training images and a real sensor that the network should not depend on.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::data::Sample;
use crate::detect::contract::Normalization;
use crate::detect::segmenter::{ReducedImage, labels_at, normalized_tensor, reduce_image};

/// Augmentation strengths.
#[derive(Debug, Clone, PartialEq)]
pub struct Augmentation {
    /// Smallest crop, as a fraction of the stored view's side.
    pub min_crop: f64,
    /// Colour gain range `1 ± gain`.
    pub colour_gain: f32,
    /// Colour offset range `± offset` (in [0, 1] units).
    pub colour_offset: f32,
    /// Depth noise standard deviation, mm.
    pub depth_noise_mm: f32,
    /// Fraction of depth returns dropped.
    pub depth_dropout: f64,
}

impl Default for Augmentation {
    fn default() -> Self {
        Self {
            min_crop: 0.8,
            colour_gain: 0.2,
            colour_offset: 0.08,
            depth_noise_mm: 3.0,
            depth_dropout: 0.02,
        }
    }
}

impl Augmentation {
    /// No augmentation: the whole stored view reduced to the input.
    pub fn none() -> Self {
        Self {
            min_crop: 1.0,
            colour_gain: 0.0,
            colour_offset: 0.0,
            depth_noise_mm: 0.0,
            depth_dropout: 0.0,
        }
    }
}

/// The network input (`[4, height, width]`) and target (`height × width` class indices) of
/// one augmented draw of `sample`.
pub fn augmented(
    sample: &Sample,
    (width, height): (usize, usize),
    norm: &Normalization,
    aug: &Augmentation,
    rng: &mut ChaCha8Rng,
) -> (Vec<f32>, Vec<u8>) {
    let image = &sample.image;
    let scale = if aug.min_crop < 1.0 {
        rng.random_range(aug.min_crop..=1.0)
    } else {
        1.0
    };
    let cw =
        ((image.width as f64 * scale).round() as usize).clamp(width.min(image.width), image.width);
    let ch = ((image.height as f64 * scale).round() as usize)
        .clamp(height.min(image.height), image.height);
    let x0 = rng.random_range(0..=image.width - cw);
    let y0 = rng.random_range(0..=image.height - ch);
    let mut crop = ReducedImage {
        width: cw,
        height: ch,
        rgb: Vec::with_capacity(3 * cw * ch),
        depth_mm: Vec::with_capacity(cw * ch),
    };
    let mut labels = Vec::with_capacity(cw * ch);
    for y in y0..y0 + ch {
        let row = y * image.width + x0;
        crop.rgb
            .extend_from_slice(&image.rgb[3 * row..3 * (row + cw)]);
        crop.depth_mm
            .extend_from_slice(&image.depth_mm[row..row + cw]);
        labels.extend_from_slice(&sample.labels[row..row + cw]);
    }
    let mut reduced = reduce_image(&crop.rgb, &crop.depth_mm, 1.0, (cw, ch), (width, height));
    let target = labels_at(&labels, cw, ch, width, height);
    for c in 0..3 {
        let gain = 1.0 + aug.colour_gain * rng.random_range(-1.0f32..=1.0);
        let offset = 255.0 * aug.colour_offset * rng.random_range(-1.0f32..=1.0);
        for v in reduced.rgb.iter_mut().skip(c).step_by(3) {
            *v = (f32::from(*v) * gain + offset).round().clamp(0.0, 255.0) as u8;
        }
    }
    let mut input = normalized_tensor(&reduced, norm);
    let plane = width * height;
    if aug.depth_noise_mm > 0.0 || aug.depth_dropout > 0.0 {
        let noise = aug.depth_noise_mm / 1000.0 / norm.depth_std_m;
        for (v, &d) in input[3 * plane..].iter_mut().zip(&reduced.depth_mm) {
            if d == 0 {
                continue;
            }
            if rng.random_bool(aug.depth_dropout) {
                *v = 0.0;
            } else {
                // Sum of uniforms: a cheap, bounded near-Gaussian with unit variance.
                let g: f32 = (0..3).map(|_| rng.random_range(-1.0f32..=1.0)).sum();
                *v += noise * g;
            }
        }
    }
    (input, target)
}
