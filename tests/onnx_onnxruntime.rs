//! ONNX models on ONNX Runtime, loaded at run time. Skipped (with a message) where no
//! library is found, unless `PHYSCELL_REQUIRE_ORT` is set, as `.ci/run` does.

#[path = "onnx/parity.rs"]
mod parity;

/// Whether ONNX Runtime is set up for this process.
fn on_onnxruntime() -> bool {
    physcell::onnx::prefer("onnxruntime");
    match physcell::onnx::backend() {
        Ok(b) => {
            assert_eq!(b.kind.name(), "onnxruntime");
            true
        }
        Err(e) => {
            assert!(
                std::env::var_os("PHYSCELL_REQUIRE_ORT").is_none(),
                "PHYSCELL_REQUIRE_ORT is set: {e}"
            );
            eprintln!("skipping: {e}");
            false
        }
    }
}

#[test]
fn exported_model_matches_the_trainer_on_onnxruntime() {
    if on_onnxruntime() {
        parity::exported_model_matches_the_trainer("onnxruntime", false);
    }
}

#[test]
fn mismatched_models_are_refused_on_onnxruntime() {
    if on_onnxruntime() {
        parity::mismatched_models_are_refused();
    }
}

#[test]
fn yolo_models_load_and_decode_on_onnxruntime() {
    if on_onnxruntime() {
        parity::yolo_models_load_and_decode();
    }
}
