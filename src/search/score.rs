//! The render score of a scene hypothesis (the paper's `C(I_D, T_1:N)`): the tree's objects
//! rendered at their poses, compared with the observed depth pixel by pixel, over the pixels
//! that matter — those the tree's detections observe off the resting surface and those its
//! objects cover in the render where the sensor returned a depth. A pixel agrees when the
//! depths differ by less than ε. The score is the fraction of agreeing pixels, in [0, 1]; the
//! paper counted them, which ties its exploration constant to the image size (see
//! [`super::SearchOptions::exploration`]).
//!
//! A rendered pixel without an observed depth is left out rather than counted against the
//! pose: depth sensors return nothing on faces seen at grazing angles and along depth edges,
//! so the truth renders into holes as often as a wrong pose does. Counted as disagreeing, the
//! holes favoured poses turned to hide the faces the sensor could not see (measured: a fully
//! visible soap whose side and top faces had no returns scored 0.60 at its true pose and 0.71
//! turned by 39°).
//!
//! With [`super::SearchOptions::owned_pixels`] a rendered pixel does not agree where other
//! detections observe it — the tree's or another tree's — and the detection of the object
//! rendered there does not: an object placed over another object's pixels is not credited
//! for explaining them.
//!
//! Only a region of interest is rendered and scanned: the tree's detection boxes and the
//! projected bounding boxes of the placed objects, which contain every pixel of both sets.

use super::SearchError;
use super::expand::{Placed, SearchContext, Workspace};
use crate::config::CameraIntrinsics;
use crate::render::{Instance, Roi, projected_extent};

/// The observed side of a tree's score, built once per tree.
#[derive(Debug, Clone)]
pub struct TreePixels {
    /// Row-major, the image's size: which detections observe each pixel (bit `k` for the
    /// tree's `k`-th object, [`OUTSIDE_TREE`] for any detection of another tree; 0: none).
    /// Off-surface pixels of a detection only.
    owners: Vec<u64>,
    /// The owner bits each object of the context may agree on: its own bit; for the tree's
    /// objects past the 63rd, which share every bit but [`OUTSIDE_TREE`], any of the tree's
    /// owners (ownership is not enforced against them); every bit when ownership is off; 0
    /// for objects outside the tree.
    bit: Vec<u64>,
    /// Union of the tree's detection boxes.
    roi: Roi,
}

/// The owner bit of pixels that detections outside the tree observe. They count for the
/// ownership rule only: they are not the tree's pixels, so an object rendered elsewhere does
/// not lose them.
const OUTSIDE_TREE: u64 = 1 << 63;

impl TreePixels {
    /// The observed pixels and boxes of the objects `tree` (indices into `context.objects`),
    /// and what each may agree on under the options' `owned_pixels`.
    pub fn new(context: &SearchContext<'_>, tree: &[usize]) -> Self {
        let k = &context.observation.intrinsics;
        let mut owners = vec![0u64; (k.width * k.height) as usize];
        let mut bit = vec![0u64; context.objects.len()];
        let mut roi: Option<Roi> = None;
        for (i, object) in context.objects.iter().enumerate() {
            if !tree.contains(&i) {
                for &p in &object.pixels {
                    owners[p as usize] |= OUTSIDE_TREE;
                }
            }
        }
        for (n, &i) in tree.iter().enumerate() {
            let object = &context.objects[i];
            let own = if n < 63 { 1u64 << n } else { !OUTSIDE_TREE };
            bit[i] = if context.options.owned_pixels {
                own
            } else {
                u64::MAX
            };
            for &p in &object.pixels {
                owners[p as usize] |= own;
            }
            roi = Some(roi.map_or(object.roi, |r| r.union(&object.roi)));
        }
        TreePixels {
            owners,
            bit,
            roi: roi.unwrap_or(Roi {
                x0: 0,
                y0: 0,
                x1: 1,
                y1: 1,
            }),
        }
    }

    /// Whether a pixel rendered by `object` (index into the context's objects) may agree:
    /// not where other detections observe the pixel and `object`'s own does not
    /// (with ownership on). Pixels no detection observes (the band along the resting surface,
    /// outside every box) agree as in the paper's score.
    #[inline]
    fn may_agree(&self, pixel: usize, object: usize) -> bool {
        let owners = self.owners[pixel];
        owners == 0 || owners & self.bit[object] != 0
    }
}

