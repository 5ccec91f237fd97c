//! The objects of a BOP dataset from its own `models/` folder: any BOP dataset (ours, the BOP
//! benchmark's, BlenderProc's) can then be estimated and scored without a cell configuration.
//!
//! Meshes are `models/obj_NNNNNN.ply` in millimetres and come out in metres; symmetries come
//! from `models/models_info.json` (the inverse of [`ModelInfo::of`]). BOP files carry no
//! physical properties, so mass, friction and restitution are plausible defaults (see
//! [`DEFAULT_DENSITY`]): the physics step only needs them to be sensible, not exact.

use std::path::PathBuf;

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};
use rayon::prelude::*;

use super::reader::BopDataset;
use crate::geometry::mesh::Mesh;
use crate::geometry::mesh_io::{LoadOptions, MeshError, load_mesh_with};
use crate::geometry::mesh_ops::{MeshOps, MeshRequirements};
use crate::objects::{
    ContinuousSymmetry, ModelInfo, ObjectError, ObjectId, ObjectLibrary, ObjectModel, Symmetries,
    geodesic_angle,
};

/// Density assumed for every object, kg/m³: about that of the packaged goods of the paper's
/// objects (a box of crayons, a book, a bottle with air in it); BOP models carry no mass.
pub const DEFAULT_DENSITY: f64 = 500.0;
/// Coulomb friction assumed for every object (cardboard and plastic on wood, roughly).
pub const DEFAULT_FRICTION: f64 = 0.5;

/// BOP files are in millimetres.
const MM_PER_M: f64 = 1000.0;
/// How far a listed discrete symmetry's 3×3 block may be from a rotation: BOP files carry
/// about six significant digits (T-LESS writes `0.866025`).
const ROTATION_TOLERANCE: f64 = 1e-3;

