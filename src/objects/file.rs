//! `object.toml`: one object's description, parsed and validated.
//!
//! ```toml
//! id = 7                       # BOP id, 1..=999999, unique in the library
//! name = "expo_eraser"         # a-z 0-9 _ -, unique
//! mesh = "mesh.obj"            # relative to this file; OBJ, PLY or STL, metres
//! mass = 0.045                 # kg, > 0
//! friction = 0.5               # >= 0
//! restitution = 0.1            # optional, in [0, 1], default 0
//! # Symmetries of the textured appearance, BOP form, metres (the identity is implied):
//! symmetries_discrete = [[-1, 0, 0, 0,  0, -1, 0, 0,  0, 0, 1, 0,  0, 0, 0, 1]]
//! [[symmetries_continuous]]    # at most one
//! axis = [0, 0, 1]
//! offset = [0, 0, 0]           # a point on the axis, m; optional, default the origin
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};
use serde::Deserialize;

use super::symmetry::{ContinuousSymmetry, Symmetries, geodesic_angle};
use super::{ObjectError, ObjectId, ObjectModel};
use crate::geometry::mesh_io::{MeshError, load_mesh};
use crate::geometry::mesh_ops::{MeshOps, MeshRequirements};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectFile {
    /// Signed so that a negative id is reported with the field-and-reason message.
    id: i64,
    name: String,
    mesh: PathBuf,
    mass: f64,
    friction: f64,
    #[serde(default)]
    restitution: Option<f64>,
    #[serde(default)]
    symmetries_discrete: Vec<Vec<f64>>,
    #[serde(default)]
    symmetries_continuous: Vec<ContinuousFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ContinuousFile {
    axis: [f64; 3],
    #[serde(default)]
    offset: [f64; 3],
}

/// Largest BOP object id (`obj_NNNNNN` has six digits).
const MAX_ID: i64 = 999_999;
/// How far a listed symmetry may be from a rotation, and two symmetries from each other, to
/// count as the same: BOP files carry 6 significant digits.
const ROTATION_TOLERANCE: f64 = 1e-4;
/// Same for translations, metres.
const TRANSLATION_TOLERANCE: f64 = 1e-5;

/// Loads one object: the file, its mesh (which must be a surface) and the derived diameter.
/// Returns the mesh loader's warnings alongside.
pub(super) fn load_object(path: &Path) -> Result<(ObjectModel, Vec<String>), ObjectError> {
    let file: ObjectFile = read_toml(path)?;
    let invalid = |field: &str, value: &dyn std::fmt::Display, reason: &str| {
        ObjectError::invalid(path, field, value, reason)
    };
    if !(1..=MAX_ID).contains(&file.id) {
        return Err(invalid(
            "id",
            &file.id,
            "must be between 1 and 999999 (BOP numbers models obj_NNNNNN)",
        ));
    }
    if !valid_name(&file.name) {
        return Err(invalid(
            "name",
            &format!("{:?}", file.name),
            "must be 1-64 characters of a-z, 0-9, '_' or '-' (it names files and detector classes)",
        ));
    }
    if file.mesh.is_absolute() || file.mesh.as_os_str().is_empty() {
        return Err(invalid(
            "mesh",
            &format!("{:?}", file.mesh),
            "must be a relative path (relative to this file)",
        ));
    }
    positive(path, "mass", file.mass)?;
    if !(file.friction.is_finite() && file.friction >= 0.0) {
        return Err(invalid(
            "friction",
            &file.friction,
            "must be a finite number >= 0",
        ));
    }
    let restitution = file.restitution.unwrap_or(0.0);
    if !(0.0..=1.0).contains(&restitution) {
        return Err(invalid("restitution", &restitution, "must be in [0, 1]"));
    }
    let symmetries = parse_symmetries(path, &file)?;

    let mesh_path = path.parent().unwrap_or(Path::new("")).join(&file.mesh);
    let mesh_error = |source| ObjectError::Mesh {
        path: path.to_path_buf(),
        source,
    };
    let loaded = load_mesh(&mesh_path).map_err(mesh_error)?;
    loaded
        .mesh
        .validate(&MeshRequirements::surface())
        .map_err(|problem| {
            mesh_error(MeshError::Invalid {
                path: mesh_path.clone(),
                problem,
            })
        })?;
    let diameter = loaded.mesh.diameter();
    Ok((
        ObjectModel {
            id: ObjectId(file.id as u32),
            name: file.name,
            mesh: loaded.mesh,
            mass: file.mass,
            friction: file.friction,
            restitution,
            symmetries,
            diameter,
            source: path.to_path_buf(),
        },
        loaded.warnings,
    ))
}

fn valid_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

fn positive(path: &Path, field: &str, v: f64) -> Result<f64, ObjectError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(ObjectError::invalid(path, field, v, "must be > 0"))
    }
}

