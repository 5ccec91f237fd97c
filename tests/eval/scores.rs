//! `eval`: scoring results against the ground truth of a generated evaluation set recovers the
//! errors that were put in (none, a known turn, a symmetry, a shift), matches instances one to
//! one, and reports broken results files by line.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use physcell::dataset::bop::{GtEntry, read_scene_annotations, write_scene_annotations};
use physcell::dataset::eval_scenes::{EvalOptions as SceneOptions, EvaluationJob};
use physcell::dataset::generate::DatasetSource;
use physcell::dataset::models::load_bop_objects;
use physcell::dataset::reader::BopDataset;
use physcell::dataset::results::{ResultRow, write_results};
use physcell::eval::{EvalError, EvalJob, EvalOptions, Evaluation};
use physcell::objects::ObjectLibrary;
use physcell::sim::arrangement::{ArrangeOptions, SceneCategory};

/// One scene per table-top category, generated once into `target/` and reused across runs
/// (generation resumes: finished scenes with the same parameters are kept).
fn eval_set() -> &'static Path {
    static SET: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    SET.get_or_init(|| {
        let f = crate::common::builtin_world();
        let dir = crate::common::repo().join("target/test-eval-set");
        let source = DatasetSource {
            cell: &f.cell,
            library: &f.library,
            set: &f.set,
            domain: &f.cell.camera_domain,
        };
        let options = SceneOptions {
            categories: SceneCategory::TABLE_TOP.to_vec(),
            per_category: 1,
            seed: 11,
            arrange: ArrangeOptions::default(),
            drop_height: 0.15,
            world_pose: true,
        };
        let job = EvaluationJob::prepare(&dir, source, options).unwrap();
        job.run(&|_| {}, &AtomicBool::new(false)).unwrap();
        dir
    })
}

/// A ground-truth instance that counts (visible enough) and the rows written for it.
struct Target {
    scene_id: u32,
    im_id: u32,
    gt: GtEntry,
    visib: f64,
}

/// Every annotated instance of the set, with its visible fraction.
fn targets(root: &Path) -> Vec<Target> {
    let dataset = BopDataset::open(root).unwrap();
    let mut out = Vec::new();
    for &scene_id in dataset.scenes("test") {
        let a = read_scene_annotations(&dataset.scene_dir("test", scene_id)).unwrap();
        for (&im_id, gts) in &a.gt {
            for (k, gt) in gts.iter().enumerate() {
                out.push(Target {
                    scene_id,
                    im_id,
                    gt: gt.clone(),
                    visib: a.gt_info[&im_id][k].visib_fract,
                });
            }
        }
    }
    out
}

fn row(t: &Target, pose: Isometry3<f64>, score: f64) -> ResultRow {
    ResultRow {
        scene_id: t.scene_id,
        im_id: t.im_id,
        obj_id: t.gt.obj_id,
        score,
        pose,
        time: 0.5,
    }
}

fn evaluate(root: &Path, rows: &[ResultRow]) -> Evaluation {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("results.csv");
    write_results(&csv, rows).unwrap();
    try_evaluate(root, &csv, EvalOptions::default()).unwrap()
}

fn try_evaluate(root: &Path, csv: &Path, options: EvalOptions) -> Result<Evaluation, EvalError> {
    let dataset = BopDataset::open(root).unwrap();
    EvalJob::prepare(&dataset, csv, options)?.run(&|| {})
}

fn models(root: &Path) -> ObjectLibrary {
    load_bop_objects(&BopDataset::open(root).unwrap()).unwrap()
}

/// The most visible instance whose object passes `pick`.
fn best_target(all: &[Target], pick: impl Fn(&Target) -> bool) -> &Target {
    all.iter()
        .filter(|t| pick(t))
        .max_by(|a, b| a.visib.total_cmp(&b.visib))
        .expect("the set has such an instance")
}

#[test]
fn ground_truth_as_results_scores_zero_everywhere() {
    let root = eval_set();
    let all = targets(root);
    let rows: Vec<ResultRow> = all.iter().map(|t| row(t, t.gt.pose(), 1.0)).collect();
    let evaluation = evaluate(root, &rows);
    let counted = all.iter().filter(|t| t.visib >= 0.1).count();
    let report = evaluation.report("truth", 0.3);
    assert_eq!(
        report.images,
        3 * crate::common::builtin_world().cell.views.len()
    );
    assert_eq!((report.matched, report.missed), (counted, 0));
    assert_eq!(
        report.false_positives, 0,
        "hidden instances are not false positives"
    );
    for s in &evaluation.scores {
        let e = &s.errors;
        assert!(e.rotation < 1e-6 && e.rotation_rpy < 1e-6, "{s:?}");
        assert!(e.translation < 1e-6 && e.add_s < 1e-6, "{s:?}");
        assert!(s.vsd < 0.01, "{s:?}");
    }
    assert_eq!(report.overall.vsd_recall, Some(1.0));
    let categories: Vec<&str> = report.categories.keys().map(String::as_str).collect();
    assert_eq!(
        categories,
        ["independent", "three_dependency", "two_dependency"]
    );
    for summary in report.categories.values() {
        assert!(summary.matched > 0 && summary.missed == 0);
    }
}

