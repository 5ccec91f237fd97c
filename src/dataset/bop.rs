//! Reading and writing the BOP format (the standard of 6D pose benchmarks), for datasets we
//! make and datasets other tools made.
//!
//! Per scene folder: `scene_camera.json`, `scene_gt.json`, optionally `scene_gt_info.json` and
//! `scene_meta.json`, and the images `rgb/`, `depth/`, `mask/`, `mask_visib/`. JSON keys are
//! image ids as strings. Poses in files are millimetres; in memory they are metres.
//! Everything wrong in a file is reported with the file and the entry (`scene_gt.json: image
//! "3", instance 1: cam_t_m2c: ...`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Translation3};

use crate::geometry::nearest_rotation;
use serde::{Deserialize, Serialize};

/// What is wrong with a BOP file or folder.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BopError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A file's content is wrong.
    #[error("{}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What and where.
        message: String,
    },
}

impl BopError {
    fn invalid(path: &Path, message: impl Into<String>) -> Self {
        BopError::Invalid {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// One image's camera, `scene_camera.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraEntry {
    /// K, row-major 3×3.
    #[serde(rename = "cam_K")]
    pub cam_k: [f64; 9],
    /// depth_mm = stored value × depth_scale.
    pub depth_scale: f64,
    /// World → camera rotation, row-major (optional in BOP).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[serde(rename = "cam_R_w2c")]
    pub cam_r_w2c: Option<[f64; 9]>,
    /// World → camera translation, mm (optional in BOP).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cam_t_w2c: Option<[f64; 3]>,
}

/// One object instance's ground truth, `scene_gt.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtEntry {
    /// Model → camera rotation, row-major.
    #[serde(rename = "cam_R_m2c")]
    pub cam_r_m2c: [f64; 9],
    /// Model → camera translation, mm.
    pub cam_t_m2c: [f64; 3],
    /// Object id (models/obj_NNNNNN.ply).
    pub obj_id: u32,
}

/// One instance's visibility statistics, `scene_gt_info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtInfoEntry {
    /// Box of the whole projected object `[x, y, w, h]` (−1s when not in the image).
    pub bbox_obj: [i64; 4],
    /// Box of the visible part.
    pub bbox_visib: [i64; 4],
    /// Pixels of the whole projected object.
    pub px_count_all: u64,
    /// Of those, pixels with a valid depth.
    pub px_count_valid: u64,
    /// Visible pixels.
    pub px_count_visib: u64,
    /// px_count_visib / px_count_all.
    pub visib_fract: f64,
}

impl CameraEntry {
    /// `T_camera_world` when the file has it.
    pub fn camera_from_world(&self) -> Option<Isometry3<f64>> {
        Some(pose_from_bop(&self.cam_r_w2c?, &self.cam_t_w2c?))
    }
}

impl GtEntry {
    /// `T_camera_model`, metres.
    pub fn pose(&self) -> Isometry3<f64> {
        pose_from_bop(&self.cam_r_m2c, &self.cam_t_m2c)
    }

    /// The entry for an object at `T_camera_model` (metres).
    pub fn from_pose(obj_id: u32, pose: &Isometry3<f64>) -> Self {
        let (r, t) = pose_to_bop(pose);
        GtEntry {
            cam_r_m2c: r,
            cam_t_m2c: t,
            obj_id,
        }
    }
}

/// Row-major rotation + translation in mm → isometry in metres (the rotation is
/// re-orthonormalised: files carry rounded numbers).
pub fn pose_from_bop(r: &[f64; 9], t_mm: &[f64; 3]) -> Isometry3<f64> {
    let m = Matrix3::new(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]);
    Isometry3::from_parts(
        Translation3::new(t_mm[0] / 1000.0, t_mm[1] / 1000.0, t_mm[2] / 1000.0),
        nearest_rotation(&m),
    )
}

