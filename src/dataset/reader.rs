//! Reading a BOP dataset folder, ours or one made by other tools (the BOP toolkit, BlenderProc):
//! which splits and scenes it has, where each image and mask of a scene lives, and frames as the
//! pipeline consumes them ([`RgbdFrame`]: metric intrinsics, raw depth with its scale).
//!
//! Layout: `models/obj_NNNNNN.ply` (mm) and `models/models_info.json`; optionally
//! `dataset_info.json` (the parameters our generator used; other tools do not write it);
//! `<split>/<scene_id:06>/` per scene. Only folders named by exactly six digits are scenes, so
//! temporary folders (`000003.partial`) and anything else beside them are ignored.
//!
//! Optional parts are optional here too: `models_info.json`, `scene_gt_info.json`, the mask
//! folders, the class folder and the camera extrinsics may each be absent.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

use super::bop::{
    BopError, SceneAnnotations, read_class_png, read_depth_png, read_mask_png, read_rgb,
    read_scene_annotations,
};
use crate::camera::RgbdFrame;
use crate::config::CameraIntrinsics;
use crate::detect::GroundTruthInstance;
use crate::objects::{ModelInfo, ObjectError, ObjectId, read_models_info};

/// A BOP dataset folder: its splits, their scenes and the object models' info.
#[derive(Debug, Clone)]
pub struct BopDataset {
    root: PathBuf,
    models_info: Option<BTreeMap<ObjectId, ModelInfo>>,
    dataset_info: Option<serde_json::Value>,
    splits: BTreeMap<String, Vec<u32>>,
}

/// What [`BopDataset::scan`] found, before any file is parsed.
pub(super) struct Scan {
    /// The dataset with no file read yet (`models_info` and `dataset_info` are `None`).
    pub dataset: BopDataset,
    /// Split folders that exist but could not be listed.
    pub unreadable: Vec<BopError>,
}

impl BopDataset {
    /// Opens a dataset: lists its splits and scenes and reads `models/models_info.json` and
    /// `dataset_info.json` where present.
    ///
    /// # Errors
    /// The root or a split folder cannot be listed, or one of those two files is malformed.
    pub fn open(root: impl AsRef<Path>) -> Result<Self, BopError> {
        let Scan {
            mut dataset,
            unreadable,
        } = Self::scan(root.as_ref())?;
        if let Some(e) = unreadable.into_iter().next() {
            return Err(e);
        }
        dataset.models_info = read_models_info_if_present(&dataset.models_info_path())?;
        dataset.dataset_info = read_dataset_info_if_present(&dataset.dataset_info_path())?;
        Ok(dataset)
    }

    /// Lists splits and scenes without reading any file, so that the check can report each
    /// malformed file as one problem among others instead of stopping at it.
    pub(super) fn scan(root: &Path) -> Result<Scan, BopError> {
        let mut splits = BTreeMap::new();
        let mut unreadable = Vec::new();
        for entry in list_dir(root)? {
            let Some(name) = entry.file_name().to_str().map(str::to_owned) else {
                continue;
            };
            // `models`, `models_eval`, `models_cad`, ... hold meshes, not scenes.
            if name.starts_with('.') || name.starts_with("models") || !entry.path().is_dir() {
                continue;
            }
            match list_dir(&entry.path()) {
                Ok(children) => {
                    let mut scenes: Vec<u32> = children
                        .iter()
                        .filter(|c| c.path().is_dir())
                        .filter_map(|c| scene_id_of(&c.file_name().to_string_lossy()))
                        .collect();
                    scenes.sort_unstable();
                    if !scenes.is_empty() {
                        splits.insert(name, scenes);
                    }
                }
                Err(e) => unreadable.push(e),
            }
        }
        Ok(Scan {
            dataset: BopDataset {
                root: root.to_path_buf(),
                models_info: None,
                dataset_info: None,
                splits,
            },
            unreadable,
        })
    }

    /// The dataset folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `models/models_info.json` (diameters, extents and symmetries, mm); `None` when the
    /// dataset has none.
    pub fn models_info(&self) -> Option<&BTreeMap<ObjectId, ModelInfo>> {
        self.models_info.as_ref()
    }

    /// `dataset_info.json` as written by the generator; `None` for datasets other tools made.
    pub fn dataset_info(&self) -> Option<&serde_json::Value> {
        self.dataset_info.as_ref()
    }

