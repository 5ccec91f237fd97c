//! `dataset generate`: labels agree with the masks written beside them, the same seed gives the
//! same bytes, an interrupted run resumes to exactly what an uninterrupted one writes, and a
//! folder made with other parameters is refused.

use crate::common::builtin_world as fixture;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use physcell::dataset::bop::{read_mask_png, read_scene_annotations};
use physcell::dataset::check::{CheckOptions, check_dataset};
use physcell::dataset::generate::{
    DatasetSource, GenerateError, GenerationJob, GenerationMode, GenerationOptions,
};

fn source() -> DatasetSource<'static> {
    let f = fixture();
    DatasetSource {
        cell: &f.cell,
        library: &f.library,
        set: &f.set,
        domain: &f.cell.training_domain,
    }
}

fn options(mode: GenerationMode, scenes: u32, seed: u64) -> GenerationOptions {
    let mut o = GenerationOptions::new(mode, scenes, seed);
    o.objects_per_scene = [3, 4];
    o
}

/// Generates into `out`, stopping after `stop_after` scenes when given.
fn generate(out: &Path, options: GenerationOptions, stop_after: Option<usize>) {
    let job = GenerationJob::prepare(out, source(), options).unwrap();
    let stop = AtomicBool::new(false);
    let done = std::sync::atomic::AtomicUsize::new(0);
    job.run(
        &|_| {
            let finished = done.fetch_add(1, Ordering::SeqCst) + 1;
            if stop_after.is_some_and(|n| finished >= n) {
                stop.store(true, Ordering::SeqCst);
            }
        },
        &stop,
    )
    .unwrap();
}

/// Every file under `dir` (relative path → bytes).
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// The extent `[x, y, w, h]` of a mask, −1s when empty, and its pixel count.
fn extent(width: u32, mask: &[bool]) -> ([i64; 4], u64) {
    let (mut x0, mut y0, mut x1, mut y1, mut n) = (i64::MAX, i64::MAX, -1, -1, 0);
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (x, y) = ((i as u32 % width) as i64, (i as u32 / width) as i64);
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        n += 1;
    }
    if n == 0 {
        return ([-1; 4], 0);
    }
    ([x0, y0, x1 - x0 + 1, y1 - y0 + 1], n)
}

/// Boxes, pixel counts and visible fractions in scene_gt_info.json are those of the mask
/// files; visible masks lie inside full masks; the class image marks visible pixels.
fn assert_labels_match_masks(scene_dir: &Path) -> usize {
    let a = read_scene_annotations(scene_dir).unwrap();
    let mut instances = 0;
    for (im, infos) in &a.gt_info {
        let (w, _, class) =
            physcell::dataset::bop::read_depth_png(&scene_dir.join(format!("class/{im:06}.png")))
                .unwrap();
        for (k, info) in infos.iter().enumerate() {
            let name = format!("{im:06}_{k:06}.png");
            let (_, _, mask) = read_mask_png(&scene_dir.join("mask").join(&name)).unwrap();
            let (_, _, visib) = read_mask_png(&scene_dir.join("mask_visib").join(&name)).unwrap();
            let (bbox, all) = extent(w, &mask);
            let (bbox_v, vis) = extent(w, &visib);
            assert_eq!(info.bbox_obj, bbox, "{name}");
            assert_eq!(info.bbox_visib, bbox_v, "{name}");
            assert_eq!(
                (info.px_count_all, info.px_count_visib),
                (all, vis),
                "{name}"
            );
            assert!(all > 0, "{name}: labeled instances cover pixels");
            assert!((info.visib_fract - vis as f64 / all as f64).abs() < 1e-12);
            assert!(mask.iter().zip(&visib).all(|(m, v)| *m || !*v), "{name}");
            let obj = a.gt[im][k].obj_id as u16;
            assert!(visib.iter().zip(&class).all(|(v, c)| !*v || *c == obj));
            instances += 1;
        }
    }
    instances
}

