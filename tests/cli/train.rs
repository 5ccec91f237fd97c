//! `physcell train` → `detect eval` → `estimate --detector onnx:` as a user chains them, on
//! a tiny generated dataset: the commands run end to end on the model file, a resumed run
//! reproduces the uninterrupted model byte for byte, and bad arguments are errors naming
//! them. (That the trainer learns is tests/train.rs.)

use std::path::Path;

use crate::common::*;
use serde_json::Value;

fn ok_json(args: &[&str]) -> Value {
    let (code, stdout, err) = physcell(args);
    assert_eq!(code, 0, "{args:?}: {err}");
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {stdout}"))
}

fn generate(dir: &Path) -> String {
    let out = dir.join("data").to_str().unwrap().to_owned();
    let (code, _, err) = physcell(&[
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
        &out,
    ]);
    assert_eq!(code, 0, "{err}");
    out
}

fn train(data: &str, out: &str, epochs: &str, resume: bool) -> Value {
    let mut args = vec![
        "train",
        "--dataset",
        data,
        "--epochs",
        epochs,
        "--seed",
        "3",
        "--input",
        "32x24",
        "--width",
        "4",
        "--scales",
        "3",
        "--batch",
        "2",
        "--out",
        out,
        "--json",
    ];
    if resume {
        args.push("--resume");
    }
    ok_json(&args)
}

#[test]
fn a_trained_model_serves_detect_eval_and_estimate() {
    let dir = tempfile::tempdir().unwrap();
    let data = generate(dir.path());
    let straight = dir.path().join("straight.onnx");
    let resumed = dir.path().join("resumed.onnx");
    let s = train(&data, straight.to_str().unwrap(), "2", false);
    assert_eq!(s["epochs_run"], 2);
    assert!(s["model_bytes"].as_u64().unwrap() > 1000);
    train(&data, resumed.to_str().unwrap(), "1", false);
    let r = train(&data, resumed.to_str().unwrap(), "2", true);
    assert_eq!(r["epochs_run"], 1, "resumed after epoch 1");
    assert_eq!(
        std::fs::read(&straight).unwrap(),
        std::fs::read(&resumed).unwrap(),
        "a resumed run must end with the uninterrupted run's model"
    );
    let model = straight.to_str().unwrap();
    // The training split serves as the evaluation set here: what matters is that the
    // commands run on the model and report what they should.
    let eval = ok_json(&[
        "detect",
        "eval",
        "--model",
        model,
        "--dataset",
        &data,
        "--split",
        "train",
        "--json",
    ]);
    // ONNX Runtime where the run requires it (`.ci/run`), either engine otherwise.
    let backend = eval["backend"].as_str().unwrap();
    if std::env::var_os("PHYSCELL_REQUIRE_ORT").is_some() {
        assert_eq!(backend, "onnxruntime", "{eval}");
    } else {
        assert!(["onnxruntime", "tract"].contains(&backend), "{eval}");
    }
    assert!(eval["ms_per_image"].as_f64().unwrap() > 0.0);
    let csv = dir.path().join("results.csv");
    let est = ok_json(&[
        "estimate",
        "--scenes",
        &data,
        "--split",
        "train",
        "--method",
        "single",
        "--detector",
        &format!("onnx:{model}"),
        "--max-images",
        "1",
        "--out",
        csv.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(est["images"], 1);
    assert!(csv.exists());
}

#[test]
fn bad_training_arguments_are_errors_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.onnx");
    let (code, _, err) = physcell(&[
        "train",
        "--dataset",
        "/nonexistent/set",
        "--epochs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/set"), "{err}");
    let (code, _, err) = physcell(&[
        "train",
        "--dataset",
        "/nonexistent/set",
        "--input",
        "30x20",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("--input") && err.contains("30x20"), "{err}");
    assert!(!out.exists(), "nothing is written on failure");
    let (code, _, err) = physcell(&[
        "estimate",
        "--scenes",
        "/nonexistent",
        "--detector",
        "onnx:/nonexistent/m.onnx",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("/nonexistent/m.onnx"), "{err}");
}
