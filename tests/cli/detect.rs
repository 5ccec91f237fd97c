//! `physcell detect eval` as a user runs it, on a small generated scene set: the ground-truth
//! detectors score a perfect mAP, a box moved off its object costs the AP the COCO
//! interpolation predicts, a barely visible instance is an ignore region, and bad input is an
//! error naming it.

use std::path::Path;

use crate::common::*;
use serde_json::Value;

fn json(stdout: &str) -> Value {
    serde_json::from_str(stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {stdout}"))
}

fn detect_eval(dataset: &str, extra: &[&str]) -> Value {
    let mut args = vec!["detect", "eval", "--dataset", dataset, "--json"];
    args.extend_from_slice(extra);
    let (code, stdout, err) = physcell(&args);
    assert_eq!(code, 0, "{err}");
    json(&stdout)
}

#[test]
fn ground_truth_detectors_score_a_perfect_map_and_draw_every_image() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::independent_scenes();
    let images = dir.path().join("drawn");
    let v = detect_eval(
        data,
        &["--model", "gt-bbox", "--images", images.to_str().unwrap()],
    );
    assert_eq!(v["map50"], 1.0, "{v}");
    let n = v["images"].as_u64().unwrap();
    assert!(n >= 2, "{v}");
    assert_eq!(v["backend"], Value::Null);
    let per_class = v["per_class"].as_object().unwrap();
    assert_eq!(per_class.len(), 3, "{v}");
    assert!(
        per_class
            .iter()
            .all(|(name, ap)| name.starts_with("obj_") && *ap == 1.0),
        "{v}"
    );
    // One PNG per image, named by scene and image, of the images' size.
    let mut drawn: Vec<String> = std::fs::read_dir(&images)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    drawn.sort();
    let expected: Vec<String> = (0..n).map(|im| format!("000000_{im:06}.png")).collect();
    assert_eq!(drawn, expected);
    let rgb = Path::new(&data).join("test/000000/rgb/000000.png");
    let (w, h) = image::image_dimensions(rgb).unwrap();
    assert_eq!(
        image::image_dimensions(images.join(&drawn[0])).unwrap(),
        (w, h)
    );

    let v = detect_eval(data, &["--model", "gt-mask", "--max-images", "2"]);
    assert_eq!(v["map50"], 1.0, "{v}");
    assert_eq!(v["images"], 2, "{v}");

    // The readable table names every object and the mean.
    let (code, stdout, err) =
        physcell(&["detect", "eval", "--model", "gt-bbox", "--dataset", data]);
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains("mAP50 (3 objects)") && stdout.contains("1.000"),
        "{stdout}"
    );
}

/// The row of `object` in the readable table: AP, boxes, kept, TP, ignored.
fn table_row(dataset: &str, object: &str, extra: &[&str]) -> Vec<String> {
    let mut args = vec!["detect", "eval", "--model", "gt-bbox", "--dataset", dataset];
    args.extend_from_slice(extra);
    let (code, stdout, err) = physcell(&args);
    assert_eq!(code, 0, "{err}");
    let line = stdout
        .lines()
        .find(|l| l.starts_with(object))
        .unwrap_or_else(|| panic!("no {object} in {stdout}"));
    line.split_whitespace().skip(1).map(str::to_owned).collect()
}