#[test]
fn a_known_turn_about_the_model_z_is_that_rotation_error() {
    let root = eval_set();
    let library = models(root);
    let all = targets(root);
    let t = best_target(&all, |t| {
        library
            .get(physcell::objects::ObjectId(t.gt.obj_id))
            .is_some_and(|o| o.symmetries.is_empty())
    });
    let angle = 20f64.to_radians();
    let turned = t.gt.pose() * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle);
    let evaluation = evaluate(root, &[row(t, turned, 1.0)]);
    assert_eq!(evaluation.scores.len(), 1);
    let e = evaluation.scores[0].errors;
    assert!((e.rotation - angle).abs() < 1e-6, "{e:?}");
    assert!((e.rotation_rpy - angle / 3.0).abs() < 1e-6, "{e:?}");
    // Models are centred on their bounding box, so a turn about z leaves the centre in place.
    assert!(e.translation < 1e-4, "{e:?}");
    assert!(e.add_s > 0.003, "{e:?}");
    let report = evaluation.report("turn", 0.3);
    assert!((report.overall.rotation_deg.unwrap() - 20.0).abs() < 1e-4);
    assert_eq!(report.missed + 1, report.instances);
}

#[test]
fn a_turn_by_the_objects_own_symmetry_is_no_error() {
    let root = eval_set();
    let library = models(root);
    let all = targets(root);
    let symmetric = |t: &Target| {
        library
            .get(physcell::objects::ObjectId(t.gt.obj_id))
            .is_some_and(|o| !o.symmetries.is_empty())
    };
    let t = best_target(&all, symmetric);
    let object = library
        .get(physcell::objects::ObjectId(t.gt.obj_id))
        .unwrap();
    let s = match object.symmetries.continuous.first() {
        Some(c) => c.at(1.0),
        None => object.symmetries.discrete[0],
    };
    let evaluation = evaluate(root, &[row(t, t.gt.pose() * s, 1.0)]);
    let score = &evaluation.scores[0];
    let e = score.errors;
    assert!(
        e.rotation < 1e-6 && e.rotation_rpy < 1e-6,
        "{}: {e:?}",
        object.name
    );
    assert!(e.translation < 1e-5, "{e:?}");
    assert!(e.add_s < 0.003, "{e:?}");
    // VSD sees the same surface: only tessellation and pixel rounding differ.
    assert!(score.vsd < 0.1, "{}", score.vsd);
}

#[test]
fn a_five_centimetre_shift_fails_vsd_and_measures_five_centimetres() {
    let root = eval_set();
    let all = targets(root);
    let t = best_target(&all, |_| true);
    let shifted = Translation3::new(0.0, 0.0, 0.05) * t.gt.pose();
    let evaluation = evaluate(root, &[row(t, shifted, 1.0)]);
    let score = &evaluation.scores[0];
    assert!(
        (score.errors.translation - 0.05).abs() < 1e-6,
        "{:?}",
        score.errors
    );
    assert!(score.vsd > 0.3, "{}", score.vsd);
    assert_eq!(
        evaluation.report("shift", 0.3).overall.vsd_recall,
        Some(0.0)
    );
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let target = to.join(path.file_name().unwrap());
        if path.is_dir() {
            copy_dir(&path, &target);
        } else {
            std::fs::copy(&path, &target).unwrap();
        }
    }
}

