//! Loading meshes from OBJ (+ MTL and PNG textures), PLY, STL and COLLADA files, and writing
//! PLY.
//!
//! Every loader returns a [`LoadedMesh`]: a [`Mesh`] in the file's own frame and units (times
//! [`LoadOptions::scale`]) plus warnings about what it recovered from (a missing texture or
//! material library, file normals that had to be recomputed). What would make the mesh wrong is
//! a [`MeshError`] that names the file. No input makes a loader panic, and none makes it
//! allocate more than the file's size justifies: declared counts are checked against
//! [`MeshLimits`] and the file length before anything is reserved.
//!
//! Normals: taken from the file where it has them (normalised), otherwise computed,
//! area-weighted (see [`compute_vertex_normals`]). A vertex no triangle uses, in a file without
//! normals (a bare point cloud), gets a zero normal: there is no surface to take one from.

mod atomic;
mod dae;
mod obj;
mod ply;
mod stl;
mod texture;

use std::path::{Path, PathBuf};

pub use atomic::write_atomically;
pub(crate) use ply::write_ply_textured;
pub use ply::{PlyFormat, write_ply};
pub use texture::{TextureError, encode_png, load_png};

use super::mesh::Mesh;
use super::mesh_ops::{MeshLimits, MeshOps, MeshProblem, MeshRequirements, compute_vertex_normals};

/// What went wrong reading or writing a mesh file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    /// The file does not exist.
    #[error("{}: file not found", path.display())]
    NotFound {
        /// The file.
        path: PathBuf,
    },
    /// The file exists but could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The extension is not one of `.obj`, `.ply`, `.stl`, `.dae` (any case).
    #[error("{}: unknown mesh format {extension:?} (expected .obj, .ply, .stl or .dae)", path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// Its extension, empty if none.
        extension: String,
    },
    /// The file is not valid in its format.
    #[error("{}: {format} parse error: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// `OBJ`, `PLY`, `STL` or `COLLADA`.
        format: &'static str,
        /// What the parser says (with a line number where it gives one).
        message: String,
    },
    /// The file parsed but its content is unusable.
    #[error("{}: {problem}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: MeshProblem,
    },
    /// [`LoadOptions::scale`] is zero, negative (which would mirror the mesh and turn its
    /// triangles inside out) or not finite.
    #[error("{}: scale factor {scale} must be finite and > 0", path.display())]
    BadScale {
        /// The file.
        path: PathBuf,
        /// The factor given.
        scale: f32,
    },
    /// Writing an output file failed.
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

impl MeshError {
    fn parse(path: &Path, format: &'static str, message: impl std::fmt::Display) -> Self {
        MeshError::Parse {
            path: path.to_path_buf(),
            format,
            message: message.to_string(),
        }
    }

    fn invalid(path: &Path, problem: MeshProblem) -> Self {
        MeshError::Invalid {
            path: path.to_path_buf(),
            problem,
        }
    }

    fn read(path: &Path, source: std::io::Error) -> Self {
        if source.kind() == std::io::ErrorKind::NotFound {
            MeshError::NotFound {
                path: path.to_path_buf(),
            }
        } else {
            MeshError::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    }
}

/// A mesh as loaded, with what the loader had to work around.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedMesh {
    /// The mesh, validated with [`MeshRequirements::points`] (it may be a point cloud; call
    /// [`MeshOps::validate`] with [`MeshRequirements::surface`] where triangles are needed).
    pub mesh: Mesh,
    /// Human-readable warnings, each naming the file (also logged with `tracing::warn!`).
    pub warnings: Vec<String>,
}

/// How to load a mesh. `LoadOptions::default()` keeps the file's units with default limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadOptions {
    /// Factor applied to every position: 1.0 (default) keeps the file's units, 0.001 reads a
    /// millimetre file (a BOP model) as metres.
    pub scale: f32,
    /// Size limits checked before and after reading.
    pub limits: MeshLimits,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            scale: 1.0,
            limits: MeshLimits::default(),
        }
    }
}

impl LoadOptions {
    /// For files in millimetres (BOP models, including [`export_bop_models`]' output): scale
    /// 0.001, so the mesh comes out in metres.
    ///
    /// [`export_bop_models`]: crate::objects::export_bop_models
    pub fn millimetres() -> Self {
        Self::default().with_scale(0.001)
    }

