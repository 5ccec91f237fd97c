//! The live view as a Foxglove viewer sees it: `examples/foxglove_viewer.py` (the PyPI
//! `websockets` package, the protobuf schemas the server advertises) connects to a running
//! daemon beside a viewer that subscribes to the images and never reads, and decodes colour,
//! depth in millimetres (REP 118), the URDF's TF tree, the robot description, the status and
//! the estimated objects as scene entities — while the camera keeps its rate.

use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::{python_with, repo, serve_daemon, test_cell};
use physcell::daemon::DaemonOptions;
use physcell::ipc::control::Command as Request;
use physcell::ipc::services::ControlClient;
use serde_json::Value;

#[test]
fn a_foxglove_viewer_decodes_images_transforms_and_objects_beside_a_stalled_one() {
    let Some(python) = python_with("websockets, google.protobuf, PIL") else {
        return;
    };
    let cell = test_cell("live", Some(10.0));
    let options = DaemonOptions {
        sim_objects: Some(2),
        seed: Some(3),
        detector: Some("sim-mask".into()),
        ..DaemonOptions::new(cell.path.clone())
    };
    let (daemon, client) = serve_daemon(&options);
    let status = |client: &ControlClient| {
        client
            .call(&Request::Status, Duration::from_secs(30))
            .unwrap()
            .body
    };
    let port = status(&client)["live_view"]["port"].as_u64().unwrap();
    assert_ne!(port, 0);
    let frames_before = status(&client)["camera"]["frames"].as_u64().unwrap();

    let viewer = Command::new(&python)
        .arg(repo().join("examples/foxglove_viewer.py"))
        .args(["--url", &format!("ws://127.0.0.1:{port}")])
        .args(["--seconds", "60", "--stalled", "1", "--until-scene"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Once the viewer is in, an estimate: its objects reach the scene.
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while status(&client)["live_view"]["viewers"].as_u64() < Some(2) {
        assert!(std::time::Instant::now() < deadline, "no viewer connected");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_secs(2));
    let estimate = client
        .call(
            &Request::Estimate {
                view: Some("top".into()),
            },
            Duration::from_secs(120),
        )
        .unwrap();
    assert!(estimate.ok, "{:#}", estimate.body);
    assert!(
        !estimate.body["objects"].as_array().unwrap().is_empty(),
        "{:#}",
        estimate.body
    );
    let out = viewer.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();

    let rgb = &report["/camera/wrist/rgb"];
    assert_eq!(rgb["encoding"], "rgb8", "{report:#}");
    assert_eq!(rgb["width"], 640);
    assert!(rgb["messages"].as_u64().unwrap() >= 10, "{report:#}");
    assert!(rgb["first_after_s"].as_f64().unwrap() < 5.0, "{report:#}");
    // Depth in millimetres: what the daemon's own frames hold, scaled from their units.
    let depth = &report["/camera/wrist/depth"];
    assert_eq!(depth["encoding"], "16UC1");
    let centre_mm = depth["centre_mm"].as_f64().unwrap();
    let (frame, _) = daemon
        .shared
        .frame_at_least(0, Duration::from_secs(10))
        .unwrap();
    let k = frame.intrinsics;
    let raw = frame.depth[(k.height as usize / 2) * k.width as usize + k.width as usize / 2];
    let truth_mm = f64::from(raw) * k.depth_scale;
    assert!(
        (centre_mm - truth_mm).abs() < 15.0 && truth_mm > 200.0,
        "viewer {centre_mm} mm, frame {truth_mm} mm"
    );
    // The compressed pair for remote viewers: JPEG colour, millimetre PNG depth.
    let jpeg = &report["/camera/wrist/rgb/compressed"];
    assert_eq!(
        (&jpeg["format"], &jpeg["width"]),
        (&"jpeg".into(), &640.into()),
        "{report:#}"
    );
    assert!(jpeg["bytes"].as_u64().unwrap() < 200_000, "{report:#}");
    let png = &report["/camera/wrist/depth/compressed"];
    assert_eq!(
        (&png["format"], &png["height"]),
        (&"png".into(), &480.into()),
        "{report:#}"
    );
    let png_mm = png["centre_mm"].as_f64().unwrap();
    assert!(
        (png_mm - truth_mm).abs() < 15.0,
        "compressed depth {png_mm} mm, frame {truth_mm} mm"
    );
    // The URDF's tree: world → base, each joint, flange → the calibrated camera, and the
    // estimated objects under the camera.
    let edges: Vec<(String, String)> = report["/tf"]["edges"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (e[0].as_str().unwrap().into(), e[1].as_str().unwrap().into()))
        .collect();
    for (parent, child) in [
        ("world", "base_link"),
        ("base_link", "shoulder_link"),
        ("wrist_3_link", "flange"),
        ("flange", "camera_wrist"),
    ] {
        assert!(
            edges.contains(&(parent.into(), child.into())),
            "{parent} → {child} missing: {edges:?}"
        );
    }
    assert!(
        edges
            .iter()
            .any(|(p, c)| p == "camera_wrist" && c.starts_with("object_")),
        "{edges:?}"
    );
    assert!(
        report["/robot_description"]["urdf_bytes"].as_u64().unwrap() > 1000,
        "{report:#}"
    );
    assert!(report["/physcell/status"]["frames"].as_u64().is_some());
    let scene = &report["/scene"];
    assert!(
        !scene["entities"].as_array().unwrap().is_empty() && scene["triangles"].as_u64() > Some(0),
        "{report:#}"
    );

    // The camera kept going beside the stalled viewer.
    let after = status(&client);
    let frames = after["camera"]["frames"].as_u64().unwrap();
    assert!(frames > frames_before + 20, "{frames_before} → {frames}");
    assert!(
        after["camera"]["frame_rate_hz"].as_f64().unwrap() > 8.0,
        "{after:#}"
    );
}
