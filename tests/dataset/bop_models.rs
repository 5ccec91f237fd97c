//! Objects from a BOP dataset's own `models/`: the built-in library exported and loaded back is
//! the same library (ids, symmetries, mesh bounds), and every broken input is reported with
//! its file.

use std::path::Path;

use nalgebra::Point3;
use physcell::dataset::models::{BopModelsError, load_bop_objects};
use physcell::dataset::reader::BopDataset;
use physcell::geometry::mesh_ops::MeshOps;
use physcell::objects::{ObjectLibrary, ObjectModel};

fn builtin_library() -> ObjectLibrary {
    ObjectLibrary::load(&crate::common::repo().join("sim/objects")).unwrap()
}

fn exported(library: &ObjectLibrary) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    library.export_bop(dir.path()).unwrap();
    dir
}

fn load(root: &Path) -> Result<ObjectLibrary, BopModelsError> {
    load_bop_objects(&BopDataset::open(root).unwrap())
}

/// Two symmetry groups act alike when every listed element moves every probe point to the
/// same place (up to 1e-6 m).
fn assert_same_symmetries(a: &ObjectModel, b: &ObjectModel) {
    let probes = [
        Point3::new(0.03, -0.02, 0.05),
        Point3::new(-0.04, 0.01, -0.02),
    ];
    assert_eq!(a.symmetries.discrete.len(), b.symmetries.discrete.len());
    for (sa, sb) in a.symmetries.discrete.iter().zip(&b.symmetries.discrete) {
        for p in &probes {
            assert!((sa * p - sb * p).norm() < 1e-6, "{}: {sa} vs {sb}", a.name);
        }
    }
    assert_eq!(a.symmetries.continuous.len(), b.symmetries.continuous.len());
    for (ca, cb) in a.symmetries.continuous.iter().zip(&b.symmetries.continuous) {
        for angle in [0.3, 2.0] {
            for p in &probes {
                assert!(
                    (ca.at(angle) * p - cb.at(angle) * p).norm() < 1e-6,
                    "{}",
                    a.name
                );
            }
        }
    }
}

#[test]
fn exported_builtin_library_loads_back_the_same() {
    let library = builtin_library();
    let dir = exported(&library);
    let back = load(dir.path()).unwrap();
    let ids = |l: &ObjectLibrary| l.objects().iter().map(|o| o.id).collect::<Vec<_>>();
    let mut want = ids(&library);
    want.sort();
    assert_eq!(ids(&back), want);
    assert!(library.objects().iter().any(|o| !o.symmetries.is_empty()));
    for original in library.objects() {
        let loaded = back.get(original.id).unwrap();
        assert_eq!(loaded.name, format!("obj_{:06}", original.id.0));
        assert_eq!(
            loaded.source,
            dir.path()
                .join(format!("models/obj_{:06}.ply", original.id.0))
        );
        assert_same_symmetries(original, loaded);
        let (a, b) = (
            original.mesh.bounds().unwrap(),
            loaded.mesh.bounds().unwrap(),
        );
        assert!((a.min - b.min).norm() < 1e-6 && (a.max - b.max).norm() < 1e-6);
        assert!((original.diameter - loaded.diameter).abs() < 1e-6);
        assert_eq!(loaded.mesh.triangles.len(), original.mesh.triangles.len());
        // 500 kg/m³ of a closed mesh of a few decilitres: tens to hundreds of grams.
        assert!(loaded.mass > 0.001 && loaded.mass < 5.0, "{}", loaded.mass);
        assert_eq!((loaded.friction, loaded.restitution), (0.5, 0.0));
    }
}

#[test]
fn without_models_info_every_ply_is_an_object_without_symmetries() {
    let library = builtin_library();
    let dir = exported(&library);
    std::fs::remove_file(dir.path().join("models/models_info.json")).unwrap();
    std::fs::write(dir.path().join("models/readme.txt"), "not a model").unwrap();
    let back = load(dir.path()).unwrap();
    assert_eq!(back.objects().len(), library.objects().len());
    assert!(back.objects().iter().all(|o| o.symmetries.is_empty()));
    // The mesh's own diameter stands in for the listed one.
    for o in library.objects() {
        assert!((back.get(o.id).unwrap().diameter - o.diameter).abs() < 1e-6);
    }
}

#[test]
fn broken_models_are_reported_with_their_file() {
    let library = builtin_library();
    let first = library.objects()[0].id.0;
    let ply = |dir: &Path| dir.join(format!("models/obj_{first:06}.ply"));

    let missing = exported(&library);
    std::fs::remove_file(ply(missing.path())).unwrap();
    let e = load(missing.path()).unwrap_err().to_string();
    assert!(
        e.contains(&ply(missing.path()).display().to_string()) && e.contains("not found"),
        "{e}"
    );

    let cloud = exported(&library);
    std::fs::write(
        ply(cloud.path()),
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
         property float z\nend_header\n0 0 0\n1 0 0\n",
    )
    .unwrap();
    let e = load(cloud.path()).unwrap_err().to_string();
    assert!(
        e.contains(&ply(cloud.path()).display().to_string()) && e.contains("no triangles"),
        "{e}"
    );

    let bad_symmetry = exported(&library);
    let info = bad_symmetry.path().join("models/models_info.json");
    let text = std::fs::read_to_string(&info).unwrap();
    let shear = "\"symmetries_discrete\": [[2.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, \
                 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]], \"diameter\"";
    std::fs::write(&info, text.replacen("\"diameter\"", shear, 1)).unwrap();
    let e = load(bad_symmetry.path()).unwrap_err().to_string();
    assert!(
        e.contains("models_info.json")
            && e.contains("symmetries_discrete[0]")
            && e.contains("must be a rotation"),
        "{e}"
    );

    let empty = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(empty.path().join("models")).unwrap();
    let e = load(empty.path()).unwrap_err();
    assert!(matches!(e, BopModelsError::NoModels { .. }), "{e}");
}