/// Renders `placed` into `workspace`'s renderer over the region that covers them and the
/// tree's boxes; returns that region.
fn render_placed<'a>(
    context: &SearchContext<'a>,
    workspace: &mut Workspace<'a>,
    tree: &TreePixels,
    placed: &[Placed],
) -> Result<Roi, SearchError> {
    let k = &context.observation.intrinsics;
    let mut roi = tree.roi;
    workspace.instances.clear();
    for (n, p) in placed.iter().enumerate() {
        let mesh = context.objects[p.object].mesh;
        roi = roi.union(&projected_box(mesh, p, k).unwrap_or(Roi::full(k.width, k.height)));
        workspace
            .instances
            .push(Instance::new(mesh, p.pose, (n + 1) as u16));
    }
    let roi = roi
        .clamped(k.width, k.height)
        .unwrap_or(Roi::full(k.width, k.height));
    workspace
        .renderer
        .render_depth(k, &workspace.instances, Some(roi))?;
    Ok(roi)
}

/// The score of the complete tree state `placed` (see the module doc).
///
/// # Errors
/// The renderer refusing a pose (non-finite).
pub fn render_score<'a>(
    context: &SearchContext<'a>,
    workspace: &mut Workspace<'a>,
    tree: &TreePixels,
    placed: &[Placed],
) -> Result<f64, SearchError> {
    let roi = render_placed(context, workspace, tree, placed)?;
    let epsilon = context.options.depth_tolerance as f32;
    let width = context.observation.intrinsics.width as usize;
    let (rendered, ids) = (workspace.renderer.depth(), workspace.renderer.ids());
    let observed = &context.observation.depth;
    let (mut considered, mut agreeing) = (0u32, 0u32);
    for y in roi.y0 as usize..roi.y1 as usize {
        let row = y * width;
        for i in row + roi.x0 as usize..row + roi.x1 as usize {
            let (r, o) = (rendered[i], observed[i]);
            if (r > 0.0 && o > 0.0) || tree.owners[i] & !OUTSIDE_TREE != 0 {
                considered += 1;
                agreeing += u32::from(
                    r > 0.0
                        && (r - o).abs() < epsilon
                        && tree.may_agree(i, placed[usize::from(ids[i] - 1)].object),
                );
            }
        }
    }
    Ok(if considered == 0 {
        0.0
    } else {
        f64::from(agreeing) / f64::from(considered)
    })
}

/// Per placed object, the same agreement over its own pixels: those its detection observes
/// (unless another placed object is rendered in front there) and those it covers in the
/// render where the sensor returned a depth. The confidence reported with each estimate.
///
/// # Errors
/// As [`render_score`].
pub fn object_scores<'a>(
    context: &SearchContext<'a>,
    workspace: &mut Workspace<'a>,
    tree: &TreePixels,
    placed: &[Placed],
) -> Result<Vec<f64>, SearchError> {
    let roi = render_placed(context, workspace, tree, placed)?;
    let epsilon = context.options.depth_tolerance as f32;
    let width = context.observation.intrinsics.width as usize;
    let (rendered, ids) = (workspace.renderer.depth(), workspace.renderer.ids());
    let observed = &context.observation.depth;
    let mut considered = vec![0u32; placed.len()];
    let mut agreeing = vec![0u32; placed.len()];
    for y in roi.y0 as usize..roi.y1 as usize {
        for i in y * width + roi.x0 as usize..y * width + roi.x1 as usize {
            let (r, o) = (rendered[i], observed[i]);
            if ids[i] > 0 && o > 0.0 {
                let n = usize::from(ids[i] - 1);
                considered[n] += 1;
                agreeing[n] +=
                    u32::from((r - o).abs() < epsilon && tree.may_agree(i, placed[n].object));
            }
        }
    }
    for (n, p) in placed.iter().enumerate() {
        for &i in &context.objects[p.object].pixels {
            // Covered pixels were counted above; behind another object is not a miss.
            considered[n] += u32::from(ids[i as usize] == 0);
        }
    }
    Ok(considered
        .iter()
        .zip(&agreeing)
        .map(|(&c, &a)| {
            if c == 0 {
                0.0
            } else {
                f64::from(a) / f64::from(c)
            }
        })
        .collect())
}

/// Pixel box of the model's bounding box at `placed.pose`; `None` when a corner is behind the
/// camera (the caller then takes the whole image).
fn projected_box(
    mesh: &crate::geometry::Mesh,
    placed: &Placed,
    k: &CameraIntrinsics,
) -> Option<Roi> {
    let e = projected_extent(k, mesh, &[placed.pose])?;
    let clamp = |v: f64, hi: u32| v.clamp(0.0, f64::from(hi)) as u32;
    Some(Roi {
        x0: clamp(e.u0.floor(), k.width),
        y0: clamp(e.v0.floor(), k.height),
        x1: clamp(e.u1.ceil() + 1.0, k.width),
        y1: clamp(e.v1.ceil() + 1.0, k.height),
    })
}
