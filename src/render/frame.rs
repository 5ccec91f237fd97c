//! The output images and their reuse between frames.
//!
//! Buffers are allocated once per image size. Instead of clearing whole images each frame,
//! the frame remembers the rectangle it drew into and the next one clears only that: a search
//! rendering one object in a region of interest then pays for the region, not the image.

use super::roi::Rect;

/// Depth, id and (when rendered) colour images of one size.
#[derive(Debug, Default)]
pub(crate) struct Frame {
    pub width: u32,
    pub height: u32,
    pub depth: Vec<f32>,
    pub ids: Vec<u16>,
    pub rgb: Vec<u8>,
    /// Where depth and ids may be non-zero.
    dirty: Rect,
    /// Where colour may be non-zero.
    rgb_dirty: Rect,
    /// Whether the last frame rendered colour.
    pub rgb_valid: bool,
}

/// Zeroes `rect` in a row-major image of `width` pixels with `channels` values each.
fn clear<T: Copy + Default>(buf: &mut [T], width: u32, channels: usize, rect: &Rect) {
    if rect.is_empty() {
        return;
    }
    let (w, x0, x1) = (
        width as usize * channels,
        rect.x0 as usize * channels,
        rect.x1 as usize * channels,
    );
    let rows = &mut buf[rect.y0 as usize * w..rect.y1 as usize * w];
    if x0 == 0 && x1 == w {
        rows.fill(T::default());
    } else {
        for row in rows.chunks_exact_mut(w) {
            row[x0..x1].fill(T::default());
        }
    }
}

/// Makes `buf` `len` zeroes; allocates only when it must grow.
fn reset<T: Copy + Default>(buf: &mut Vec<T>, len: usize) {
    buf.clear();
    buf.resize(len, T::default());
}

impl Frame {
    /// Prepares a blank `width × height` frame (colour too when `with_rgb`).
    pub fn begin(&mut self, width: u32, height: u32, with_rgb: bool) {
        let n = width as usize * height as usize;
        if (width, height) != (self.width, self.height) {
            (self.width, self.height) = (width, height);
            reset(&mut self.depth, n);
            reset(&mut self.ids, n);
            self.rgb.clear();
            self.dirty = Rect::EMPTY;
            self.rgb_dirty = Rect::EMPTY;
        } else {
            clear(&mut self.depth, width, 1, &self.dirty);
            clear(&mut self.ids, width, 1, &self.dirty);
            self.dirty = Rect::EMPTY;
        }
        if with_rgb {
            if self.rgb.len() == n * 3 {
                clear(&mut self.rgb, width, 3, &self.rgb_dirty);
            } else {
                reset(&mut self.rgb, n * 3);
            }
            self.rgb_dirty = Rect::EMPTY;
        }
        self.rgb_valid = with_rgb;
    }

    /// Records that the frame drew inside `touched`.
    pub fn finish(&mut self, touched: Rect) {
        self.dirty = touched;
        if self.rgb_valid {
            self.rgb_dirty = touched;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn next_frame_clears_exactly_what_the_last_one_drew() {
        let mut f = Frame::default();
        f.begin(4, 3, true);
        f.depth.fill(1.0);
        f.ids.fill(1);
        f.rgb.fill(9);
        f.finish(Rect {
            x0: 1,
            y0: 1,
            x1: 3,
            y1: 3,
        });
        f.begin(4, 3, false);
        let expect: Vec<f32> = (0..12)
            .map(|i| {
                if (i % 4 == 1 || i % 4 == 2) && i >= 4 {
                    0.0
                } else {
                    1.0
                }
            })
            .collect();
        assert_eq!(f.depth, expect);
        assert!(!f.rgb_valid);
        // The colour image is cleared when colour is next rendered, not by depth frames.
        f.finish(Rect::EMPTY);
        f.begin(4, 3, true);
        assert_eq!(f.rgb.iter().filter(|&&c| c == 0).count(), 4 * 3);
        f.begin(5, 3, true);
        assert!(f.depth.iter().all(|&d| d == 0.0) && f.rgb.iter().all(|&c| c == 0));
        assert_eq!(f.depth.len(), 15);
    }
}