/// Isometry in metres → row-major rotation and translation in mm.
pub fn pose_to_bop(p: &Isometry3<f64>) -> ([f64; 9], [f64; 3]) {
    let m = p.rotation.to_rotation_matrix();
    let mut r = [0.0; 9];
    for i in 0..3 {
        for j in 0..3 {
            r[i * 3 + j] = m[(i, j)];
        }
    }
    let t = p.translation.vector * 1000.0;
    (r, [t.x, t.y, t.z])
}

/// A scene folder's annotations.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneAnnotations {
    /// Per image id.
    pub camera: BTreeMap<u32, CameraEntry>,
    /// Per image id, one entry per instance (several instances of one object allowed).
    pub gt: BTreeMap<u32, Vec<GtEntry>>,
    /// Per image id, same order as `gt`; empty when the file is absent (it is optional).
    pub gt_info: BTreeMap<u32, Vec<GtInfoEntry>>,
}

/// Reads and parses a per-image JSON map (`{"<im_id>": entry}`), naming what is wrong: an
/// empty file, the line and column of a syntax or type error, and, for a type error (an array
/// of the wrong length, a negative `obj_id`, a missing key), the image and instance it is in;
/// a pretty-printed file's line number alone leaves the reader counting entries.
fn read_image_map<T: serde::de::DeserializeOwned>(
    path: &Path,
    entry_error: fn(&serde_json::Value) -> Option<String>,
) -> Result<BTreeMap<u32, T>, BopError> {
    let text = std::fs::read_to_string(path).map_err(|source| BopError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if text.trim().is_empty() {
        return Err(BopError::invalid(path, "the file is empty"));
    }
    let map: BTreeMap<String, T> = serde_json::from_str(&text).map_err(|e| {
        let full = e.to_string();
        let suffix = format!(" at line {} column {}", e.line(), e.column());
        let what = full.strip_suffix(&suffix).unwrap_or(&full);
        let mut message = format!("line {} column {}: {what}", e.line(), e.column());
        if e.is_eof() {
            message.push_str(" (the file is truncated)");
        } else if let Some(entry) = locate_entry(&text, entry_error) {
            message.push_str(&format!(" ({entry})"));
        }
        BopError::invalid(path, message)
    })?;
    by_image(path, map)
}

/// The first image (in numeric order) whose entry `entry_error` rejects, and where in it.
fn locate_entry(
    text: &str,
    entry_error: fn(&serde_json::Value) -> Option<String>,
) -> Option<String> {
    let raw: BTreeMap<String, serde_json::Value> = serde_json::from_str(text).ok()?;
    let mut keyed: Vec<_> = raw.iter().collect();
    keyed.sort_by_key(|(k, _)| (k.parse::<u64>().ok(), k.as_str()));
    keyed
        .into_iter()
        .find_map(|(k, v)| entry_error(v).map(|at| format!("image \"{k}\"{at}")))
}

/// For [`locate_entry`]: why one image's value is not a `T`.
fn single_entry_error<T: serde::de::DeserializeOwned>(v: &serde_json::Value) -> Option<String> {
    T::deserialize(v).err().map(|_| String::new())
}

/// For [`locate_entry`]: which instance of one image's list is not a `T`.
fn list_entry_error<T: serde::de::DeserializeOwned>(v: &serde_json::Value) -> Option<String> {
    match v {
        serde_json::Value::Array(items) => items
            .iter()
            .position(|item| T::deserialize(item).is_err())
            .map(|k| format!(", instance {k}")),
        _ => Some(": not a list of instances".into()),
    }
}

/// Parses the image-id keys of a per-image JSON map.
fn by_image<T>(path: &Path, map: BTreeMap<String, T>) -> Result<BTreeMap<u32, T>, BopError> {
    map.into_iter()
        .map(|(k, v)| {
            k.parse::<u32>()
                .map(|id| (id, v))
                .map_err(|_| BopError::invalid(path, format!("key {k:?} is not an image id")))
        })
        .collect()
}

/// Reads a scene folder's annotations, checking them for consistency.
pub fn read_scene_annotations(dir: &Path) -> Result<SceneAnnotations, BopError> {
    let cam_path = dir.join("scene_camera.json");
    let camera: BTreeMap<u32, CameraEntry> =
        read_image_map(&cam_path, single_entry_error::<CameraEntry>)?;
    let gt_path = dir.join("scene_gt.json");
    let gt: BTreeMap<u32, Vec<GtEntry>> = read_image_map(&gt_path, list_entry_error::<GtEntry>)?;
    let info_path = dir.join("scene_gt_info.json");
    let gt_info: BTreeMap<u32, Vec<GtInfoEntry>> = if info_path.exists() {
        read_image_map(&info_path, list_entry_error::<GtInfoEntry>)?
    } else {
        BTreeMap::new()
    };
    for (id, cam) in &camera {
        let k = &cam.cam_k;
        if !(k.iter().all(|v| v.is_finite())
            && k[0] > 0.0
            && k[4] > 0.0
            && cam.depth_scale.is_finite()
            && cam.depth_scale > 0.0)
        {
            return Err(BopError::invalid(
                &cam_path,
                format!(
                    "image \"{id}\": cam_K {k:?} / depth_scale {} invalid (focal lengths and depth_scale must be > 0)",
                    cam.depth_scale
                ),
            ));
        }
    }
    for (id, entries) in &gt {
        if !camera.contains_key(id) {
            return Err(BopError::invalid(
                &gt_path,
                format!("image \"{id}\" has no entry in scene_camera.json"),
            ));
        }
        for (k, e) in entries.iter().enumerate() {
            if e.obj_id == 0 {
                return Err(BopError::invalid(
                    &gt_path,
                    format!(
                        "image \"{id}\", instance {k}: obj_id 0 (object ids start at 1; 0 is the background of class images)"
                    ),
                ));
            }
            check_rotation(&e.cam_r_m2c).map_err(|m| {
                BopError::invalid(
                    &gt_path,
                    format!("image \"{id}\", instance {k}: cam_R_m2c: {m}"),
                )
            })?;
            if !e.cam_t_m2c.iter().all(|v| v.is_finite()) {
                return Err(BopError::invalid(
                    &gt_path,
                    format!(
                        "image \"{id}\", instance {k}: cam_t_m2c {:?} not finite",
                        e.cam_t_m2c
                    ),
                ));
            }
        }
        if let Some(info) = gt_info.get(id)
            && info.len() != entries.len()
        {
            return Err(BopError::invalid(
                &info_path,
                format!(
                    "image \"{id}\": {} entries, scene_gt.json has {}",
                    info.len(),
                    entries.len()
                ),
            ));
        }
    }
    if let Some(id) = gt_info.keys().find(|id| !gt.contains_key(id)) {
        return Err(BopError::invalid(
            &info_path,
            format!("image \"{id}\" has no entry in scene_gt.json"),
        ));
    }
    Ok(SceneAnnotations {
        camera,
        gt,
        gt_info,
    })
}

fn check_rotation(r: &[f64; 9]) -> Result<(), String> {
    if !r.iter().all(|v| v.is_finite()) {
        return Err("not finite".into());
    }
    let m = Matrix3::new(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]);
    let err = (m * m.transpose() - Matrix3::identity()).abs().max();
    let det = m.determinant();
    if err > 1e-3 || (det - 1.0).abs() > 1e-3 {
        return Err(format!(
            "not a rotation (|RRᵀ − I| = {err:.2e}, det = {det:.4})"
        ));
    }
    Ok(())
}

