//! Writing a scene's images and annotations as one BOP scene folder, all or nothing.
//!
//! A scene is written into a hidden `.NNNNNN.partial` folder beside its final place and renamed
//! to `NNNNNN` only when every file is in it, so a folder named like a scene is always complete:
//! an interrupted generation leaves at most partial folders, which [`remove_partial_scenes`]
//! clears and the next run redoes.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::bop::{
    BopError, CameraEntry, GtEntry, SceneAnnotations, encode_png_u8, encode_png_u16, pose_to_bop,
    write_json_atomic, write_scene_annotations,
};
use super::render_scene::LabeledImage;
use crate::config::CameraIntrinsics;

/// The folder name of scene `id`.
pub fn scene_dir_name(id: u32) -> String {
    format!("{id:06}")
}

/// Ids of the complete scene folders in `split_dir` (none when it does not exist).
///
/// # Errors
/// [`BopError::Io`] when the folder exists but cannot be listed.
pub fn finished_scenes(split_dir: &Path) -> Result<BTreeSet<u32>, BopError> {
    let mut done = BTreeSet::new();
    let Ok(entries) = std::fs::read_dir(split_dir) else {
        return Ok(done);
    };
    for entry in entries {
        let entry = entry.map_err(|source| io(split_dir, source))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.len() == 6
            && entry.path().is_dir()
            && let Ok(id) = name.parse::<u32>()
        {
            done.insert(id);
        }
    }
    Ok(done)
}

/// Deletes the partial scene folders an interrupted run left in `split_dir`; returns how many.
///
/// # Errors
/// [`BopError::Io`] when one cannot be removed.
pub fn remove_partial_scenes(split_dir: &Path) -> Result<usize, BopError> {
    let Ok(entries) = std::fs::read_dir(split_dir) else {
        return Ok(0);
    };
    let mut removed = 0;
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.contains(".partial") {
            let path = entry.path();
            std::fs::remove_dir_all(&path).map_err(|source| io(&path, source))?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Writes scene `scene_id` into `split_dir` (replacing a finished folder of that id): per image `rgb/`, `depth/`, `mask/`,
/// `mask_visib/` and `class/` PNGs, and `scene_camera.json`, `scene_gt.json`,
/// `scene_gt_info.json`, plus `scene_meta.json` when `meta` is given. Image `i` of `images`
/// gets image id `i`.
///
/// # Errors
/// [`BopError::Io`] when a file cannot be written; the scene's final folder is then absent.
pub fn write_scene(
    split_dir: &Path,
    scene_id: u32,
    camera: &CameraIntrinsics,
    images: &[LabeledImage],
    meta: Option<&serde_json::Value>,
) -> Result<PathBuf, BopError> {
    let name = scene_dir_name(scene_id);
    let final_dir = split_dir.join(&name);
    let partial = split_dir.join(format!(".{name}.partial{}", std::process::id()));
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(|source| io(&partial, source))?;
    }
    for sub in ["rgb", "depth", "mask", "mask_visib", "class"] {
        let d = partial.join(sub);
        std::fs::create_dir_all(&d).map_err(|source| io(&d, source))?;
    }
    let (w, h) = (camera.width, camera.height);
    let mut annotations = SceneAnnotations::default();
    for (im, image) in images.iter().enumerate() {
        let im = im as u32;
        let put = |sub: &str, file: String, bytes: Vec<u8>| {
            let path = partial.join(sub).join(file);
            std::fs::write(&path, bytes).map_err(|source| io(&path, source))
        };
        put(
            "rgb",
            format!("{im:06}.png"),
            encode_png_u8(w, h, 3, &image.rgb),
        )?;
        put(
            "depth",
            format!("{im:06}.png"),
            encode_png_u16(w, h, &image.depth),
        )?;
        put(
            "class",
            format!("{im:06}.png"),
            encode_png_u16(w, h, &image.labels.class),
        )?;
        for (k, label) in image.labels.instances.iter().enumerate() {
            let file = format!("{im:06}_{k:06}.png");
            put("mask", file.clone(), encode_png_u8(w, h, 1, &label.mask))?;
            put(
                "mask_visib",
                file,
                encode_png_u8(w, h, 1, &label.mask_visib),
            )?;
        }
        let (r, t) = pose_to_bop(&image.camera_pose.inverse());
        annotations.camera.insert(
            im,
            CameraEntry {
                cam_k: camera.k_matrix(),
                depth_scale: camera.depth_scale,
                cam_r_w2c: Some(r),
                cam_t_w2c: Some(t),
            },
        );
        let labels = &image.labels.instances;
        annotations.gt.insert(
            im,
            labels
                .iter()
                .map(|l| GtEntry::from_pose(l.obj_id, &l.pose))
                .collect(),
        );
        annotations
            .gt_info
            .insert(im, labels.iter().map(|l| l.info.clone()).collect());
    }
    write_scene_annotations(&partial, &annotations)?;
    if let Some(meta) = meta {
        write_json_atomic(&partial.join("scene_meta.json"), meta)?;
    }
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir).map_err(|source| io(&final_dir, source))?;
    }
    std::fs::rename(&partial, &final_dir).map_err(|source| io(&final_dir, source))?;
    Ok(final_dir)
}

fn io(path: &Path, source: std::io::Error) -> BopError {
    BopError::Io {
        path: path.to_path_buf(),
        source,
    }
}
