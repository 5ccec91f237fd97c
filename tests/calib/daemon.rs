//! Calibrating a running daemon: the simulated cell of a daemon whose camera sits 20 mm and
//! 3° from its file and whose table is 5 mm and 1° off, the built-in board on its surface
//! (`[sim] calibration_board`). Through `calib` requests the check shows the drift; a
//! hand-eye run stopped mid-way answers `stopped` and writes nothing; a whole run recovers
//! the camera's true mount within the targets; the surface, measured through the new file
//! with the board still on it, the table's; the check then shows the drift gone — and the daemon serves on.

use std::path::Path;
use std::time::{Duration, Instant};

use physcell::daemon::DaemonOptions;
use physcell::ipc::ServiceNames;
use physcell::ipc::control::{Command, Reply};
use physcell::ipc::services::ControlClient;
use serde_json::{Value, json};

use super::miscalibrated_cell;

const CALL: Duration = Duration::from_secs(300);

fn calibrate(client: &ControlClient, request: Value) -> Reply {
    client
        .call(
            &Command::Calibrate {
                request: request.to_string(),
            },
            CALL,
        )
        .unwrap()
}

fn number(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

/// Starts a hand-eye run on a client of its own and stops it once a view is accepted.
fn stopped_run(names: &ServiceNames, out: &Path) -> Reply {
    let worker = {
        let (names, out) = (names.clone(), out.to_path_buf());
        std::thread::spawn(move || {
            let client = ControlClient::connect_within(&names, Duration::from_secs(30)).unwrap();
            calibrate(&client, json!({"run": "hand-eye", "poses": 8, "out": out}))
        })
    };
    let client = ControlClient::connect_within(names, Duration::from_secs(30)).unwrap();
    let started = Instant::now();
    loop {
        let status = client.call(&Command::Status, CALL).unwrap().body;
        if status["calibration"]["views_accepted"].as_u64() >= Some(1) {
            break;
        }
        assert!(
            !worker.is_finished() && started.elapsed() < CALL,
            "the run never accepted a view: {status:#}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(client.call(&Command::Stop, CALL).unwrap().ok);
    worker.join().unwrap()
}

#[test]
fn a_running_daemon_is_calibrated_by_requests_and_a_stopped_run_writes_nothing() {
    let (cell, calibration) = miscalibrated_cell(
        "calib-daemon",
        Some(5.0),
        "hand_eye_mm = 20.0\nhand_eye_deg = 3.0\nsurface_height_mm = 5.0\nsurface_tilt_deg = 1.0\nseed = 11",
    );
    let mut table: toml::Table =
        toml::from_str(&std::fs::read_to_string(&cell.path).unwrap()).unwrap();
    table["sim"]
        .as_table_mut()
        .unwrap()
        .insert("calibration_board".into(), toml::Table::new().into());
    std::fs::write(&cell.path, toml::to_string(&table).unwrap()).unwrap();
    let options = DaemonOptions {
        sim_objects: Some(0),
        seed: Some(5),
        ..DaemonOptions::new(cell.path.clone())
    };
    let (daemon, client) = crate::common::serve_daemon(&options);
    let names = daemon.shared.names.clone();

    let check = |client: &ControlClient| {
        // Three views are enough to see drift (and keep the test short).
        let reply = calibrate(
            client,
            json!({"run": "check", "views": ["top", "left", "right"]}),
        );
        assert!(reply.ok, "{:#}", reply.body);
        number(&reply.body["rms_mm"])
    };
    let drifted = check(&client);
    assert!(drifted > 5.0, "{drifted} mm");

    // Malformed requests are refused with what is wrong, and nothing moves.
    for (request, says) in [
        (json!({"run": "hand-eye", "poses": 2}), "at least 3"),
        (json!({"run": "wobble"}), "unknown variant"),
        (json!({"run": "surface", "out": "surface.toml"}), "absolute"),
        (
            json!({"run": "hand-eye", "out": "/nonexistent/hand_eye.toml"}),
            "folder does not exist",
        ),
        (json!({"run": "check", "views": ["nowhere"]}), "nowhere"),
    ] {
        let reply = calibrate(&client, request.clone());
        assert!(!reply.ok, "{request}: {:#}", reply.body);
        let error = reply.body["error"].as_str().unwrap();
        assert!(error.contains(says), "{request}: {error}");
    }

    let out = calibration.join("hand_eye.toml");
    let before = std::fs::read(&out).unwrap();
    let stopped = stopped_run(&names, &out);
    assert!(!stopped.ok, "{:#}", stopped.body);
    assert_eq!(stopped.body["reason"], "stopped", "{:#}", stopped.body);
    assert!(
        stopped.body["error"]
            .as_str()
            .unwrap()
            .contains("nothing written"),
        "{:#}",
        stopped.body
    );
    assert_eq!(std::fs::read(&out).unwrap(), before);
    assert_eq!(std::fs::read_dir(&calibration).unwrap().count(), 3);

    let hand_eye = calibrate(&client, json!({"run": "hand-eye", "poses": 6, "out": out}));
    assert!(hand_eye.ok, "{:#}", hand_eye.body);
    let body = &hand_eye.body;
    let truth = &body["truth"];
    assert!(
        (number(&truth["before"]["mm"]) - 20.0).abs() < 1e-6,
        "{truth}"
    );
    assert!(number(&truth["after"]["mm"]) <= 1.0, "{truth}");
    assert!(number(&truth["after"]["deg"]) <= 0.1, "{truth}");
    assert_eq!(body["accepted_views"], 6, "{body:#}");
    assert!(
        body["in_use"].as_str().unwrap().contains("restart"),
        "{body:#}"
    );
    let kept = body["previous_kept_as"].as_str().unwrap();
    assert_eq!(std::fs::read(kept).unwrap(), before);
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.contains("physcell client calib hand-eye") && text.contains("view_rms_px"),
        "{text}"
    );

    // The surface run looks through the file just written, not the one the daemon loaded.
    let surface = calibration.join("surface.toml");
    let reply = calibrate(&client, json!({"run": "surface", "out": surface}));
    assert!(reply.ok, "{:#}", reply.body);
    let truth = &reply.body["truth"];
    assert!(
        (number(&truth["before"]["mm"]) - 5.0).abs() < 0.1,
        "{truth}"
    );
    // Within the target, and the board still on the table left out of the fit: counted in,
    // its 3 mm lift the plane by 0.59 mm.
    assert!(number(&truth["after"]["mm"]) <= 0.2, "{truth}");
    assert!(number(&truth["after"]["deg"]) <= 0.1, "{truth}");

    let calibrated = check(&client);
    assert!(calibrated < 1.0, "{calibrated} mm (was {drifted})");
    let status = client.call(&Command::Status, CALL).unwrap().body;
    assert_eq!(status["calibration"], Value::Null, "{status:#}");
    assert_eq!(status["jobs"]["failed"], 6, "{status:#}");
}