/// Writes `value` as pretty JSON to `path` atomically (temporary file + rename).
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<(), BopError> {
    let text =
        serde_json::to_string_pretty(value).map_err(|e| BopError::invalid(path, e.to_string()))?;
    write_atomic(path, text.as_bytes())
}

/// Writes bytes to `path` atomically (temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), BopError> {
    let io = |source| BopError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Writes a scene's annotations (`scene_camera.json`, `scene_gt.json`, `scene_gt_info.json`).
pub fn write_scene_annotations(dir: &Path, a: &SceneAnnotations) -> Result<(), BopError> {
    fn keyed<T: Clone>(m: &BTreeMap<u32, T>) -> BTreeMap<String, T> {
        m.iter().map(|(k, v)| (k.to_string(), v.clone())).collect()
    }
    write_json_atomic(&dir.join("scene_camera.json"), &keyed(&a.camera))?;
    write_json_atomic(&dir.join("scene_gt.json"), &keyed(&a.gt))?;
    if !a.gt_info.is_empty() {
        write_json_atomic(&dir.join("scene_gt_info.json"), &keyed(&a.gt_info))?;
    }
    Ok(())
}

/// A 16-bit depth PNG: (width, height, raw values).
pub fn read_depth_png(path: &Path) -> Result<(u32, u32, Vec<u16>), BopError> {
    read_u16_png(path, "depth image")
}

