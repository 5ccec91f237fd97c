//! YOLO-style box detectors ([`YOLO_CONTRACT`]), as common training tools export them:
//! RGB letterboxed into the model's square-ish input (grey 114 padding, as Ultralytics
//! trains), outputs `[1, 4 + C, N]`, decoded to the best class of each candidate and
//! thinned by per-class non-maximum suppression.
//!
//! [`YOLO_CONTRACT`]: super::contract::YOLO_CONTRACT

use super::DetectedInstance;
use super::contract::Classes;
use crate::detect::Detection;

/// How a frame sits in the model's input: `input = frame × scale + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Uniform scale.
    pub scale: f64,
    /// Left padding, input pixels.
    pub offset_x: f64,
    /// Top padding, input pixels.
    pub offset_y: f64,
}

/// The `[3, height, width]` input in [0, 1] of an RGB8 frame, letterboxed (nearest pixel).
pub fn letterbox_input(
    rgb: &[u8],
    frame_width: usize,
    frame_height: usize,
    width: usize,
    height: usize,
) -> (Vec<f32>, Letterbox) {
    let scale = (width as f64 / frame_width as f64).min(height as f64 / frame_height as f64);
    let (scaled_w, scaled_h) = (
        (frame_width as f64 * scale).round() as usize,
        (frame_height as f64 * scale).round() as usize,
    );
    let (ox, oy) = ((width - scaled_w) / 2, (height - scaled_h) / 2);
    let plane = width * height;
    let mut out = vec![114.0 / 255.0; 3 * plane];
    for y in 0..scaled_h {
        let sy = ((y as f64 + 0.5) / scale) as usize;
        for x in 0..scaled_w {
            let sx = ((x as f64 + 0.5) / scale) as usize;
            let s = 3 * (sy.min(frame_height - 1) * frame_width + sx.min(frame_width - 1));
            let o = (y + oy) * width + x + ox;
            for c in 0..3 {
                out[c * plane + o] = f32::from(rgb[s + c]) / 255.0;
            }
        }
    }
    let letterbox = Letterbox {
        scale,
        offset_x: ox as f64,
        offset_y: oy as f64,
    };
    (out, letterbox)
}

/// Decoding thresholds.
#[derive(Debug, Clone, PartialEq)]
pub struct YoloOptions {
    /// Candidates whose best class scores less are dropped.
    pub min_score: f64,
    /// Of two boxes of one class overlapping more than this (IoU), the lower-scoring goes.
    pub nms_iou: f64,
}

impl Default for YoloOptions {
    fn default() -> Self {
        Self {
            min_score: 0.25,
            nms_iou: 0.45,
        }
    }
}

/// Instances from a `[4 + C, N]` output (row-major), boxes mapped back to the frame and
/// clipped to it.
pub fn decode(
    output: &[f32],
    classes: &Classes,
    candidates: usize,
    letterbox: Letterbox,
    frame_width: usize,
    frame_height: usize,
    options: &YoloOptions,
) -> Vec<DetectedInstance> {
    let rows = 4 + classes.len();
    assert_eq!(output.len(), rows * candidates, "output of the wrong size");
    let at = |row: usize, n: usize| f64::from(output[row * candidates + n]);
    // (class, score, [x0, y0, x1, y1] in frame pixels)
    let mut boxes: Vec<(usize, f64, [f64; 4])> = Vec::new();
    for n in 0..candidates {
        let (class, score) = (0..classes.len())
            .map(|c| (c, at(4 + c, n)))
            .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
        if score < options.min_score {
            continue;
        }
        let (cx, cy, w, h) = (at(0, n), at(1, n), at(2, n), at(3, n));
        let to_frame_x =
            |v: f64| ((v - letterbox.offset_x) / letterbox.scale).clamp(0.0, frame_width as f64);
        let to_frame_y =
            |v: f64| ((v - letterbox.offset_y) / letterbox.scale).clamp(0.0, frame_height as f64);
        let corners = [
            to_frame_x(cx - w / 2.0),
            to_frame_y(cy - h / 2.0),
            to_frame_x(cx + w / 2.0),
            to_frame_y(cy + h / 2.0),
        ];
        if corners[2] - corners[0] >= 1.0 && corners[3] - corners[1] >= 1.0 {
            boxes.push((class, score, corners));
        }
    }
    boxes.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut kept: Vec<(usize, f64, [f64; 4])> = Vec::new();
    for candidate in boxes {
        let suppressed = kept
            .iter()
            .any(|k| k.0 == candidate.0 && iou(&k.2, &candidate.2) > options.nms_iou);
        if !suppressed {
            kept.push(candidate);
        }
    }
    kept.into_iter()
        .map(|(class, score, c)| {
            let x = c[0].floor() as u32;
            let y = c[1].floor() as u32;
            let bbox = [
                x,
                y,
                (c[2].ceil() as u32 - x).max(1),
                (c[3].ceil() as u32 - y).max(1),
            ];
            DetectedInstance {
                object_id: classes.ids[class],
                score,
                bbox,
                detection: Detection::Box(bbox),
            }
        })
        .collect()
}

fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: &[f64; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    inter / (area(a) + area(b) - inter)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects::ObjectId;

    #[test]
    fn letterbox_pads_the_short_side() {
        let rgb = vec![255u8; 8 * 4 * 3];
        let (t, lb) = letterbox_input(&rgb, 8, 4, 4, 4);
        assert_eq!(lb.scale, 0.5);
        assert_eq!((lb.offset_x, lb.offset_y), (0.0, 1.0));
        assert!((t[0] - 114.0 / 255.0).abs() < 1e-6, "top row is padding");
        assert_eq!(t[4], 1.0, "second row is the image");
    }

    #[test]
    fn decode_maps_boxes_back_and_suppresses_overlaps() {
        let classes = Classes {
            ids: vec![ObjectId(1), ObjectId(2)],
            names: vec!["a".into(), "b".into()],
        };
        // 3 candidates: two overlapping class-0 boxes and one class-1 box.
        let columns = [
            [20.0, 20.0, 10.0, 10.0, 0.9, 0.1],
            [21.0, 20.0, 10.0, 10.0, 0.8, 0.1],
            [20.0, 20.0, 10.0, 10.0, 0.1, 0.7],
        ];
        let mut output = vec![0.0f32; 6 * 3];
        for (n, col) in columns.iter().enumerate() {
            for (r, v) in col.iter().enumerate() {
                output[r * 3 + n] = *v;
            }
        }
        let lb = Letterbox {
            scale: 0.5,
            offset_x: 0.0,
            offset_y: 10.0,
        };
        let found = decode(&output, &classes, 3, lb, 100, 100, &YoloOptions::default());
        assert_eq!(found.len(), 2, "{found:?}");
        assert_eq!(found[0].object_id, ObjectId(1));
        assert!((found[0].score - 0.9).abs() < 1e-6);
        // centre (20, 20) size 10 → input [15, 15, 25, 25] → frame x [30, 50], y [10, 30].
        assert_eq!(found[0].bbox, [30, 10, 20, 20]);
        assert_eq!(
            found[1].object_id,
            ObjectId(2),
            "other classes are not suppressed"
        );
    }
}
