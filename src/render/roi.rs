//! Pixel rectangles: the public region of interest and the renderer's internal bookkeeping
//! (which pixels a frame may touch, which ones it dirtied).

use super::RenderError;

/// A region of interest in pixels, half-open: columns `x0..x1`, rows `y0..y1`.
///
/// Only pixels inside are written; everything outside reads as background. The search scores
/// one hypothesis on the pixels near one object, so it renders only those.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roi {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl Roi {
    /// The whole `width × height` image.
    #[must_use]
    pub fn full(width: u32, height: u32) -> Self {
        Self {
            x0: 0,
            y0: 0,
            x1: width,
            y1: height,
        }
    }

    /// The part of this region that lies in a `width × height` image, if any: lets a caller
    /// build a region around a projected object and not care about the image border.
    #[must_use]
    pub fn clamped(&self, width: u32, height: u32) -> Option<Self> {
        let r = Self {
            x0: self.x0,
            y0: self.y0,
            x1: self.x1.min(width),
            y1: self.y1.min(height),
        };
        (r.x0 < r.x1 && r.y0 < r.y1).then_some(r)
    }

    /// The smallest region holding both: the search renders one region around several
    /// objects.
    #[must_use]
    pub fn union(&self, other: &Self) -> Self {
        Self {
            x0: self.x0.min(other.x0),
            y0: self.y0.min(other.y0),
            x1: self.x1.max(other.x1),
            y1: self.y1.max(other.y1),
        }
    }

    /// Checks the region is non-empty and inside a `width × height` image.
    ///
    /// # Errors
    /// [`RenderError::InvalidRoi`].
    pub fn validate(&self, width: u32, height: u32) -> Result<(), RenderError> {
        if self.x0 < self.x1 && self.y0 < self.y1 && self.x1 <= width && self.y1 <= height {
            Ok(())
        } else {
            Err(RenderError::InvalidRoi(*self))
        }
    }
}

/// A half-open pixel rectangle that may be empty (`x0 >= x1` or `y0 >= y1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Rect {
    pub x0: u32,
    pub y0: u32,
    pub x1: u32,
    pub y1: u32,
}

impl Rect {
    pub const EMPTY: Self = Self {
        x0: u32::MAX,
        y0: u32::MAX,
        x1: 0,
        y1: 0,
    };

    pub fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }

    /// Smallest rectangle holding both.
    pub fn union(&self, other: &Self) -> Self {
        if self.is_empty() {
            *other
        } else if other.is_empty() {
            *self
        } else {
            Self {
                x0: self.x0.min(other.x0),
                y0: self.y0.min(other.y0),
                x1: self.x1.max(other.x1),
                y1: self.y1.max(other.y1),
            }
        }
    }
}

impl Default for Rect {
    fn default() -> Self {
        Self::EMPTY
    }
}

impl From<Roi> for Rect {
    fn from(r: Roi) -> Self {
        Self {
            x0: r.x0,
            y0: r.y0,
            x1: r.x1,
            y1: r.y1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roi_validation_and_clamping() {
        assert!(
            Roi {
                x0: 0,
                y0: 0,
                x1: 10,
                y1: 10
            }
            .validate(10, 10)
            .is_ok()
        );
        for bad in [
            Roi {
                x0: 5,
                y0: 0,
                x1: 5,
                y1: 10,
            },
            Roi {
                x0: 0,
                y0: 0,
                x1: 11,
                y1: 10,
            },
            Roi {
                x0: 0,
                y0: 7,
                x1: 3,
                y1: 2,
            },
        ] {
            assert_eq!(bad.validate(10, 10), Err(RenderError::InvalidRoi(bad)));
        }
        let r = Roi {
            x0: 4,
            y0: 5,
            x1: 40,
            y1: 50,
        };
        assert_eq!(
            r.clamped(20, 30),
            Some(Roi {
                x0: 4,
                y0: 5,
                x1: 20,
                y1: 30
            })
        );
        assert_eq!(r.clamped(4, 30), None);
    }

    #[test]
    fn union_ignores_empty() {
        let a = Rect {
            x0: 1,
            y0: 2,
            x1: 3,
            y1: 4,
        };
        let b = Rect {
            x0: 0,
            y0: 3,
            x1: 2,
            y1: 9,
        };
        assert_eq!(Rect::EMPTY.union(&a), a);
        assert_eq!(a.union(&Rect::EMPTY), a);
        assert_eq!(
            a.union(&b),
            Rect {
                x0: 0,
                y0: 2,
                x1: 3,
                y1: 9
            }
        );
        assert!(Rect::EMPTY.is_empty());
    }
}
