//! The `pick` request on the simulated cell, a scripted session: objects dropped fresh are
//! picked to a named placement and to a free point, an object that is not there and a
//! placement that is taken are refused with their reasons, a grasp the simulated gripper is
//! told to miss is retried with the next grasp, an object that slips out mid-transfer is
//! reported dropped, and a stop mid-transfer ends the pick with the gripper still holding.
//! No motion touches the table or another object (the simulator's audit), every pick is in
//! the recording, and the daemon keeps serving throughout.

use std::time::{Duration, Instant};

use crate::common::test_cell;
use physcell::daemon::DaemonOptions;
use physcell::ipc::ServiceNames;
use physcell::ipc::control::{Command, Reply};
use physcell::ipc::services::ControlClient;
use physcell::objects::ObjectLibrary;
use physcell::record::Recording;
use serde_json::{Value, json};

const CALL: Duration = Duration::from_secs(240);

fn call(client: &ControlClient, command: Command) -> Reply {
    client.call(&command, CALL).unwrap()
}

fn pick(client: &ControlClient, request: Value) -> Reply {
    call(
        client,
        Command::Pick {
            request: request.to_string(),
        },
    )
}

/// Asserts the pick answered `reason` (`None`: success) and moved through nothing.
fn expect(reply: &Reply, reason: Option<&str>) {
    let body = &reply.body;
    assert_eq!(reply.ok, reason.is_none(), "{body:#}");
    assert_eq!(body["reason"].as_str(), reason, "{body:#}");
    assert_eq!(body["collisions"], json!([]), "{body:#}");
}

