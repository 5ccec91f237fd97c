//! A library as BOP models: `models/obj_NNNNNN.ply` in millimetres (plus `obj_NNNNNN.png` for
//! textured objects) and `models/models_info.json`, laid out as the BOP toolkit writes it.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use super::{ObjectError, ObjectId, ObjectLibrary, ObjectModel};
use crate::geometry::mesh_io::{PlyFormat, encode_png, write_atomically, write_ply_textured};
use crate::geometry::mesh_ops::MeshOps;

/// BOP files are in millimetres; the program works in metres.
const MM_PER_M: f64 = 1000.0;

/// A continuous symmetry as `models_info.json` writes it (mm).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct ContinuousSymmetryInfo {
    /// Axis direction.
    pub axis: [f64; 3],
    /// A point on the axis, mm.
    pub offset: [f64; 3],
}

/// One object's entry in `models_info.json`, millimetres.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ModelInfo {
    /// Largest vertex-to-vertex distance, mm.
    pub diameter: f64,
    /// Bounding box corner with the smallest coordinates, mm.
    pub min_x: f64,
    /// See `min_x`.
    pub min_y: f64,
    /// See `min_x`.
    pub min_z: f64,
    /// Bounding box size, mm.
    pub size_x: f64,
    /// See `size_x`.
    pub size_y: f64,
    /// See `size_x`.
    pub size_z: f64,
    /// Discrete symmetries, row-major 4×4, translation in mm (absent in the file when none).
    #[serde(default)]
    pub symmetries_discrete: Vec<[f64; 16]>,
    /// Continuous symmetries (absent in the file when none).
    #[serde(default)]
    pub symmetries_continuous: Vec<ContinuousSymmetryInfo>,
}

/// Rounds away the ~1e-16 residue of quaternion round trips (a 180° turn's zeros), and -0.
fn clean(x: f64) -> f64 {
    (x * 1e12).round() / 1e12 + 0.0
}

impl ModelInfo {
    /// The entry for an object (bounds and diameter of its mesh vertices, symmetries in mm).
    pub fn of(object: &ObjectModel) -> Self {
        let (min, size) = match object.mesh.bounds() {
            Some(b) => (b.min.coords * MM_PER_M, b.extents() * MM_PER_M),
            None => Default::default(),
        };
        let symmetries_discrete = object
            .symmetries
            .discrete
            .iter()
            .map(|s| {
                let mut h = s.to_homogeneous();
                for r in 0..3 {
                    h[(r, 3)] *= MM_PER_M;
                }
                let mut out = [0.0; 16];
                for r in 0..4 {
                    for c in 0..4 {
                        out[r * 4 + c] = clean(h[(r, c)]);
                    }
                }
                out
            })
            .collect();
        let symmetries_continuous = object
            .symmetries
            .continuous
            .iter()
            .map(|c| ContinuousSymmetryInfo {
                axis: [c.axis.x, c.axis.y, c.axis.z].map(clean),
                offset: [c.offset.x, c.offset.y, c.offset.z].map(|v| clean(v * MM_PER_M)),
            })
            .collect();
        ModelInfo {
            diameter: object.diameter * MM_PER_M,
            min_x: min.x,
            min_y: min.y,
            min_z: min.z,
            size_x: size.x,
            size_y: size.y,
            size_z: size.z,
            symmetries_discrete,
            symmetries_continuous,
        }
    }