#[test]
fn moved_and_barely_visible_ground_truth_boxes_are_scored_as_documented() {
    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::independent_scenes_in(&dir.path().join("scenes"));
    let scene = Path::new(&data).join("test/000000");
    let read = |name: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(scene.join(name)).unwrap()).unwrap()
    };
    let gt = read("scene_gt.json");
    let original = read("scene_gt_info.json");
    let obj_id = gt["0"][0]["obj_id"].as_u64().unwrap();
    let object = format!("obj_{obj_id:06}");
    // The object's counted boxes over all images (at least 10 % visible).
    let m = gt
        .as_object()
        .unwrap()
        .iter()
        .flat_map(|(im, instances)| {
            let infos = original[im].as_array().unwrap().clone();
            instances
                .as_array()
                .unwrap()
                .iter()
                .zip(infos)
                .map(|(g, i)| {
                    g["obj_id"].as_u64() == Some(obj_id)
                        && i["visib_fract"].as_f64().unwrap() >= 0.1
                        && i["bbox_visib"][2].as_i64().unwrap() > 0
                })
                .collect::<Vec<_>>()
        })
        .filter(|&counted| counted)
        .count();
    assert!(m >= 2 && original["0"][0]["visib_fract"].as_f64().unwrap() >= 0.1);
    let write =
        |info: &Value| std::fs::write(scene.join("scene_gt_info.json"), info.to_string()).unwrap();

    // Image 0's box moved beside its object: the oracle's box there matches nothing.
    let mut info = original.clone();
    let b = &mut info["0"][0]["bbox_visib"];
    let (x, w) = (b[0].as_i64().unwrap(), b[2].as_i64().unwrap());
    b[0] = Value::from(if x >= w { x - w } else { x + w });
    write(&info);
    let v = detect_eval(&data, &["--model", "gt-bbox"]);
    // All its detections score 1; in image order the false positive of image 0 ranks first,
    // then m − 1 true positives: the envelope is (m − 1) / m up to recall (m − 1) / m.
    let top = (m - 1) as f64 / m as f64;
    let reached = (0..=100).filter(|i| *i as f64 / 100.0 <= top).count() as f64;
    let expected = reached * top / 101.0;
    let ap = v["per_class"][&object].as_f64().unwrap();
    assert!((ap - expected).abs() < 1e-9, "{ap} vs {expected}: {v}");
    let classes = v["per_class"].as_object().unwrap().len() as f64;
    let map = v["map50"].as_f64().unwrap();
    assert!(
        (map - (expected + classes - 1.0) / classes).abs() < 1e-9,
        "{v}"
    );

    // In place but 5 % visible: an ignore region, not counted, its detection ignored.
    let mut info = original.clone();
    info["0"][0]["visib_fract"] = Value::from(0.05);
    write(&info);
    let v = detect_eval(&data, &["--model", "gt-bbox"]);
    assert_eq!(v["per_class"][&object], 1.0, "{v}");
    let (n, kept) = ((m - 1).to_string(), m.to_string());
    assert_eq!(
        table_row(&data, &object, &[]),
        ["1.000", &n, &kept, &n, "1"]
    );
    // Below --min-visib-fract it counts again.
    assert_eq!(
        table_row(&data, &object, &["--min-visib-fract", "0.01"]),
        ["1.000", &kept, &kept, &kept, "0"]
    );
}

#[test]
fn bad_input_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    // Its own set: it removes a file of it.
    let data = crate::common::independent_scenes_in(&dir.path().join("scenes"));
    let missing = dir.path().join("nope");
    let model = dir.path().join("model.onnx");
    std::fs::write(&model, b"not a model").unwrap();
    let cases: [(Vec<&str>, String); 5] = [
        (
            vec!["--model", "gt-bbox", "--dataset", missing.to_str().unwrap()],
            format!("{}: no such dataset folder", missing.display()),
        ),
        (
            vec!["--model", "gt-bbox", "--dataset", &data, "--split", "val"],
            "no scenes in split \"val\" (splits with scenes: test)".into(),
        ),
        (
            vec!["--model", "missing.onnx", "--dataset", &data],
            "--model missing.onnx: no such file".into(),
        ),
        (
            vec!["--model", model.to_str().unwrap(), "--dataset", &data],
            format!("{}", model.display()),
        ),
        (
            vec![
                "--model",
                "gt-bbox",
                "--dataset",
                &data,
                "--min-visib-fract",
                "1.5",
            ],
            "--min-visib-fract 1.5: must be in [0, 1]".into(),
        ),
    ];
    for (args, message) in cases {
        let mut all = vec!["detect", "eval"];
        all.extend(args);
        let (code, _, err) = physcell(&all);
        assert_eq!(code, 2, "{all:?}: {err}");
        assert!(err.contains(&message), "{all:?}: {err}");
    }
    // A scene without scene_gt_info.json cannot be scored: say which file is missing.
    let info = Path::new(&data).join("test/000000/scene_gt_info.json");
    std::fs::remove_file(&info).unwrap();
    let (code, _, err) = physcell(&["detect", "eval", "--model", "gt-bbox", "--dataset", &data]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(&format!("{}: missing", info.display())),
        "{err}"
    );
}

