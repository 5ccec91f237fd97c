//! Object folders: a built-in object's `object.toml` (with a symmetry), mutated, loaded as a
//! one-object library beside its real mesh and texture (`ObjectLibrary::load`).

use physcell::objects::ObjectLibrary;
use proptest::prelude::*;

use super::{edits, mutate};
use crate::common::seeded;

proptest! {
    #![proptest_config(seeded(64))]

    #[test]
    fn mutated_object_files_never_panic((e, t) in edits()) {
        let real = crate::common::repo().join("sim/objects/expo_eraser");
        let library = tempfile::tempdir().unwrap();
        let object = library.path().join("expo_eraser");
        std::fs::create_dir(&object).unwrap();
        for file in ["mesh.obj", "mesh.mtl", "texture.png"] {
            std::os::unix::fs::symlink(real.join(file), object.join(file)).unwrap();
        }
        let toml = std::fs::read(real.join("object.toml")).unwrap();
        std::fs::write(object.join("object.toml"), mutate(&toml, &e, t)).unwrap();
        let _ = ObjectLibrary::load(library.path());
    }
}