    /// The entry as `json.dumps(v, sort_keys=True)` writes it.
    fn to_bop_json(&self) -> String {
        let list = |v: &[f64]| {
            let items: Vec<String> = v.iter().map(|x| py_float(*x)).collect();
            format!("[{}]", items.join(", "))
        };
        let mut fields = vec![
            format!("\"diameter\": {}", py_float(self.diameter)),
            format!("\"min_x\": {}", py_float(self.min_x)),
            format!("\"min_y\": {}", py_float(self.min_y)),
            format!("\"min_z\": {}", py_float(self.min_z)),
            format!("\"size_x\": {}", py_float(self.size_x)),
            format!("\"size_y\": {}", py_float(self.size_y)),
            format!("\"size_z\": {}", py_float(self.size_z)),
        ];
        if !self.symmetries_continuous.is_empty() {
            let items: Vec<String> = self
                .symmetries_continuous
                .iter()
                .map(|c| {
                    format!(
                        "{{\"axis\": {}, \"offset\": {}}}",
                        list(&c.axis),
                        list(&c.offset)
                    )
                })
                .collect();
            fields.push(format!("\"symmetries_continuous\": [{}]", items.join(", ")));
        }
        if !self.symmetries_discrete.is_empty() {
            let items: Vec<String> = self.symmetries_discrete.iter().map(|m| list(m)).collect();
            fields.push(format!("\"symmetries_discrete\": [{}]", items.join(", ")));
        }
        format!("{{{}}}", fields.join(", "))
    }
}

/// A float as Python's `repr` (and so `json.dumps`) writes it: the shortest digits that read
/// back exactly, positional for exponents -4..16 with at least one decimal (`100.0`), else
/// scientific with a signed two-digit exponent (`1e-05`, `1.5e+16`).
fn py_float(x: f64) -> String {
    if x.is_nan() {
        return "NaN".into();
    }
    if x.is_infinite() {
        return if x > 0.0 {
            "Infinity".into()
        } else {
            "-Infinity".into()
        };
    }
    if x == 0.0 {
        return if x.is_sign_negative() {
            "-0.0".into()
        } else {
            "0.0".into()
        };
    }
    let sci = format!("{:e}", x.abs());
    let (mantissa, exponent) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exponent: i32 = exponent.parse().unwrap_or(0);
    let digits: String = mantissa.chars().filter(|c| *c != '.').collect();
    let sign = if x < 0.0 { "-" } else { "" };
    if (-4..16).contains(&exponent) {
        if exponent >= 0 {
            let point = exponent as usize + 1;
            let (int, frac) = if digits.len() > point {
                (digits[..point].to_string(), digits[point..].to_string())
            } else {
                (format!("{digits:0<point$}"), "0".to_string())
            };
            format!("{sign}{int}.{frac}")
        } else {
            format!("{sign}0.{}{digits}", "0".repeat((-exponent - 1) as usize))
        }
    } else {
        let rest = &digits[1..];
        let mantissa = if rest.is_empty() {
            digits[..1].to_string()
        } else {
            format!("{}.{rest}", &digits[..1])
        };
        let exp_sign = if exponent < 0 { '-' } else { '+' };
        format!("{sign}{mantissa}e{exp_sign}{:02}", exponent.abs())
    }
}

/// `models_info.json` as BOP's `inout.save_json` lays out a dict: one entry per line, ids in
/// numeric order.
fn models_info_json(infos: &BTreeMap<ObjectId, ModelInfo>) -> String {
    let lines: Vec<String> = infos
        .iter()
        .map(|(id, info)| format!("  \"{id}\": {}", info.to_bop_json()))
        .collect();
    format!("{{\n{}\n}}", lines.join(",\n"))
}

/// Writes `out_dir/models/`: `obj_NNNNNN.ply` per object (NNNNNN its id; millimetres; binary;
/// normals, per-vertex colours, `texture_u texture_v` and a `TextureFile` comment naming
/// `obj_NNNNNN.png` when textured) and `models_info.json`. Every file is written atomically.
pub fn export_bop_models(library: &ObjectLibrary, out_dir: &Path) -> Result<(), ObjectError> {
    let models = out_dir.join("models");
    std::fs::create_dir_all(&models).map_err(|e| ObjectError::write(&models, e))?;
    let mut infos = BTreeMap::new();
    for object in library.objects() {
        let stem = format!("obj_{:06}", object.id.0);
        let texture_name = match &object.mesh.texture {
            Some(texture) if object.mesh.uvs.is_some() => {
                let name = format!("{stem}.png");
                let path = models.join(&name);
                let png = encode_png(texture)
                    .map_err(|e| ObjectError::write(&path, std::io::Error::other(e)))?;
                write_atomically(&path, |w| w.write_all(&png))
                    .map_err(|e| ObjectError::write(&path, e))?;
                Some(name)
            }
            _ => None,
        };
        let ply = models.join(format!("{stem}.ply"));
        write_ply_textured(
            &ply,
            &object.mesh,
            PlyFormat::BinaryLittleEndian,
            MM_PER_M as f32,
            texture_name.as_deref(),
        )
        .map_err(|source| ObjectError::Mesh {
            path: object.source.clone(),
            source,
        })?;
        infos.insert(object.id, ModelInfo::of(object));
    }
    let path = models.join("models_info.json");
    let json = models_info_json(&infos);
    write_atomically(&path, |w| w.write_all(json.as_bytes()))
        .map_err(|e| ObjectError::write(&path, e))
}

