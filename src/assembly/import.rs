//! A user's mesh made a library object: `physcell objects import`. The mesh is read (OBJ with
//! its texture, PLY, STL), its units checked against a plausible object size, its shape
//! symmetries found (the tangent-plane test `eval --symmetries shape` uses), and the object's
//! folder written (`mesh.ply`, its texture, `object.toml`); the library is then loaded again,
//! which validates the new object, and its convex decomposition computed into the cache.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

use super::{JobError, at};
use crate::geometry::mesh::Mesh;
use crate::geometry::mesh_io::{
    PlyFormat, encode_png, load_mesh, write_atomically, write_ply_textured,
};
use crate::geometry::mesh_ops::MeshOps;
use crate::objects::{ObjectId, ObjectLibrary, Symmetries};
use crate::physics::{ConvexCache, ObjectSet};
use crate::pose::shape_symmetry::shape_symmetry_group;

/// The units of the mesh file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Units {
    /// Metres.
    Metres,
    /// Millimetres (BOP models, most CAD exports).
    Millimetres,
    /// Millimetres when the largest side would otherwise exceed [`LARGEST_OBJECT`] m.
    Auto,
}

/// Smallest side of the bounding box an object may have, m: below, the units are wrong.
pub const SMALLEST_OBJECT: f64 = 0.005;
/// Largest side, m: a pick-and-place object is not bigger.
pub const LARGEST_OBJECT: f64 = 2.0;

/// Density the mass is estimated with when none is given, kg/m³ (boxed goods, light bottles).
const DEFAULT_DENSITY: f64 = 400.0;

/// How to import.
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// The object's name (its folder and detector class).
    pub name: String,
    /// The mesh file's units.
    pub units: Units,
    /// Mass, kg; estimated from the volume when `None`.
    pub mass: Option<f64>,
    /// Coulomb friction.
    pub friction: f64,
}

/// What was imported.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The object's folder.
    pub folder: PathBuf,
    /// Its id (one more than the library's largest).
    pub id: ObjectId,
    /// The factor the file's coordinates were multiplied by (1 or 0.001).
    pub scale: f64,
    /// Bounding-box sides, m.
    pub size: [f64; 3],
    /// Mass, kg, and whether it was estimated.
    pub mass: (f64, bool),
    /// The symmetries written (the shape's, made a group).
    pub symmetries: Symmetries,
}

/// Imports `mesh` into the library at `library` (created when new).
///
/// # Errors
/// The step that failed and why: an unreadable mesh, an implausible size, a name the library
/// has, an invalid object.
pub fn import_object(
    mesh: &Path,
    library: &Path,
    options: &ImportOptions,
) -> Result<Imported, JobError> {
    let folder = library.join(&options.name);
    if folder.exists() {
        return Err(at("the object's folder")(format!(
            "{} exists: choose another --name",
            folder.display()
        )));
    }
    let existing = if library.is_dir() {
        ObjectLibrary::load(library).map_err(at("the library"))?
    } else {
        ObjectLibrary::from_models(Vec::new()).map_err(at("the library"))?
    };
    let id = ObjectId(existing.objects().iter().map(|o| o.id.0).max().unwrap_or(0) + 1);

    let mut model = load_mesh(mesh).map_err(at("the mesh"))?.mesh;
    let largest = |m: &Mesh| {
        m.bounds()
            .map_or(0.0, |b| b.extents().iter().copied().fold(0.0, f64::max))
    };
    let scale = match options.units {
        Units::Metres => 1.0,
        Units::Millimetres => 0.001,
        Units::Auto if largest(&model) > LARGEST_OBJECT => 0.001,
        Units::Auto => 1.0,
    };
    for p in &mut model.positions {
        *p = p.map(|v| (f64::from(v) * scale) as f32);
    }
    let extents = model
        .bounds()
        .map(|b| b.extents())
        .ok_or_else(|| at("the mesh")("it has no vertices"))?;
    let size = [extents.x, extents.y, extents.z];
    let (lo, hi) = (
        size.iter().copied().fold(f64::MAX, f64::min),
        largest(&model),
    );
    if lo < SMALLEST_OBJECT || hi > LARGEST_OBJECT {
        return Err(at("the mesh's units")(format!(
            "read as {}, it is {:.4} × {:.4} × {:.4} m: an object's sides lie between {SMALLEST_OBJECT} \
             and {LARGEST_OBJECT} m — give --units mm or --units m",
            if scale == 1.0 {
                "metres"
            } else {
                "millimetres"
            },
            size[0],
            size[1],
            size[2]
        )));
    }
    let symmetries = file_symmetries(&model);
    let mass = match options.mass {
        Some(m) => (m, false),
        None => (volume(&model) * DEFAULT_DENSITY, true),
    };

    std::fs::create_dir_all(&folder).map_err(at("the object's folder"))?;
    let texture = match (&model.texture, &model.uvs) {
        (Some(texture), Some(_)) => {
            let path = folder.join("texture.png");
            let png = encode_png(texture).map_err(at("the texture"))?;
            write_atomically(&path, |w| w.write_all(&png)).map_err(at("the texture"))?;
            Some("texture.png")
        }
        _ => None,
    };
    write_ply_textured(
        &folder.join("mesh.ply"),
        &model,
        PlyFormat::BinaryLittleEndian,
        1.0,
        texture,
    )
    .map_err(at("writing the mesh"))?;
    // The library's own validation of what was written (the symmetries are a group by
    // construction), then the convex decomposition.
    let toml = object_toml(mesh, id, options, mass, size, &symmetries);
    let check = write_atomically(&folder.join("object.toml"), |w| {
        w.write_all(toml.as_bytes())
    })
    .map_err(at("object.toml"))
    .and_then(|()| ObjectLibrary::load(library).map_err(at("the new object")))
    .and_then(|l| {
        ObjectSet::new(&l, &ConvexCache::default_location())
            .map(|_| ())
            .map_err(at("the convex decomposition"))
    });
    if let Err(e) = check {
        // Nothing half-written stays in the user's library.
        let _ = std::fs::remove_dir_all(&folder);
        return Err(e);
    }
    Ok(Imported {
        folder,
        id,
        scale,
        size,
        mass,
        symmetries,
    })
}

