//! Calibration: the target seen by the simulated camera, its corners and pose against the
//! renderer's truth, and the views a calibration refuses.

use std::path::PathBuf;

use crate::common::{repo, test_cell};

mod daemon;
mod detection;
mod hand_eye;

/// A copy of the built-in cell with its own calibration folder (a copy of the shipped one),
/// its simulated hardware placed by the shipped folder and moved by `error` (the TOML of
/// `[sim] calibration_error`).
pub fn miscalibrated_cell(
    tag: &str,
    frame_rate_hz: Option<f64>,
    error: &str,
) -> (crate::common::TestCell, PathBuf) {
    let cell = test_cell(tag, frame_rate_hz);
    let dir = cell.path.parent().unwrap().to_path_buf();
    let calibration = dir.join("calib");
    std::fs::create_dir_all(&calibration).unwrap();
    for file in ["camera.toml", "hand_eye.toml", "surface.toml"] {
        std::fs::copy(
            repo().join("calib/sim-cell").join(file),
            calibration.join(file),
        )
        .unwrap();
    }
    let mut table: toml::Table =
        toml::from_str(&std::fs::read_to_string(&cell.path).unwrap()).unwrap();
    table.insert(
        "calibration".into(),
        calibration.display().to_string().into(),
    );
    let sim = table["sim"].as_table_mut().unwrap();
    sim.insert(
        "hardware_calibration".into(),
        repo().join("calib/sim-cell").display().to_string().into(),
    );
    sim.insert(
        "calibration_error".into(),
        toml::Value::Table(toml::from_str(error).unwrap()),
    );
    std::fs::write(&cell.path, toml::to_string(&table).unwrap()).unwrap();
    (cell, calibration)
}
