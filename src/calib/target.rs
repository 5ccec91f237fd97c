//! The calibration target: an AprilGrid (Kalibr's board), `rows × cols` tag36h11 tags at a
//! fixed pitch, with its exact geometry in a small TOML file.
//!
//! Why an AprilGrid and not a ChArUco board: every tag carries its id, so each of its four
//! corners is identified on its own — a view with half the board out of frame or under a
//! reflection still gives correspondences; the AprilTag 3 detector is a maintained library
//! that builds from source here (OpenCV's ArUco module would bring all of OpenCV); and it is
//! the board robotics engineers already print for Kalibr.
//!
//! The target frame (Kalibr's): origin at the bottom-left corner of tag `first_id`'s black
//! square as printed, x to the right along a row, y up along a column, z out of the print
//! towards the viewer. Tag `first_id + r·cols + c` sits in row `r` (from the bottom) and column
//! `c`; its corners are listed bottom-left, bottom-right, top-right, top-left, the order the
//! detector reports them in.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::tags::{TAG_BLACK_CELLS, TAG_CELLS, Tag36h11};

/// What can be wrong with a target or its file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TargetError {
    /// The file cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a target description.
    #[error("{path}: not a calibration target file: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        reason: String,
    },
    /// A field holds an impossible value.
    #[error("{where_}: {field} = {value}: {reason}")]
    Invalid {
        /// The file, or "the target" for one made in code.
        where_: String,
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// Why it is refused.
        reason: String,
    },
}

/// The only tag family supported: tag36h11 (587 tags, 11-bit minimum distance), Kalibr's and
/// AprilTag's recommended one.
pub const FAMILY: &str = "tag36h11";

/// The file's fields, as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TargetFile {
    kind: String,
    family: String,
    rows: usize,
    cols: usize,
    tag_size_m: f64,
    spacing_ratio: f64,
    #[serde(default)]
    first_id: usize,
}

/// An AprilGrid's geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AprilGrid {
    /// Rows of tags.
    pub rows: usize,
    /// Tags per row.
    pub cols: usize,
    /// Side of a tag's black square, m.
    pub tag_size: f64,
    /// White gap between two tags' black squares, as a fraction of `tag_size` (Kalibr's
    /// `tagSpacing`).
    pub spacing_ratio: f64,
    /// The id of the tag in row 0, column 0.
    pub first_id: usize,
}

impl Default for AprilGrid {
    /// 4 × 6 tags of 32 mm (a 259 × 176 mm board: A4 landscape at 100 %): whole in the sim
    /// cell's camera from 0.3 m, its tags still 22 px wide from 0.9 m.
    fn default() -> Self {
        AprilGrid {
            rows: 4,
            cols: 6,
            tag_size: 0.032,
            spacing_ratio: 0.3,
            first_id: 0,
        }
    }
}

impl AprilGrid {
    /// Checks the geometry; `where_` names the file (or "the target") in errors.
    ///
    /// # Errors
    /// Fewer than 2 rows or columns, a tag size outside 5 mm – 1 m, a gap narrower than the
    /// tag's white border (the detector needs it) or wider than a tag, or ids past the
    /// family's 587.
    pub fn validated(self, where_: &str) -> Result<Self, TargetError> {
        let invalid = |field, value: String, reason: String| TargetError::Invalid {
            where_: where_.to_string(),
            field,
            value,
            reason,
        };
        if self.rows < 2 {
            return Err(invalid("rows", self.rows.to_string(), "at least 2".into()));
        }
        if self.cols < 2 {
            return Err(invalid("cols", self.cols.to_string(), "at least 2".into()));
        }
        if !(0.005..=1.0).contains(&self.tag_size) {
            return Err(invalid(
                "tag_size_m",
                self.tag_size.to_string(),
                "a tag's black square is 0.005 to 1 m wide".into(),
            ));
        }
        let min_spacing = 1.0 / TAG_BLACK_CELLS as f64;
        if !(min_spacing..=1.0).contains(&self.spacing_ratio) {
            return Err(invalid(
                "spacing_ratio",
                self.spacing_ratio.to_string(),
                format!(
                    "the gap must be {min_spacing} (one white cell) to 1 tag wide; Kalibr's is 0.3"
                ),
            ));
        }
        let family = Tag36h11::new().len();
        if self.first_id + self.rows * self.cols > family {
            return Err(invalid(
                "first_id",
                self.first_id.to_string(),
                format!(
                    "{} tags from id {} pass the family's last id {}",
                    self.rows * self.cols,
                    self.first_id,
                    family - 1
                ),
            ));
        }
        Ok(self)
    }