    /// Sets [`LoadOptions::scale`].
    pub fn with_scale(mut self, scale: f32) -> Self {
        self.scale = scale;
        self
    }
}

/// Loads a mesh, choosing the format by extension (`.obj`, `.ply`, `.stl`, `.dae`, any case), with
/// default options.
pub fn load_mesh(path: impl AsRef<Path>) -> Result<LoadedMesh, MeshError> {
    load_mesh_with(path.as_ref(), &LoadOptions::default())
}

/// [`load_mesh`] with explicit options.
pub fn load_mesh_with(path: &Path, options: &LoadOptions) -> Result<LoadedMesh, MeshError> {
    if !(options.scale.is_finite() && options.scale > 0.0) {
        return Err(MeshError::BadScale {
            path: path.to_path_buf(),
            scale: options.scale,
        });
    }
    let extension = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let raw = match extension.as_str() {
        "obj" => obj::read(path, &options.limits)?,
        "ply" => ply::read(path, &options.limits)?,
        "stl" => stl::read(path, &options.limits)?,
        "dae" => dae::read(path, &options.limits)?,
        _ => {
            // Report a missing file as such even when its name is odd.
            std::fs::metadata(path).map_err(|e| MeshError::read(path, e))?;
            return Err(MeshError::UnknownFormat {
                path: path.to_path_buf(),
                extension,
            });
        }
    };
    finish(path, raw, options)
}

/// A mesh as a format reader produces it, before normals are settled and it is validated.
struct RawMesh {
    mesh: Mesh,
    /// Whether `mesh.normals` came from the file (else it is empty and will be computed).
    file_normals: bool,
    warnings: Vec<String>,
}

/// Scales, settles normals, validates; shared by every format.
fn finish(path: &Path, raw: RawMesh, options: &LoadOptions) -> Result<LoadedMesh, MeshError> {
    let RawMesh {
        mut mesh,
        file_normals,
        mut warnings,
    } = raw;
    if options.scale != 1.0 {
        for p in &mut mesh.positions {
            for v in p.iter_mut() {
                *v *= options.scale;
            }
        }
    }
    let needs_computed = !file_normals || mesh.normals.len() != mesh.positions.len();
    if needs_computed {
        if file_normals {
            warnings.push(format!(
                "{}: the file has {} normals for {} vertices; computed them from the triangles",
                path.display(),
                mesh.normals.len(),
                mesh.positions.len()
            ));
        }
        mesh.normals = compute_vertex_normals(&mesh.positions, &mesh.triangles);
    } else {
        // File normals need not be unit (MeshLab writes unnormalised ones); zero or
        // non-finite ones are replaced by computed ones.
        let mut computed: Option<Vec<[f32; 3]>> = None;
        let mut replaced = 0usize;
        for (i, n) in mesh.normals.iter_mut().enumerate() {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len.is_finite() && len > 0.0 {
                *n = n.map(|v| v / len);
            } else {
                let c = computed.get_or_insert_with(|| {
                    compute_vertex_normals(&mesh.positions, &mesh.triangles)
                });
                *n = c[i];
                replaced += 1;
            }
        }
        if replaced > 0 {
            warnings.push(format!(
                "{}: {replaced} vertex normals were missing from the file, zero or not finite; \
                 computed them from the triangles",
                path.display()
            ));
        }
    }
    let requirements = MeshRequirements {
        triangles: false,
        limits: options.limits,
    };
    mesh.validate(&requirements)
        .map_err(|problem| MeshError::invalid(path, problem))?;
    for w in &warnings {
        tracing::warn!("{w}");
    }
    Ok(LoadedMesh { mesh, warnings })
}

/// Base colour when a file says nothing about colour: the OBJ/MTL default diffuse of 0.8.
const DEFAULT_GREY: [u8; 3] = [204, 204, 204];

/// A colour given as 0..1 floats (MTL `Kd`) as bytes.
fn unit_color_to_u8(c: [f32; 3]) -> [u8; 3] {
    c.map(|v| {
        if v.is_finite() {
            (v.clamp(0.0, 1.0) * 255.0).round() as u8
        } else {
            0
        }
    })
}

#[cfg(test)]
mod tests;
