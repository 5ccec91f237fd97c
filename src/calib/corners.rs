//! Sub-pixel tag corners: each side of a tag's black square refined as a straight line fitted
//! to the edge's gradient peaks, the corners as the lines' intersections.
//!
//! Why not the detector's corners: AprilTag 3's edge refinement gets within a few tenths of a
//! pixel; calibration wants better, and a side spans 20–200 edge samples whose errors average
//! out in a line fit. The sides are fitted straight in the image as it is: over a tag a few
//! centimetres across a lens bends them by a small fraction of a pixel, and the corners are
//! undistorted afterwards ([`super::board::observe_board`]; measured through a D435-like lens:
//! 0.06 px worst, 3.3 px with the lens ignored).
//!
//! Each sample searches along the side's normal, within 0.9 of a code cell across the tag (so
//! the search never reaches the next rising edge inside it), for the steepest dark-to-bright step going
//! outwards; the edge is placed at the centroid of the profile's gradient. The line is the weighted total least squares fit of the
//! edge points (weights: the gradient), refit twice from the refined corners.

use nalgebra::{Matrix2, Vector2};

use super::tags::{TAG_BLACK_CELLS, TagDetection};

/// A grey image for sampling between pixels.
#[derive(Debug, Clone, Copy)]
pub struct GrayImage<'a> {
    /// Pixels, row-major, 0 black.
    pub pixels: &'a [u8],
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
}

impl GrayImage<'_> {
    /// Bilinear intensity at `(u, v)` (pixel centres at integers); `None` outside the image.
    fn at(&self, u: f64, v: f64) -> Option<f64> {
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let (x0, y0) = (u.floor() as usize, v.floor() as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let (fx, fy) = (u - x0 as f64, v - y0 as f64);
        let p = |x: usize, y: usize| f64::from(self.pixels[y * self.width + x]);
        let top = p(x0, y0) + fx * (p(x0 + 1, y0) - p(x0, y0));
        let bottom = p(x0, y0 + 1) + fx * (p(x0 + 1, y0 + 1) - p(x0, y0 + 1));
        Some(top + fy * (bottom - top))
    }
}

/// Search step along the normal, pixels.
const STEP: f64 = 0.1;
/// Line fits per side: each recentres the search profiles on the last fit.
const ITERATIONS: usize = 3;
/// The search's reach each way once the profiles are centred on a fit, pixels.
const CENTRED_REACH: f64 = 1.5;
/// Edge samples per pixel of side length (at least [`MIN_SAMPLES`]).
const SAMPLES_PER_PIXEL: f64 = 1.0;
/// The fewest samples along a side.
const MIN_SAMPLES: usize = 8;

/// A tag's refined corners and how sharp its edges were.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefinedTag {
    /// The tag's id.
    pub id: usize,
    /// Corners in the detector's order (bottom-left, bottom-right, top-right, top-left).
    pub corners: [[f64; 2]; 4],
    /// The edges' median width, pixels: the contrast across an edge over its steepest
    /// gradient. A sharp edge is about 1 px; blur widens it.
    pub edge_width: f64,
}

/// How close to the image's border a corner may be, pixels: nearer, part of its edges'
/// search profiles would fall outside and the corner would be extrapolated, not measured.
const BORDER: f64 = 4.0;

/// Refines `tag`'s corners in `image`; `None` when a corner is not well inside the image or a
/// side has too few usable edge samples (too faint, too small).
pub fn refine_tag(image: &GrayImage<'_>, tag: &TagDetection) -> Option<RefinedTag> {
    let inside = |c: &[f64; 2]| {
        c[0] >= BORDER
            && c[1] >= BORDER
            && c[0] <= image.width as f64 - 1.0 - BORDER
            && c[1] <= image.height as f64 - 1.0 - BORDER
    };
    if !tag.corners.iter().all(inside) {
        return None;
    }
    let mut corners = tag.corners;
    // Edge widths from the first, widest search: the centred ones see too little of a blurred
    // edge to measure its width.
    let mut widths = Vec::new();
    for iteration in 0..ITERATIONS {
        let mut lines = [Line::default(); 4];
        for (side, line) in lines.iter_mut().enumerate() {
            let (a, b) = (corners[side], corners[(side + 1) % 4]);
            // The tag's width across this side (to the opposite side's middle): under
            // foreshortening it is not this side's length.
            let (c, d) = (corners[(side + 2) % 4], corners[(side + 3) % 4]);
            let across = distance_to_line(a, b, [0.5 * (c[0] + d[0]), 0.5 * (c[1] + d[1])]);
            let first = iteration == 0;
            *line = fit_side(image, a, b, across, !first, first.then_some(&mut widths))?;
        }
        for (k, corner) in corners.iter_mut().enumerate() {
            // Corner k joins side k−1 (ending at it) and side k (starting at it).
            *corner = lines[(k + 3) % 4].intersect(&lines[k])?;
        }
    }
    widths.sort_by(f64::total_cmp);
    Some(RefinedTag {
        id: tag.id,
        corners,
        edge_width: widths[widths.len() / 2],
    })
}