/// The shipped detector (`sim/detector/segmenter.onnx`) on a generated set it was not chosen
/// on (5 images of independent objects, seed 2): its mAP@0.5 stays above a floor (measured
/// 1.000 on ONNX Runtime), so a model or a pre- or post-processing change that breaks
/// detection fails CI.
#[test]
fn the_shipped_detector_keeps_its_map_on_a_generated_set() {
    let data = crate::common::independent_scenes();
    let model = crate::common::repo().join("sim/detector/segmenter.onnx");
    let v = detect_eval(data, &["--model", model.to_str().unwrap()]);
    let map = v["map50"].as_f64().unwrap();
    eprintln!("shipped detector on the generated set: mAP@0.5 {map:.3}, {v}");
    assert!(map >= 0.9, "mAP@0.5 {map:.3}: {v}");
}

/// `detect calibrate` on the shipped model over a generated set: the chosen threshold is in
/// the written model's metadata with the precision the JSON reports (at least the target),
/// the model it read is untouched, the calibrated model detects exactly as before, and a
/// target no score reaches or outside (0, 1] is an error that writes nothing.
#[test]
fn calibrating_writes_the_threshold_into_a_copy_and_refuses_impossible_targets() {
    use physcell::detect::contract::{Confidence, KEY_CONFIDENCE};
    use physcell::onnx::model_file::{read_float_initializers, read_model};

    let dir = tempfile::tempdir().unwrap();
    let data = crate::common::independent_scenes();
    let shipped = crate::common::repo().join("sim/detector/segmenter.onnx");
    let before = std::fs::read(&shipped).unwrap();
    let out = dir.path().join("calibrated.onnx");
    let (code, stdout, err) = physcell(&[
        "detect",
        "calibrate",
        "--model",
        shipped.to_str().unwrap(),
        "--dataset",
        data,
        "--precision",
        "0.8",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let v = json(&stdout);
    let threshold = v["threshold"].as_f64().unwrap();
    assert!(v["precision"].as_f64().unwrap() >= 0.8, "{v}");
    assert_eq!(
        std::fs::read(&shipped).unwrap(),
        before,
        "the input model changed"
    );
    let (bytes, summary) = read_model(&out).unwrap();
    let confidence = Confidence::from_summary(&summary).unwrap().unwrap();
    assert_eq!(confidence.threshold, threshold);
    assert_eq!(confidence.target_precision, 0.8);
    assert_eq!(confidence.precision, v["precision"].as_f64().unwrap());
    assert_eq!(confidence.images as u64, v["images"].as_u64().unwrap());
    assert!(summary.metadata.contains_key(KEY_CONFIDENCE));
    assert_eq!(
        read_float_initializers(&bytes).unwrap(),
        read_float_initializers(&before).unwrap()
    );
    // Fewer detections pass a higher score.
    let curve = v["curve"].as_array().unwrap();
    assert!(
        curve
            .windows(2)
            .all(|w| w[0]["detections"].as_u64() >= w[1]["detections"].as_u64())
    );
    let a = detect_eval(data, &["--model", shipped.to_str().unwrap()]);
    let b = detect_eval(data, &["--model", out.to_str().unwrap()]);
    assert_eq!(a["map50"], b["map50"]);

    for (precision, message) in [("1.5", "must be in (0, 1]"), ("0", "must be in (0, 1]")] {
        let refused = dir.path().join(format!("refused-{precision}.onnx"));
        let (code, _, err) = physcell(&[
            "detect",
            "calibrate",
            "--model",
            shipped.to_str().unwrap(),
            "--dataset",
            data,
            "--precision",
            precision,
            "--out",
            refused.to_str().unwrap(),
        ]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains(message), "{err}");
        assert!(!refused.exists());
    }
    let (code, _, err) = physcell(&[
        "detect",
        "calibrate",
        "--model",
        "gt-bbox",
        "--dataset",
        data,
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("gt-bbox"), "{err}");
}