fn list(v: &[f64]) -> String {
    format!("{v:?}")
}

/// Parses and checks the symmetries: each discrete one a proper rigid transform, none the
/// identity, together (with the identity) closed under composition; at most one continuous
/// symmetry, whose axis every discrete symmetry maps onto itself (else the set is not a group
/// and distances over it mean nothing).
fn parse_symmetries(path: &Path, file: &ObjectFile) -> Result<Symmetries, ObjectError> {
    let mut discrete = Vec::with_capacity(file.symmetries_discrete.len());
    for (i, m) in file.symmetries_discrete.iter().enumerate() {
        let field = format!("symmetries_discrete[{i}]");
        let bad = |reason: &str| ObjectError::invalid(path, &field, list(m), reason);
        if m.len() != 16 {
            return Err(bad(&format!(
                "must have 16 numbers (a row-major 4x4 matrix), has {}",
                m.len()
            )));
        }
        if !m.iter().all(|v| v.is_finite()) {
            return Err(bad("must be finite numbers"));
        }
        let h = Matrix4::from_row_slice(m);
        if (h.fixed_view::<1, 4>(3, 0) - nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0)).amax()
            > ROTATION_TOLERANCE
        {
            return Err(bad("the last row must be [0, 0, 0, 1]"));
        }
        let r: Matrix3<f64> = h.fixed_view::<3, 3>(0, 0).into_owned();
        if (r.transpose() * r - Matrix3::identity()).amax() > ROTATION_TOLERANCE
            || r.determinant() < 0.0
        {
            return Err(bad(
                "the 3x3 block must be a rotation (orthonormal, determinant +1)",
            ));
        }
        // Already checked orthonormal, so take the matrix as it is (Shepperd's method via the
        // quaternion, which also renormalises). Not `Rotation3::from_matrix`: its iteration
        // starts at the identity and fails on exact half turns (diag(-1, 1, -1) comes back
        // as the identity), which are the commonest symmetries.
        let s = Isometry3::from_parts(
            Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        );
        if same(&s, &Isometry3::identity()) {
            return Err(bad("the identity is implied; do not list it"));
        }
        discrete.push(s);
    }
    for i in 0..discrete.len() {
        for j in 0..discrete.len() {
            let product = discrete[i] * discrete[j];
            if !same(&product, &Isometry3::identity())
                && !discrete.iter().any(|d| same(d, &product))
            {
                return Err(ObjectError::invalid(
                    path,
                    "symmetries_discrete",
                    format!("{} matrices", discrete.len()),
                    format!(
                        "[{i}]·[{j}] is neither the identity nor listed: the symmetries (with the \
                         identity) must form a group"
                    ),
                ));
            }
        }
    }
    if file.symmetries_continuous.len() > 1 {
        return Err(ObjectError::invalid(
            path,
            "symmetries_continuous",
            format!("{} entries", file.symmetries_continuous.len()),
            "at most one continuous symmetry is supported (as in BOP)",
        ));
    }
    let mut continuous = Vec::new();
    for (i, c) in file.symmetries_continuous.iter().enumerate() {
        let axis_v = Vector3::from(c.axis);
        let axis = match axis_v
            .iter()
            .all(|v| v.is_finite())
            .then(|| Unit::try_new(axis_v, 1e-9))
            .flatten()
        {
            Some(a) => a,
            None => {
                return Err(ObjectError::invalid(
                    path,
                    format!("symmetries_continuous[{i}].axis"),
                    list(&c.axis),
                    "must be a finite, non-zero direction",
                ));
            }
        };
        if !c.offset.iter().all(|v| v.is_finite()) {
            return Err(ObjectError::invalid(
                path,
                format!("symmetries_continuous[{i}].offset"),
                list(&c.offset),
                "must be finite numbers",
            ));
        }
        let offset = Vector3::from(c.offset);
        for (j, d) in discrete.iter().enumerate() {
            let mapped_axis = d.rotation * axis.into_inner();
            let mapped_point = d * Point3::from(offset) - Point3::from(offset);
            let off_axis = (mapped_point - axis.into_inner() * mapped_point.dot(&axis)).norm();
            if mapped_axis.cross(&axis).norm() > ROTATION_TOLERANCE
                || off_axis > TRANSLATION_TOLERANCE
            {
                return Err(ObjectError::invalid(
                    path,
                    format!("symmetries_discrete[{j}]"),
                    list(&file.symmetries_discrete[j]),
                    "does not map the continuous symmetry's axis onto itself",
                ));
            }
        }
        continuous.push(ContinuousSymmetry { axis, offset });
    }
    Ok(Symmetries {
        discrete,
        continuous,
    })
}

