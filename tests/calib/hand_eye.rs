//! `physcell calib` on a simulated cell whose camera sits 20 mm and 3° from where its
//! calibration file says and whose table is 5 mm and 1° off (`[sim] calibration_error`): the
//! check shows the drift, 15 views through the `real` sensor domain recover the camera's true
//! mount, the surface is then measured from depth, and the check shows the drift gone; each
//! result is written atomically with its provenance and the old file kept. A target file of
//! the wrong size is refused before anything is written.

use std::path::{Path, PathBuf};

use super::miscalibrated_cell;
use crate::common::physcell;
use physcell::config::load_pose_file;

fn arg(p: &Path) -> String {
    p.display().to_string()
}

#[test]
fn a_camera_moved_20_mm_and_3_degrees_and_a_table_5_mm_and_1_degree_are_found_within_the_targets() {
    let (cell, calibration) = miscalibrated_cell(
        "calib-he",
        None,
        "hand_eye_mm = 20.0\nhand_eye_deg = 3.0\nsurface_height_mm = 5.0\nsurface_tilt_deg = 1.0\nseed = 11",
    );
    let check = || {
        let (code, stdout, stderr) =
            physcell(&["calib", "check", "--cell", &arg(&cell.path), "--json"]);
        assert_eq!(code, 0, "{stderr}");
        serde_json::from_str::<serde_json::Value>(&stdout).unwrap()["rms_mm"]
            .as_f64()
            .unwrap()
    };
    let drifted = check();
    assert!(drifted > 5.0, "{drifted} mm");
    // The surface cannot be measured through a wrong hand-eye: the views disagree.
    let (code, _, stderr) = physcell(&["calib", "surface", "--cell", &arg(&cell.path)]);
    assert_ne!(code, 0);
    assert!(
        stderr.contains("views disagree") && stderr.contains("hand-eye"),
        "{stderr}"
    );

    let out = calibration.join("hand_eye.toml");
    let before = std::fs::read_to_string(&out).unwrap();
    let (code, stdout, stderr) = physcell(&[
        "calib",
        "hand-eye",
        "--cell",
        &arg(&cell.path),
        "--poses",
        "15",
        "--out",
        &arg(&out),
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let truth = &report["truth"];
    assert!(
        (truth["before"]["mm"].as_f64().unwrap() - 20.0).abs() < 1e-6,
        "{truth}"
    );
    assert!(
        (truth["before"]["deg"].as_f64().unwrap() - 3.0).abs() < 1e-6,
        "{truth}"
    );
    assert!(truth["after"]["mm"].as_f64().unwrap() <= 1.0, "{truth}");
    assert!(truth["after"]["deg"].as_f64().unwrap() <= 0.1, "{truth}");
    assert_eq!(report["accepted_views"], 15, "{report}");
    // Both closed forms agree with the refined result to within the targets too.
    for c in report["closed_forms"].as_array().unwrap() {
        assert!(c["to_refined"]["mm"].as_f64().unwrap() < 1.0, "{c}");
    }
    assert!(report["spread"]["mm"].as_f64().unwrap() > 0.0);

    // The file the cell loads is the result, with its provenance; the old one is kept.
    let written = load_pose_file(&out).unwrap();
    let x = &report["flange_camera"]["translation"];
    assert!((written.translation.vector.x - x[0].as_f64().unwrap()).abs() < 1e-12);
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.contains("[provenance]") && text.contains("view_rms_px"),
        "{text}"
    );
    let kept = PathBuf::from(report["previous_kept_as"].as_str().unwrap());
    assert_eq!(std::fs::read_to_string(kept).unwrap(), before);
    physcell::cell::Cell::load(&cell.path).unwrap();

    // Then the surface, through the new hand-eye.
    let surface = calibration.join("surface.toml");
    let (code, stdout, stderr) = physcell(&[
        "calib",
        "surface",
        "--cell",
        &arg(&cell.path),
        "--out",
        &arg(&surface),
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let truth = &report["truth"];
    assert!(
        (truth["before"]["mm"].as_f64().unwrap() - 5.0).abs() < 0.1,
        "{truth}"
    );
    assert!(truth["after"]["mm"].as_f64().unwrap() <= 1.0, "{truth}");
    assert!(truth["after"]["deg"].as_f64().unwrap() <= 0.1, "{truth}");
    load_pose_file(&surface).unwrap();

    let calibrated = check();
    assert!(calibrated < 1.0, "{calibrated} mm (was {drifted})");
}

#[test]
fn a_target_file_of_the_wrong_size_is_refused_and_the_calibration_left_alone() {
    let (cell, calibration) = miscalibrated_cell("calib-size", None, "hand_eye_mm = 5.0\nseed = 3");
    let out = calibration.join("hand_eye.toml");
    let before = std::fs::read(&out).unwrap();
    // The built-in board on the table, described by a file that says its tags are 25 mm,
    // not 32.
    let printed = calibration.join("printed.toml");
    std::fs::write(
        &printed,
        physcell::calib::target::AprilGrid::default().to_toml(),
    )
    .unwrap();
    let target = calibration.join("target.toml");
    let grid = physcell::calib::target::AprilGrid {
        tag_size: 0.025,
        ..Default::default()
    };
    std::fs::write(&target, grid.to_toml()).unwrap();
    let (code, _, stderr) = physcell(&[
        "calib",
        "hand-eye",
        "--cell",
        &arg(&cell.path),
        "--target",
        &arg(&target),
        "--sim-board",
        &arg(&printed),
        "--out",
        &arg(&out),
    ]);
    assert_ne!(code, 0);
    assert!(
        stderr.contains("tag_size_m") && stderr.contains("25.0 mm"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(&out).unwrap(), before);
    // The three calibration files and the two boards': nothing else written.
    assert_eq!(std::fs::read_dir(&calibration).unwrap().count(), 5);

    // A target file that is not one: named.
    std::fs::write(&target, "kind = \"aprilgrid\"\nrows = 0\n").unwrap();
    let (code, _, stderr) = physcell(&[
        "calib",
        "hand-eye",
        "--cell",
        &arg(&cell.path),
        "--target",
        &arg(&target),
    ]);
    assert_ne!(code, 0);
    assert!(stderr.contains("target.toml"), "{stderr}");
}