#[test]
fn physics_lit_labels_match_their_masks_and_the_same_seed_gives_the_same_bytes() {
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    generate(a.path(), options(GenerationMode::PhysicsLit, 2, 3), None);
    let views = fixture().cell.views.len();
    let mut instances = 0;
    for scene in ["000000", "000001"] {
        let dir = a.path().join("train").join(scene);
        instances += assert_labels_match_masks(&dir);
        assert_eq!(
            std::fs::read_dir(dir.join("rgb")).unwrap().count(),
            views,
            "one image per viewpoint"
        );
    }
    assert!(instances >= 2 * views * 2, "{instances} labeled instances");
    let report = check_dataset(a.path(), &CheckOptions::default()).unwrap();
    assert!(report.is_ok(), "{report}");
    assert!(
        report.poses_checked * 10 >= report.instances * 9,
        "{report}"
    );
    generate(b.path(), options(GenerationMode::PhysicsLit, 2, 3), None);
    assert!(tree(a.path()) == tree(b.path()), "same seed, same bytes");
    generate(c.path(), options(GenerationMode::PhysicsLit, 2, 4), None);
    let (ta, tc) = (tree(a.path()), tree(c.path()));
    let rgb = Path::new("train/000000/rgb/000000.png");
    assert_ne!(ta[rgb], tc[rgb], "another seed, another scene");
}

#[test]
fn an_interrupted_generation_resumes_to_the_same_bytes() {
    let (whole, resumed) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    generate(whole.path(), options(GenerationMode::Physics, 3, 9), None);
    generate(
        resumed.path(),
        options(GenerationMode::Physics, 3, 9),
        Some(1),
    );
    let train = resumed.path().join("train");
    let finished: Vec<_> = std::fs::read_dir(&train)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(finished.len() < 3, "stopped early: {finished:?}");
    // A scene a killed run was writing: partial, hidden, to be redone.
    std::fs::create_dir_all(train.join(".000002.partial4242/rgb")).unwrap();
    std::fs::write(train.join(".000002.partial4242/rgb/000000.png"), b"junk").unwrap();
    let first = train.join("000000/rgb/000000.png");
    let kept_mtime = std::fs::metadata(&first).unwrap().modified().unwrap();
    let job = GenerationJob::prepare(
        resumed.path(),
        source(),
        options(GenerationMode::Physics, 3, 9),
    )
    .unwrap();
    assert_eq!(job.kept(), finished.len());
    job.run(&|_| {}, &AtomicBool::new(false)).unwrap();
    assert_eq!(
        std::fs::metadata(&first).unwrap().modified().unwrap(),
        kept_mtime,
        "finished scenes are not rewritten"
    );
    assert!(tree(whole.path()) == tree(resumed.path()));
}

#[test]
fn a_folder_generated_with_other_parameters_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let job = GenerationJob::prepare(dir.path(), source(), options(GenerationMode::Physics, 0, 1))
        .unwrap();
    assert!(job.pending().is_empty());
    let err = GenerationJob::prepare(dir.path(), source(), options(GenerationMode::Physics, 0, 2))
        .err()
        .unwrap();
    assert!(
        matches!(&err, GenerateError::Mismatch { field, .. } if field == "seed"),
        "{err}"
    );
    assert!(err.to_string().contains("dataset_info.json"), "{err}");
    let mut bad = options(GenerationMode::Physics, 1, 1);
    bad.objects_per_scene = [0, 3];
    let err = GenerationJob::prepare(dir.path(), source(), bad)
        .err()
        .unwrap();
    assert!(err.to_string().contains("objects per scene"), "{err}");
}

#[test]
fn uniform_baseline_pastes_objects_in_order_with_exact_labels() {
    let dir = tempfile::tempdir().unwrap();
    generate(dir.path(), options(GenerationMode::Uniform, 1, 5), None);
    let scene = dir.path().join("train/000000");
    assert!(assert_labels_match_masks(&scene) > 0);
    let a = read_scene_annotations(&scene).unwrap();
    for (im, infos) in &a.gt_info {
        // Pasted last, covered by nothing, whatever its depth: the last instance is whole.
        let last = infos.last().expect("every image shows pasted objects");
        assert_eq!(last.visib_fract, 1.0, "image {im}: {last:?}");
        assert_eq!(last.px_count_all, last.px_count_visib);
    }
}