/// Reads a BOP `models_info.json` (ours or the BOP datasets').
pub fn read_models_info(path: &Path) -> Result<BTreeMap<ObjectId, ModelInfo>, ObjectError> {
    let text = std::fs::read_to_string(path).map_err(|source| ObjectError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let raw: BTreeMap<String, ModelInfo> =
        serde_json::from_str(&text).map_err(|e| ObjectError::Parse {
            path: path.to_path_buf(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        })?;
    raw.into_iter()
        .map(|(key, info)| match key.parse::<u32>() {
            Ok(id) => Ok((ObjectId(id), info)),
            Err(_) => Err(ObjectError::invalid(
                path,
                "key",
                format!("{key:?}"),
                "must be an object id",
            )),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::Mesh;
    use crate::geometry::mesh_io::{LoadOptions, load_mesh_with};
    use crate::geometry::mesh_ops::MeshLimits;
    use crate::geometry::mesh_ops::compute_vertex_normals;
    use crate::objects::{ContinuousSymmetry, Symmetries};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    fn assert_close(a: [f32; 3], b: [f32; 3]) {
        assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-7), "{a:?} vs {b:?}");
    }

    #[test]
    fn python_float_repr() {
        for (x, s) in [
            (100.0, "100.0"),
            (0.1, "0.1"),
            (-2.5, "-2.5"),
            (1e-5, "1e-05"),
            (0.0001, "0.0001"),
            (1.5e16, "1.5e+16"),
            (1e15, "1000000000000000.0"),
            (123456.789, "123456.789"),
            (374.16573867739413, "374.16573867739413"),
            (-0.0, "-0.0"),
            (0.0, "0.0"),
            (2.220446049250313e-16, "2.220446049250313e-16"),
        ] {
            assert_eq!(py_float(x), s, "{x}");
            assert_eq!(py_float(x).parse::<f64>().unwrap(), x);
        }
    }

    /// A 0.1 × 0.2 × 0.3 m box with its corner at the origin (not centred, so min ≠ −size/2),
    /// as 8 shared vertices and 12 outward triangles.
    fn corner_box() -> Mesh {
        let (x, y, z) = (0.1f32, 0.2f32, 0.3f32);
        let positions = vec![
            [0.0, 0.0, 0.0],
            [x, 0.0, 0.0],
            [x, y, 0.0],
            [0.0, y, 0.0],
            [0.0, 0.0, z],
            [x, 0.0, z],
            [x, y, z],
            [0.0, y, z],
        ];
        let triangles = vec![
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [1, 2, 6],
            [1, 6, 5],
            [2, 3, 7],
            [2, 7, 6],
            [3, 0, 4],
            [3, 4, 7],
        ];
        Mesh {
            normals: compute_vertex_normals(&positions, &triangles),
            positions,
            uvs: None,
            colors: None,
            triangles,
            texture: None,
            base_color: [10, 20, 30],
        }
    }

    #[test]
    fn box_export_matches_hand_computed_values() {
        let mesh = corner_box();
        // A 180° turn about the box's vertical centre line (x = 0.05, y = 0.1), and the
        // continuous symmetry of a cylinder standing there, to check mm offsets.
        let turn = Isometry3::from_parts(
            Translation3::new(0.1, 0.2, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
        );
        let object = ObjectModel {
            id: ObjectId(7),
            name: "box".into(),
            diameter: mesh.diameter(),
            mesh,
            mass: 1.0,
            friction: 0.5,
            restitution: 0.0,
            symmetries: Symmetries {
                discrete: vec![turn],
                continuous: vec![ContinuousSymmetry {
                    axis: Vector3::z_axis(),
                    offset: Vector3::new(0.05, 0.1, 0.0),
                }],
            },
            source: "box/object.toml".into(),
        };
        let plain = ObjectModel {
            id: ObjectId(12),
            name: "plain".into(),
            symmetries: Symmetries::none(),
            ..object.clone()
        };
        let library = ObjectLibrary::from_models(vec![object, plain]).unwrap();
        let dir = tempfile::tempdir().unwrap();
        library.export_bop(dir.path()).unwrap();
        let infos = read_models_info(&dir.path().join("models/models_info.json")).unwrap();
        let info = &infos[&ObjectId(7)];
        // diameter = sqrt(100² + 200² + 300²) mm
        assert!(
            (info.diameter - 374.165_738_677_394_1).abs() < 1e-4,
            "{}",
            info.diameter
        );
        for (got, want) in [
            (info.min_x, 0.0),
            (info.min_y, 0.0),
            (info.min_z, 0.0),
            (info.size_x, 100.0),
            (info.size_y, 200.0),
            (info.size_z, 300.0),
        ] {
            assert!((got - want).abs() < 1e-4, "{got} vs {want}");
        }
        assert_eq!(
            info.symmetries_discrete,
            vec![[
                -1.0, 0.0, 0.0, 100.0, 0.0, -1.0, 0.0, 200.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0,
                1.0
            ]]
        );
        assert_eq!(
            info.symmetries_continuous,
            vec![ContinuousSymmetryInfo {
                axis: [0.0, 0.0, 1.0],
                offset: [50.0, 100.0, 0.0]
            }]
        );
        let plain = &infos[&ObjectId(12)];
        assert!(plain.symmetries_discrete.is_empty() && plain.symmetries_continuous.is_empty());

        // The layout BOP's save_json produces, and keys only where there are symmetries.
        let text = std::fs::read_to_string(dir.path().join("models/models_info.json")).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[0], "{");
        assert!(
            lines[1].starts_with("  \"7\": {\"diameter\": 374.16") && lines[1].ends_with("]]},"),
            "{}",
            lines[1]
        );
        assert!(lines[1].contains("\"symmetries_continuous\": [{\"axis\": [0.0, 0.0, 1.0], \"offset\": [50.0, 100.0, 0.0]}], \"symmetries_discrete\": [[-1.0, 0.0, 0.0, 100.0, "), "{}", lines[1]);
        assert!(
            lines[2].starts_with("  \"12\": {\"diameter\"") && !lines[2].contains("symmetries"),
            "{}",
            lines[2]
        );
        assert_eq!(lines[3], "}");

        // The PLY is the box in millimetres.
        let ply = load_mesh_with(
            &dir.path().join("models/obj_000007.ply"),
            &LoadOptions::millimetres(),
        )
        .unwrap()
        .mesh;
        assert_eq!(ply.triangles, corner_box().triangles);
        assert_close(ply.positions[6], [0.1, 0.2, 0.3]);
        assert_eq!(ply.colors.unwrap()[0], [10, 20, 30]);
        assert!(
            !dir.path().join("models/obj_000007.png").exists(),
            "untextured: no image"
        );
        // Millimetres in the file itself (read unscaled, with room for a 300 "m" box).
        let unscaled = LoadOptions {
            scale: 1.0,
            limits: MeshLimits {
                max_extent: 1000.0,
                ..MeshLimits::default()
            },
        };
        let raw = load_mesh_with(&dir.path().join("models/obj_000007.ply"), &unscaled)
            .unwrap()
            .mesh;
        assert_eq!(raw.positions[6], [100.0, 200.0, 300.0]);
    }
}