fn same(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
    geodesic_angle(&(a.rotation.inverse() * b.rotation)) < ROTATION_TOLERANCE
        && (a.translation.vector - b.translation.vector).norm() < TRANSLATION_TOLERANCE
}

/// Reads and deserialises a TOML file with the configuration loader, so that object files
/// report errors exactly like the cell's files (file:line:column, unknown keys rejected).
fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ObjectError> {
    crate::config::error::read_toml(path).map_err(ObjectError::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TRIANGLE_OBJ: &str = "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n";

    fn object_dir(toml: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("mesh.obj"), TRIANGLE_OBJ).unwrap();
        let path = dir.path().join("object.toml");
        std::fs::write(&path, toml).unwrap();
        (dir, path)
    }

    const BASE: &str =
        "id = 3\nname = \"dove\"\nmesh = \"mesh.obj\"\nmass = 0.12\nfriction = 0.5\n";

    /// Text to replace in the base file, and its replacement.
    type Replace<'a> = (&'a str, &'a str);

    fn error(extra: &str, replace: Option<Replace>) -> String {
        let mut text = BASE.to_string();
        if let Some((a, b)) = replace {
            text = text.replace(a, b);
        }
        text.push_str(extra);
        let (_dir, path) = object_dir(&text);
        let err = load_object(&path).unwrap_err().to_string();
        assert!(err.starts_with(&path.display().to_string()), "{err}");
        err
    }

    #[test]
    fn valid_file_loads_with_defaults() {
        let (_dir, path) = object_dir(BASE);
        let (object, warnings) = load_object(&path).unwrap();
        assert!(warnings.is_empty());
        assert_eq!(
            (object.id, object.name.as_str(), object.restitution),
            (ObjectId(3), "dove", 0.0)
        );
        assert!(object.symmetries.is_empty());
        assert!((object.diameter - 0.1 * 2f64.sqrt()).abs() < 1e-7);
        assert_eq!(object.source, path);
    }

    #[test]
    fn each_bad_value_is_named_with_file_field_and_reason() {
        let quarter_z = "[0, -1, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]";
        let flip_x = "[1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]";
        let cases: Vec<(String, Option<Replace>, &str)> = vec![
            (String::new(), Some(("mass = 0.12", "mass = -1")), "object.toml: mass = -1: must be > 0"),
            (String::new(), Some(("id = 3", "id = 0")), "id = 0: must be between 1 and 999999"),
            (String::new(), Some(("id = 3", "id = -5")), "id = -5: must be between 1 and 999999"),
            (String::new(), Some(("\"dove\"", "\"Dove Bar\"")), "name = \"Dove Bar\": must be 1-64 characters"),
            (String::new(), Some(("\"mesh.obj\"", "\"/abs/mesh.obj\"")), "mesh = \"/abs/mesh.obj\": must be a relative path"),
            (String::new(), Some(("friction = 0.5", "friction = -0.1")), "friction = -0.1: must be a finite number >= 0"),
            ("restitution = 1.5\n".into(), None, "restitution = 1.5: must be in [0, 1]"),
            ("colour = \"red\"\n".into(), None, "object.toml:6:1: unknown field `colour`"),
            (String::new(), Some(("mass = 0.12\n", "")), "missing field `mass`"),
            ("symmetries_discrete = [[1, 0, 0]]\n".into(), None, "symmetries_discrete[0] = [1.0, 0.0, 0.0]: must have 16 numbers"),
            ("symmetries_discrete = [[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]\n".into(), None, "the identity is implied"),
            ("symmetries_discrete = [[2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]\n".into(), None, "must be a rotation"),
            ("symmetries_discrete = [[-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]\n".into(), None, "must be a rotation"),
            (format!("symmetries_discrete = [{quarter_z}]\n"), None, "[0]·[0] is neither the identity nor listed"),
            (
                "[[symmetries_continuous]]\naxis = [0, 0, 0]\n".into(),
                None,
                "symmetries_continuous[0].axis = [0.0, 0.0, 0.0]: must be a finite, non-zero direction",
            ),
            (
                "[[symmetries_continuous]]\naxis = [0, 0, 1]\n[[symmetries_continuous]]\naxis = [0, 1, 0]\n".into(),
                None,
                "at most one continuous symmetry",
            ),
            (
                format!("symmetries_discrete = [{flip_x}]\n[[symmetries_continuous]]\naxis = [1, 1, 0]\n"),
                None,
                "symmetries_discrete[0] = [1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0]: does not map the continuous symmetry's axis onto itself",
            ),
            (
                format!("symmetries_discrete = [{flip_x}]\n[[symmetries_continuous]]\naxis = [0, 0, 1]\noffset = [0, 0.01, 0]\n"),
                None,
                "does not map the continuous symmetry's axis onto itself",
            ),
        ];
        for (extra, replace, expected) in cases {
            let err = error(&extra, replace);
            assert!(err.contains(expected), "expected {expected:?} in {err}");
        }
        // A valid tape-roll group: continuous z plus a flip about x.
        let (_dir, path) = object_dir(&format!(
            "{BASE}symmetries_discrete = [{flip_x}]\n[[symmetries_continuous]]\naxis = [0, 0, 2]\n"
        ));
        let (object, _) = load_object(&path).unwrap();
        assert_eq!(object.symmetries.continuous[0].axis, Vector3::z_axis());
        assert_eq!(object.symmetries.continuous[0].offset, Vector3::zeros());
        // A valid 3-element group (180° about x, y, z).
        let flip_y = "[-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]";
        let flip_z = "[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]";
        let (_dir, path) = object_dir(&format!(
            "{BASE}symmetries_discrete = [{flip_x}, {flip_y}, {flip_z}]\n"
        ));
        let half_turns = load_object(&path).unwrap().0.symmetries.discrete;
        for (s, axis) in
            half_turns
                .iter()
                .zip([Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()])
        {
            let expected = UnitQuaternion::from_axis_angle(&axis, std::f64::consts::PI);
            assert!(s.rotation.angle_to(&expected) < 1e-12, "{s}");
        }
    }

    #[test]
    fn mesh_problems_are_reported_through_the_object_file() {
        let (dir, path) = object_dir(&BASE.replace("mesh.obj", "cloud.ply"));
        let cloud = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n";
        std::fs::write(dir.path().join("cloud.ply"), cloud).unwrap();
        let err = load_object(&path).unwrap_err().to_string();
        assert!(
            err.contains("object.toml: mesh: ") && err.contains("cloud.ply: no triangles"),
            "{err}"
        );
        std::fs::write(&path, BASE).unwrap();
        std::fs::remove_file(dir.path().join("mesh.obj")).unwrap();
        let err = load_object(&path).unwrap_err().to_string();
        assert!(err.contains("mesh.obj: file not found"), "{err}");
    }
}
