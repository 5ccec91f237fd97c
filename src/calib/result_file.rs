//! Writing a calibration result: the pose file the cell loads (`hand_eye.toml`,
//! `surface.toml`) with a `[provenance]` table, atomically, the file it replaces kept beside
//! it under a time-stamped name.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

use crate::config::PoseFile;
use crate::geometry::mesh_io::write_atomically;
use crate::geometry::quat_wxyz;
use crate::stamp::{unix_ns, utc_stamp};

/// Writing failed; nothing under the real name changed.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {source}")]
pub struct WriteError {
    /// The file.
    pub path: PathBuf,
    /// Why.
    pub source: std::io::Error,
}

/// Writes `pose` with `provenance` (a `date` is added) to `path`. An existing file is first
/// copied to `<stem>.<YYYYMMDD-HHMMSS>.toml` beside it; the new one then replaces it by a
/// rename, so a crash leaves either the old file or the new one, never a torn one. Returns
/// where the old file was kept.
///
/// # Errors
/// The folder does not exist or cannot be written; the old file cannot be copied.
pub fn write_pose_file(
    path: &Path,
    pose: &Isometry3<f64>,
    mut provenance: toml::Table,
    comment: &str,
) -> Result<Option<PathBuf>, WriteError> {
    let fail = |path: &Path, source| WriteError {
        path: path.to_path_buf(),
        source,
    };
    let stamp = utc_stamp(unix_ns() / 1_000_000_000);
    provenance.insert("date_utc".into(), toml::Value::String(stamp.clone()));
    let t = pose.translation.vector;
    let file = PoseFile {
        translation: [t.x, t.y, t.z],
        rotation_wxyz: quat_wxyz(pose),
        provenance: Some(provenance),
    };
    let body =
        toml::to_string(&file).map_err(|e| fail(path, std::io::Error::other(e.to_string())))?;
    let kept = if path.exists() {
        let stem = path.file_stem().map_or_else(
            || "calibration".into(),
            |s| s.to_string_lossy().into_owned(),
        );
        let old = path.with_file_name(format!("{stem}.{stamp}.toml"));
        std::fs::copy(path, &old).map_err(|e| fail(&old, e))?;
        Some(old)
    } else {
        None
    };
    let text: String = comment
        .lines()
        .map(|l| format!("# {l}\n"))
        .chain(std::iter::once(body))
        .collect();
    write_atomically(path, |w| w.write_all(text.as_bytes())).map_err(|e| fail(path, e))?;
    Ok(kept)
}
