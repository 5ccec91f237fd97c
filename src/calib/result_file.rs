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

/// Refuses, before a run that takes minutes, a result path that cannot be written: its
/// folder missing, or the path a folder.
///
/// # Errors
/// What is wrong with `path`.
pub fn check_destination(path: &Path) -> Result<(), WriteError> {
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    let fail = |what: &str| WriteError {
        path: path.to_path_buf(),
        source: std::io::Error::other(what.to_owned()),
    };
    if !folder.is_dir() {
        return Err(fail("its folder does not exist; create it first"));
    }
    if path.is_dir() {
        return Err(fail("is a folder; give the file to write"));
    }
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_destination_in_a_missing_folder_or_on_a_folder_is_refused_before_the_run() {
        let dir = tempfile::tempdir().unwrap();
        assert!(check_destination(&dir.path().join("hand_eye.toml")).is_ok());
        let missing = check_destination(&dir.path().join("nope/hand_eye.toml")).unwrap_err();
        assert!(
            missing.to_string().contains("nope/hand_eye.toml")
                && missing.to_string().contains("folder does not exist"),
            "{missing}"
        );
        let folder = check_destination(dir.path()).unwrap_err();
        assert!(folder.to_string().contains("is a folder"), "{folder}");
    }
}
