//! The built-in segmenter's input and output ([`SEGMENTER_CONTRACT`]): frames are reduced
//! to the model's input size by area averaging and scaled by the model's
//! [`Normalization`]; per-pixel logits become instances by connected components per class.
//! The trainer uses the same input function, so that training and inference see the same
//! tensors.
//!
//! [`SEGMENTER_CONTRACT`]: super::contract::SEGMENTER_CONTRACT

use super::DetectedInstance;
use super::contract::{Classes, Normalization};
use crate::detect::Detection;

/// Source pixels `[start, end)` along one axis of size `source` that output pixel `i` of
/// `target` covers (at least one pixel).
fn source_span(i: usize, target: usize, source: usize) -> (usize, usize) {
    let start = i * source / target;
    let end = ((i + 1) * source / target).max(start + 1).min(source);
    (start, end)
}

/// An RGB-D image reduced to a smaller size.
#[derive(Debug, Clone, PartialEq)]
pub struct ReducedImage {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// RGB8, row-major.
    pub rgb: Vec<u8>,
    /// Depth, mm (0 = no return).
    pub depth_mm: Vec<u16>,
}

/// `source_width × source_height` RGB8 and raw depth (× `depth_scale` = mm, 0 = no return)
/// reduced to `width × height`: colour averaged over each output pixel's area, depth over
/// its valid returns.
pub fn reduce_image(
    rgb: &[u8],
    depth: &[u16],
    depth_scale: f64,
    (source_width, source_height): (usize, usize),
    (width, height): (usize, usize),
) -> ReducedImage {
    let mut out = ReducedImage {
        width,
        height,
        rgb: Vec::with_capacity(3 * width * height),
        depth_mm: Vec::with_capacity(width * height),
    };
    for y in 0..height {
        let (y0, y1) = source_span(y, height, source_height);
        for x in 0..width {
            let (x0, x1) = source_span(x, width, source_width);
            let (mut colour, mut depth_sum, mut returns) = ([0u32; 3], 0.0f64, 0u32);
            for sy in y0..y1 {
                for sx in x0..x1 {
                    let i = sy * source_width + sx;
                    for (c, acc) in colour.iter_mut().enumerate() {
                        *acc += u32::from(rgb[3 * i + c]);
                    }
                    if depth[i] > 0 {
                        depth_sum += f64::from(depth[i]) * depth_scale;
                        returns += 1;
                    }
                }
            }
            let area = ((y1 - y0) * (x1 - x0)) as u32;
            out.rgb
                .extend(colour.map(|c| ((c + area / 2) / area) as u8));
            out.depth_mm.push(if returns > 0 {
                (depth_sum / f64::from(returns)).round().min(65535.0) as u16
            } else {
                0
            });
        }
    }
    out
}

/// The `[4, height, width]` tensor (channel-major) of a reduced image, scaled by `norm`;
/// pixels without depth get 0 (the normalised mean).
pub fn normalized_tensor(image: &ReducedImage, norm: &Normalization) -> Vec<f32> {
    let plane = image.width * image.height;
    let mut out = vec![0.0f32; 4 * plane];
    for c in 0..3 {
        let channel = image
            .rgb
            .iter()
            .skip(c)
            .step_by(3)
            .map(|&v| f32::from(v) / 255.0);
        let (mean, std) = if norm.per_image_rgb {
            let n = plane.max(1) as f64;
            let (sum, sum_sq) = channel.clone().fold((0.0f64, 0.0f64), |(s, q), v| {
                (s + f64::from(v), q + f64::from(v * v))
            });
            let mean = sum / n;
            let std = (sum_sq / n - mean * mean).max(0.0).sqrt();
            // A flat image would divide by zero; 0.02 is ~5 grey levels.
            (mean as f32, (std as f32).max(0.02))
        } else {
            (norm.rgb_mean[c], norm.rgb_std[c])
        };
        for (o, v) in out[c * plane..(c + 1) * plane].iter_mut().zip(channel) {
            *o = (v - mean) / std;
        }
    }
    for (o, &d) in out[3 * plane..].iter_mut().zip(&image.depth_mm) {
        if d > 0 {
            *o = (f32::from(d) / 1000.0 - norm.depth_mean_m) / norm.depth_std_m;
        }
    }
    out
}

