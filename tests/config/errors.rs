//! Bad configuration and calibration values are reported with file, field and reason.

use std::path::{Path, PathBuf};

use crate::common::repo;
use physcell::cell::Cell;

/// A copy of the built-in cell (cell file, calibration, robot) in a temporary folder.
struct CellCopy {
    dir: tempfile::TempDir,
}

impl CellCopy {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        for (from, to) in [
            ("sim/cell.toml", "sim/cell.toml"),
            ("calib/sim-cell/camera.toml", "calib/sim-cell/camera.toml"),
            (
                "calib/sim-cell/hand_eye.toml",
                "calib/sim-cell/hand_eye.toml",
            ),
            ("calib/sim-cell/surface.toml", "calib/sim-cell/surface.toml"),
            ("robots/ur5e/ur5e.urdf", "robots/ur5e/ur5e.urdf"),
            ("sim/domains/real.toml", "sim/domains/real.toml"),
            ("sim/domains/synthetic.toml", "sim/domains/synthetic.toml"),
        ] {
            let dest = dir.path().join(to);
            std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
            std::fs::copy(repo().join(from), dest).unwrap();
        }
        CellCopy { dir }
    }

    fn edit(&self, file: &str, from: &str, to: &str) -> &Self {
        let p = self.dir.path().join(file);
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains(from), "{file} has no {from:?}");
        std::fs::write(&p, text.replacen(from, to, 1)).unwrap();
        self
    }

    fn cell_path(&self) -> PathBuf {
        self.dir.path().join("sim/cell.toml")
    }

    fn error(&self) -> String {
        match Cell::load(&self.cell_path()) {
            Ok(_) => panic!("cell loaded despite the edit"),
            Err(e) => e.to_string(),
        }
    }
}

fn assert_ends_with(message: &str, tail: &str) {
    assert!(
        message.ends_with(tail),
        "message {message:?} does not end with {tail:?}"
    );
}

#[test]
fn the_built_in_cell_loads() {
    let cell = Cell::load(Path::new(&repo().join("sim/cell.toml"))).unwrap();
    assert_eq!(cell.views.len(), 5);
    assert_eq!(cell.arm_variables.len(), 6);
}

#[test]
fn negative_focal_length_names_file_field_and_reason() {
    let c = CellCopy::new();
    c.edit("calib/sim-cell/camera.toml", "fx = 615.0", "fx = -600");
    assert_ends_with(
        &c.error(),
        "calib/sim-cell/camera.toml: fx = -600: must be > 0",
    );
}

#[test]
fn unknown_keys_are_rejected_with_line_and_column() {
    let c = CellCopy::new();
    c.edit(
        "calib/sim-cell/camera.toml",
        "fy = 615.0",
        "fy = 615.0\nfocal = 3",
    );
    let e = c.error();
    assert!(
        e.contains("calib/sim-cell/camera.toml:6:1:") && e.contains("unknown field `focal`"),
        "{e}"
    );
    let c = CellCopy::new();
    c.edit("sim/cell.toml", "[surface]", "[surface]\ncolour = \"red\"");
    assert!(c.error().contains("unknown field `colour`"));
}

#[test]
fn wrong_types_and_missing_keys_are_parse_errors() {
    let c = CellCopy::new();
    c.edit(
        "calib/sim-cell/camera.toml",
        "width = 640",
        "width = \"wide\"",
    );
    assert!(
        c.error().contains(
            "calib/sim-cell/camera.toml:2:9: invalid type: string \"wide\", expected u32"
        ),
        "{}",
        c.error()
    );
    let c = CellCopy::new();
    c.edit("calib/sim-cell/camera.toml", "height = 480\n", "");
    assert!(
        c.error().contains("missing field `height`"),
        "{}",
        c.error()
    );
    let c = CellCopy::new();
    c.edit(
        "sim/cell.toml",
        "recording_profile = \"physcell\"",
        "recording_profile = \"ros1\"",
    );
    assert!(
        c.error()
            .contains("unknown variant `ros1`, expected `physcell` or `ros2`"),
        "{}",
        c.error()
    );
}

#[test]
fn out_of_range_values_are_named() {
    let cases: [(&str, &str, &str, &str); 11] = [
        (
            "sim/cell.toml",
            "record_joint_rate_hz = 50.0",
            "record_joint_rate_hz = 50.0\nrecording_jpeg_quality = 0",
            "sim/cell.toml: daemon.recording_jpeg_quality = 0: must be 1 to 100",
        ),
        (
            "sim/cell.toml",
            "record_joint_rate_hz = 50.0",
            "record_joint_rate_hz = 50.0\nestimate_budget_s = 0",
            "sim/cell.toml: daemon.estimate_budget_s = 0: must be > 0",
        ),
        (
            "calib/sim-cell/camera.toml",
            "cx = 319.5",
            "cx = 900",
            "calib/sim-cell/camera.toml: cx = 900: must lie inside the image (0..=width)",
        ),
        (
            "calib/sim-cell/camera.toml",
            "depth_scale = 0.1",
            "depth_scale = 0",
            "calib/sim-cell/camera.toml: depth_scale = 0: must be > 0",
        ),
        (
            "calib/sim-cell/hand_eye.toml",
            "rotation_wxyz = [0.7071067811865476, 0.0, 0.0, -0.7071067811865476]",
            "rotation_wxyz = [1.0, 1.0, 0.0, 0.0]",
            "calib/sim-cell/hand_eye.toml: rotation_wxyz = [1.0, 1.0, 0.0, 0.0]: must be a unit quaternion (norm is 1.414214)",
        ),
        (
            "calib/sim-cell/surface.toml",
            "translation = [0.55, 0.0, 0.0]",
            "translation = [0.55, nan, 0.0]",
            "calib/sim-cell/surface.toml: translation[1] = NaN: must be a finite number",
        ),
        (
            "sim/cell.toml",
            "max_jerk = 30.0",
            "max_jerk = -1.0",
            "sim/cell.toml: motion.max_jerk[0] = -1: must be > 0",
        ),
        (
            "sim/cell.toml",
            "extent = [0.5, 0.6]",
            "extent = [0.5, 0.0]",
            "sim/cell.toml: surface.extent[1] = 0: must be > 0",
        ),
        (
            "sim/cell.toml",
            "name = \"front\"",
            "name = \"top\"",
            "sim/cell.toml: viewpoints[1].name = top: duplicate viewpoint name",
        ),
        (
            "sim/cell.toml",
            "min_score = 0.5",
            "min_score = 1.5",
            "sim/cell.toml: pick.min_score = 1.5: must be in [0, 1]",
        ),
        (
            "sim/cell.toml",
            "# view = \"top\"",
            "view = \"overhead\"",
            "sim/cell.toml: pick.view = overhead: names no [[viewpoints]] entry",
        ),
    ];
    for (file, from, to, tail) in cases {
        let c = CellCopy::new();
        c.edit(file, from, to);
        assert_ends_with(&c.error(), tail);
    }
}