    /// `models/obj_NNNNNN.ply`, millimetres.
    pub fn model_path(&self, obj_id: u32) -> PathBuf {
        self.root
            .join("models")
            .join(format!("obj_{obj_id:06}.ply"))
    }

    /// `models/models_info.json`.
    pub fn models_info_path(&self) -> PathBuf {
        self.root.join("models").join("models_info.json")
    }

    /// `dataset_info.json`.
    pub fn dataset_info_path(&self) -> PathBuf {
        self.root.join("dataset_info.json")
    }

    /// The split names (`train`, `test`, `train_pbr`, ...), sorted: the folders holding at
    /// least one scene folder.
    pub fn splits(&self) -> impl Iterator<Item = &str> {
        self.splits.keys().map(String::as_str)
    }

    /// A split's scene ids, ascending; empty for an unknown split.
    pub fn scenes(&self, split: &str) -> &[u32] {
        self.splits.get(split).map_or(&[], Vec::as_slice)
    }

    /// `<root>/<split>/<scene_id:06>`.
    pub fn scene_dir(&self, split: &str, scene_id: u32) -> PathBuf {
        self.root.join(split).join(format!("{scene_id:06}"))
    }

    /// Reads one scene's annotations.
    ///
    /// # Errors
    /// As [`SceneReader::open`].
    pub fn open_scene(&self, split: &str, scene_id: u32) -> Result<SceneReader, BopError> {
        SceneReader::open(self.scene_dir(split, scene_id))
    }
}

/// `Some(id)` for a scene folder's name: exactly six ASCII digits.
fn scene_id_of(name: &str) -> Option<u32> {
    (name.len() == 6 && name.bytes().all(|b| b.is_ascii_digit()))
        .then(|| name.parse().ok())
        .flatten()
}

fn list_dir(dir: &Path) -> Result<Vec<std::fs::DirEntry>, BopError> {
    let io = |source| BopError::Io {
        path: dir.to_path_buf(),
        source,
    };
    std::fs::read_dir(dir)
        .map_err(io)?
        .collect::<Result<Vec<_>, _>>()
        .map_err(io)
}

/// `models_info.json` through the object library's reader, its error turned into ours.
pub(super) fn read_models_info_if_present(
    path: &Path,
) -> Result<Option<BTreeMap<ObjectId, ModelInfo>>, BopError> {
    if !path.exists() {
        return Ok(None);
    }
    read_models_info(path).map(Some).map_err(|e| match e {
        ObjectError::Io { path, source } => BopError::Io { path, source },
        ObjectError::Parse {
            path,
            line,
            column,
            message,
        } => BopError::Invalid {
            path,
            message: format!("line {line} column {column}: {message}"),
        },
        ObjectError::Invalid {
            path,
            field,
            value,
            reason,
        } => BopError::Invalid {
            path,
            message: format!("{field} = {value}: {reason}"),
        },
        other => BopError::Invalid {
            path: path.to_path_buf(),
            message: other.to_string(),
        },
    })
}

/// `dataset_info.json` (or `scene_meta.json`: any JSON file whose content is not ours to
/// interpret) parsed as a JSON value.
pub(super) fn read_dataset_info_if_present(
    path: &Path,
) -> Result<Option<serde_json::Value>, BopError> {
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(path).map_err(|source| BopError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| BopError::Invalid {
            path: path.to_path_buf(),
            message: format!("line {} column {}: not valid JSON", e.line(), e.column()),
        })
}

/// A boolean image: one mask of one instance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Row-major, `true` inside.
    pub pixels: Vec<bool>,
}

impl Mask {
    /// Pixels inside.
    pub fn count(&self) -> u64 {
        self.pixels.iter().filter(|&&p| p).count() as u64
    }

    /// Inclusive pixel extent `(x_min, y_min, x_max, y_max)` of the pixels inside; `None` when
    /// empty.
    pub fn extent(&self) -> Option<(u32, u32, u32, u32)> {
        let w = self.width as usize;
        let mut ext: Option<(u32, u32, u32, u32)> = None;
        for (i, _) in self.pixels.iter().enumerate().filter(|(_, p)| **p) {
            let (x, y) = ((i % w) as u32, (i / w) as u32);
            ext = Some(match ext {
                None => (x, y, x, y),
                Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
            });
        }
        ext
    }
}

