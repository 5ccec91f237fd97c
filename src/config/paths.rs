use std::path::{Component, Path, PathBuf};

/// Removes `.` and `name/..` components without touching the file system, so that a path
/// built as `sim/../calib/sim-cell/camera.toml` is reported as `calib/sim-cell/camera.toml`.
pub fn normalize_lexically(path: &Path) -> PathBuf {
    let mut out: Vec<Component> = Vec::new();
    for c in path.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => match out.last() {
                Some(Component::Normal(_)) => {
                    out.pop();
                }
                Some(Component::RootDir) | Some(Component::Prefix(_)) => {}
                _ => out.push(c),
            },
            other => out.push(other),
        }
    }
    if out.is_empty() {
        PathBuf::from(".")
    } else {
        out.iter().collect()
    }
}

/// Resolves `relative` against the folder of `file`.
pub(crate) fn resolve_beside(file: &Path, relative: &Path) -> PathBuf {
    let base = file.parent().unwrap_or(Path::new(""));
    normalize_lexically(&base.join(relative))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parent_components_are_folded() {
        assert_eq!(
            normalize_lexically(Path::new("sim/../calib/./sim-cell/camera.toml")),
            PathBuf::from("calib/sim-cell/camera.toml")
        );
        assert_eq!(
            normalize_lexically(Path::new("../a/b/..")),
            PathBuf::from("../a")
        );
        assert_eq!(
            normalize_lexically(Path::new("/x/../../y")),
            PathBuf::from("/y")
        );
    }
}