/// What went wrong loading a dataset's models.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BopModelsError {
    /// The `models/` folder could not be listed.
    #[error("{}: cannot list: {source}", dir.display())]
    Io {
        /// The folder.
        dir: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Neither `models_info.json` nor any `obj_NNNNNN.ply` names an object.
    #[error("{}: no models (expected models_info.json or obj_NNNNNN.ply files)", dir.display())]
    NoModels {
        /// The `models/` folder.
        dir: PathBuf,
    },
    /// An object's mesh is missing, unreadable or not a surface (the error names the file).
    #[error("object {obj_id}: {source}")]
    Mesh {
        /// The object.
        obj_id: u32,
        /// What is wrong with its PLY file.
        source: MeshError,
    },
    /// An entry of `models_info.json` parsed but is not usable.
    #[error("{}: object \"{obj_id}\": {field}: {reason}", path.display())]
    ModelsInfo {
        /// `models_info.json`.
        path: PathBuf,
        /// The object's key.
        obj_id: u32,
        /// The field (`symmetries_discrete[1]`, ...).
        field: String,
        /// Why it is rejected.
        reason: String,
    },
    /// The objects do not form a library (an id out of range or used twice).
    #[error(transparent)]
    Library(#[from] ObjectError),
}

/// Loads every object of the dataset: the ids listed in `models/models_info.json`, or, when the
/// dataset has none, every `models/obj_NNNNNN.ply`. Each gets its mesh in metres, its
/// symmetries, its BOP diameter (from `models_info.json` when listed, else the mesh's), the name
/// `obj_NNNNNN`, a mass of [`DEFAULT_DENSITY`] × its enclosed volume, friction
/// [`DEFAULT_FRICTION`], restitution 0, and the PLY path as `source`. Meshes load in parallel.
///
/// # Errors
/// A listed object without its PLY, a mesh that cannot be read or has no triangles, a symmetry
/// that is not a rigid transform, or no object at all; each names the file.
pub fn load_bop_objects(dataset: &BopDataset) -> Result<ObjectLibrary, BopModelsError> {
    let ids = object_ids(dataset)?;
    let objects = ids
        .par_iter()
        .map(|&id| load_object(dataset, id))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(ObjectLibrary::from_models(objects)?)
}

/// The ids of `models_info.json`, else those of the PLY files, ascending.
fn object_ids(dataset: &BopDataset) -> Result<Vec<u32>, BopModelsError> {
    let dir = dataset.root().join("models");
    let ids: Vec<u32> = match dataset.models_info() {
        Some(info) => info.keys().map(|id| id.0).collect(),
        None => {
            let io = |source| BopModelsError::Io {
                dir: dir.clone(),
                source,
            };
            let mut ids = Vec::new();
            if dir.is_dir() {
                for entry in std::fs::read_dir(&dir).map_err(io)? {
                    let name = entry.map_err(io)?.file_name();
                    if let Some(id) = ply_id(&name.to_string_lossy()) {
                        ids.push(id);
                    }
                }
            }
            ids.sort_unstable();
            ids
        }
    };
    if ids.is_empty() {
        return Err(BopModelsError::NoModels { dir });
    }
    Ok(ids)
}

/// `Some(id)` for `obj_NNNNNN.ply` (exactly six digits).
fn ply_id(name: &str) -> Option<u32> {
    let digits = name.strip_prefix("obj_")?.strip_suffix(".ply")?;
    (digits.len() == 6 && digits.bytes().all(|b| b.is_ascii_digit()))
        .then(|| digits.parse().ok())
        .flatten()
}

fn load_object(dataset: &BopDataset, id: u32) -> Result<ObjectModel, BopModelsError> {
    let path = dataset.model_path(id);
    let mesh_error = |source| BopModelsError::Mesh { obj_id: id, source };
    let mesh = load_mesh_with(&path, &LoadOptions::millimetres())
        .map_err(mesh_error)?
        .mesh;
    mesh.validate(&MeshRequirements::surface())
        .map_err(|problem| {
            mesh_error(MeshError::Invalid {
                path: path.clone(),
                problem,
            })
        })?;
    let info = dataset.models_info().and_then(|m| m.get(&ObjectId(id)));
    let symmetries = match info {
        Some(info) => {
            symmetries_of(info).map_err(|(field, reason)| BopModelsError::ModelsInfo {
                path: dataset.models_info_path(),
                obj_id: id,
                field,
                reason,
            })?
        }
        None => Symmetries::none(),
    };
    let diameter = match info {
        Some(info) if info.diameter.is_finite() && info.diameter > 0.0 => info.diameter / MM_PER_M,
        _ => mesh.diameter(),
    };
    Ok(ObjectModel {
        id: ObjectId(id),
        name: format!("obj_{id:06}"),
        mass: DEFAULT_DENSITY * volume(&mesh),
        friction: DEFAULT_FRICTION,
        restitution: 0.0,
        symmetries,
        diameter,
        mesh,
        source: path,
    })
}

/// The symmetries of a `models_info.json` entry in metres; `Err((field, reason))` for one
/// that is not a rigid transform or an axis that is not a direction. Identity entries (some
/// tools list it) are dropped: it is always implied.
fn symmetries_of(info: &ModelInfo) -> Result<Symmetries, (String, String)> {
    let mut discrete = Vec::with_capacity(info.symmetries_discrete.len());
    for (i, m) in info.symmetries_discrete.iter().enumerate() {
        let field = || format!("symmetries_discrete[{i}]");
        if !m.iter().all(|v| v.is_finite()) {
            return Err((field(), "must be finite numbers".into()));
        }
        let h = Matrix4::from_row_slice(m);
        let r: Matrix3<f64> = h.fixed_view::<3, 3>(0, 0).into_owned();
        if (r.transpose() * r - Matrix3::identity()).amax() > ROTATION_TOLERANCE
            || r.determinant() < 0.0
        {
            return Err((
                field(),
                "the 3x3 block must be a rotation (orthonormal, determinant +1)".into(),
            ));
        }
        // Through the quaternion, not `Rotation3::from_matrix`, which fails on exact half
        // turns (see `objects::file`), the commonest symmetries.
        let s = Isometry3::from_parts(
            Translation3::from(Vector3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]) / MM_PER_M),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        );
        let identity =
            geodesic_angle(&s.rotation) < ROTATION_TOLERANCE && s.translation.vector.norm() < 1e-6;
        if !identity {
            discrete.push(s);
        }
    }
    let mut continuous = Vec::with_capacity(info.symmetries_continuous.len());
    for (i, c) in info.symmetries_continuous.iter().enumerate() {
        let axis = Vector3::from(c.axis);
        let axis = (axis.iter().all(|v| v.is_finite()))
            .then(|| Unit::try_new(axis, 1e-9))
            .flatten()
            .ok_or_else(|| {
                (
                    format!("symmetries_continuous[{i}].axis"),
                    format!("{:?} must be a finite, non-zero direction", c.axis),
                )
            })?;
        if !c.offset.iter().all(|v| v.is_finite()) {
            return Err((
                format!("symmetries_continuous[{i}].offset"),
                format!("{:?} must be finite numbers", c.offset),
            ));
        }
        continuous.push(ContinuousSymmetry {
            axis,
            offset: Vector3::from(c.offset) / MM_PER_M,
        });
    }
    Ok(Symmetries {
        discrete,
        continuous,
    })
}

/// Enclosed volume, m³: the signed-volume sum over triangles (exact for a closed mesh wound
/// outwards). Scanned models with holes or inward winding can make it meaningless, so a sum
/// that is not positive falls back to half the bounding box (a typical fill for packaged
/// goods), keeping the mass positive as the physics needs.
fn volume(mesh: &Mesh) -> f64 {
    let signed: f64 = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| Vector3::from(mesh.positions[i as usize].map(f64::from)));
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum();
    if signed > 0.0 {
        return signed;
    }
    let e = mesh.bounds().map_or_else(Vector3::zeros, |b| b.extents());
    0.5 * e.x * e.y * e.z
}
