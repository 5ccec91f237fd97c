//! Detections drawn over the colour image, so that a person sees at a glance what a detector
//! found and missed: each detection's box outlined in its object's colour (the overlay
//! palette of [`crate::eval::overlay`], chosen by object id, so an object keeps its colour
//! across images) with the object id in a small label, its mask (when it has one) tinted at
//! 40 %, and the ground-truth boxes in thin white (dotted for ignore regions).
//! [`crate::eval::overlay::write_overlay`] writes the result.

use super::average_precision::{GroundTruthBox, PixelBox};
use crate::camera::RgbdFrame;
use crate::detect::DetectedInstance;
use crate::detect::Detection;
use crate::eval::overlay::PALETTE;
use crate::objects::ObjectId;

/// How much of the class colour replaces the image inside a mask, of 256 (~40 %).
const MASK_TINT: u16 = 102;
/// Width of a detection's outline, px.
const OUTLINE: i64 = 2;
/// Ground truth's colour.
const WHITE: [u8; 3] = [255, 255, 255];
/// Label digits' colour (on the class colour).
const BLACK: [u8; 3] = [0, 0, 0];

/// 5×7 bitmaps of the digits 0–9: one row per byte, the five low bits left to right.
const DIGITS: [[u8; 7]; 10] = [
    [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
    [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
    [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
    [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
    [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
    [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
    [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
    [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
    [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
    [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
];
/// A glyph's size and the label's padding, px.
const GLYPH_W: i64 = 5;
const GLYPH_H: i64 = 7;
const PAD: i64 = 1;

/// The colour an object is drawn in.
pub fn class_colour(id: ObjectId) -> [u8; 3] {
    PALETTE[id.0 as usize % PALETTE.len()]
}

/// The frame's colour image with `detections` and `ground_truth` drawn over it (masks
/// first, then the ground-truth boxes, then the detections' outlines and labels, so that
/// outlines stay visible). Masks of another size than the frame are not drawn; boxes may
/// reach past the image and are clipped. Returns RGB8, row-major.
pub fn draw_detections(
    frame: &RgbdFrame,
    detections: &[DetectedInstance],
    ground_truth: &[GroundTruthBox],
) -> Vec<u8> {
    let mut canvas = Canvas {
        width: i64::from(frame.intrinsics.width),
        height: i64::from(frame.intrinsics.height),
        rgb: frame.rgb.clone(),
    };
    for d in detections {
        if let Detection::Mask(mask) = &d.detection {
            canvas.tint(mask, class_colour(d.object_id));
        }
    }
    for g in ground_truth {
        canvas.outline(g.bbox, 1, WHITE, g.ignore);
    }
    for d in detections {
        let colour = class_colour(d.object_id);
        let bbox = d.bbox.map(i64::from);
        canvas.outline(bbox, OUTLINE, colour, false);
        canvas.label(bbox, d.object_id.0, colour);
    }
    canvas.rgb
}

/// An RGB8 image being drawn on; every write is clipped to it.
struct Canvas {
    width: i64,
    height: i64,
    rgb: Vec<u8>,
}

impl Canvas {
    fn set(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        if (0..self.width).contains(&x) && (0..self.height).contains(&y) {
            let i = ((y * self.width + x) * 3) as usize;
            self.rgb[i..i + 3].copy_from_slice(&colour);
        }
    }

    /// Blends `colour` into the pixels of `mask` (row-major, the image's size).
    fn tint(&mut self, mask: &[bool], colour: [u8; 3]) {
        if mask.len() as i64 != self.width * self.height {
            return;
        }
        for (px, _) in self.rgb.chunks_exact_mut(3).zip(mask).filter(|(_, m)| **m) {
            for (c, &t) in px.iter_mut().zip(&colour) {
                *c = ((u16::from(*c) * (256 - MASK_TINT) + u16::from(t) * MASK_TINT) >> 8) as u8;
            }
        }
    }

    /// The outline of `b`, `thickness` px inside its edge; every other pixel when `dotted`.
    fn outline(&mut self, b: PixelBox, thickness: i64, colour: [u8; 3], dotted: bool) {
        let [x, y, w, h] = b;
        if w <= 0 || h <= 0 {
            return;
        }
        let (x1, y1) = (x + w - 1, y + h - 1);
        // Clip the loops to the image so that a huge box costs no more than the image.
        let (cx0, cx1) = (x.max(0), x1.min(self.width - 1));
        let (cy0, cy1) = (y.max(0), y1.min(self.height - 1));
        let t = thickness.min(w).min(h);
        let on = |i: i64| !dotted || i % 2 == 0;
        for k in 0..t {
            for px in (cx0..=cx1).filter(|&i| on(i)) {
                self.set(px, y + k, colour);
                self.set(px, y1 - k, colour);
            }
            for py in (cy0..=cy1).filter(|&i| on(i)) {
                self.set(x + k, py, colour);
                self.set(x1 - k, py, colour);
            }
        }
    }

    /// `id` in digits on a filled tag of `colour`: above the box's top-left corner, or just
    /// inside it when the box touches the top of the image.
    fn label(&mut self, b: PixelBox, id: u32, colour: [u8; 3]) {
        let digits: Vec<usize> = id
            .to_string()
            .bytes()
            .map(|c| usize::from(c - b'0'))
            .collect();
        let tag_w = digits.len() as i64 * (GLYPH_W + PAD) + PAD;
        let tag_h = GLYPH_H + 2 * PAD;
        let x0 = b[0].clamp(0, (self.width - tag_w).max(0));
        let y0 = if b[1] >= tag_h {
            b[1] - tag_h
        } else {
            b[1].max(0)
        };
        for dy in 0..tag_h {
            for dx in 0..tag_w {
                self.set(x0 + dx, y0 + dy, colour);
            }
        }
        for (n, &digit) in digits.iter().enumerate() {
            let gx = x0 + PAD + n as i64 * (GLYPH_W + PAD);
            for (row, bits) in DIGITS[digit].iter().enumerate() {
                for col in 0..GLYPH_W {
                    if bits >> (GLYPH_W - 1 - col) & 1 == 1 {
                        self.set(gx + col, y0 + PAD + row as i64, BLACK);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::CameraIntrinsics;
    use nalgebra::Isometry3;

    const GREY: [u8; 3] = [100, 100, 100];

    fn frame(w: u32, h: u32) -> RgbdFrame {
        RgbdFrame {
            frame_id: 0,
            timestamp_ns: 0,
            intrinsics: CameraIntrinsics {
                width: w,
                height: h,
                fx: 100.0,
                fy: 100.0,
                cx: w as f64 / 2.0,
                cy: h as f64 / 2.0,
                depth_scale: 1.0,
                distortion: Default::default(),
            },
            camera_pose: Isometry3::identity(),
            rgb: GREY.repeat((w * h) as usize),
            depth: vec![0; (w * h) as usize],
        }
    }

    fn px(rgb: &[u8], w: u32, x: u32, y: u32) -> [u8; 3] {
        let i = ((y * w + x) * 3) as usize;
        [rgb[i], rgb[i + 1], rgb[i + 2]]
    }

    #[test]
    fn boxes_are_outlined_in_the_class_colour_and_truth_in_white() {
        let f = frame(60, 40);
        let bbox = [20, 15, 10, 8];
        let d = DetectedInstance {
            object_id: ObjectId(3),
            score: 1.0,
            bbox,
            detection: Detection::Box(bbox),
        };
        let truth = GroundTruthBox {
            object_id: ObjectId(3),
            bbox: [5, 25, 6, 6],
            ignore: false,
        };
        let out = draw_detections(&f, &[d], &[truth]);
        let c = class_colour(ObjectId(3));
        // Both outline rows and columns, inclusive-pixel: the last column is x + w − 1.
        for (x, y) in [(20, 15), (21, 16), (29, 22), (28, 21), (25, 15), (20, 19)] {
            assert_eq!(px(&out, 60, x, y), c, "({x}, {y})");
        }
        // Inside and outside untouched.
        assert_eq!(px(&out, 60, 24, 19), GREY);
        assert_eq!(px(&out, 60, 30, 19), GREY);
        // The ground truth is one pixel wide.
        assert_eq!(px(&out, 60, 5, 25), WHITE);
        assert_eq!(px(&out, 60, 10, 30), WHITE);
        assert_eq!(px(&out, 60, 6, 26), GREY);
        // The label sits above the box, with black digit pixels on the class colour.
        let tag: Vec<[u8; 3]> = (6..15)
            .flat_map(|y| (20..27).map(move |x| (x, y)))
            .map(|(x, y)| px(&out, 60, x, y))
            .collect();
        assert!(tag.contains(&BLACK) && tag.contains(&c));
        // The source frame is not modified.
        assert!(f.rgb.chunks(3).all(|p| p == GREY));
    }

    #[test]
    fn masks_are_tinted_and_ignore_regions_dotted() {
        let f = frame(20, 10);
        let mut mask = vec![false; 200];
        mask[5 * 20 + 8] = true;
        // Without its outline (drawn over it), a mask pixel is 40 % of the way to the colour.
        let mut canvas = Canvas {
            width: 20,
            height: 10,
            rgb: f.rgb.clone(),
        };
        canvas.tint(&mask, [255, 0, 0]);
        let p = px(&canvas.rgb, 20, 8, 5);
        assert_eq!(
            p,
            [
                (100 * 154 + 255 * 102) >> 8,
                (100 * 154) >> 8,
                (100 * 154) >> 8
            ]
            .map(|v: u32| v as u8)
        );
        assert_eq!(px(&canvas.rgb, 20, 9, 5), GREY);
        let d = DetectedInstance {
            object_id: ObjectId(1),
            score: 0.5,
            bbox: [8, 5, 1, 1],
            detection: Detection::Mask(mask),
        };
        let ignore = GroundTruthBox {
            object_id: ObjectId(1),
            bbox: [0, 0, 6, 3],
            ignore: true,
        };
        let out = draw_detections(&f, &[d], &[ignore]);
        assert_eq!(px(&out, 20, 0, 0), WHITE);
        assert_eq!(px(&out, 20, 1, 0), GREY);
        assert_eq!(px(&out, 20, 2, 0), WHITE);
    }

    #[test]
    fn boxes_past_the_border_and_wrong_sized_masks_are_clipped_or_skipped() {
        let f = frame(8, 8);
        let d = DetectedInstance {
            object_id: ObjectId(123_456),
            score: 1.0,
            bbox: [4, 4, 1000, 1000],
            detection: Detection::Mask(vec![true; 3]),
        };
        let truth = GroundTruthBox {
            object_id: ObjectId(1),
            bbox: [-5, -5, 7, 7],
            ignore: false,
        };
        let empty = GroundTruthBox {
            object_id: ObjectId(1),
            bbox: [-1, -1, -1, -1],
            ignore: false,
        };
        let out = draw_detections(&f, &[d], &[truth, empty]);
        assert_eq!(out.len(), 8 * 8 * 3);
        assert_eq!(px(&out, 8, 1, 0), WHITE);
        assert_eq!(px(&out, 8, 1, 1), WHITE);
        assert_eq!(px(&out, 8, 2, 2), GREY);
    }
}