#[test]
fn two_instances_of_one_object_are_matched_one_to_one() {
    // A copy of the first scene in which instance 1 is relabelled as instance 0's object: two
    // instances of one object, with estimates listed in the opposite order.
    let root = eval_set();
    let copy = tempfile::tempdir().unwrap();
    copy_dir(&root.join("models"), &copy.path().join("models"));
    let scene = copy.path().join("test/000000");
    copy_dir(&root.join("test/000000"), &scene);
    let mut a = read_scene_annotations(&scene).unwrap();
    for gts in a.gt.values_mut() {
        gts[1].obj_id = gts[0].obj_id;
    }
    write_scene_annotations(&scene, &a).unwrap();
    let (&im_id, gts) =
        a.gt.iter()
            .find(|(im, _)| a.gt_info[im][..2].iter().all(|i| i.visib_fract >= 0.1))
            .expect("an image showing both");
    let target = |k: usize| Target {
        scene_id: 0,
        im_id,
        gt: gts[k].clone(),
        visib: 1.0,
    };
    let rows = [
        row(&target(1), gts[1].pose(), 0.9),
        row(&target(0), gts[0].pose(), 0.8),
    ];
    let evaluation = evaluate(copy.path(), &rows);
    let mut matched: Vec<usize> = evaluation.scores.iter().map(|s| s.gt_index).collect();
    matched.sort_unstable();
    assert_eq!(matched, [0, 1]);
    for s in &evaluation.scores {
        assert!(
            s.errors.rotation < 1e-6 && s.errors.translation < 1e-6,
            "{s:?}"
        );
        let want = if s.gt_index == 1 { 0.9 } else { 0.8 };
        assert_eq!(s.score, want, "each estimate found its own instance");
    }
    assert_eq!(evaluation.report("swap", 0.3).false_positives, 0);
}

#[test]
fn broken_results_are_reported_with_file_and_line() {
    let root = eval_set();
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("results.csv");
    let header = "scene_id,im_id,obj_id,score,R,t,time\n";
    let good = "0,0,{obj},0.9,1 0 0 0 1 0 0 0 1,0 0 600,0.1\n";
    let obj = targets(root)[0].gt.obj_id;
    let cases = [
        (
            format!(
                "{header}{}0,0,{obj},0.9,1 0 0 0 NaN 0 0 0 1,0 0 600,0.1\n",
                good.replace("{obj}", &obj.to_string())
            ),
            "line 3: R: expected 9 finite numbers",
        ),
        (
            format!("{header}0,0,999,0.9,1 0 0 0 1 0 0 0 1,0 0 600,0.1\n"),
            "line 2: obj_id 999 has no model",
        ),
        (
            format!("{header}77,0,{obj},0.9,1 0 0 0 1 0 0 0 1,0 0 600,0.1\n"),
            "line 2: scene 77 is not in split \"test\"",
        ),
        (
            format!("{header}0,4000,{obj},0.9,1 0 0 0 1 0 0 0 1,0 0 600,0.1\n"),
            "line 2: scene 0 has no image 4000",
        ),
        (
            format!("{header}0,0\n"),
            "line 2: expected 7 comma-separated fields",
        ),
    ];
    for (text, expected) in cases {
        std::fs::write(&csv, &text).unwrap();
        let e = try_evaluate(root, &csv, EvalOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&csv.display().to_string()) && e.contains(expected),
            "expected {expected:?} in {e}"
        );
    }
    let e = try_evaluate(root, &csv, EvalOptions::default().with_split("val"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no scenes in split \"val\""), "{e}");
}

#[test]
fn cli_prints_json_writes_the_table_and_overlays() {
    let root = eval_set();
    let all = targets(root);
    let t = best_target(&all, |_| true);
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("mcts.csv");
    write_results(&csv, &[row(t, t.gt.pose(), 1.0)]).unwrap();
    let (table, overlays) = (dir.path().join("table4.md"), dir.path().join("overlays"));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_physcell"))
        .args(["eval", "--scenes"])
        .arg(root)
        .arg("--results")
        .arg(&csv)
        .arg("--markdown")
        .arg(&table)
        .arg("--overlays")
        .arg(&overlays)
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["method"], "mcts");
    assert_eq!(json["matched"], 1);
    assert!(json["missed"].as_u64().unwrap() > 0);
    assert_eq!(json["overall"]["vsd_recall"], 1.0);
    assert!(json["categories"].as_object().unwrap().len() == 3);
    let md = std::fs::read_to_string(&table).unwrap();
    assert!(md.starts_with("| Method | No Dependencies | |"), "{md}");
    assert!(md.contains("| mcts |"), "{md}");
    // The overlay differs from the colour image where the model is drawn.
    let png = overlays.join(format!("{:06}_{:06}.png", t.scene_id, t.im_id));
    let overlay = image::open(&png).unwrap().to_rgb8();
    let rgb_path = root.join(format!("test/{:06}/rgb/{:06}.png", t.scene_id, t.im_id));
    let original = image::open(&rgb_path).unwrap().to_rgb8();
    assert_eq!(overlay.dimensions(), original.dimensions());
    let changed = overlay
        .pixels()
        .zip(original.pixels())
        .filter(|(a, b)| a != b)
        .count();
    assert!(changed > 100, "{changed} pixels changed");
    // A missing dataset is an error, not a panic.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_physcell"))
        .args(["eval", "--scenes", "/nonexistent/set", "--results"])
        .arg(&csv)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/set"));
}
