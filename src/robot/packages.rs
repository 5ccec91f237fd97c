//! Where a URDF's `package://` mesh paths point: ROS descriptions name their meshes by package
//! (`package://ur_description/meshes/ur5e/collision/base.stl`), and a ROS installation finds
//! the package on its search paths. physcell needs no ROS installation, so it looks where ROS
//! would and where a copied description folder puts them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Finds packages: a cell file's explicit `[robot] packages` map first, then the folders of
/// `ROS_PACKAGE_PATH` (ROS 1: a package is a folder of that name inside one, or the folder
/// itself) and `AMENT_PREFIX_PATH` (ROS 2: `<prefix>/share/<package>`), then the folders above
/// the URDF (a description package copied whole: `ur_description/urdf/ur5e.urdf` finds
/// `ur_description/meshes/…`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PackageResolver {
    /// Package name → its folder.
    pub packages: BTreeMap<String, PathBuf>,
    /// Folders that hold packages (`<dir>/<package>`), in search order.
    pub search: Vec<PathBuf>,
}

impl PackageResolver {
    /// The explicit `packages`, then the ROS search paths of this process's environment.
    pub fn from_env(packages: BTreeMap<String, PathBuf>) -> Self {
        let split = |var: &str| -> Vec<PathBuf> {
            std::env::var_os(var)
                .map(|v| {
                    std::env::split_paths(&v)
                        .filter(|p| !p.as_os_str().is_empty())
                        .collect()
                })
                .unwrap_or_default()
        };
        let mut search = split("ROS_PACKAGE_PATH");
        search.extend(
            split("AMENT_PREFIX_PATH")
                .into_iter()
                .map(|p| p.join("share")),
        );
        PackageResolver { packages, search }
    }

    /// The file a URDF at `urdf` means by mesh `filename` (`package://`, `file://` or a path
    /// relative to the URDF's folder); `Err` says where it looked.
    ///
    /// # Errors
    /// The package or the file is not found.
    pub fn resolve(&self, filename: &str, urdf: &Path) -> Result<PathBuf, String> {
        let base = urdf.parent().unwrap_or(Path::new(""));
        let Some(rest) = filename.strip_prefix("package://") else {
            let file = filename.strip_prefix("file://").unwrap_or(filename);
            let path = base.join(file);
            return if path.is_file() {
                Ok(path)
            } else {
                Err(format!("{} not found", path.display()))
            };
        };
        let (package, inside) = rest.split_once('/').unwrap_or((rest, ""));
        let mut tried = Vec::new();
        let explicit = self.packages.get(package).cloned();
        let searched = self.search.iter().flat_map(|dir| {
            [dir.join(package)]
                .into_iter()
                .chain((dir.file_name() == Some(package.as_ref())).then(|| dir.clone()))
        });
        let above = base
            .ancestors()
            .filter(|a| a.file_name() == Some(package.as_ref()))
            .map(Path::to_path_buf);
        for root in explicit.into_iter().chain(searched).chain(above) {
            let path = root.join(inside);
            if path.is_file() {
                return Ok(path);
            }
            tried.push(path.display().to_string());
        }
        Err(if tried.is_empty() {
            format!(
                "package {package:?} not found: name it in the cell file's [robot] packages, or set \
                 ROS_PACKAGE_PATH / AMENT_PREFIX_PATH"
            )
        } else {
            format!(
                "not found in package {package:?} (looked at {})",
                tried.join(", ")
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A description package copied whole, a ROS 1 search path and an explicit map each find
    /// the file; an unknown package says how to name it.
    #[test]
    fn package_paths_resolve_where_ros_would_look() {
        let root = tempfile::tempdir().unwrap();
        let pkg = root.path().join("ws/src/ur_description");
        std::fs::create_dir_all(pkg.join("urdf")).unwrap();
        std::fs::create_dir_all(pkg.join("meshes")).unwrap();
        std::fs::write(pkg.join("meshes/base.stl"), b"").unwrap();
        let urdf = pkg.join("urdf/ur5e.urdf");
        let mesh = "package://ur_description/meshes/base.stl";
        let want = pkg.join("meshes/base.stl");
        // The folder above the URDF.
        let none = PackageResolver::default();
        assert_eq!(none.resolve(mesh, &urdf).unwrap(), want);
        // Elsewhere, through ROS_PACKAGE_PATH-style search folders or an explicit map.
        let elsewhere = root.path().join("robot.urdf");
        let search = PackageResolver {
            search: vec![root.path().join("ws/src")],
            ..PackageResolver::default()
        };
        assert_eq!(search.resolve(mesh, &elsewhere).unwrap(), want);
        let explicit = PackageResolver {
            packages: BTreeMap::from([("ur_description".into(), pkg.clone())]),
            ..PackageResolver::default()
        };
        assert_eq!(explicit.resolve(mesh, &elsewhere).unwrap(), want);
        let err = none.resolve(mesh, &elsewhere).unwrap_err();
        assert!(err.contains("[robot] packages"), "{err}");
        let err = search
            .resolve("package://ur_description/meshes/missing.stl", &elsewhere)
            .unwrap_err();
        assert!(err.contains("missing.stl"), "{err}");
        // Relative and file:// paths are beside the URDF.
        assert_eq!(
            none.resolve("../meshes/base.stl", &urdf).unwrap(),
            pkg.join("urdf/../meshes/base.stl")
        );
    }
}
