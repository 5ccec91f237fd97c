//! Self-learning sessions: `physcell selflearn` labels rounds, rearranges the world between
//! them by pick-and-place without collisions and records every round; the daemon's session
//! is stopped mid-way without losing what was labeled, and refuses to move the arm for
//! anyone else meanwhile.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use crate::common::test_cell;
use physcell::assembly::open_backend;
use physcell::daemon::{Daemon, DaemonOptions};
use physcell::ipc::ControlClient;
use physcell::ipc::control::Command;
use physcell::record::reader::Recording;
use serde_json::Value;

#[test]
fn a_session_labels_rearranges_and_records_every_round() {
    let cell = test_cell("session", Some(3.0));
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().to_str().unwrap();
    let (code, stdout, err) = crate::common::physcell(&[
        "selflearn",
        "--cell",
        cell.path.to_str().unwrap(),
        "--rounds",
        "2",
        "--detector",
        "sim-mask",
        "--objects",
        "4",
        "--seed",
        "6",
        "--out",
        dir,
        "--json",
    ]);
    assert_eq!(code, 0, "{err}");
    let summary: Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(summary["ended"], "finished", "{summary}");
    assert_eq!(summary["finished"], 2);
    assert_eq!(summary["collisions"], 0, "{summary}");
    assert!(summary["labels"].as_u64().unwrap() > 0);

    let rounds: Vec<Value> = std::fs::read_to_string(out.path().join("session.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rounds.len(), 2);
    for r in &rounds {
        let grade = &r["grade"];
        assert_eq!(grade["labels"], grade["box_iou_50"], "{r}");
    }
    // The first round ends with an object carried to a placement, and it landed there; the
    // last round does not rearrange.
    let first = &rounds[0]["reconfiguration"];
    let placed: Vec<&Value> = first["attempts"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["outcome"] == "placed")
        .collect();
    assert_eq!(placed.len(), 1, "{first}");
    assert_eq!(rounds[0]["placed_as_planned"], true);
    assert!(rounds[1]["reconfiguration"].is_null());
    // The second round saw the new configuration: the placed object is labeled where it was
    // put, on its placement's spot of the surface, in every image of the round that has it.
    let scene_meta: Value = serde_json::from_str(
        &std::fs::read_to_string(out.path().join("train/000001/scene_meta.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(scene_meta["round"], 1);
    let loaded = physcell::cell::Cell::load(&cell.path).unwrap();
    let spot = loaded
        .config
        .placements
        .iter()
        .find(|p| p.name == placed[0]["placement"].as_str().unwrap())
        .expect("the placement is the cell's");
    let object = placed[0]["object_id"].as_u64().unwrap() as u32;
    let round1 =
        physcell::dataset::reader::SceneReader::open(out.path().join("train/000001")).unwrap();
    let mut seen = 0;
    for image in round1.image_ids().collect::<Vec<_>>() {
        let frame = round1.load_frame(image).unwrap();
        for label in &round1.annotations().gt[&image] {
            if label.obj_id != object {
                continue;
            }
            let on_surface =
                loaded.config.surface_pose.inverse() * frame.camera_pose * label.pose();
            let t = on_surface.translation.vector;
            let off = (t.x - spot.position[0]).hypot(t.y - spot.position[1]);
            assert!(
                off < 0.03,
                "image {image}: object {object} labeled {off:.3} m from {}",
                spot.name
            );
            seen += 1;
        }
    }
    assert!(seen > 0, "round 1 never labeled the placed object {object}");

    for round in 0..2 {
        let path = out.path().join(format!("recordings/round-{round:03}.mcap"));
        let recording = Recording::open(&path).unwrap();
        let frames = recording.frames("wrist", None::<&BTreeSet<u64>>).unwrap();
        assert!(
            frames.len() >= 5,
            "{}: {} frames",
            path.display(),
            frames.len()
        );
    }
    let (code, stdout, err) = crate::common::physcell(&["dataset", "check", dir, "--json"]);
    assert_eq!(code, 0, "{stdout}{err}");
}

/// A control call. A stop is answered once the session has ended at its next step: within
/// a labeling round, the next view or registration; otherwise the end of the pick-and-place
/// under way. The limit leaves room for a loaded 2-core machine.
fn call(client: &ControlClient, command: Command) -> (bool, Value) {
    let reply = client.call(&command, Duration::from_secs(120)).unwrap();
    (reply.ok, reply.body)
}

#[test]
fn a_daemon_session_stops_at_the_next_step_and_keeps_its_labels() {
    let cell = test_cell("session-stop", Some(5.0));
    let out = tempfile::tempdir().unwrap();
    let options = DaemonOptions {
        detector: Some("sim-mask".into()),
        sim_objects: Some(3),
        ..DaemonOptions::new(cell.path.clone())
    };
    let daemon = Daemon::start(&options, open_backend)
        .unwrap()
        .serve_in_background()
        .unwrap();
    let client =
        ControlClient::connect_within(&daemon.shared.names, Duration::from_secs(30)).unwrap();

    let (ok, body) = call(
        &client,
        Command::StartSelfLearning {
            settings: Some(r#"{"rounds": 2, "colour": "blue"}"#.into()),
        },
    );
    assert!(!ok);
    assert!(body["error"].as_str().unwrap().contains("colour"), "{body}");

    let settings = serde_json::json!({"rounds": 20, "out": out.path(), "record": false});
    let (ok, body) = call(
        &client,
        Command::StartSelfLearning {
            settings: Some(settings.to_string()),
        },
    );
    assert!(ok, "{body}");
    // While it runs, the arm is the session's.
    let (ok, body) = call(&client, Command::MoveToView { view: "top".into() });
    assert!(!ok);
    assert!(
        body["error"].as_str().unwrap().contains("self-learning"),
        "{body}"
    );
    let (ok, _) = call(&client, Command::StartSelfLearning { settings: None });
    assert!(!ok, "a second session");

    let started = Instant::now();
    loop {
        let (_, status) = call(&client, Command::Status);
        if status["self_learning"]["finished"].as_u64().unwrap_or(0) >= 1 {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(300), "{status}");
        std::thread::sleep(Duration::from_millis(200));
    }
    let (ok, summary) = call(&client, Command::StopSelfLearning);
    assert!(ok, "{summary}");
    assert_eq!(summary["ended"], "stopped", "{summary}");
    let finished = summary["finished"].as_u64().unwrap();
    assert!((1..20).contains(&finished), "{summary}");
    // Every finished round is on disk, and its journal line.
    let scenes = std::fs::read_dir(out.path().join("train"))
        .unwrap()
        .filter(|e| {
            !e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with('.')
        })
        .count();
    assert_eq!(scenes as u64, finished);
    let lines = std::fs::read_to_string(out.path().join("session.jsonl"))
        .unwrap()
        .lines()
        .count();
    assert_eq!(lines as u64, finished);
    // The arm is free again.
    let (ok, body) = call(&client, Command::MoveToView { view: "top".into() });
    assert!(ok, "{body}");
    daemon.stop().unwrap();
}

/// Retrains after a round, scores the new model beside the one in use, and swaps it in
/// exactly when it beats it by the margin: forced both ways (a margin of -1 swaps in any
/// scored model, one of 1 never swaps), so both branches run whatever the scores are.
#[test]
fn a_session_retrains_scores_and_swaps_only_a_better_model() {
    let cell = test_cell("session-retrain", Some(3.0));
    let work = tempfile::tempdir().unwrap();
    let path = |p: &str| work.path().join(p).to_str().unwrap().to_owned();
    let (synthetic, heldout) = (path("synthetic"), path("heldout"));
    for args in [
        &[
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
            &synthetic,
        ][..],
        &[
            "scenes",
            "generate",
            "--per-category",
            "1",
            "--seed",
            "5",
            "--out",
            &heldout,
        ][..],
    ] {
        let (code, _, err) = crate::common::physcell(args);
        assert_eq!(code, 0, "{args:?}: {err}");
    }
    for (gain, swaps) in [("-1", true), ("1", false)] {
        let out = path(&format!("session{gain}"));
        let (code, stdout, err) = crate::common::physcell(&[
            "selflearn",
            "--cell",
            cell.path.to_str().unwrap(),
            "--rounds",
            "1",
            "--retrain-every",
            "1",
            "--synthetic",
            &synthetic,
            "--heldout",
            &heldout,
            "--epochs",
            "1",
            "--fine-tune",
            "--min-map-gain",
            gain,
            "--no-record",
            "--out",
            &out,
            "--json",
        ]);
        assert_eq!(code, 0, "{err}");
        let summary: Value = serde_json::from_str(stdout.trim()).unwrap();
        let out = std::path::Path::new(&out);
        let round: Value = serde_json::from_str(
            std::fs::read_to_string(out.join("session.jsonl"))
                .unwrap()
                .lines()
                .next()
                .unwrap(),
        )
        .unwrap();
        let retrained = &round["retrained"];
        assert!(retrained.is_object(), "{round}");
        let model = out.join("detectors/round-000.onnx");
        assert!(model.is_file());
        // The evaluation is kept beside the model and says what the round's line says.
        let evaluation: Value =
            serde_json::from_str(&std::fs::read_to_string(model.with_extension("json")).unwrap())
                .unwrap();
        assert_eq!(evaluation["swapped"], retrained["swapped"]);
        assert!(
            retrained["images"][1].as_u64().unwrap() > 0,
            "self-labeled images trained on"
        );
        assert!(retrained["score"]["map50"].is_number(), "{retrained}");
        assert!(retrained["previous"]["map50"].is_number(), "{retrained}");
        // The swap happened (or not) as forced, and the session went on with that detector.
        assert_eq!(retrained["swapped"], swaps, "margin {gain}: {retrained}");
        let in_use = summary["detector"].as_str().unwrap();
        assert_eq!(in_use == model.to_str().unwrap(), swaps, "{summary}");
        // Fine-tuned: it started from the detector the session began with.
        let (_, written) = physcell::onnx::model_file::read_model(&model).unwrap();
        let provenance: Value =
            serde_json::from_str(&written.metadata[physcell::train::KEY_PROVENANCE]).unwrap();
        let started = std::path::Path::new(provenance["init"].as_str().unwrap());
        assert_eq!(
            started.file_name().unwrap(),
            "segmenter.onnx",
            "{provenance}"
        );
        assert_eq!(provenance["learning_rate"], 5e-4, "{provenance}");
    }
}
