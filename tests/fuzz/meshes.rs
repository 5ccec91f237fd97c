//! Truncated and byte-mutated versions of real model files: the mesh loader must answer `Ok`
//! or `Err` every time, never panic.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use physcell::geometry::mesh_io::{PlyFormat, load_mesh, write_ply};
use proptest::prelude::*;

use super::{edits, mutate};
use crate::common::seeded;

/// Real files (and real meshes re-encoded) to mutate, read once.
struct Corpus {
    linemod_ply: Vec<u8>,
    binary_ply: Vec<u8>,
    binary_stl: Vec<u8>,
    ascii_stl: Vec<u8>,
    collada: Vec<u8>,
    glue_obj: Vec<u8>,
    glue_mtl: Vec<u8>,
    glue_png: PathBuf,
    kleenex_obj: Vec<u8>,
    kleenex_mtl: Vec<u8>,
    kleenex_png: Vec<u8>,
}

fn corpus() -> &'static Corpus {
    static CORPUS: OnceLock<Corpus> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let data = crate::common::vendored();
        let linemod = data.join("linemod/obj_models/obj_01/obj_01.ply");
        let mesh = load_mesh(&linemod).unwrap().mesh;
        let dir = tempfile::tempdir().unwrap();
        let binary = dir.path().join("b.ply");
        write_ply(&binary, &mesh, PlyFormat::BinaryLittleEndian, 1.0).unwrap();
        let triangles = crate::common::stl_triangles(&mesh);
        let mut binary_stl = Vec::new();
        stl_io::write_stl(&mut binary_stl, triangles.iter()).unwrap();
        let mut ascii_stl = String::from("solid obj_01\n");
        for t in &triangles {
            ascii_stl.push_str("facet normal 0 0 0\nouter loop\n");
            for v in t.vertices {
                ascii_stl.push_str(&format!("vertex {} {} {}\n", v[0], v[1], v[2]));
            }
            ascii_stl.push_str("endloop\nendfacet\n");
        }
        ascii_stl.push_str("endsolid obj_01\n");
        let apc = data.join("apc2016/obj_models");
        let glue = apc.join("elmers_washable_no_run_school_glue");
        let kleenex = apc.join("kleenex_tissue_box");
        let read = |p: &Path| std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        Corpus {
            linemod_ply: read(&linemod),
            binary_ply: read(&binary),
            binary_stl,
            ascii_stl: ascii_stl.into_bytes(),
            collada: crate::common::collada(
                &mesh.positions,
                &mesh.triangles,
                0.001,
                &nalgebra::Isometry3::translation(0.1, 0.0, 0.0),
            )
            .into_bytes(),
            glue_obj: read(&glue.join("elmers_washable_no_run_school_glue.obj")),
            glue_mtl: read(&glue.join("elmers_washable_no_run_school_glue.mtl")),
            glue_png: glue.join("elmers_washable_no_run_school_glue.png"),
            kleenex_obj: read(&kleenex.join("kleenex_tissue_box.obj")),
            kleenex_mtl: read(&kleenex.join("kleenex_tissue_box.obj.mtl")),
            kleenex_png: read(&kleenex.join("kleenex_tissue_box.png")),
        }
    })
}

/// Loads `bytes` written as `name` in a fresh folder; the answer itself does not matter.
fn load_bytes(name: &str, bytes: &[u8]) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    let _ = load_mesh(&path);
}

proptest! {
    #![proptest_config(seeded(96))]

    #[test]
    fn mutated_ascii_ply_never_panics((e, t) in edits()) {
        load_bytes("m.ply", &mutate(&corpus().linemod_ply, &e, t));
    }

    #[test]
    fn mutated_binary_ply_never_panics((e, t) in edits()) {
        load_bytes("m.ply", &mutate(&corpus().binary_ply, &e, t));
    }

    #[test]
    fn mutated_stl_never_panics((e, t) in edits(), ascii in any::<bool>()) {
        let c = corpus();
        load_bytes("m.stl", &mutate(if ascii { &c.ascii_stl } else { &c.binary_stl }, &e, t));
    }

    #[test]
    fn mutated_collada_never_panics((e, t) in edits()) {
        load_bytes("m.dae", &mutate(&corpus().collada, &e, t));
    }

    /// The OBJ or its MTL mutated; the texture is the real one, linked in place (not copied).
    #[test]
    fn mutated_obj_and_mtl_never_panic((e, t) in edits(), mutate_mtl in any::<bool>()) {
        let c = corpus();
        let dir = tempfile::tempdir().unwrap();
        let (obj, mtl) = if mutate_mtl {
            (c.glue_obj.clone(), mutate(&c.glue_mtl, &e, t))
        } else {
            (mutate(&c.glue_obj, &e, t), c.glue_mtl.clone())
        };
        let path = dir.path().join("elmers_washable_no_run_school_glue.obj");
        std::fs::write(&path, obj).unwrap();
        std::fs::write(dir.path().join("elmers_washable_no_run_school_glue.mtl"), mtl).unwrap();
        std::os::unix::fs::symlink(&c.glue_png, dir.path().join("elmers_washable_no_run_school_glue.png")).unwrap();
        let _ = load_mesh(&path);
    }

    /// A mutated texture must at worst become the warned flat colour.
    #[test]
    fn mutated_png_texture_never_panics((e, t) in edits()) {
        let c = corpus();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("kleenex_tissue_box.obj");
        std::fs::write(&path, &c.kleenex_obj).unwrap();
        std::fs::write(dir.path().join("kleenex_tissue_box.obj.mtl"), &c.kleenex_mtl).unwrap();
        std::fs::write(dir.path().join("kleenex_tissue_box.png"), mutate(&c.kleenex_png, &e, t)).unwrap();
        let loaded = load_mesh(&path);
        prop_assert!(loaded.is_ok(), "{:?}", loaded.err());
    }
}
