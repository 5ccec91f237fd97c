//! `physcelld` as a user runs it: clients estimate, record and read poses and frames over
//! shared memory (from Rust and, where the PyPI packages are installed, from Python), bad
//! requests get errors while the daemon keeps serving, recordings replay to the same poses
//! and read in the PyPI `mcap` reader, a second daemon on the cell is refused, and a daemon
//! killed with SIGKILL restarts at once.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::common::{repo, test_cell};
use serde_json::Value;

/// A copy of the built-in cell under a name of its own (services and lock are per name), with
/// its recordings in a temporary folder.
/// A running daemon whose log is collected as it is written.
struct Daemon {
    child: Child,
    log: Arc<Mutex<String>>,
}

impl Daemon {
    fn start(cell: &Path) -> Daemon {
        let mut daemon = Daemon::spawn(cell);
        let started = Instant::now();
        while !daemon.log().contains("ready: serving requests") {
            if let Some(status) = daemon.child.try_wait().unwrap() {
                panic!(
                    "daemon exited with {status} before ready:\n{}",
                    daemon.log()
                );
            }
            assert!(
                started.elapsed() < Duration::from_secs(180),
                "daemon not ready after 180 s:\n{}",
                daemon.log()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        daemon
    }

    fn spawn(cell: &Path) -> Daemon {
        let mut child = Command::new(env!("CARGO_BIN_EXE_physcelld"))
            .args(["--config", cell.to_str().unwrap()])
            .current_dir(repo())
            .env("RUST_LOG", "info,ort=warn")
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let log = Arc::new(Mutex::new(String::new()));
        let sink = log.clone();
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let mut s = sink.lock().unwrap();
                s.push_str(&line);
                s.push('\n');
            }
        });
        Daemon { child, log }
    }

    fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    fn signal(&self, signal: i32) {
        // SAFETY: plain libc call on a child we own.
        unsafe { libc::kill(self.child.id() as i32, signal) };
    }

    /// Waits for the exit (at most `timeout`).
    fn wait(&mut self, timeout: Duration) -> std::process::ExitStatus {
        let started = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            assert!(
                started.elapsed() < timeout,
                "daemon still running:\n{}",
                self.log()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Runs `program` with `args` from the repository root and waits for it.
fn run(program: &str, args: &[&str]) -> std::process::Output {
    Command::new(program)
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap()
}

/// `physcell client --cell CELL --json ARGS…`: exit code, parsed stdout (or Null), stderr.
fn client(cell: &Path, args: &[&str]) -> (i32, Value, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_physcell"))
        .args(["client", "--cell", cell.to_str().unwrap(), "--json"])
        .args(args)
        .current_dir(repo())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    (
        out.status.code().unwrap_or(-1),
        serde_json::from_str(&stdout).unwrap_or(Value::Null),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn poses_of(v: &Value) -> Vec<Value> {
    v["poses"].as_array().cloned().unwrap_or_default()
}

#[test]
fn the_daemon_serves_clients_records_replays_and_restarts() {
    let cell = test_cell("daemon", Some(10.0));
    let mut daemon = Daemon::start(&cell.path);

    // Health.
    let (code, status, err) = client(&cell.path, &["status"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(status["cell"], cell.name.as_str());
    assert_eq!(status["arm"]["status"], "idle");
    assert!(
        status["arm"]["control_loop"]["ticks"].as_u64().unwrap() > 0,
        "{status}"
    );
    assert!(status["uptime_s"].as_f64().unwrap() > 0.0);

    // Bad requests get errors; the daemon keeps serving.
    let (code, _, err) = client(&cell.path, &["move", "nowhere"]);
    assert_eq!(code, 1);
    assert!(err.contains("no view \"nowhere\""), "{err}");
    let (code, _, err) = client(&cell.path, &["record", "stop"]);
    assert_eq!(code, 1);
    assert!(err.contains("nothing is being recorded"), "{err}");

    // Record an estimate from the top view.
    let recording = cell.recordings.join("session.mcap");
    let (code, started, err) = client(
        &cell.path,
        &["record", "start", "--out", recording.to_str().unwrap()],
    );
    assert_eq!(code, 0, "{err}");
    assert_eq!(started["path"], recording.display().to_string());
    let (code, estimate, err) = client(&cell.path, &["estimate", "--view", "top"]);
    assert_eq!(code, 0, "{err}");
    let objects = estimate["objects"].as_array().unwrap();
    assert_eq!(estimate["moved"]["view"], "top");
    // The main job (the shipped detector and the scene search): every object found
    // confidently is near its truth, and at least one of the 4 dropped is (how many depends on
    // the frame the request gets).
    let found = crate::common::confident_estimates_near_truth(objects, 1);
    eprintln!("daemon estimate from the top view: {found} of 4 objects found near their truth");
    // Every detection is an object or dropped with its reason.
    let dropped = estimate["dropped"].as_array().unwrap();
    assert_eq!(
        estimate["detections"].as_u64().unwrap() as usize,
        objects.len() + dropped.len(),
        "{estimate}"
    );
    assert!(
        dropped.iter().all(|d| d["reason"].is_string()),
        "{estimate}"
    );

    // The pose service holds that estimate, as the reply gave it.
    let (code, poses, err) = client(&cell.path, &["poses"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(poses["estimate_id"], estimate["estimate_id"]);
    let published = poses_of(&poses);
    assert_eq!(published.len(), objects.len());
    for (p, o) in published.iter().zip(objects) {
        assert_eq!(p["world"]["translation"], o["translation"]);
        assert_eq!(p["world"]["rotation_xyzw"], o["rotation_xyzw"]);
    }
    // Frames flow, with depth.
    let (code, _, err) = client(&cell.path, &["frames", "--count", "2"]);
    assert_eq!(code, 0, "{err}");
    // A subscriber process killed while it holds frames does not stall the camera.
    let mut reader = Command::new(env!("CARGO_BIN_EXE_physcell"))
        .args([
            "client",
            "--cell",
            cell.path.to_str().unwrap(),
            "frames",
            "--count",
            "100000",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    reader.kill().unwrap();
    reader.wait().unwrap();
    let frames_now = || {
        client(&cell.path, &["status"]).1["camera"]["frames"]
            .as_u64()
            .unwrap()
    };
    // Frames keep coming: 15 more (half a second at the camera's rate). The deadline only
    // bounds a stalled camera; the rate is the benchmarks' concern.
    let before = frames_now();
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    let mut after = before;
    while after < before + 15 && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(250));
        after = frames_now();
    }
    assert!(
        after >= before + 15,
        "camera stalled after a subscriber died: {before} → {after} in 60 s"
    );

    let python = crate::common::python_with("iceoryx2, mcap");
    if let Some(python) = &python {
        let out = run(
            python,
            &[
                "examples/pose_client.py",
                "--cell",
                &cell.name,
                "--timeout",
                "30",
            ],
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["poses"]["estimate_id"], poses["estimate_id"]);
        assert_eq!(
            poses_of(&v["poses"]),
            published,
            "Python reads the same poses"
        );
        assert!(
            v["frame"]["valid_depth_pixels"].as_u64().unwrap() > 100_000,
            "{v}"
        );
        assert_eq!(v["frame"]["width"], 640);
        // The control service answers Python too (the same call sends a pick).
        assert_eq!(v["status"]["cell"], cell.name.as_str(), "{v}");
    }

    let (code, summary, err) = client(&cell.path, &["record", "stop"]);
    assert_eq!(code, 0, "{err}");
    let frames = summary["stats"]["frames"].as_u64().unwrap();
    assert!(frames > 0, "{summary}");
    assert_eq!(summary["dropped_frames"], 0, "{summary}");
    assert_eq!(summary["stats"]["estimates"], 1);

    // Replay re-runs perception on the recorded frame and gets the same poses.
    let (code, out, err) =
        crate::common::physcell(&["replay", recording.to_str().unwrap(), "--json"]);
    assert_eq!(code, 0, "{out}{err}");
    let replay: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(replay["reproduced"], 1, "{replay}");

    if let Some(python) = &python {
        let script = r#"
import sys, collections
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    r = make_reader(f)
    assert r.get_header().profile == "physcell"
    counts = collections.Counter()
    for schema, channel, message in r.iter_messages():
        counts[(channel.topic, schema.name)] += 1
print(counts[("/camera/wrist/rgb", "foxglove.RawImage")],
      counts[("/camera/wrist/depth", "foxglove.RawImage")],
      counts[("/poses", "physcell.PoseEstimates")],
      counts[("/scene", "foxglove.SceneUpdate")])
"#;
        let out = run(python, &["-c", script, recording.to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(
            String::from_utf8_lossy(&out.stdout).trim(),
            format!("{frames} {frames} 1 1"),
            "the PyPI mcap reader sees every frame and the estimate"
        );
    }

    // A ROS 2 bag with compressed images, as a client asks for one: two independent ROS 2
    // readers open it, and its depth reads in millimetres as physcell's reader gives it.
    let bag = cell.recordings.join("session-ros2.mcap");
    let args = ["record", "start", "--out", bag.to_str().unwrap()];
    let (code, started, err) = client(
        &cell.path,
        &[&args[..], &["--profile", "ros2", "--images", "png"]].concat(),
    );
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        (&started["profile"], &started["images"]),
        (&"ros2".into(), &"png".into())
    );
    std::thread::sleep(Duration::from_millis(1000));
    let (code, summary, err) = client(&cell.path, &["record", "stop"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        summary["stats"]["frames"].as_u64().unwrap() > 0,
        "{summary}"
    );
    assert_eq!(summary["dropped_frames"], 0, "{summary}");
    let first = physcell::record::Recording::open(&bag)
        .unwrap()
        .frames("wrist", None)
        .unwrap()
        .remove(0)
        .frame;
    if crate::common::python_with("rosbags, mcap_ros2, PIL").is_some() {
        let python = python.as_ref().expect("the same interpreter");
        let out = run(
            python,
            &["tests/ipc/read_ros2_recording.py", bag.to_str().unwrap()],
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let report: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(report["rosbags"]["counts"], report["mcap_ros2"]["counts"]);
        assert_eq!(report["depth"]["topic"], "/camera/wrist/depth/compressed");
        let mm: Vec<f64> = serde_json::from_value(report["depth"]["mm"].clone()).unwrap();
        assert_eq!(mm.len(), first.depth.len());
        for (got, raw) in mm.iter().zip(&first.depth) {
            let want = f64::from(*raw) * first.intrinsics.depth_scale;
            assert!(
                (got - want).abs() <= 0.5,
                "{got} mm read, {want} mm recorded"
            );
        }
    }

    // A second daemon on the same cell is refused, naming the first.
    let second = run(
        env!("CARGO_BIN_EXE_physcelld"),
        &["--config", cell.path.to_str().unwrap()],
    );
    assert_eq!(second.status.code(), Some(2), "every error exits 2");
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(
        err.contains(&format!("already serves cell \"{}\"", cell.name))
            && err.contains(&daemon.child.id().to_string()),
        "{err}"
    );

    // Killed without a chance to clean up, it restarts at once.
    daemon.signal(libc::SIGKILL);
    daemon.wait(Duration::from_secs(10));
    let mut daemon = Daemon::start(&cell.path);
    let (code, status, err) = client(&cell.path, &["status"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(status["last_estimate"], Value::Null, "a fresh daemon");

    // SIGTERM: a clean shutdown, after which no daemon answers.
    daemon.signal(libc::SIGTERM);
    let exit = daemon.wait(Duration::from_secs(30));
    assert!(exit.success(), "{exit:?}\n{}", daemon.log());
    assert!(daemon.log().contains("received SIGTERM, shutting down"));
    let (code, _, err) = client(&cell.path, &["status"]);
    assert_ne!(code, 0);
    assert!(err.contains("no physcelld serves"), "{err}");
}

#[test]
fn a_bad_cell_or_detector_stops_the_daemon_with_a_clear_message() {
    let exe = env!("CARGO_BIN_EXE_physcelld");
    let check = run(exe, &["--config", "sim/cell.toml", "--check"]);
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let missing = run(exe, &["--config", "sim/missing.toml"]);
    assert_eq!(missing.status.code(), Some(2), "every error exits 2");
    assert!(String::from_utf8_lossy(&missing.stderr).contains("sim/missing.toml"));

    let cell = test_cell("baddetector", None);
    let out = run(
        exe,
        &[
            "--config",
            cell.path.to_str().unwrap(),
            "--detector",
            "onnx:/nonexistent.onnx",
        ],
    );
    assert_eq!(out.status.code(), Some(2), "every error exits 2");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent.onnx"), "{err}");
}
