//! ONNX models on the pure-Rust tract backend (always available).

#[path = "onnx/parity.rs"]
mod parity;

fn on_tract() {
    assert!(
        physcell::onnx::prefer("tract"),
        "another backend is already in use"
    );
}

#[test]
fn exported_model_matches_the_trainer_on_tract_and_in_python() {
    on_tract();
    parity::exported_model_matches_the_trainer("tract", true);
}

#[test]
fn mismatched_models_are_refused_on_tract() {
    on_tract();
    parity::mismatched_models_are_refused();
}

#[test]
fn yolo_models_load_and_decode_on_tract() {
    on_tract();
    parity::yolo_models_load_and_decode();
}
