//! AprilTag codes and detection, from the AprilTag 3 reference library (the April Robotics
//! lab's C code, vendored and built by the `apriltag-sys` crate; no system library needed).
//!
//! Why that library: it is the detector Kalibr, ROS's `apriltag_ros` and most calibration
//! toolkits run, maintained by the tags' authors, robust to blur, glare and partial
//! occlusion; a tag's id makes every corner identifiable on its own, so a board half out of
//! view still yields correspondences (a chessboard needs all of its corners). Its corners are
//! refined further in [`super::corners`].

use std::ptr::NonNull;

use apriltag::{DetectorBuilder, Family, Image};

/// Cells across a tag36h11 tag image, its 1-cell white border included.
pub const TAG_CELLS: usize = 10;
/// Cells across the black border of a tag36h11 tag: the "tag size" of the target file is
/// this square's side.
pub const TAG_BLACK_CELLS: usize = 8;

/// The tag36h11 family's codes: 587 tags of 36 data bits, at least 11 bits apart.
pub struct Tag36h11 {
    family: NonNull<apriltag_sys::apriltag_family_t>,
}

impl Tag36h11 {
    /// The family.
    pub fn new() -> Self {
        // SAFETY: `tag36h11_create` allocates and fills a family (static code tables, no
        // input); a null return would only come from a failed allocation.
        let raw = unsafe { apriltag_sys::tag36h11_create() };
        Tag36h11 {
            family: NonNull::new(raw).expect("tag36h11_create returned null (out of memory)"),
        }
    }

    /// How many tags the family has.
    pub fn len(&self) -> usize {
        // SAFETY: the family lives as long as `self`.
        unsafe { self.family.as_ref().ncodes as usize }
    }

    /// Whether the family has no tags (never: tag36h11 has 587).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Tag `id`'s image, [`TAG_CELLS`]² cells, row 0 at the top, `true` for black; `None` when
    /// the family has no tag `id`.
    pub fn cells(&self, id: usize) -> Option<[[bool; TAG_CELLS]; TAG_CELLS]> {
        if id >= self.len() {
            return None;
        }
        // SAFETY: `id` is in range; `apriltag_to_image` returns a freshly allocated image of
        // `total_width`² pixels (10 for tag36h11) that we read within its stride and free.
        unsafe {
            let image = apriltag_sys::apriltag_to_image(self.family.as_ptr(), id as _);
            let im = &*image;
            debug_assert!(im.width as usize == TAG_CELLS && im.height as usize == TAG_CELLS);
            let mut out = [[false; TAG_CELLS]; TAG_CELLS];
            for (y, row) in out.iter_mut().enumerate() {
                for (x, cell) in row.iter_mut().enumerate() {
                    *cell = *im.buf.add(y * im.stride as usize + x) < 128;
                }
            }
            apriltag_sys::image_u8_destroy(image);
            Some(out)
        }
    }
}

impl Default for Tag36h11 {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for Tag36h11 {
    fn drop(&mut self) {
        // SAFETY: created by `tag36h11_create`, destroyed once.
        unsafe { apriltag_sys::tag36h11_destroy(self.family.as_ptr()) }
    }
}

/// One tag the detector found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagDetection {
    /// The tag's id in the family.
    pub id: usize,
    /// Its black border's corners in pixels (pixel centres at integer coordinates), in the
    /// tag's own order: bottom-left, bottom-right, top-right, top-left of the upright tag.
    pub corners: [[f64; 2]; 4],
    /// How far the decoded bits were from the threshold (the library's quality measure).
    pub decision_margin: f64,
    /// Bits corrected to match the code.
    pub hamming: usize,
}

/// Finds the tag36h11 tags in a grey image (`width × height`, row-major).
///
/// The library's own edge refinement is on; full resolution (no decimation): calibration
/// views are few and their corners are what matters, not the frame rate.
pub fn detect_tags(gray: &[u8], width: usize, height: usize) -> Vec<TagDetection> {
    let Ok(mut detector) = DetectorBuilder::new()
        .add_family_bits(Family::tag_36h11(), 1)
        .build()
    else {
        // Only an empty family list fails to build, and one family is added above.
        unreachable!("a detector with one family always builds");
    };
    detector.set_decimation(1.0);
    detector.set_refine_edges(true);
    let Ok(mut image) = Image::zeros_with_stride(width, height, width) else {
        return Vec::new();
    };
    image.as_slice_mut()[..width * height].copy_from_slice(&gray[..width * height]);
    detector
        .detect(&image)
        .into_iter()
        .map(|d| {
            let c = d.corners();
            // The library puts pixel centres at half-integers (its (0, 0) is the top-left
            // pixel's corner); ours are at integers, as OpenCV's and the intrinsics' are.
            TagDetection {
                id: d.id(),
                corners: c.map(|[u, v]| [u - 0.5, v - 0.5]),
                decision_margin: f64::from(d.decision_margin()),
                hamming: d.hamming(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tag_zero_has_a_black_border_inside_a_white_one() {
        let family = Tag36h11::new();
        assert_eq!(family.len(), 587);
        let cells = family.cells(0).unwrap();
        // The white ring, then the black one, all round.
        let ring = |d: usize, black: bool| {
            (d..TAG_CELLS - d).all(|i| {
                [
                    cells[d][i],
                    cells[TAG_CELLS - 1 - d][i],
                    cells[i][d],
                    cells[i][TAG_CELLS - 1 - d],
                ]
                .iter()
                .all(|&c| c == black)
            })
        };
        assert!(ring(0, false) && ring(1, true));
        assert!(family.cells(587).is_none());
        assert_ne!(family.cells(1), family.cells(2));
    }
}
