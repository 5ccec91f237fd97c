//! ONNX models: the shipped detector, mutated, read as a model file and checked against the
//! detector contract (`read_model`, `Contract::from_summary`): what physcell itself parses
//! before it hands the bytes to an inference engine.

use std::sync::OnceLock;

use physcell::detect::contract::Contract;
use physcell::onnx::model_file::read_model;
use proptest::prelude::*;

use super::{edits, mutate};
use crate::common::seeded;

fn model() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        std::fs::read(crate::common::repo().join("sim/detector/segmenter.onnx")).unwrap()
    })
}

proptest! {
    #![proptest_config(seeded(48))]

    #[test]
    fn mutated_models_never_panic((e, t) in edits()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.onnx");
        std::fs::write(&path, mutate(model(), &e, t)).unwrap();
        if let Ok((_, summary)) = read_model(&path) {
            let _ = Contract::from_summary(&summary);
        }
    }
}