/// The masks of one instance (`k`, its index in `scene_gt.json`'s list for the image); each is
/// `None` when the scene has no such folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InstanceMasks {
    /// `mask/{im_id:06}_{k:06}.png`: the whole silhouette, occluded parts included.
    pub mask: Option<Mask>,
    /// `mask_visib/{im_id:06}_{k:06}.png`: the visible part.
    pub visib: Option<Mask>,
}

/// One scene folder: its annotations and where its images are.
#[derive(Debug, Clone)]
pub struct SceneReader {
    dir: PathBuf,
    annotations: SceneAnnotations,
}

impl SceneReader {
    /// Reads the scene's annotations (`scene_camera.json`, `scene_gt.json`, and
    /// `scene_gt_info.json` when present).
    ///
    /// # Errors
    /// As [`read_scene_annotations`]: a missing or malformed file, named with the entry.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, BopError> {
        let dir = dir.as_ref().to_path_buf();
        let annotations = read_scene_annotations(&dir)?;
        Ok(SceneReader { dir, annotations })
    }

    /// The scene folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Cameras, ground truth and visibility statistics per image.
    pub fn annotations(&self) -> &SceneAnnotations {
        &self.annotations
    }

    /// The images of the scene: those `scene_camera.json` lists, ascending.
    pub fn image_ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.annotations.camera.keys().copied()
    }

    /// The colour image: `rgb/{im_id:06}.png` or `.jpg`, else `gray/` (datasets from
    /// monochrome cameras) with either extension; `None` when there is none.
    pub fn rgb_path(&self, im_id: u32) -> Option<PathBuf> {
        ["rgb", "gray"]
            .iter()
            .flat_map(|d| ["png", "jpg"].map(|e| self.dir.join(d).join(format!("{im_id:06}.{e}"))))
            .find(|p| p.is_file())
    }

    /// Where the colour image is expected when it is missing (for messages).
    pub fn expected_rgb_path(&self, im_id: u32) -> PathBuf {
        self.dir.join("rgb").join(format!("{im_id:06}.png"))
    }

    /// `depth/{im_id:06}.png`.
    pub fn depth_path(&self, im_id: u32) -> PathBuf {
        self.dir.join("depth").join(format!("{im_id:06}.png"))
    }

    /// `mask/{im_id:06}_{k:06}.png`.
    pub fn mask_path(&self, im_id: u32, k: usize) -> PathBuf {
        self.dir.join("mask").join(format!("{im_id:06}_{k:06}.png"))
    }

    /// `mask_visib/{im_id:06}_{k:06}.png`.
    pub fn mask_visib_path(&self, im_id: u32, k: usize) -> PathBuf {
        self.dir
            .join("mask_visib")
            .join(format!("{im_id:06}_{k:06}.png"))
    }

    /// `class/{im_id:06}.png`.
    pub fn class_path(&self, im_id: u32) -> PathBuf {
        self.dir.join("class").join(format!("{im_id:06}.png"))
    }

    /// Whether the scene has a `mask/` folder.
    pub fn has_masks(&self) -> bool {
        self.dir.join("mask").is_dir()
    }

    /// Whether the scene has a `mask_visib/` folder.
    pub fn has_visib_masks(&self) -> bool {
        self.dir.join("mask_visib").is_dir()
    }

    /// Whether the scene has a `class/` folder.
    pub fn has_class_images(&self) -> bool {
        self.dir.join("class").is_dir()
    }

    /// Intrinsics of image `im_id` for a `width × height` image: `cam_K` (OpenCV convention,
    /// pixel centres at integers, as [`CameraIntrinsics`] has it; its skew term is ignored)
    /// and `depth_scale`.
    ///
    /// # Errors
    /// The image has no entry in `scene_camera.json`.
    pub fn intrinsics(
        &self,
        im_id: u32,
        width: u32,
        height: u32,
    ) -> Result<CameraIntrinsics, BopError> {
        let cam = self.camera(im_id)?;
        let k = &cam.cam_k;
        Ok(CameraIntrinsics {
            width,
            height,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            depth_scale: cam.depth_scale,
            distortion: Default::default(),
        })
    }

    fn camera(&self, im_id: u32) -> Result<&super::bop::CameraEntry, BopError> {
        self.annotations
            .camera
            .get(&im_id)
            .ok_or_else(|| BopError::Invalid {
                path: self.dir.join("scene_camera.json"),
                message: format!("no entry for image \"{im_id}\""),
            })
    }

    /// Image `im_id` as a frame: colour (grey images expanded to RGB), raw depth and the
    /// intrinsics with the image's `depth_scale` (so [`RgbdFrame::depth_m`] is metric whatever
    /// the scale); `camera_pose` is `T_world_camera` from `cam_R_w2c`/`cam_t_w2c`, identity
    /// when the file has none; `frame_id` is the image id.
    ///
    /// # Errors
    /// A missing or undecodable image, colour and depth of different sizes, or no camera entry.
    pub fn load_frame(&self, im_id: u32) -> Result<RgbdFrame, BopError> {
        let cam = self.camera(im_id)?;
        let rgb_path = self
            .rgb_path(im_id)
            .unwrap_or_else(|| self.expected_rgb_path(im_id));
        let (w, h, rgb) = read_rgb(&rgb_path)?;
        let depth_path = self.depth_path(im_id);
        let (dw, dh, depth) = read_depth_png(&depth_path)?;
        if (dw, dh) != (w, h) {
            return Err(BopError::Invalid {
                path: depth_path,
                message: format!("{dw}×{dh} px, but {} is {w}×{h}", rgb_path.display()),
            });
        }
        let camera_pose = cam
            .camera_from_world()
            .map_or_else(Isometry3::identity, |c| c.inverse());
        Ok(RgbdFrame {
            frame_id: u64::from(im_id),
            timestamp_ns: 0,
            intrinsics: self.intrinsics(im_id, w, h)?,
            camera_pose,
            rgb,
            depth,
        })
    }

    /// The masks of instance `k` of image `im_id` (each `None` when its folder is absent).
    ///
    /// # Errors
    /// The folder exists but the file is missing or cannot be decoded.
    pub fn load_masks(&self, im_id: u32, k: usize) -> Result<InstanceMasks, BopError> {
        let load = |present: bool, path: PathBuf| -> Result<Option<Mask>, BopError> {
            if !present {
                return Ok(None);
            }
            let (width, height, pixels) = read_mask_png(&path)?;
            Ok(Some(Mask {
                width,
                height,
                pixels,
            }))
        };
        Ok(InstanceMasks {
            mask: load(self.has_masks(), self.mask_path(im_id, k))?,
            visib: load(self.has_visib_masks(), self.mask_visib_path(im_id, k))?,
        })
    }

    /// The annotated instances of image `im_id` with their visible masks, in annotation
    /// order: what the ground-truth detectors are handed.
    ///
    /// # Errors
    /// A missing `mask_visib` folder or an unreadable mask.
    pub fn ground_truth(&self, im_id: u32) -> Result<Vec<GroundTruthInstance>, BopError> {
        let Some(gts) = self.annotations().gt.get(&im_id) else {
            return Ok(Vec::new());
        };
        let mut out = Vec::with_capacity(gts.len());
        for (k, gt) in gts.iter().enumerate() {
            let Some(mask) = self.load_masks(im_id, k)?.visib else {
                return Err(BopError::Invalid {
                    path: self.mask_visib_path(im_id, k),
                    message: "no mask_visib folder: ground-truth detections need visible masks"
                        .into(),
                });
            };
            out.push(GroundTruthInstance {
                object_id: ObjectId(gt.obj_id),
                width: mask.width,
                visible: mask.pixels,
            });
        }
        Ok(out)
    }

    /// [`SceneReader::ground_truth`] of `im_id` when `needed` (a detector that reads it, see
    /// [`crate::detect::Detector::needs_ground_truth`]); masks are not read otherwise.
    ///
    /// # Errors
    /// See [`SceneReader::ground_truth`].
    pub fn ground_truth_if(
        &self,
        needed: bool,
        im_id: u32,
    ) -> Result<Option<Vec<GroundTruthInstance>>, BopError> {
        needed.then(|| self.ground_truth(im_id)).transpose()
    }

    /// The class image of `im_id` (object id per pixel, 0 = background): (width, height, ids);
    /// `None` when the scene has no `class/` folder.
    ///
    /// # Errors
    /// The folder exists but the file is missing or is not a 16-bit PNG.
    pub fn load_class(&self, im_id: u32) -> Result<Option<(u32, u32, Vec<u16>)>, BopError> {
        if !self.has_class_images() {
            return Ok(None);
        }
        read_class_png(&self.class_path(im_id)).map(Some)
    }
}