/// The network input of a frame: [`reduce_image`] then [`normalized_tensor`].
pub fn input_tensor(
    rgb: &[u8],
    depth: &[u16],
    depth_scale: f64,
    source: (usize, usize),
    input: (usize, usize),
    norm: &Normalization,
) -> Vec<f32> {
    normalized_tensor(&reduce_image(rgb, depth, depth_scale, source, input), norm)
}

/// The class at the centre of each output pixel's area of a per-pixel label image: the
/// training target at the model's resolution.
pub fn labels_at<T: Copy>(
    labels: &[T],
    source_width: usize,
    source_height: usize,
    width: usize,
    height: usize,
) -> Vec<T> {
    let mut out = Vec::with_capacity(width * height);
    for y in 0..height {
        let (y0, y1) = source_span(y, height, source_height);
        let sy = (y0 + y1 - 1) / 2;
        for x in 0..width {
            let (x0, x1) = source_span(x, width, source_width);
            out.push(labels[sy * source_width + (x0 + x1 - 1) / 2]);
        }
    }
    out
}

/// How logits become instances.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmenterOptions {
    /// Components smaller than this (model pixels) are dropped as noise.
    pub min_component_pixels: usize,
    /// Instances scoring less are dropped.
    pub min_score: f64,
    /// Components smaller than this fraction of a larger one of their class near them
    /// (`Component::near`) are dropped: a segmenter unsure of part of an object leaves
    /// stray pieces of its class around it, and a small piece scored by its mean
    /// probability can outrank the object itself (EXPERIMENTS.md: +1.2 to 3.4 points of mAP).
    pub min_fragment_fraction: f64,
}

impl Default for SegmenterOptions {
    fn default() -> Self {
        Self {
            min_component_pixels: 6,
            min_score: 0.3,
            min_fragment_fraction: 0.5,
        }
    }
}

/// Instances from `[C + 1, height, width]` logits: each pixel takes its most likely class;
/// each 4-connected component of one class is an instance, scored by the mean softmax
/// probability of that class over it, with its mask brought back to the frame's
/// `frame_width × frame_height` (nearest model pixel) and the mask's box.
pub fn instances_from_logits(
    logits: &[f32],
    classes: &Classes,
    width: usize,
    height: usize,
    frame_width: usize,
    frame_height: usize,
    options: &SegmenterOptions,
) -> Vec<DetectedInstance> {
    let plane = width * height;
    let channels = classes.len() + 1;
    assert_eq!(logits.len(), channels * plane, "logits of the wrong size");
    let mut label = vec![0u16; plane];
    let mut probability = vec![0.0f32; plane];
    for p in 0..plane {
        let (mut best, mut best_logit) = (0usize, f32::NEG_INFINITY);
        for c in 0..channels {
            let v = logits[c * plane + p];
            if v > best_logit {
                (best, best_logit) = (c, v);
            }
        }
        let sum: f32 = (0..channels)
            .map(|c| (logits[c * plane + p] - best_logit).exp())
            .sum();
        label[p] = best as u16;
        probability[p] = 1.0 / sum;
    }
    let mut seen = vec![false; plane];
    let mut components: Vec<Component> = Vec::new();
    let mut stack = Vec::new();
    for start in 0..plane {
        if seen[start] || label[start] == 0 {
            continue;
        }
        let class = label[start];
        let mut component = Vec::new();
        seen[start] = true;
        stack.push(start);
        while let Some(p) = stack.pop() {
            component.push(p);
            let (x, y) = (p % width, p / width);
            let neighbours = [
                (x > 0).then(|| p - 1),
                (x + 1 < width).then(|| p + 1),
                (y > 0).then(|| p - width),
                (y + 1 < height).then(|| p + width),
            ];
            for q in neighbours.into_iter().flatten() {
                if !seen[q] && label[q] == class {
                    seen[q] = true;
                    stack.push(q);
                }
            }
        }
        if component.len() < options.min_component_pixels {
            continue;
        }
        let score = component
            .iter()
            .map(|&p| f64::from(probability[p]))
            .sum::<f64>()
            / component.len() as f64;
        if score < options.min_score {
            continue;
        }
        components.push(Component::new(class, component, score, width));
    }
    let mut instances = Vec::new();
    for (i, c) in components.iter().enumerate() {
        let fragment = components.iter().enumerate().any(|(j, other)| {
            j != i
                && other.class == c.class
                && (c.pixels.len() as f64)
                    < options.min_fragment_fraction * other.pixels.len() as f64
                && c.near(other)
        });
        if fragment {
            continue;
        }
        let mut in_component = vec![false; plane];
        for &p in &c.pixels {
            in_component[p] = true;
        }
        let [x0, x1, y0, y1] = c.bounds;
        let window = (
            x0 * frame_width / width..((x1 + 1) * frame_width).div_ceil(width).min(frame_width),
            y0 * frame_height / height
                ..((y1 + 1) * frame_height).div_ceil(height).min(frame_height),
        );
        let (mask, bbox) = upsample_mask(
            &in_component,
            (width, height),
            (frame_width, frame_height),
            window,
        );
        let Some(bbox) = bbox else {
            continue;
        };
        instances.push(DetectedInstance {
            object_id: classes.ids[usize::from(c.class) - 1],
            score: c.score,
            bbox,
            detection: Detection::Mask(mask),
        });
    }
    instances
}

