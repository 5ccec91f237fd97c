//! BOP scenes from another simulator (`pybullet_val`, written by Bullet and TinyRenderer, not
//! physcell): one of a scene's files — its annotations, a colour or depth PNG, a mask —
//! mutated, and the scene opened and its image read as a frame, ground truth and masks
//! (`SceneReader`).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use physcell::dataset::reader::SceneReader;
use proptest::prelude::*;

use super::{edits, mutate};
use crate::common::seeded;

/// The files of scene 0 (one image, three objects), relative to the scene folder.
const FILES: [&str; 7] = [
    "scene_gt.json",
    "scene_camera.json",
    "scene_gt_info.json",
    "rgb/000000.png",
    "depth/000000.png",
    "mask/000000_000000.png",
    "mask_visib/000000_000001.png",
];

/// The scene, when the full corpus is there (asked once, so a skip prints one line).
fn scene() -> Option<&'static PathBuf> {
    static SCENE: OnceLock<Option<PathBuf>> = OnceLock::new();
    SCENE
        .get_or_init(|| {
            let corpus = crate::common::full_corpus("the BOP reader's property on pybullet_val")?;
            Some(corpus.join("pybullet_val/test/000000"))
        })
        .as_ref()
}

/// Scene `real` copied into `to` (symlinks, but `mutated` written with `bytes`).
fn copy_with(real: &Path, to: &Path, mutated: &str, bytes: &[u8]) {
    for sub in ["rgb", "depth", "mask", "mask_visib"] {
        std::fs::create_dir_all(to.join(sub)).unwrap();
        for entry in std::fs::read_dir(real.join(sub)).unwrap() {
            let name = entry.unwrap().file_name();
            std::os::unix::fs::symlink(real.join(sub).join(&name), to.join(sub).join(&name))
                .unwrap();
        }
    }
    for file in std::fs::read_dir(real).unwrap() {
        let file = file.unwrap();
        if file.file_type().unwrap().is_file() {
            std::os::unix::fs::symlink(file.path(), to.join(file.file_name())).unwrap();
        }
    }
    let target = to.join(mutated);
    std::fs::remove_file(&target).unwrap();
    std::fs::write(target, bytes).unwrap();
}

proptest! {
    #![proptest_config(seeded(64))]

    #[test]
    fn mutated_bop_scenes_never_panic((e, t) in edits(), which in 0..FILES.len()) {
        let Some(real) = scene() else { return Ok(()) };
        let original = std::fs::read(real.join(FILES[which])).unwrap();
        let dir = tempfile::tempdir().unwrap();
        copy_with(real, dir.path(), FILES[which], &mutate(&original, &e, t));
        if let Ok(reader) = SceneReader::open(dir.path()) {
            let _ = reader.load_frame(0);
            let _ = reader.ground_truth(0);
            for k in 0..3 {
                let _ = reader.load_masks(0, k);
            }
        }
    }
}