/// A line `n · p = c` with a unit normal.
#[derive(Debug, Clone, Copy, Default)]
struct Line {
    n: Vector2<f64>,
    c: f64,
}

impl Line {
    fn intersect(&self, other: &Line) -> Option<[f64; 2]> {
        let m = Matrix2::new(self.n.x, self.n.y, other.n.x, other.n.y);
        let p = m.try_inverse()? * Vector2::new(self.c, other.c);
        Some([p.x, p.y])
    }
}

/// The distance from `p` to the line through `a` and `b`.
fn distance_to_line(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (a, b, p) = (Vector2::from(a), Vector2::from(b), Vector2::from(p));
    let d = b - a;
    let n = d.norm();
    if n == 0.0 {
        return 0.0;
    }
    (d.x * (p - a).y - d.y * (p - a).x).abs() / n
}

/// Fits the side from corner `a` to corner `b` of a tag `across` pixels wide perpendicular
/// to it (which side is out is found from the data, not assumed), pushing each sample's edge
/// width to `widths` when given. The first search reaches 0.9 of a code cell each way (inwards, the next
/// dark-to-bright step is at least two cells in; the bright-to-dark one at one cell adds
/// nothing, negative steps being ignored); `centred` searches, on a line already fitted,
/// reach [`CENTRED_REACH`] at most.
fn fit_side(
    image: &GrayImage<'_>,
    a: [f64; 2],
    b: [f64; 2],
    across: f64,
    centred: bool,
    mut widths: Option<&mut Vec<f64>>,
) -> Option<Line> {
    let (a, b) = (Vector2::from(a), Vector2::from(b));
    let along = b - a;
    let length = along.norm();
    if length < 4.0 {
        return None;
    }
    let dir = along / length;
    let normal = Vector2::new(-dir.y, dir.x);
    let mut reach = (0.9 * across / TAG_BLACK_CELLS as f64).clamp(0.75, 4.0);
    if centred {
        // The line is within a fraction of a pixel: the transition (±1 px for a sharp edge)
        // is all the profile needs, and every sample more only adds noise to the centroid.
        reach = reach.min(CENTRED_REACH);
    }
    let count = ((length * SAMPLES_PER_PIXEL) as usize).max(MIN_SAMPLES);
    let steps = (reach / STEP).round() as i32;
    let mut points = Vec::with_capacity(count);
    let mut profile = Vec::with_capacity(2 * steps as usize + 1);
    // Which way is out (dark to bright): decided by the sum over all samples, so one noisy
    // sample cannot flip a side.
    let mut outward = 0.0;
    let mut samples = Vec::with_capacity(count);
    for i in 0..count {
        // Away from the corners, where the neighbouring side bends the profile.
        let t = 0.12 + 0.76 * (i as f64 + 0.5) / count as f64;
        let p = a + along * t;
        profile.clear();
        for s in -steps..=steps {
            let q = p + normal * (f64::from(s) * STEP);
            match image.at(q.x, q.y) {
                Some(v) => profile.push(v),
                None => break,
            }
        }
        if profile.len() != 2 * steps as usize + 1 {
            continue;
        }
        outward += profile[profile.len() - 1] - profile[0];
        samples.push((p, profile.clone()));
    }
    let sign = if outward >= 0.0 { 1.0 } else { -1.0 };
    for (p, profile) in &samples {
        let g: Vec<f64> = profile
            .windows(2)
            .map(|w| sign * (w[1] - w[0]) / STEP)
            .collect();
        let peak = g.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let contrast = sign * (profile[profile.len() - 1] - profile[0]);
        if peak <= 0.0 || contrast < 20.0 {
            continue;
        }
        // The edge is the centroid of the gradient over the whole profile: for a step seen
        // through any symmetric blur (a pixel's area, a lens) that is the step's position when
        // the profile holds the whole transition, which it does once the side's line is
        // within a fraction of a pixel — hence the iterations; the peak alone is only known
        // to within the spacing of the pixels it is interpolated from.
        let (mut mass, mut moment) = (0.0, 0.0);
        for (j, &gj) in g.iter().enumerate() {
            let w = gj.max(0.0);
            mass += w;
            moment += w * j as f64;
        }
        // Gradient sample j lies between profile samples j and j + 1.
        let s = (moment / mass + 0.5 - f64::from(steps)) * STEP;
        points.push((p + normal * s, peak));
        if let Some(widths) = widths.as_deref_mut() {
            widths.push(contrast / peak);
        }
    }
    if points.len() < MIN_SAMPLES / 2 {
        return None;
    }
    fit_line(&points)
}