/// A 16-bit class PNG (`class/{im_id:06}.png`: the object id seen at each pixel, 0 for
/// background): (width, height, ids).
pub fn read_class_png(path: &Path) -> Result<(u32, u32, Vec<u16>), BopError> {
    read_u16_png(path, "class image")
}

/// A 16-bit single-channel PNG; `what` names it in errors.
fn read_u16_png(path: &Path, what: &str) -> Result<(u32, u32, Vec<u16>), BopError> {
    let img = open_image(path, what)?;
    match img {
        image::DynamicImage::ImageLuma16(b) => Ok((b.width(), b.height(), b.into_raw())),
        other => Err(BopError::invalid(
            path,
            format!(
                "{what} must be a 16-bit single-channel PNG, found {:?}",
                other.color()
            ),
        )),
    }
}

/// Opens and decodes an image; a missing file is [`BopError::Io`] (so that callers can tell
/// "absent" from "broken"), anything else that fails is [`BopError::Invalid`].
fn open_image(path: &Path, what: &str) -> Result<image::DynamicImage, BopError> {
    image::open(path).map_err(|e| match e {
        image::ImageError::IoError(source) if source.kind() == std::io::ErrorKind::NotFound => {
            BopError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
        e => BopError::invalid(path, format!("cannot decode {what}: {e}")),
    })
}

/// An RGB image (PNG or JPEG) as RGB8: (width, height, bytes).
pub fn read_rgb(path: &Path) -> Result<(u32, u32, Vec<u8>), BopError> {
    let img = open_image(path, "image")?;
    let rgb = img.to_rgb8();
    Ok((rgb.width(), rgb.height(), rgb.into_raw()))
}

/// An 8-bit mask PNG as booleans (nonzero = inside).
pub fn read_mask_png(path: &Path) -> Result<(u32, u32, Vec<bool>), BopError> {
    let img = open_image(path, "mask")?;
    let g = img.to_luma8();
    Ok((
        g.width(),
        g.height(),
        g.into_raw().into_iter().map(|v| v > 0).collect(),
    ))
}

/// Encodes a 16-bit single-channel PNG.
pub fn encode_png_u16(width: u32, height: u32, data: &[u16]) -> Vec<u8> {
    let mut bytes = Vec::new();
    let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(width, height, data.to_vec())
        .expect("buffer size matches");
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .expect("PNG encoding to memory");
    bytes
}

/// Encodes an 8-bit PNG with 1 (grey) or 3 (RGB) channels.
pub fn encode_png_u8(width: u32, height: u32, channels: u8, data: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::new();
    let color = if channels == 3 {
        image::ExtendedColorType::Rgb8
    } else {
        image::ExtendedColorType::L8
    };
    image::write_buffer_with_format(
        &mut std::io::Cursor::new(&mut bytes),
        data,
        width,
        height,
        color,
        image::ImageFormat::Png,
    )
    .expect("PNG encoding to memory");
    bytes
}