/// Starts `request` on a client of its own and, once the pick's status shows step `step`,
/// sends `interrupt`; the pick's answer.
fn pick_interrupted(names: &ServiceNames, request: Value, step: &str, interrupt: Command) -> Reply {
    let worker = {
        let names = names.clone();
        std::thread::spawn(move || {
            let client = ControlClient::connect_within(&names, Duration::from_secs(30)).unwrap();
            pick(&client, request)
        })
    };
    let client = ControlClient::connect_within(names, Duration::from_secs(30)).unwrap();
    let started = Instant::now();
    loop {
        let status = call(&client, Command::Status).body;
        if status["pick"]["step"] == step {
            break;
        }
        assert!(
            !worker.is_finished() && started.elapsed() < CALL,
            "the pick never reached {step}: {status:#}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let interrupted = call(&client, interrupt);
    assert!(interrupted.ok, "{:#}", interrupted.body);
    worker.join().unwrap()
}

#[test]
fn a_scripted_session_of_picks_answers_each_with_its_reason() {
    let cell = test_cell("pick", Some(5.0));
    let options = DaemonOptions {
        sim_objects: Some(3),
        seed: Some(2),
        // The simulator's masks: the detector is not what this test is about (`bench pick`
        // measures the shipped one).
        detector: Some("sim-mask".into()),
        ..DaemonOptions::new(cell.path.clone())
    };
    let (daemon, client) = crate::common::serve_daemon(&options);
    let names = daemon.shared.names.clone();
    let recording = cell.recordings.join("picks.mcap");
    let started = call(
        &client,
        Command::StartRecording {
            request: Some(recording.display().to_string()),
        },
    );
    assert!(started.ok, "{:#}", started.body);

    let estimate = call(
        &client,
        Command::Estimate {
            view: Some("top".into()),
        },
    )
    .body;
    let objects = estimate["objects"].as_array().unwrap().clone();
    let names_seen: Vec<&str> = objects
        .iter()
        .map(|o| o["name"].as_str().unwrap())
        .collect();
    assert!(objects.len() >= 3, "{estimate:#}");

    // By estimate id and index, to a named placement: placed and seen there again.
    let first = pick(
        &client,
        json!({"estimate": estimate["estimate_id"], "index": 0, "place": "far-left"}),
    );
    expect(&first, None);
    let b = &first.body;
    assert!(b["placement_offset_m"].as_f64().unwrap() <= 0.03, "{b:#}");
    assert!(b["sim_truth_offset_m"].as_f64().unwrap() <= 0.03, "{b:#}");
    assert_eq!(b["estimates"][0]["reused"], true, "{b:#}");
    let phases: Vec<&str> = b["phases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    for (earlier, later) in [
        ("approach", "grasp"),
        ("grasp", "transfer"),
        ("release", "estimate"),
    ] {
        let at = |name| phases.iter().position(|p| *p == name).unwrap_or(usize::MAX);
        assert!(at(earlier) < at(later), "{phases:?}");
    }
    let placed_name = objects[0]["name"].as_str().unwrap();

    // An object of the library that is not in the scene.
    let library = ObjectLibrary::load(
        &physcell::config::load_cell_config(&cell.path)
            .unwrap()
            .objects_dir,
    )
    .unwrap();
    let absent = library
        .objects()
        .iter()
        .find(|o| !names_seen.contains(&o.name.as_str()))
        .unwrap();
    let missing = pick(
        &client,
        json!({"object": absent.name, "place": "far-right"}),
    );
    expect(&missing, Some("not found"));

    // The placement the first pick filled.
    let second_name = objects[1]["name"].as_str().unwrap();
    assert_ne!(second_name, placed_name, "the seed drops distinct objects");
    let occupied = pick(&client, json!({"object": second_name, "place": "far-left"}));
    expect(&occupied, Some("placement occupied"));

    // A grasp emptied on purpose is retried once with the next grasp; to a free point.
    let slip = call(
        &client,
        Command::SimSlip {
            when: "next-grasp".into(),
        },
    );
    assert!(slip.ok, "{:#}", slip.body);
    let retried = pick(&client, json!({"object": second_name, "at": [-0.02, 0.22]}));
    expect(&retried, None);
    assert_eq!(retried.body["grasps_executed"], 2, "{:#}", retried.body);

    // The object falls out of the gripper while carried.
    let third_name = objects[2]["name"].as_str().unwrap();
    let dropped = pick_interrupted(
        &names,
        json!({"object": third_name, "place": "far-right"}),
        "transfer",
        Command::SimSlip { when: "now".into() },
    );
    expect(&dropped, Some("dropped"));

    // A stop mid-transfer: the arm stops, the gripper keeps holding.
    let stopped = pick_interrupted(
        &names,
        json!({"object": placed_name, "place": "far-centre"}),
        "transfer",
        Command::Stop,
    );
    expect(&stopped, Some("stopped"));
    let status = call(&client, Command::Status).body;
    assert_eq!(status["gripper"]["holding"], true, "{status:#}");
    assert!(status["pick"].is_null(), "{status:#}");

    // Malformed requests are refused before anything moves; the daemon keeps serving.
    let bad = pick(&client, json!({"object": placed_name}));
    assert!(!bad.ok && bad.body["reason"].is_null(), "{:#}", bad.body);
    assert!(
        bad.body["error"].as_str().unwrap().contains("place or at"),
        "{:#}",
        bad.body
    );
    let off = pick(&client, json!({"object": placed_name, "at": [2.0, 0.0]}));
    assert!(
        off.body["error"]
            .as_str()
            .unwrap()
            .contains("off the surface"),
        "{:#}",
        off.body
    );

    let finished = call(&client, Command::StopRecording);
    assert!(finished.ok, "{:#}", finished.body);
    let recorded = Recording::open(&recording).unwrap().picks().unwrap();
    let reasons: Vec<Value> = recorded.iter().map(|p| p["reason"].clone()).collect();
    assert_eq!(
        reasons,
        [
            Value::Null,
            json!("not found"),
            json!("placement occupied"),
            Value::Null,
            json!("dropped"),
            json!("stopped")
        ]
    );
    drop(client);
    daemon.stop().unwrap();
}