/// Weighted total least squares: the line through the weighted centroid along the scatter's
/// principal direction.
fn fit_line(points: &[(Vector2<f64>, f64)]) -> Option<Line> {
    let total: f64 = points.iter().map(|(_, w)| w).sum();
    if total <= 0.0 {
        return None;
    }
    let centroid = points.iter().map(|(p, w)| p * *w).sum::<Vector2<f64>>() / total;
    let mut scatter = Matrix2::zeros();
    for (p, w) in points {
        let d = p - centroid;
        scatter += d * d.transpose() * *w;
    }
    let eig = scatter.symmetric_eigen();
    let k = if eig.eigenvalues[0] < eig.eigenvalues[1] {
        0
    } else {
        1
    };
    let n = eig.eigenvectors.column(k).into_owned();
    Some(Line {
        n,
        c: n.dot(&centroid),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A dark square of side `s` at `(x0, y0)` rotated by `angle` about its centre, rendered
    /// with 32×32 supersampling (a camera's pixel integrates its area; the edge is then where
    /// it is to 1/64 px).
    fn square_image(x0: f64, y0: f64, s: f64, angle: f64) -> (Vec<u8>, [[f64; 2]; 4]) {
        let (w, h) = (120, 120);
        let (c, sn) = (angle.cos(), angle.sin());
        let centre = Vector2::new(x0 + s / 2.0, y0 + s / 2.0);
        let corner = |dx: f64, dy: f64| {
            let d = Vector2::new(dx, dy);
            let r = Vector2::new(c * d.x - sn * d.y, sn * d.x + c * d.y);
            let p = centre + r;
            [p.x, p.y]
        };
        let half = s / 2.0;
        // Bottom-left, bottom-right, top-right, top-left with y down: (−,+), (+,+), (+,−), (−,−).
        let corners = [
            corner(-half, half),
            corner(half, half),
            corner(half, -half),
            corner(-half, -half),
        ];
        let mut pixels = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut dark = 0;
                for sy in 0..32 {
                    for sx in 0..32 {
                        let p = Vector2::new(
                            x as f64 - 0.5 + (sx as f64 + 0.5) / 32.0,
                            y as f64 - 0.5 + (sy as f64 + 0.5) / 32.0,
                        ) - centre;
                        let q = Vector2::new(c * p.x + sn * p.y, -sn * p.x + c * p.y);
                        if q.x.abs() < half && q.y.abs() < half {
                            dark += 1;
                        }
                    }
                }
                pixels[y * w + x] = (230.0 - 200.0 * f64::from(dark) / 1024.0).round() as u8;
            }
        }
        (pixels, corners)
    }

    #[test]
    fn rough_corners_are_refined_to_a_few_hundredths_of_a_pixel() {
        for angle in [0.0f64, 0.3, 1.0] {
            let (pixels, truth) = square_image(30.3, 35.7, 48.0, angle);
            let image = GrayImage {
                pixels: &pixels,
                width: 120,
                height: 120,
            };
            // The detector's corners, off by up to 0.8 px.
            let rough = [[0.8, -0.5], [-0.6, 0.7], [0.4, 0.6], [-0.7, -0.4]];
            let tag = TagDetection {
                id: 3,
                corners: std::array::from_fn(|k| {
                    [truth[k][0] + rough[k][0], truth[k][1] + rough[k][1]]
                }),
                decision_margin: 100.0,
                hamming: 0,
            };
            let refined = refine_tag(&image, &tag).unwrap();
            for (k, (r, t)) in refined.corners.iter().zip(&truth).enumerate() {
                let e = (r[0] - t[0]).hypot(r[1] - t[1]);
                assert!(e < 0.05, "angle {angle}, corner {k}: {e} px");
            }
            assert!(refined.edge_width < 1.6, "{}", refined.edge_width);
        }
    }

    #[test]
    fn a_side_out_of_the_image_gives_nothing() {
        let (pixels, truth) = square_image(30.0, 30.0, 48.0, 0.0);
        let image = GrayImage {
            pixels: &pixels,
            width: 120,
            height: 120,
        };
        let mut corners = truth;
        corners[1][0] += 200.0;
        corners[2][0] += 200.0;
        let tag = TagDetection {
            id: 0,
            corners,
            decision_margin: 1.0,
            hamming: 0,
        };
        assert!(refine_tag(&image, &tag).is_none());
    }
}
