//! Exact labels of a rendered image: each instance's full mask (the instance rendered alone),
//! its visible mask (its pixels in the scene's instance image), their boxes, pixel counts and
//! visible fraction (BOP's `scene_gt_info.json`), and the per-pixel class image.
//!
//! Both masks come from the same rasteriser with the same fill rule, so the visible mask is a
//! subset of the full one pixel for pixel, and every number in `scene_gt_info.json` is a count
//! over the mask files written beside it.

use nalgebra::Isometry3;

use super::bop::GtInfoEntry;
use crate::config::CameraIntrinsics;
use crate::geometry::Mesh;
use crate::geometry::mesh_ops::MeshOps;
use crate::render::{Instance, PixelExtent, RenderError, Renderer, Roi, projected_extent};

/// An object instance in a rendered image.
#[derive(Debug, Clone, Copy)]
pub struct LabelInstance<'a> {
    /// Its mesh (model frame).
    pub mesh: &'a Mesh,
    /// `T_camera_object`.
    pub pose: Isometry3<f64>,
    /// Its id in the scene's instance image.
    pub instance: u16,
    /// BOP `obj_id`.
    pub obj_id: u32,
}

/// The labels of one instance seen in an image.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceLabel {
    /// BOP `obj_id`.
    pub obj_id: u32,
    /// Its id in the scene's instance image.
    pub instance: u16,
    /// `T_camera_object`.
    pub pose: Isometry3<f64>,
    /// Every pixel the object covers, occluders ignored: 255 inside, 0 outside.
    pub mask: Vec<u8>,
    /// The pixels where it is the nearest surface: 255 inside, 0 outside.
    pub mask_visib: Vec<u8>,
    /// Boxes, pixel counts and visible fraction.
    pub info: GtInfoEntry,
}

/// Which instances an image's labels list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Listed {
    /// Only instances covering at least one pixel (training data: nothing to learn from the
    /// others).
    Seen,
    /// Every instance, in input order, so that a label's index is the instance's index in the
    /// scene in every image (evaluation scenes refer to objects by that index).
    All,
}

/// The labels of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageLabels {
    /// The listed instances, in input order.
    pub instances: Vec<InstanceLabel>,
    /// `obj_id` of the visible surface per pixel, 0 for background and supports,
    /// [`UNLABELED_CLASS`] for surfaces known to be an object the labels do not name.
    pub class: Vec<u16>,
}

/// The class-image value of a pixel that shows some object the labels do not name (a
/// self-labeled image's unexplained foreground): neither background nor any class, so
/// training leaves it out of the loss. A physcell extension of BOP's `class/` images.
pub const UNLABELED_CLASS: u16 = u16::MAX;

/// Labels `instances` in an image whose visible instance ids are `visible_ids` (supports and
/// background: any id not among the instances) and whose sensor depth is `depth_raw` (0 = no
/// return). `renderer` renders each instance alone, inside the box its bounding box projects
/// to; `listed` says whether instances covering no pixel are kept (with empty masks).
///
/// # Errors
/// A [`RenderError`] for a pose the renderer refuses (not finite).
pub fn label_image(
    renderer: &mut Renderer,
    intrinsics: &CameraIntrinsics,
    instances: &[LabelInstance<'_>],
    visible_ids: &[u16],
    depth_raw: &[u16],
    listed: Listed,
) -> Result<ImageLabels, RenderError> {
    let n = (intrinsics.width * intrinsics.height) as usize;
    let mut class = vec![0u16; n];
    let mut labels = Vec::new();
    for inst in instances {
        let mut mask = vec![0u8; n];
        let mut mask_visib = vec![0u8; n];
        let (mut all, mut valid, mut visib) = (0u64, 0u64, 0u64);
        let mut full_box = PixelBox::default();
        let mut visib_box = PixelBox::default();
        let w = intrinsics.width as usize;
        // Outside the image: nothing rendered, an empty region, empty masks.
        let roi = projected_roi(inst.mesh, &inst.pose, intrinsics).unwrap_or(Roi {
            x0: 0,
            y0: 0,
            x1: 0,
            y1: 0,
        });
        if roi.x1 > roi.x0 {
            renderer.render_depth(
                intrinsics,
                &[Instance::new(inst.mesh, inst.pose, inst.instance)],
                Some(roi),
            )?;
        }
        let alone = renderer.ids();
        for y in roi.y0 as usize..roi.y1 as usize {
            for x in roi.x0 as usize..roi.x1 as usize {
                let i = y * w + x;
                if alone[i] != inst.instance {
                    continue;
                }
                mask[i] = 255;
                all += 1;
                full_box.add(x, y);
                if depth_raw[i] > 0 {
                    valid += 1;
                }
                if visible_ids[i] == inst.instance {
                    mask_visib[i] = 255;
                    class[i] = inst.obj_id as u16;
                    visib += 1;
                    visib_box.add(x, y);
                }
            }
        }
        if all == 0 && listed == Listed::Seen {
            continue;
        }
        labels.push(InstanceLabel {
            obj_id: inst.obj_id,
            instance: inst.instance,
            pose: inst.pose,
            mask,
            mask_visib,
            info: GtInfoEntry {
                bbox_obj: full_box.xywh(),
                bbox_visib: visib_box.xywh(),
                px_count_all: all,
                px_count_valid: valid,
                px_count_visib: visib,
                visib_fract: if all == 0 {
                    0.0
                } else {
                    visib as f64 / all as f64
                },
            },
        });
    }
    Ok(ImageLabels {
        instances: labels,
        class,
    })
}

/// The image region the mesh's bounding box projects into (every pixel the mesh can cover),
/// `None` when it lies wholly outside the image. A box reaching behind the near plane gives
/// the whole image (its projection is unbounded there).
pub fn projected_roi(mesh: &Mesh, pose: &Isometry3<f64>, k: &CameraIntrinsics) -> Option<Roi> {
    mesh.bounds()?;
    let Some(PixelExtent { u0, v0, u1, v1 }) = projected_extent(k, mesh, &[*pose]) else {
        return Some(Roi::full(k.width, k.height));
    };
    if u1 < 0.0 || v1 < 0.0 || u0 >= k.width as f64 || v0 >= k.height as f64 {
        return None;
    }
    // One pixel of margin: sampling at pixel centres never reaches past the projected box.
    let lo_px = |v: f64| (v.floor() - 1.0).max(0.0) as u32;
    Roi {
        x0: lo_px(u0),
        y0: lo_px(v0),
        x1: (u1.ceil() + 1.0).min(k.width as f64) as u32,
        y1: (v1.ceil() + 1.0).min(k.height as f64) as u32,
    }
    .clamped(k.width, k.height)
}

/// The extent of a set of pixels.
#[derive(Debug, Clone, Copy)]
struct PixelBox {
    min: [usize; 2],
    max: [usize; 2],
}

impl Default for PixelBox {
    fn default() -> Self {
        PixelBox {
            min: [usize::MAX; 2],
            max: [0; 2],
        }
    }
}

impl PixelBox {
    fn add(&mut self, x: usize, y: usize) {
        self.min = [self.min[0].min(x), self.min[1].min(y)];
        self.max = [self.max[0].max(x), self.max[1].max(y)];
    }

    /// BOP's `[x, y, width, height]`, `[-1, -1, -1, -1]` when empty.
    fn xywh(&self) -> [i64; 4] {
        if self.min[0] == usize::MAX {
            return [-1; 4];
        }
        [
            self.min[0] as i64,
            self.min[1] as i64,
            (self.max[0] - self.min[0] + 1) as i64,
            (self.max[1] - self.min[1] + 1) as i64,
        ]
    }
}