/// One connected component of a class in the model's output.
struct Component {
    class: u16,
    /// Model pixel indices.
    pixels: Vec<usize>,
    /// Mean probability of its class over it.
    score: f64,
    /// Inclusive model-pixel bounds `[x0, x1, y0, y1]`.
    bounds: [usize; 4],
}

impl Component {
    fn new(class: u16, pixels: Vec<usize>, score: f64, width: usize) -> Self {
        let mut bounds = [usize::MAX, 0, usize::MAX, 0];
        for &p in &pixels {
            let (x, y) = (p % width, p / width);
            bounds = [
                bounds[0].min(x),
                bounds[1].max(x),
                bounds[2].min(y),
                bounds[3].max(y),
            ];
        }
        Self {
            class,
            pixels,
            score,
            bounds,
        }
    }

    /// Whether this component's box meets `other`'s grown by half its sides: where the
    /// pieces a segmenter leaves of a partly recognised object lie, and a second instance
    /// of the object seldom does.
    fn near(&self, other: &Self) -> bool {
        let [ax0, ax1, ay0, ay1] = self.bounds;
        let [bx0, bx1, by0, by1] = other.bounds;
        let (mx, my) = ((bx1 - bx0 + 1).div_ceil(2), (by1 - by0 + 1).div_ceil(2));
        ax0 <= bx1 + mx && bx0 <= ax1 + mx && ay0 <= by1 + my && by0 <= ay1 + my
    }
}