    /// Reads a target file.
    ///
    /// # Errors
    /// An unreadable file, unknown fields, another kind or family, or an invalid geometry.
    pub fn load(path: &Path) -> Result<Self, TargetError> {
        let text = std::fs::read_to_string(path).map_err(|source| TargetError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let file: TargetFile = toml::from_str(&text).map_err(|e| TargetError::Parse {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let where_ = path.display().to_string();
        let invalid = |field, value: &str, reason: &str| TargetError::Invalid {
            where_: where_.clone(),
            field,
            value: value.to_string(),
            reason: reason.to_string(),
        };
        if file.kind != "aprilgrid" {
            return Err(invalid(
                "kind",
                &file.kind,
                "only \"aprilgrid\" is supported",
            ));
        }
        if file.family != FAMILY {
            return Err(invalid(
                "family",
                &file.family,
                "only \"tag36h11\" is supported",
            ));
        }
        AprilGrid {
            rows: file.rows,
            cols: file.cols,
            tag_size: file.tag_size_m,
            spacing_ratio: file.spacing_ratio,
            first_id: file.first_id,
        }
        .validated(&where_)
    }

    /// The target file's text.
    pub fn to_toml(&self) -> String {
        let body = toml::to_string(&TargetFile {
            kind: "aprilgrid".into(),
            family: FAMILY.into(),
            rows: self.rows,
            cols: self.cols,
            tag_size_m: self.tag_size,
            spacing_ratio: self.spacing_ratio,
            first_id: self.first_id,
        })
        .expect("a target file serialises");
        format!(
            "# A physcell calibration target (AprilGrid, Kalibr's layout): tag ids from first_id,\n\
             # row by row from the bottom-left; tag_size_m is a tag's black square as printed —\n\
             # measure it on the print and correct it here.\n{body}"
        )
    }

    /// Distance between two neighbouring tags' origins, m.
    pub fn pitch(&self) -> f64 {
        self.tag_size * (1.0 + self.spacing_ratio)
    }

    /// How many tags the board has.
    pub fn tag_count(&self) -> usize {
        self.rows * self.cols
    }

    /// The ids on the board, row by row from the bottom.
    pub fn ids(&self) -> std::ops::Range<usize> {
        self.first_id..self.first_id + self.tag_count()
    }

    /// Tag `id`'s four corners in the target frame (bottom-left, bottom-right, top-right,
    /// top-left); `None` for an id not on the board.
    pub fn corners(&self, id: usize) -> Option<[Point3<f64>; 4]> {
        if !self.ids().contains(&id) {
            return None;
        }
        let k = id - self.first_id;
        let (x, y) = (
            (k % self.cols) as f64 * self.pitch(),
            (k / self.cols) as f64 * self.pitch(),
        );
        let s = self.tag_size;
        Some([
            Point3::new(x, y, 0.0),
            Point3::new(x + s, y, 0.0),
            Point3::new(x + s, y + s, 0.0),
            Point3::new(x, y + s, 0.0),
        ])
    }

    /// The white margin around the outermost tags' black squares, m: the gap, and never less
    /// than two cells (the detector needs a white ring around each tag).
    pub fn margin(&self) -> f64 {
        (self.spacing_ratio * self.tag_size).max(2.0 * self.cell())
    }

    /// The printed board's lower-left and upper-right corners in the target frame, margin
    /// included.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        let m = self.margin();
        let span = |n: usize| (n - 1) as f64 * self.pitch() + self.tag_size;
        ([-m, -m], [span(self.cols) + m, span(self.rows) + m])
    }

    /// The board's centre in the target frame.
    pub fn centre(&self) -> Point3<f64> {
        let (lo, hi) = self.bounds();
        Point3::new(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0)
    }

    /// Side of one code cell, m.
    fn cell(&self) -> f64 {
        self.tag_size / TAG_BLACK_CELLS as f64
    }

    /// Every black cell of the board as `(x, y, side)`: its lower-left corner in the target
    /// frame and its side, m.
    pub fn black_cells(&self, family: &Tag36h11) -> Vec<(f64, f64, f64)> {
        let cell = self.cell();
        let border = (TAG_CELLS - TAG_BLACK_CELLS) / 2;
        let mut out = Vec::new();
        for id in self.ids() {
            let cells = family.cells(id).expect("validated ids are in the family");
            let origin = self.corners(id).expect("the board's own id")[0];
            for (row, line) in cells.iter().enumerate() {
                for (col, &black) in line.iter().enumerate() {
                    if black {
                        // Image row 0 is the tag's top; the target's y goes up.
                        let x = origin.x + (col as f64 - border as f64) * cell;
                        let y =
                            origin.y + (TAG_CELLS - 1 - row) as f64 * cell - border as f64 * cell;
                        out.push((x, y, cell));
                    }
                }
            }
        }
        out
    }

    /// The board as a grey image at `pixels_per_m` (row 0 at the top, margin included; 0 black,
    /// 255 white); each pixel takes the colour at its centre. Returns `(width, height, pixels)`.
    pub fn raster(&self, family: &Tag36h11, pixels_per_m: f64) -> (usize, usize, Vec<u8>) {
        let (lo, hi) = self.bounds();
        let width = ((hi[0] - lo[0]) * pixels_per_m).round() as usize;
        let height = ((hi[1] - lo[1]) * pixels_per_m).round() as usize;
        let mut pixels = vec![255u8; width * height];
        for (x, y, side) in self.black_cells(family) {
            // Pixel columns whose centres fall inside [x, x + side).
            let span = |from: f64, to: f64, n: usize| {
                let a = ((from * pixels_per_m - 0.5).ceil().max(0.0)) as usize;
                let b = ((to * pixels_per_m - 0.5).ceil().max(0.0) as usize).min(n);
                a..b
            };
            let cols = span(x - lo[0], x + side - lo[0], width);
            // Row 0 is the board's top (largest y).
            let rows = span(hi[1] - (y + side), hi[1] - y, height);
            for r in rows {
                pixels[r * width + cols.start..r * width + cols.end].fill(0);
            }
        }
        (width, height, pixels)
    }

    /// A one-page PDF of the board at its true size (vector squares, so any printer draws the
    /// edges sharp), with a caption naming the geometry: an A4 landscape page when the board
    /// fits on one with 15 mm to spare, else the board plus 15 mm all round.
    pub fn pdf(&self, family: &Tag36h11) -> Vec<u8> {
        const PT_PER_M: f64 = 72.0 / 0.0254;
        const PAGE_MARGIN: f64 = 0.015;
        const A4_LANDSCAPE: [f64; 2] = [0.297, 0.210];
        let (lo, hi) = self.bounds();
        let page = [0, 1].map(|i| (hi[i] - lo[i] + 2.0 * PAGE_MARGIN).max(A4_LANDSCAPE[i]));
        let (page_w, page_h) = (page[0] * PT_PER_M, page[1] * PT_PER_M);
        // The board centred on the page.
        let offset = [0, 1].map(|i| 0.5 * (page[i] - (hi[i] - lo[i])) - lo[i]);
        let to_page = |x: f64, y: f64| ((x + offset[0]) * PT_PER_M, (y + offset[1]) * PT_PER_M);
        let mut content = String::from("0 g\n");
        for (x, y, side) in self.black_cells(family) {
            let (px, py) = to_page(x, y);
            let _ = writeln!(
                content,
                "{px:.3} {py:.3} {0:.3} {0:.3} re f",
                side * PT_PER_M
            );
        }
        let _ = writeln!(
            content,
            "BT /F1 7 Tf {:.2} {:.2} Td (physcell AprilGrid {}x{} {FAMILY}, tags {:.1} mm, \
             spacing {}, ids {}-{}: print at 100 %, no scaling) Tj ET",
            PAGE_MARGIN * PT_PER_M,
            0.4 * PAGE_MARGIN * PT_PER_M,
            self.rows,
            self.cols,
            self.tag_size * 1000.0,
            self.spacing_ratio,
            self.ids().start,
            self.ids().end - 1
        );
        let objects = [
            "<< /Type /Catalog /Pages 2 0 R >>".to_string(),
            "<< /Type /Pages /Kids [3 0 R] /Count 1 >>".to_string(),
            format!(
                "<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {page_w:.3} {page_h:.3}] \
                 /Contents 4 0 R /Resources << /Font << /F1 5 0 R >> >> >>"
            ),
            format!(
                "<< /Length {} >>\nstream\n{content}endstream",
                content.len()
            ),
            "<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica >>".to_string(),
        ];
        let mut out = b"%PDF-1.4\n".to_vec();
        let mut offsets = Vec::new();
        for (i, body) in objects.iter().enumerate() {
            offsets.push(out.len());
            out.extend_from_slice(format!("{} 0 obj\n{body}\nendobj\n", i + 1).as_bytes());
        }
        let xref = out.len();
        let mut table = format!("xref\n0 {}\n0000000000 65535 f \n", objects.len() + 1);
        for o in offsets {
            let _ = writeln!(table, "{o:010} 00000 n ");
        }
        let _ = write!(
            table,
            "trailer\n<< /Size {} /Root 1 0 R >>\nstartxref\n{xref}\n%%EOF\n",
            objects.len() + 1
        );
        out.extend_from_slice(table.as_bytes());
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_file_round_trips_and_bad_fields_are_named() {
        let grid = AprilGrid {
            rows: 4,
            cols: 3,
            tag_size: 0.04,
            spacing_ratio: 0.25,
            first_id: 10,
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("target.toml");
        std::fs::write(&path, grid.to_toml()).unwrap();
        assert_eq!(AprilGrid::load(&path).unwrap(), grid);

        for (text, field) in [
            ("tag_size_m = 0.04", "tag_size_m = -0.04"),
            ("rows = 4", "rows = 1"),
            ("spacing_ratio = 0.25", "spacing_ratio = 0.05"),
            ("first_id = 10", "first_id = 580"),
        ] {
            std::fs::write(&path, grid.to_toml().replace(text, field)).unwrap();
            let e = AprilGrid::load(&path).unwrap_err().to_string();
            let name = field.split(' ').next().unwrap();
            assert!(e.contains(name) && e.contains("target.toml"), "{e}");
        }
        std::fs::write(&path, grid.to_toml().replace("aprilgrid", "charuco")).unwrap();
        assert!(
            AprilGrid::load(&path)
                .unwrap_err()
                .to_string()
                .contains("kind")
        );
        std::fs::write(&path, "rows = [").unwrap();
        assert!(matches!(
            AprilGrid::load(&path),
            Err(TargetError::Parse { .. })
        ));
    }

    #[test]
    fn corners_follow_the_layout_and_the_raster_draws_them() {
        let grid = AprilGrid::default();
        let c = grid.corners(7).unwrap(); // row 1, column 1
        assert!((c[0].x - grid.pitch()).abs() < 1e-12 && (c[0].y - grid.pitch()).abs() < 1e-12);
        assert!((c[2].x - c[0].x - grid.tag_size).abs() < 1e-12);
        assert!(grid.corners(30).is_none());

        // At 8 pixels per cell every cell is exactly 8 × 8 pixels: the black square of tag 0
        // starts one margin in from the image's bottom-left.
        let family = Tag36h11::new();
        let ppm = 8.0 / grid.cell();
        let (w, h, px) = grid.raster(&family, ppm);
        let m = (grid.margin() * ppm).round() as usize;
        let at = |x: usize, y_from_bottom: usize| px[(h - 1 - y_from_bottom) * w + x];
        assert_eq!(at(m, m), 0);
        assert_eq!(at(m - 1, m), 255);
        assert_eq!(at(m, m - 1), 255);
        // A tag's black border runs its whole side.
        let side = (grid.tag_size * ppm).round() as usize;
        assert!((m..m + side).all(|x| at(x, m) == 0));
        assert_eq!(at(m + side, m), 255);
    }

    #[test]
    fn the_pdf_is_well_formed_with_a_true_size_page() {
        let grid = AprilGrid::default();
        let pdf = grid.pdf(&Tag36h11::new());
        let text = String::from_utf8(pdf.clone()).unwrap();
        assert!(text.starts_with("%PDF-1.4") && text.ends_with("%%EOF\n"));
        // The xref offsets point at the objects.
        let start: usize = text
            .rsplit("startxref\n")
            .next()
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(text[start..].starts_with("xref"));
        let first: usize = text[start..].lines().nth(3).unwrap()[..10].parse().unwrap();
        assert!(text[first..].starts_with("1 0 obj"));
        // The default board fits A4 landscape; a larger one gets a page of its own size.
        assert!(text.contains(&format!(
            "/MediaBox [0 0 {:.3} {:.3}]",
            0.297 * 72.0 / 0.0254,
            0.210 * 72.0 / 0.0254
        )));
        let big = AprilGrid {
            rows: 6,
            cols: 8,
            tag_size: 0.05,
            ..grid
        };
        let text = String::from_utf8(big.pdf(&Tag36h11::new())).unwrap();
        let (lo, hi) = big.bounds();
        let width_pt = (hi[0] - lo[0] + 0.03) * 72.0 / 0.0254;
        assert!(text.contains(&format!("/MediaBox [0 0 {width_pt:.3}")));
    }
}
