//! The product commands (`physcell robot fk|ik|info|plan`, `demo`, `sim`) as a user
//! runs them.

use crate::common::*;
use serde_json::Value;

fn json(stdout: &str) -> Value {
    serde_json::from_str(stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {stdout}"))
}

/// A JSON file a command wrote.
fn read_json(path: &std::path::Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap())
        .unwrap_or_else(|e| panic!("{}: not JSON ({e})", path.display()))
}

#[test]
fn fk_json_prints_link_and_row_major_matrix() {
    let (code, out, err) = physcell(&[
        "robot",
        "fk",
        "--urdf",
        "robots/ur5e/ur5e.urdf",
        "--joints",
        "0,0,0,0,0,0",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = json(&out);
    assert_eq!(v["link"], "flange");
    let m: Vec<f64> = v["matrix"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(m.len(), 16);
    // At zero the UR5e is stretched along −x: x = a2 + a3, y = −(d4 + d6), z = d1 − d5.
    assert!((m[3] - (-0.425 - 0.3922)).abs() < 1e-9);
    assert!((m[7] - (-(0.1333 + 0.0996))).abs() < 1e-9);
    assert!((m[11] - (0.1625 - 0.0997)).abs() < 1e-9);
    assert_eq!(&m[12..], &[0.0, 0.0, 0.0, 1.0]);
}

#[test]
fn ik_json_round_trips_fk_on_a_corpus_robot() {
    let urdf = vendored().join("urdf/kuka_iiwa14.urdf");
    let urdf = urdf.to_str().unwrap();
    let (_, out, _) = physcell(&[
        "robot",
        "fk",
        "--urdf",
        urdf,
        "--joints",
        "0.3,-0.5,0.2,1.1,-0.4,0.6,0.1",
        "--json",
    ]);
    let m: Vec<f64> = json(&out)["matrix"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let pose = physcell::geometry::isometry_from_matrix_row_major(&m.try_into().unwrap());
    let [w, x, y, z] = physcell::geometry::quat_wxyz(&pose);
    let t = pose.translation.vector;
    let target = format!("{},{},{},{w},{x},{y},{z}", t.x, t.y, t.z);
    let (code, out, err) =
        physcell(&["robot", "ik", "--urdf", urdf, "--target", &target, "--json"]);
    assert_eq!(code, 0, "{err}");
    let v = json(&out);
    assert_eq!(v["success"], true);
    assert_eq!(v["joints"].as_array().unwrap().len(), 7);
    // The README's tolerances.
    assert!(v["position_error_m"].as_f64().unwrap() <= 1e-7);
    assert!(v["rotation_error_rad"].as_f64().unwrap() <= 1e-6);
}

#[test]
fn ik_failure_is_reported_with_exit_status_1() {
    let (code, out, _) = physcell(&[
        "robot",
        "ik",
        "--urdf",
        "robots/ur5e/ur5e.urdf",
        "--target",
        "3,0,0,1,0,0,0",
        "--json",
    ]);
    assert_eq!(code, 1);
    assert_eq!(json(&out)["success"], false);
}

#[test]
fn bad_arguments_are_clear_errors() {
    let (code, _, err) = physcell(&[
        "robot",
        "fk",
        "--urdf",
        "robots/ur5e/ur5e.urdf",
        "--joints",
        "0,0,x",
    ]);
    assert_eq!(code, 2);
    assert!(
        err.contains("--joints: value 3 (\"x\") is not a number"),
        "{err}"
    );
    let (_, _, err) = physcell(&[
        "robot",
        "fk",
        "--urdf",
        "robots/ur5e/ur5e.urdf",
        "--joints",
        "0,0,0",
    ]);
    assert!(err.contains("expected 6 (joints to \"flange\""), "{err}");
    let (_, _, err) = physcell(&[
        "robot",
        "ik",
        "--urdf",
        "robots/ur5e/ur5e.urdf",
        "--target",
        "0,0,0,0,0,0,0",
    ]);
    assert!(err.contains("--target: the quaternion is zero"), "{err}");
    let (_, _, err) = physcell(&["robot", "info", "--urdf", "robots/nope.urdf"]);
    assert!(err.contains("robots/nope.urdf: cannot read"), "{err}");
}

#[test]
fn info_lists_joints_and_warnings() {
    let urdf = vendored().join("urdf/pybullet_panda.urdf");
    let (code, out, _) = physcell(&["robot", "info", "--urdf", urdf.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0);
    let v = json(&out);
    assert_eq!(
        v["dof"], 8,
        "7 arm joints + 1 finger (the second finger mimics it)"
    );
    assert!(!v["warnings"].as_array().unwrap().is_empty());
}

#[test]
fn plan_between_views_is_collision_checked() {
    let (code, out, err) = physcell(&["robot", "plan", "--from", "top", "--to", "left", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v = json(&out);
    assert_eq!(v["success"], true);
    assert!(v["duration_s"].as_f64().unwrap() > 0.1);
    let (code, out, _) = physcell(&["robot", "plan", "--to", "nowhere"]);
    assert_eq!(code, 2, "{out}");
}

#[test]
fn demo_visits_every_view_and_reaches_each_camera_pose() {
    let recordings = tempfile::tempdir().unwrap();
    let cell = crate::common::test_cell("demo", Some(5.0));
    let (code, out, err) = physcell(&[
        "demo",
        "--cell",
        cell.path.to_str().unwrap(),
        "--json",
        "--recordings",
        recordings.path().to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let v = json(&out);
    let views = v["views"].as_array().unwrap();
    assert_eq!(views.len(), 6, "5 views and home");
    for view in views {
        assert!(view["position_error_m"].as_f64().unwrap() < 1e-3, "{view}");
        assert!(
            view["rotation_error_rad"].as_f64().unwrap() < 1e-3,
            "{view}"
        );
    }
    // Objects perceived in the top view from their visible masks: each has hypotheses, one
    // of them near the truth, and the scene search puts it at the truth (measured: nearest
    // hypotheses within 7.5° and 4.2 mm, search poses within 0.35° and 0.43 mm, all three
    // objects).
    let objects = v["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 3, "{out}");
    for o in objects {
        assert!(o["hypotheses"].as_u64().unwrap() > 0, "{o}");
        assert!(o["set_rotation_deg"].as_f64().unwrap() < 15.0, "{o}");
        assert!(o["set_translation_mm"].as_f64().unwrap() < 20.0, "{o}");
        assert!(o["search_rotation_deg"].as_f64().unwrap() < 2.0, "{o}");
        assert!(o["search_translation_mm"].as_f64().unwrap() < 5.0, "{o}");
    }
    // The daemon estimated from the top view (the shipped detector and the scene search) and
    // recorded the session into the folder. Every confident estimate of an object that is in
    // the world is near it, and at least one of the 4 dropped is found (measured: 3, within
    // 0.5° and 0.7 mm alone; how many depends on which frame the request gets, and on a loaded
    // machine fewer were, hence the floor). A confident object that is not in the world is the
    // detector's precision, another issue's.
    let daemon = &v["daemon"];
    let estimated = daemon["estimate"]["objects"].as_array().unwrap();
    crate::common::confident_estimates_near_truth(estimated, 1);
    let recording = &daemon["recording"];
    assert!(
        recording["stats"]["frames"].as_u64().unwrap() > 0,
        "{recording}"
    );
    assert_eq!(recording["dropped_frames"], 0);
    let path = std::path::PathBuf::from(recording["path"].as_str().unwrap());
    assert!(
        path.starts_with(recordings.path()) && path.is_file(),
        "{recording}"
    );
}

#[test]
fn sim_render_writes_images_labels_and_camera() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("render");
    let (code, stdout, err) = physcell(&[
        "sim",
        "render",
        "--view",
        "top",
        "--objects",
        "3",
        "--seed",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let written = json(&stdout);
    assert_eq!(written["view"], "top");
    for file in written["files"].as_array().unwrap() {
        assert!(out.join(file.as_str().unwrap()).is_file(), "{file}");
    }
    let (w, h, depth) = physcell::dataset::bop::read_depth_png(&out.join("depth.png")).unwrap();
    assert_eq!((w, h), (640, 480));
    assert!(
        depth.iter().filter(|&&d| d > 0).count() > 640 * 480 / 2,
        "most pixels have depth"
    );
    let (_, _, ids) = physcell::dataset::bop::read_depth_png(&out.join("instance.png")).unwrap();
    let scene: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).unwrap()).unwrap();
    let n = scene["objects"].as_array().unwrap().len() as u16;
    assert_eq!(n, 3);
    assert!(
        ids.iter().all(|&id| id <= n),
        "instance ids are 0 (background) or an object's"
    );
    let camera: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("camera.json")).unwrap()).unwrap();
    assert_eq!(camera["cam_K"].as_array().unwrap().len(), 9);
    let (_, _, rgb) = physcell::dataset::bop::read_rgb(&out.join("rgb.png")).unwrap();
    assert_eq!(rgb.len(), 640 * 480 * 3);
    let (code, _, err) = physcell(&[
        "sim",
        "render",
        "--view",
        "nowhere",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("no viewpoint \"nowhere\""), "{err}");
}

#[test]
fn objects_export_bop_writes_models_and_info() {
    let dir = tempfile::tempdir().unwrap();
    let (code, stdout, err) = physcell(&[
        "objects",
        "export-bop",
        "--out",
        dir.path().to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(json(&stdout)["objects"], 12);
    let info: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("models/models_info.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(info.as_object().unwrap().len(), 12);
    assert!(dir.path().join("models/obj_000001.ply").exists());
    let (code, out, _) = physcell(&["objects", "info", "--json"]);
    assert_eq!(code, 0);
    assert_eq!(json(&out)["objects"].as_array().unwrap().len(), 12);
}

#[test]
fn sim_drop_prints_the_poses_it_writes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("drop.json");
    let (code, stdout, err) = physcell(&[
        "sim",
        "drop",
        "--objects",
        "2",
        "--seed",
        "4",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let printed = json(&stdout);
    assert_eq!(printed, read_json(&out));
    assert_eq!(printed["objects"].as_array().unwrap().len(), 2);
}

/// `PHYSCELL_CELL` names the cell when `--cell` is not given; `--cell` wins over it.
#[test]
fn the_cell_comes_from_physcell_cell_when_not_given() {
    let run = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_physcell"))
            .args(args)
            .env("PHYSCELL_CELL", "/nonexistent/cell.toml")
            .current_dir(repo())
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = run(&["robot", "plan", "--to", "top"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("/nonexistent/cell.toml"), "{err}");
    let (code, err) = run(&["robot", "plan", "--cell", "sim/cell.toml", "--to", "top"]);
    assert_eq!(code, Some(0), "{err}");
}

/// `doctor` reports the engine, the cell, the shared memory against the frame pool; a library
/// named by `PHYSCELL_ORT_LIB` that is not ONNX Runtime is reported with its path, and tract
/// is the engine when asked for.
#[test]
fn doctor_reports_the_engine_the_cell_and_shared_memory() {
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("libonnxruntime.so");
    std::fs::write(&fake, b"not a library").unwrap();
    let doctor = |env: &[(&str, &str)]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_physcell"))
            .args(["doctor", "--json"])
            .envs(env.iter().copied())
            .current_dir(repo())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(0));
        json(&String::from_utf8_lossy(&out.stdout))
    };
    let report = doctor(&[("PHYSCELL_ONNX_BACKEND", "tract")]);
    assert_eq!(report["onnx"]["engine"], "tract");
    assert_eq!(report["cell"]["name"], "sim-cell");
    let shm = &report["shared_memory"];
    assert_eq!(shm["frame_pool_bytes"], 34 * (640 * 480 * 5 + 144 + 64));
    assert_eq!(
        shm["enough"],
        serde_json::json!(shm["free_bytes"].as_u64().unwrap() >= 52_231_072 + 14_000_000)
    );
    let report = doctor(&[("PHYSCELL_ORT_LIB", fake.to_str().unwrap())]);
    assert_eq!(report["onnx"]["engine"], serde_json::Value::Null);
    let error = report["onnx"]["error"].as_str().unwrap();
    assert!(error.contains(fake.to_str().unwrap()), "{error}");
}

#[test]
fn dataset_generate_then_check_and_a_refused_resume() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let args = [
        "dataset",
        "generate",
        "--mode",
        "physics",
        "--count",
        "1",
        "--objects",
        "3",
        "--seed",
        "4",
        "--out",
        out,
    ];
    let (code, stdout, err) = physcell(&[&args[..], &["--json"]].concat());
    assert_eq!(code, 0, "{err}");
    let v = json(&stdout);
    assert_eq!(v["scenes_written"], 1);
    assert_eq!(v["images"], 5);
    let (code, stdout, err) = physcell(&["dataset", "check", out]);
    assert_eq!(code, 0, "{stdout}{err}");
    assert!(stdout.contains("no problems found"), "{stdout}");
    // Another seed into the same folder: refused, nothing rewritten.
    let (code, _, err) = physcell(&[&args[..9], &["5", "--out", out]].concat());
    assert_eq!(code, 2);
    assert!(
        err.contains("seed = 4") && err.contains("dataset_info.json"),
        "{err}"
    );
    // A corrupted visible fraction is found and named with its file.
    let info = dir.path().join("train/000000/scene_gt_info.json");
    let text = std::fs::read_to_string(&info).unwrap();
    let at = text.find("\"visib_fract\": ").unwrap() + "\"visib_fract\": ".len();
    let end = at + text[at..].find(['\n', ',']).unwrap();
    std::fs::write(&info, format!("{}0.123{}", &text[..at], &text[end..])).unwrap();
    let (code, stdout, _) = physcell(&["dataset", "check", out, "--json"]);
    assert_eq!(code, 1);
    let report = json(&stdout);
    let problems = report["problems"].as_array().unwrap();
    assert!(
        problems.iter().any(|p| p["path"]
            .as_str()
            .unwrap()
            .ends_with("train/000000/scene_gt_info.json")),
        "{stdout}"
    );
}

#[test]
fn scenes_generate_packs_a_bin_with_one_object() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = physcell(&[
        "scenes",
        "generate",
        "--cell",
        "sim/bin-cell.toml",
        "--per-category",
        "1",
        "--bin-instances",
        "5",
        "--bin-object",
        "dove_beauty_bar",
        "--out",
        out,
    ]);
    assert_eq!(code, 0, "{err}");
    let scene = dir.path().join("test/000000");
    let meta: Value = read_json(&scene.join("scene_meta.json"));
    assert_eq!(meta["category"], "bin");
    let objects = meta["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 5);
    assert!(objects.iter().all(|o| o["name"] == "dove_beauty_bar"));
    let listed: usize = meta["dependency_order"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l.as_array().unwrap().len())
        .sum();
    assert_eq!(listed, 5, "every instance in the support order once");
    let (code, stdout, _) = physcell(&["dataset", "check", out]);
    assert_eq!(code, 0, "{stdout}");
}

#[test]
fn a_packed_tote_without_a_world_pose_refuses_a_calibrated_surface_and_is_estimated_by_auto() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = physcell(&[
        "scenes",
        "generate",
        "--cell",
        "sim/bin-cell.toml",
        "--categories",
        "densely_packed",
        "--per-category",
        "1",
        "--bin-object",
        "dove_beauty_bar",
        "--packed-instances",
        "10-12",
        "--no-world-pose",
        "--seed",
        "4",
        "--out",
        out,
    ]);
    assert_eq!(code, 0, "{err}");
    let scene = dir.path().join("test/000000");
    let meta: Value = read_json(&scene.join("scene_meta.json"));
    assert_eq!(meta["category"], "densely_packed");
    let n = meta["objects"].as_array().unwrap().len();
    assert!((10..=12).contains(&n), "{n} instances");
    let cameras: Value = read_json(&scene.join("scene_camera.json"));
    assert_eq!(
        cameras["0"]["cam_t_w2c"],
        serde_json::json!([0.0, 0.0, 0.0]),
        "no world pose"
    );
    let results = dir.path().join("r.csv");
    let estimate = |surface: &str| {
        physcell(&[
            "estimate",
            "--scenes",
            out,
            "--method",
            "single",
            "--detector",
            "gt-mask",
            "--surface",
            surface,
            "--max-images",
            "1",
            "--match-bases",
            "60",
            "--out",
            results.to_str().unwrap(),
            "--json",
        ])
    };
    let (code, _, err) = estimate("calibrated");
    assert_eq!(code, 2);
    assert!(
        err.contains("no world pose") && err.contains("--surface auto"),
        "{err}"
    );
    let (code, stdout, err) = estimate("auto");
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(stdout.trim()).unwrap();
    let dropped: u64 = v["dropped"]
        .as_object()
        .unwrap()
        .values()
        .map(|c| c.as_u64().unwrap())
        .sum();
    assert_eq!(
        v["detections"].as_u64().unwrap(),
        v["estimated"].as_u64().unwrap() + dropped,
        "every detection is estimated or dropped with a reason: {stdout}"
    );
    assert!(v["estimated"].as_u64().unwrap() >= 8, "{stdout}");
    assert_eq!(v["per_image"][0]["surface"], "fitted", "{stdout}");
}

/// `pose evaluate` through the command line, both methods: the clustered set (what the scene
/// search takes) holds a pose within 10° / 2 cm for at least BENCHMARKS.md's share of the
/// instances, the single baseline for at least its own; results are written in BOP's form.
#[test]
fn pose_evaluate_scores_both_methods_and_writes_bop_results() {
    let out = independent_scenes();
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("results.csv");
    let evaluate = |method: &str| {
        let (code, stdout, err) = physcell(&[
            "pose",
            "evaluate",
            out,
            "--method",
            method,
            "--min-visible",
            "0.9",
            "--results",
            csv.to_str().unwrap(),
            "--json",
        ]);
        assert_eq!(code, 0, "{err}");
        let v = json(&stdout);
        let (n, ok) = (
            v["instances"].as_u64().unwrap(),
            v["successes"].as_u64().unwrap(),
        );
        eprintln!("pose evaluate --method {method}: {ok}/{n}");
        assert!(n >= 3, "{stdout}");
        (n, ok)
    };
    // Floors below what this set measures (clustered 15/15 and single 14/15 alone, clustered
    // 12/15 on a loaded machine: the matcher has a 1 s budget per object; BENCHMARKS.md: 96 %
    // and 73 % on 90 instances).
    let (n, ok) = evaluate("clustered");
    assert!(ok * 15 >= n * 12, "clustered {ok}/{n}");
    let (n, ok) = evaluate("single");
    assert!(ok * 100 >= n * 60, "single {ok}/{n}");
    let rows = physcell::dataset::results::read_results(&csv).unwrap();
    assert!(rows.len() as u64 <= n && !rows.is_empty());
    assert!(rows.iter().all(|r| r.scene_id == 0 && r.time > 0.0));
    // Bad input is an error naming it.
    let (code, _, err) = physcell(&["pose", "evaluate", out, "--split", "nope"]);
    assert_eq!(code, 2);
    assert!(err.contains("no scenes in split \"nope\""), "{err}");
}

#[test]
fn estimate_then_eval_scores_the_scene_search_on_ground_truth_boxes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let (code, _, err) = physcell(&[
        "scenes",
        "generate",
        "--per-category",
        "1",
        "--categories",
        "two_dependency",
        "--seed",
        "3",
        "--out",
        out,
    ]);
    assert_eq!(code, 0, "{err}");
    let csv = dir.path().join("mcts.csv");
    let hypotheses = dir.path().join("hypotheses.csv");
    let (code, stdout, err) = physcell(&[
        "estimate",
        "--scenes",
        out,
        "--method",
        "mcts",
        "--detector",
        "gt-bbox",
        "--max-images",
        "1",
        "--match-bases",
        "60",
        "--budget-expansions",
        "40",
        "--out",
        csv.to_str().unwrap(),
        "--hypotheses",
        hypotheses.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = json(&stdout);
    assert_eq!(v["images"], 1, "{stdout}");
    let rows = physcell::dataset::results::read_results(&csv).unwrap();
    let candidates = physcell::dataset::results::read_results(&hypotheses).unwrap();
    // Each estimated object had hypotheses; every one is written.
    for r in &rows {
        assert!(
            candidates.iter().any(|c| c.obj_id == r.obj_id),
            "{candidates:?}"
        );
    }
    assert!(candidates.len() > rows.len());
    assert_eq!(v["instances"].as_u64().unwrap(), rows.len() as u64);
    assert!(!rows.is_empty() && rows.iter().all(|r| r.im_id == 0 && r.time > 0.0));
    assert!(
        v["expansions_per_second"].as_f64().unwrap() > 0.0,
        "{stdout}"
    );
    // Stage times: the pipeline's stages add up to no more than the image's estimate, the
    // matching and the search took time, and the one image's figures are the summary's.
    let image = &v["per_image"][0];
    let stage = |name: &str| image["stages"][name].as_f64().unwrap();
    for name in physcell::perception::stage_times::StageTimes::NAMES {
        assert!(stage(name) >= 0.0, "{name}: {stdout}");
        assert_eq!(
            v["stages"][name]["mean"].as_f64(),
            Some(stage(name)),
            "{name}"
        );
        assert_eq!(
            v["stages"][name]["p95"].as_f64(),
            Some(stage(name)),
            "{name}"
        );
    }
    assert!(
        stage("hypotheses") > 0.0 && stage("search") > 0.0,
        "{stdout}"
    );
    let pipeline: f64 = ["surface", "segments", "hypotheses", "search", "polish"]
        .iter()
        .map(|n| stage(n))
        .sum();
    assert!(
        pipeline <= image["seconds"].as_f64().unwrap() + 1e-6,
        "{stdout}"
    );
    let (code, stdout, err) = physcell(&[
        "bench",
        "estimate",
        "--scenes",
        out,
        "--max-images",
        "1",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let bench = json(&stdout);
    assert_eq!(bench["images"], 1, "{stdout}");
    assert!(bench["cores"].as_u64().unwrap() >= 1, "{stdout}");
    assert!(
        bench["stages"]["hypotheses"]["p95"].as_f64().unwrap() > 0.0,
        "{stdout}"
    );
    let instances = dir.path().join("instances.csv");
    let (code, stdout, err) = physcell(&[
        "eval",
        "--scenes",
        out,
        "--results",
        csv.to_str().unwrap(),
        "--symmetries",
        "shape",
        "--max-images",
        "1",
        "--instances",
        instances.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = json(&stdout);
    assert_eq!(v["images"], 1, "only the images estimated: {stdout}");
    assert!(v["matched"].as_u64().unwrap() >= 1, "{stdout}");
    // One CSV row per matched instance, under the header.
    let rows = std::fs::read_to_string(&instances).unwrap();
    assert_eq!(
        rows.lines().count() as u64,
        1 + v["matched"].as_u64().unwrap(),
        "{rows}"
    );
    assert!(rows.starts_with(physcell::eval::report::INSTANCES_CSV_HEADER));
    assert_eq!(
        v["missed"].as_u64().unwrap() + v["matched"].as_u64().unwrap(),
        v["instances"].as_u64().unwrap()
    );
    // Each instance takes its closest hypothesis: the matches are those of the estimates, and
    // the hypotheses not taken are alternatives, not false positives.
    let (code, stdout, err) = physcell(&[
        "eval",
        "--scenes",
        out,
        "--results",
        hypotheses.to_str().unwrap(),
        "--matching",
        "closest",
        "--max-images",
        "1",
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let closest = json(&stdout);
    assert_eq!(closest["matched"], v["matched"], "{stdout}");
    assert_eq!(closest["false_positives"], 0, "{stdout}");
    // Bad detectors are named.
    for (detector, message) in [
        ("onnx:model.onnx", "model.onnx: No such file"),
        ("yolo", "expected gt-mask, gt-bbox or onnx:PATH"),
    ] {
        let (code, _, err) = physcell(&[
            "estimate",
            "--scenes",
            out,
            "--detector",
            detector,
            "--out",
            "x.csv",
        ]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains(message), "{err}");
    }
}

/// `objects import`: a millimetre STL box is read as millimetres, gets its three half turns,
/// and loads in the library beside a metre LINEMOD model; the wrong units and a taken name are
/// refused, and nothing is left behind by a refusal.
#[test]
fn objects_import_checks_units_finds_symmetries_and_the_library_loads_it() {
    let dir = tempfile::tempdir().unwrap();
    let library = dir.path().join("lib");
    let stl = dir.path().join("box_mm.stl");
    let mesh = physcell::geometry::primitives::box_mesh([100.0, 50.0, 30.0], [200, 200, 200]);
    let triangles = stl_triangles(&mesh);
    stl_io::write_stl(&mut std::fs::File::create(&stl).unwrap(), triangles.iter()).unwrap();
    let import = |mesh: &std::path::Path, name: &str, units: &str| {
        physcell(&[
            "objects",
            "import",
            mesh.to_str().unwrap(),
            "--name",
            name,
            "--units",
            units,
            "--library",
            library.to_str().unwrap(),
            "--json",
        ])
    };
    let (code, out, err) = import(&stl, "tote_box", "auto");
    assert_eq!(code, 0, "{err}");
    let imported = json(&out);
    assert_eq!(imported["scale"], 0.001);
    let size: Vec<f64> = imported["size_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (got, want) in size.iter().zip([0.1, 0.05, 0.03]) {
        assert!((got - want).abs() < 1e-6, "{size:?}");
    }
    assert_eq!(imported["symmetries_discrete"], 3, "{imported}");
    let linemod = vendored().join("linemod/obj_models/obj_01/obj_01.ply");
    let (code, out, err) = import(&linemod, "ape", "auto");
    assert_eq!(code, 0, "{err}");
    assert_eq!(json(&out)["id"], 2);
    let library_now = physcell::objects::ObjectLibrary::load(&library).unwrap();
    let ape = library_now.by_name("ape").unwrap();
    assert!(
        (ape.diameter - 0.1021).abs() < 0.001,
        "LINEMOD's diameter: {}",
        ape.diameter
    );
    assert_eq!(
        library_now
            .by_name("tote_box")
            .unwrap()
            .symmetries
            .discrete
            .len(),
        3
    );

    let (code, _, err) = import(&stl, "tote_box_m", "m");
    assert_eq!(code, 2);
    assert!(err.contains("--units mm"), "{err}");
    assert!(!library.join("tote_box_m").exists());
    let (code, _, err) = import(&stl, "ape", "auto");
    assert_eq!(code, 2);
    assert!(err.contains("choose another --name"), "{err}");
}

/// `replay` exits 1 when a recorded estimate is not reproduced: a recording whose estimate
/// holds an object where perception, re-run on the recorded frame (an empty table), finds
/// none.
#[test]
fn replay_exits_1_when_a_recorded_estimate_is_not_reproduced() {
    use physcell::record::{Profile, Recorder, RecorderOptions, SessionInfo};
    let cell = physcell::cell::Cell::load(&repo().join("sim/cell.toml")).unwrap();
    let camera = cell.config.camera;
    let n = (camera.width * camera.height) as usize;
    let frame = physcell::camera::RgbdFrame {
        frame_id: 7,
        timestamp_ns: 0,
        intrinsics: camera,
        camera_pose: cell.views[0].camera_pose,
        rgb: vec![90; n * 3],
        depth: vec![0; n],
    };
    let session = SessionInfo {
        estimate_budget_s: None,
        cell_file: "sim/cell.toml".into(),
        detector: "onnx:sim/detector/segmenter.onnx".into(),
        ..crate::ipc::record::session()
    };
    let dir = tempfile::tempdir().unwrap();
    // Replay reads both profiles.
    for profile in [Profile::Physcell, Profile::Ros2] {
        let path = dir.path().join(format!("claimed-{}.mcap", profile.name()));
        let options = RecorderOptions {
            profile,
            ..RecorderOptions::default()
        };
        let mut recorder = Recorder::create(&path, &session, &options).unwrap();
        let t = session.start_unix_ns;
        recorder.frame("wrist", t, &frame).unwrap();
        recorder
            .estimate(t + 1, &crate::ipc::record::estimate(7), |_| None)
            .unwrap();
        recorder.finish().unwrap();

        let (code, out, err) = physcell(&["replay", path.to_str().unwrap(), "--json"]);
        assert_eq!(code, 1, "{out}{err}");
        let replay: Value = serde_json::from_str(&out).unwrap();
        assert_eq!(replay["estimates"], 1, "{replay}");
        assert_eq!(replay["reproduced"], 0, "{replay}");
        assert!(replay["rows"][0]["why"].is_string(), "{replay}");
    }
}
