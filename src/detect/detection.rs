//! What a detector reports about one object: its visible mask or its box. The pose stages
//! take either and do not care which detector produced it.

/// What the detector says about one object in a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Detection {
    /// A per-pixel mask, row-major, the frame's size.
    Mask(Vec<bool>),
    /// A box `[x, y, width, height]` in pixels.
    Box([u32; 4]),
}

impl Detection {
    /// The detection's pixel box `[x0, y0, x1, y1]` (exclusive ends) in a `width × height`
    /// frame: a box as given, a mask's bounding box; `None` for an empty box or mask, a box
    /// leaving the frame or a mask of another size.
    pub fn pixel_bounds(&self, width: u32, height: u32) -> Option<[u32; 4]> {
        let [x0, y0, x1, y1] = match self {
            Detection::Box([x, y, bw, bh]) => {
                if x.saturating_add(*bw) > width || y.saturating_add(*bh) > height {
                    return None;
                }
                [*x, *y, x + bw, y + bh]
            }
            Detection::Mask(mask) => return mask_bounds(mask, width, height),
        };
        (x0 < x1 && y0 < y1).then_some([x0, y0, x1, y1])
    }
}

/// The pixel box `[x0, y0, x1, y1]` (exclusive ends) of a row-major `width × height` mask;
/// `None` for an empty mask or one of another size.
pub fn mask_bounds(mask: &[bool], width: u32, height: u32) -> Option<[u32; 4]> {
    if mask.len() != (width * height) as usize {
        return None;
    }
    let mut b = [width, height, 0, 0];
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (x, y) = (i as u32 % width, i as u32 / width);
        b = [b[0].min(x), b[1].min(y), b[2].max(x + 1), b[3].max(y + 1)];
    }
    (b[0] < b[2] && b[1] < b[3]).then_some(b)
}