/// A model-resolution mask at the frame's resolution: each frame pixel takes the model
/// pixel whose area holds it. Only frame pixels in `window` (which must cover the mask's
/// pixels) are visited: a frame holds many small components, and filling and scanning
/// whole frames for each was most of the detector's time. Returns the mask and its box.
fn upsample_mask(
    mask: &[bool],
    (width, height): (usize, usize),
    (frame_width, frame_height): (usize, usize),
    (columns, rows): (std::ops::Range<usize>, std::ops::Range<usize>),
) -> (Vec<bool>, Option<[u32; 4]>) {
    let mut out = vec![false; frame_width * frame_height];
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for fy in rows {
        let y = (fy * height / frame_height).min(height - 1);
        for fx in columns.clone() {
            let x = (fx * width / frame_width).min(width - 1);
            if mask[y * width + x] {
                out[fy * frame_width + fx] = true;
                (x0, y0, x1, y1) = (x0.min(fx), y0.min(fy), x1.max(fx), y1.max(fy));
            }
        }
    }
    let bbox = (x0 != usize::MAX).then(|| {
        [
            x0 as u32,
            y0 as u32,
            (x1 - x0 + 1) as u32,
            (y1 - y0 + 1) as u32,
        ]
    });
    (out, bbox)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects::ObjectId;

    #[test]
    fn input_averages_areas_and_skips_missing_depth() {
        // 4×2 frame → 2×1: left half grey 100 with depth 500 and a hole, right half 200.
        let rgb: Vec<u8> = [100u8, 100, 200, 200, 100, 100, 200, 200]
            .iter()
            .flat_map(|&v| [v, v, v])
            .collect();
        let depth = [500u16, 0, 700, 700, 500, 500, 700, 700];
        let norm = Normalization {
            per_image_rgb: false,
            ..Normalization::default()
        };
        let t = input_tensor(&rgb, &depth, 1.0, (4, 2), (2, 1), &norm);
        assert!((t[0] - (100.0 / 255.0 - 0.5) / 0.25).abs() < 1e-6);
        assert!((t[1] - (200.0 / 255.0 - 0.5) / 0.25).abs() < 1e-6);
        assert!((t[6] - (0.5 - 0.6) / 0.2).abs() < 1e-5, "{}", t[6]);
        assert!((t[7] - (0.7 - 0.6) / 0.2).abs() < 1e-5);
    }

    #[test]
    fn per_image_standardisation_removes_exposure_and_white_balance() {
        let image = |gain: [f32; 3]| ReducedImage {
            width: 4,
            height: 1,
            rgb: [40u8, 80, 120, 200]
                .iter()
                .flat_map(|&v| gain.map(|g| (f32::from(v) * g) as u8))
                .collect(),
            depth_mm: vec![0; 4],
        };
        let norm = Normalization::default();
        let a = normalized_tensor(&image([1.0, 1.0, 1.0]), &norm);
        let b = normalized_tensor(&image([0.5, 0.75, 1.25]), &norm);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 0.05, "{a:?} vs {b:?}");
        }
        let mean: f32 = a[..4].iter().sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-5);
    }

    #[test]
    fn components_of_each_class_become_instances() {
        // 4×2 model output, 2 classes: class 1 on the left column pair, class 2 on the
        // right; the frame is twice the size.
        let classes = Classes {
            ids: vec![ObjectId(7), ObjectId(9)],
            names: vec!["a".into(), "b".into()],
        };
        let (w, h) = (4, 2);
        let mut logits = vec![0.0f32; 3 * w * h];
        for y in 0..h {
            logits[w * h + y * w] = 5.0; // class 1 at x = 0
            logits[2 * w * h + y * w + 3] = 5.0; // class 2 at x = 3
        }
        let options = SegmenterOptions {
            min_component_pixels: 2,
            min_score: 0.0,
            min_fragment_fraction: 0.0,
        };
        let found = instances_from_logits(&logits, &classes, w, h, 8, 4, &options);
        assert_eq!(found.len(), 2);
        assert_eq!(found[0].object_id, ObjectId(7));
        assert_eq!(found[0].bbox, [0, 0, 2, 4]);
        assert_eq!(found[1].object_id, ObjectId(9));
        assert_eq!(found[1].bbox, [6, 0, 2, 4]);
        let expected = 5f64.exp() / (5f64.exp() + 2.0);
        assert!((found[0].score - expected).abs() < 1e-6);
        let strict = SegmenterOptions {
            min_component_pixels: 3,
            ..options
        };
        assert!(instances_from_logits(&logits, &classes, w, h, 8, 4, &strict).is_empty());
    }

    #[test]
    fn small_pieces_beside_a_larger_component_of_their_class_are_dropped() {
        // 20×10 output, one class: a 4×4 object at x 2..6 with a 2×1 piece of its class
        // just right of it (x 7..9), and a 2×1 second instance far away (x 17..19).
        let classes = Classes {
            ids: vec![ObjectId(4)],
            names: vec!["a".into()],
        };
        let (w, h) = (20, 10);
        let mut logits = vec![0.0f32; 2 * w * h];
        let mut paint = |xs: std::ops::Range<usize>, ys: std::ops::Range<usize>| {
            for y in ys {
                for x in xs.clone() {
                    logits[w * h + y * w + x] = 5.0;
                }
            }
        };
        paint(2..6, 2..6);
        paint(7..9, 3..4);
        paint(17..19, 3..4);
        let options = SegmenterOptions {
            min_component_pixels: 2,
            min_score: 0.0,
            min_fragment_fraction: 0.5,
        };
        let found = instances_from_logits(&logits, &classes, w, h, w, h, &options);
        let boxes: Vec<[u32; 4]> = found.iter().map(|i| i.bbox).collect();
        assert_eq!(boxes, [[2, 2, 4, 4], [17, 3, 2, 1]]);
        let keep_all = SegmenterOptions {
            min_fragment_fraction: 0.0,
            ..options
        };
        assert_eq!(
            instances_from_logits(&logits, &classes, w, h, w, h, &keep_all).len(),
            3
        );
    }

    #[test]
    fn labels_sample_area_centres() {
        let labels: Vec<u16> = (0..16).collect(); // 4×4
        assert_eq!(labels_at(&labels, 4, 4, 2, 2), vec![0, 2, 8, 10]);
    }
}