/// The shape's symmetries in `object.toml`'s form, a group as the library requires: an axis
/// of revolution as the continuous one, with one half turn that flips the axis when the shape
/// has one (every other flip is that one composed with a turn about the axis, which the
/// continuous symmetry already holds); else every turn of the shape's group as a discrete one.
fn file_symmetries(mesh: &Mesh) -> Symmetries {
    let found = shape_symmetry_group(mesh, 0.002);
    let mut symmetries = found.joined_with(&Symmetries::default());
    if let Some(axis) = symmetries.continuous.first().map(|c| c.axis) {
        let flip = symmetries
            .discrete
            .iter()
            .find(|m| (m.rotation * axis.into_inner()).dot(&axis) < -1.0 + 1e-6)
            .copied();
        symmetries.discrete = flip.into_iter().collect();
    }
    symmetries
}

/// The enclosed volume (m³) of a closed mesh; its bounding box's half for an open one.
fn volume(mesh: &Mesh) -> f64 {
    let p = |i: u32| nalgebra::Vector3::from(mesh.positions[i as usize].map(f64::from));
    let signed: f64 = mesh
        .triangles
        .iter()
        .map(|t| p(t[0]).dot(&p(t[1]).cross(&p(t[2]))) / 6.0)
        .sum();
    let boxed = mesh.bounds().map_or(0.0, |b| b.extents().product());
    if signed > 0.0 && signed <= boxed {
        signed
    } else {
        boxed / 2.0
    }
}

fn row_major(m: &Isometry3<f64>) -> String {
    let h = m.to_homogeneous();
    let values: Vec<String> = (0..4)
        .flat_map(|r| (0..4).map(move |c| (r, c)))
        .map(|(r, c)| format!("{:.6}", h[(r, c)]))
        .collect();
    format!("[{}]", values.join(", "))
}

fn object_toml(
    source: &Path,
    id: ObjectId,
    options: &ImportOptions,
    mass: (f64, bool),
    size: [f64; 3],
    symmetries: &Symmetries,
) -> String {
    let mut t = format!(
        "# Imported by `physcell objects import` from {}.\n# Size {:.1} × {:.1} × {:.1} mm. \
         Symmetries are the shape's: remove those the object's print breaks.\n",
        source.display(),
        size[0] * 1000.0,
        size[1] * 1000.0,
        size[2] * 1000.0
    );
    t += &format!(
        "id = {}\nname = {:?}\nmesh = \"mesh.ply\"\nmass = {:.4}{}\nfriction = {}\n",
        id.0,
        options.name,
        mass.0,
        if mass.1 {
            format!("  # estimated: volume × {DEFAULT_DENSITY} kg/m³")
        } else {
            String::new()
        },
        options.friction
    );
    if !symmetries.discrete.is_empty() {
        let rows: Vec<String> = symmetries.discrete.iter().map(row_major).collect();
        t += &format!("symmetries_discrete = [\n  {},\n]\n", rows.join(",\n  "));
    }
    for c in &symmetries.continuous {
        t += &format!(
            "[[symmetries_continuous]]\naxis = [{:.6}, {:.6}, {:.6}]\noffset = [{:.6}, {:.6}, {:.6}]\n",
            c.axis.x, c.axis.y, c.axis.z, c.offset.x, c.offset.y, c.offset.z
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh_io::write_ply;

    /// The symmetries written are the shape's whole group and the library accepts them: a
    /// square prism's seven turns (its diagonal flips are products of the turns found one by
    /// one), and a can's axis of revolution with one flip (its two found flips differ by a
    /// turn about the axis).
    #[test]
    fn a_square_prism_and_a_can_import_with_their_whole_symmetry_groups() {
        let dir = tempfile::tempdir().unwrap();
        let library = dir.path().join("lib");
        let builtin =
            ObjectLibrary::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sim/objects"))
                .unwrap();
        let shapes = [
            (
                "prism",
                crate::geometry::primitives::box_mesh([0.08, 0.08, 0.04], [200, 200, 200]),
                (7, 0),
            ),
            (
                "can",
                builtin
                    .by_name("folgers_classic_roast_coffee")
                    .unwrap()
                    .mesh
                    .clone(),
                (1, 1),
            ),
        ];
        for (name, mesh, (discrete, continuous)) in shapes {
            let file = dir.path().join(format!("{name}.ply"));
            write_ply(&file, &mesh, PlyFormat::BinaryLittleEndian, 1.0).unwrap();
            let options = ImportOptions {
                name: name.into(),
                units: Units::Metres,
                mass: Some(0.3),
                friction: 0.5,
            };
            let done = import_object(&file, &library, &options).unwrap();
            let s = &done.symmetries;
            assert_eq!(
                (s.discrete.len(), s.continuous.len()),
                (discrete, continuous),
                "{name}"
            );
            let loaded = ObjectLibrary::load(&library).unwrap();
            let written = &loaded.by_name(name).unwrap().symmetries;
            assert_eq!(written.discrete.len(), discrete, "{name}");
            assert_eq!(written.continuous.len(), continuous, "{name}");
        }
    }
}