#[test]
fn robot_section_is_checked_against_the_urdf() {
    let c = CellCopy::new();
    c.edit(
        "sim/cell.toml",
        "flange_link = \"flange\"",
        "flange_link = \"flang\"",
    );
    assert!(
        c.error()
            .contains("robot.flange_link = flang: no such link"),
        "{}",
        c.error()
    );
    let c = CellCopy::new();
    c.edit(
        "sim/cell.toml",
        "home = [3.14159265, -1.9, 1.9, -1.5708, -1.5708, 0.0]",
        "home = [3.14159265, -1.9, 1.9]",
    );
    assert!(
        c.error().contains("robot.home") && c.error().contains("needs 6 values"),
        "{}",
        c.error()
    );
    let c = CellCopy::new();
    c.edit(
        "sim/cell.toml",
        "max_acceleration = 3.0",
        "max_acceleration = [3.0, 3.0]",
    );
    assert!(
        c.error().contains("motion.max_acceleration") && c.error().contains("6 values"),
        "{}",
        c.error()
    );
}

#[test]
fn unreachable_viewpoint_is_an_error() {
    let c = CellCopy::new();
    c.edit(
        "sim/cell.toml",
        "position = [0.68, 0.0, 0.45]",
        "position = [1.6, 0.0, 0.45]",
    );
    let e = c.error();
    assert!(
        e.contains("viewpoints[4] (\"far\"): camera pose is not reachable"),
        "{e}"
    );
}

#[test]
fn missing_files_are_named() {
    let c = CellCopy::new();
    std::fs::remove_file(c.dir.path().join("calib/sim-cell/hand_eye.toml")).unwrap();
    assert!(
        c.error()
            .contains("calib/sim-cell/hand_eye.toml: cannot read"),
        "{}",
        c.error()
    );
    let c = CellCopy::new();
    std::fs::remove_file(c.dir.path().join("robots/ur5e/ur5e.urdf")).unwrap();
    assert!(
        c.error().contains("robots/ur5e/ur5e.urdf: cannot read"),
        "{}",
        c.error()
    );
}

#[test]
fn bin_and_shelf_surfaces_load_and_need_a_wall_height() {
    let c = CellCopy::new();
    c.edit(
        "sim/cell.toml",
        "kind = \"table\"",
        "kind = \"bin\"\nwall_height = 0.12",
    );
    let cell = Cell::load(&c.cell_path()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(cell.support().boxes().len(), 5, "floor and four walls");
    let surface_boxes = cell
        .collision
        .obstacles()
        .iter()
        .filter(|o| o.name == "surface")
        .count();
    assert_eq!(surface_boxes, 5, "the arm avoids the bin walls too");
    let c = CellCopy::new();
    c.edit("sim/cell.toml", "kind = \"table\"", "kind = \"shelf\"");
    assert_ends_with(
        &c.error(),
        "sim/cell.toml: surface.wall_height = (missing): a bin or shelf needs its inner height",
    );
    let c = CellCopy::new();
    c.edit(
        "sim/cell.toml",
        "kind = \"table\"",
        "kind = \"table\"\nwall_height = 0.1",
    );
    assert_ends_with(
        &c.error(),
        "sim/cell.toml: surface.wall_height = 0.1: only bins and shelves have walls",
    );
}

#[test]
fn a_simulated_calibration_board_names_its_missing_target_file() {
    let c = CellCopy::new();
    c.edit(
        "sim/cell.toml",
        "angular_damping = 0.5\n",
        "angular_damping = 0.5\ncalibration_board = { target = \"board.toml\", yaw_deg = 30.0 }\n",
    );
    let error = c.error();
    assert!(
        error.contains("sim.calibration_board.target") && error.contains("sim/board.toml"),
        "{error}"
    );
    // Beside the cell file, it loads.
    std::fs::write(
        c.dir.path().join("sim/board.toml"),
        physcell::calib::target::AprilGrid::default().to_toml(),
    )
    .unwrap();
    let cell = Cell::load(&c.cell_path()).unwrap();
    let board = cell.config.sim.calibration_board.unwrap();
    assert_eq!(board.yaw_deg, 30.0);
    assert!(board.target.unwrap().is_absolute());
}
