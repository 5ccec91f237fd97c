//! The segment's side of a run: the segment sampled once per run ([`Sample`]), and the bases
//! drawn from that sample ([`Base`]: 4 wide, nearly coplanar points split into two crossing
//! segments with their affine invariants), each from its own random stream.

use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::pairs::angle;
use super::{MatchError, Super4pcsOptions};
use crate::pose::cloud::{CloudError, PointCloud};

/// Mixed into the seed of the segment subsampling so that it draws a different stream from
/// base selection.
const SAMPLE_SEED_SALT: u64 = 0x9e37_79b9_7f4a_7c15;

/// A base: 4 segment sample indices ordered as two segments `(0,1)` and `(2,3)`.
pub(super) struct Base {
    pub(super) idx: [usize; 4],
    pub(super) r1: f64,
    pub(super) r2: f64,
}

/// Sampled segment: points and (when normal tests are on) normals.
pub(super) struct Sample {
    pub(super) points: Vec<Point3<f64>>,
    pub(super) normals: Option<Vec<Vector3<f64>>>,
}

/// Validates the segment and samples it (voxel grid at δ, then a seeded subset).
pub(super) fn sample_segment(
    segment: &PointCloud,
    options: &Super4pcsOptions,
) -> Result<Sample, MatchError> {
    segment.validate().map_err(|e| match e {
        CloudError::NonFinite { index } => MatchError::NonFinite { index },
        CloudError::NormalsLength { points, normals } => {
            MatchError::NormalsLength { points, normals }
        }
        _ => MatchError::EmptySegment,
    })?;
    let use_normals = options.max_normal_difference.is_some();
    if use_normals {
        let normals = segment.normals.as_ref().ok_or(MatchError::MissingNormals)?;
        if let Some(index) = normals
            .iter()
            .position(|n| !n.iter().all(|c| c.is_finite()))
        {
            return Err(MatchError::NonFiniteNormal { index });
        }
    }
    let extent = segment.extent();
    if !(options.delta < extent && options.delta >= 1e-4 * extent) {
        return Err(MatchError::DeltaOutOfScale {
            delta: options.delta,
            extent,
        });
    }
    let cloud = if use_normals {
        segment.clone()
    } else {
        PointCloud::new(segment.points.clone())
    };
    let voxels =
        cloud
            .voxel_downsample(options.delta)
            .map_err(|_| MatchError::DeltaOutOfScale {
                delta: options.delta,
                extent,
            })?;
    let mut idx: Vec<usize> = (0..voxels.len()).collect();
    if idx.len() > options.sample_size {
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed ^ SAMPLE_SEED_SALT);
        for k in 0..options.sample_size {
            let j = rng.random_range(k..idx.len());
            idx.swap(k, j);
        }
        idx.truncate(options.sample_size);
        // Back to voxel order: consecutive LCP queries then fall in nearby tree cells.
        idx.sort_unstable();
    }
    if idx.len() < options.min_segment_points.max(4) {
        return Err(MatchError::TooFewPoints {
            got: idx.len(),
            needed: options.min_segment_points.max(4),
        });
    }
    let picked = voxels.select(&idx);
    Ok(Sample {
        points: picked.points,
        normals: picked.normals,
    })
}

/// Draws of a base that lies on one planar patch before such a base is accepted.
const FLAT_BASE_REDRAWS: usize = 8;

/// Draws a base, re-drawing (up to [`FLAT_BASE_REDRAWS`] times) bases whose four normals all
/// agree within the normal tolerance. Such a base lies on one planar patch and fixes only 3 of
/// the 6 degrees of freedom: every placement sliding over any planar model face is congruent
/// to it, so it yields thousands of sets that only LCP can tell apart, where a base spanning
/// two faces yields few. A segment that shows
/// only one face still gets flat bases after the re-draws.
pub(super) fn draw_base(
    sample: &Sample,
    max_diameter: f64,
    eps: f64,
    options: &Super4pcsOptions,
    rng: &mut ChaCha8Rng,
) -> Option<Base> {
    let (Some(tol), Some(normals)) = (options.max_normal_difference, &sample.normals) else {
        return select_base(&sample.points, max_diameter, eps, options, rng);
    };
    let mut last = None;
    for _ in 0..=FLAT_BASE_REDRAWS {
        let base = select_base(&sample.points, max_diameter, eps, options, rng);
        let Some(b) = &base else {
            continue;
        };
        let flat = (0..4)
            .all(|i| (i + 1..4).all(|j| angle(&normals[b.idx[i]], &normals[b.idx[j]]) <= tol));
        if !flat {
            return base;
        }
        last = base;
    }
    last
}

/// Draws a base as the reference code does (see the module docs). `None` if no wide,
/// nearly planar quadrilateral was found in this draw.
fn select_base(
    pts: &[Point3<f64>],
    max_diameter: f64,
    eps: f64,
    options: &Super4pcsOptions,
    rng: &mut ChaCha8Rng,
) -> Option<Base> {
    let n = pts.len();
    let max_d2 = max_diameter * max_diameter;
    let first = rng.random_range(0..n);
    let p0 = pts[first];
    let mut best: Option<(usize, usize, f64)> = None;
    for _ in 0..options.base_trials {
        let s = rng.random_range(0..n);
        let t = rng.random_range(0..n);
        let u = pts[s] - p0;
        let w = pts[t] - p0;
        let wide = u.cross(&w).norm();
        if wide > best.map_or(0.0, |b| b.2)
            && u.norm_squared() < max_d2
            && w.norm_squared() < max_d2
            && (pts[t] - pts[s]).norm_squared() < max_d2
        {
            best = Some((s, t, wide));
        }
    }
    let (s, t, _) = best?;
    let normal = (pts[s] - p0).cross(&(pts[t] - p0)).try_normalize(1e-12)?;
    // The 4th point: the one nearest the triangle's plane that keeps the base spread out
    // (reference: at least 0.2 × max base diameter from each corner).
    let too_close2 = (0.2 * max_diameter).powi(2);
    let corners = [first, s, t];
    let mut fourth: Option<(usize, f64)> = None;
    for (i, p) in pts.iter().enumerate() {
        if corners.iter().any(|&c| {
            (p - pts[c]).norm_squared() < too_close2 || (p - pts[c]).norm_squared() >= max_d2
        }) {
            continue;
        }
        let off = normal.dot(&(p - p0)).abs();
        if fourth.is_none_or(|f| off < f.1) {
            fourth = Some((i, off));
        }
    }
    let (f, _) = fourth?;
    let quad = [first, s, t, f];
    // Split into the two segments whose lines pass closest to each other.
    let splits = [[0, 1, 2, 3], [0, 2, 1, 3], [0, 3, 1, 2]];
    let (gap, order, r1, r2) = splits
        .iter()
        .map(|o| {
            let (g, r1, r2) = segment_closest(
                &pts[quad[o[0]]],
                &pts[quad[o[1]]],
                &pts[quad[o[2]]],
                &pts[quad[o[3]]],
            );
            (g, *o, r1, r2)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    // The invariant points of the matching model pairs lie `gap` apart too; beyond ε/2 the
    // base would only match thanks to noise.
    if gap > 0.5 * eps {
        return None;
    }
    Some(Base {
        idx: order.map(|k| quad[k]),
        r1,
        r2,
    })
}

/// Closest points of segments `p1p2` and `q1q2`: their distance and parameters along each.
fn segment_closest(
    p1: &Point3<f64>,
    p2: &Point3<f64>,
    q1: &Point3<f64>,
    q2: &Point3<f64>,
) -> (f64, f64, f64) {
    let u = p2 - p1;
    let v = q2 - q1;
    let w = p1 - q1;
    let a = u.dot(&u);
    let b = u.dot(&v);
    let c = v.dot(&v);
    let d = u.dot(&w);
    let e = v.dot(&w);
    let den = a * c - b * b;
    let mut s = if den > 1e-12 * a * c {
        ((b * e - c * d) / den).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = if c > 0.0 { (b * s + e) / c } else { 0.0 };
    if t < 0.0 {
        t = 0.0;
        s = if a > 0.0 {
            (-d / a).clamp(0.0, 1.0)
        } else {
            0.0
        };
    } else if t > 1.0 {
        t = 1.0;
        s = if a > 0.0 {
            ((b - d) / a).clamp(0.0, 1.0)
        } else {
            0.0
        };
    }
    let gap = (w + u * s - v * t).norm();
    (gap, s, t)
}
