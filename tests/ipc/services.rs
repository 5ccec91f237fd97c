//! Shared-memory services in one process: frames cross intact, slow and dead subscribers
//! never stall the publisher, the control service answers and refuses bad requests.

use std::time::Duration;

use iceoryx2::port::update_connections::UpdateConnections;
use physcell::ipc::control::{Command, Reply, kind};
use physcell::ipc::frames::{FramePublisher, FrameSubscriber};
use physcell::ipc::layout::{CONTROL_TEXT_BYTES, ControlRequestV1, TransformV1};
use physcell::ipc::services::{DaemonNode, control_service};
use physcell::ipc::{ControlClient, IpcError, ServiceNames, node};

/// Service names no other test (or daemon) uses.
fn unique_cell(test: &str) -> ServiceNames {
    ServiceNames::new(&format!("test-{test}-{}", std::process::id())).unwrap()
}

#[test]
fn a_frame_crosses_intact_with_its_header() {
    let names = unique_cell("frames");
    let node = node("test-frames").unwrap();
    let service = names.rgbd("cam").unwrap();
    let (w, h) = (7u32, 5u32);
    let publisher = FramePublisher::new(&node, &service, w, h).unwrap();
    let subscriber = FrameSubscriber::new(&node, &service).unwrap();
    let pose = nalgebra::Isometry3::translation(0.1, 0.2, 0.3);
    publisher
        .publish_with(|planes| {
            for (i, v) in planes.rgb.iter_mut().enumerate() {
                *v = (i % 251) as u8;
            }
            for (i, v) in planes.depth.iter_mut().enumerate() {
                *v = 1000 + i as u16;
            }
            planes.header.frame_id = 42;
            planes.header.depth_scale_mm = 0.1;
            planes.header.camera_pose = TransformV1::from(&pose);
            Ok::<_, ()>(())
        })
        .unwrap()
        .unwrap();
    let frame = subscriber.receive().unwrap().expect("the frame arrived");
    let header = *frame.header();
    assert_eq!((header.frame_id, header.width, header.height), (42, w, h));
    assert!(header.publish_unix_ns > 0);
    assert_eq!(header.depth_offset % 8, 0);
    let rgb = frame.rgb().unwrap();
    assert_eq!(rgb.len(), (w * h * 3) as usize);
    assert!(rgb.iter().enumerate().all(|(i, &v)| v == (i % 251) as u8));
    let depth = frame.depth().unwrap();
    assert!(depth.iter().enumerate().all(|(i, &v)| v == 1000 + i as u16));
    let back = header.camera_pose.to_isometry().unwrap();
    assert!((back.translation.vector - pose.translation.vector).norm() < 1e-15);
}

#[test]
fn a_failed_fill_sends_nothing() {
    let names = unique_cell("fail");
    let node = node("test-fail").unwrap();
    let service = names.rgbd("cam").unwrap();
    let publisher = FramePublisher::new(&node, &service, 4, 4).unwrap();
    let subscriber = FrameSubscriber::new(&node, &service).unwrap();
    let result = publisher
        .publish_with(|_| Err::<(), _>("camera unplugged"))
        .unwrap();
    assert_eq!(result, Err("camera unplugged"));
    assert!(subscriber.receive().unwrap().is_none());
}

#[test]
fn slow_and_stuck_subscribers_never_stall_the_publisher() {
    let names = unique_cell("slow");
    let node = node("test-slow").unwrap();
    let service = names.rgbd("cam").unwrap();
    let publisher = FramePublisher::new(&node, &service, 640, 480).unwrap();
    // One subscriber never reads; another holds the most samples it may borrow.
    let idle = FrameSubscriber::new(&node, &service).unwrap();
    let holder = FrameSubscriber::new(&node, &service).unwrap();
    let mut held = Vec::new();
    for i in 0..100u64 {
        publisher
            .publish_with(|planes| {
                planes.header.frame_id = i;
                Ok::<_, ()>(())
            })
            .expect("publishing never fails for a slow subscriber")
            .unwrap();
        if held.len() < 2
            && let Some(f) = holder.receive().unwrap()
        {
            held.push(f);
        }
    }
    // The idle subscriber's queue kept only the newest frames (older ones overwritten).
    let mut ids = Vec::new();
    while let Some(f) = idle.receive().unwrap() {
        ids.push(f.header().frame_id);
    }
    assert_eq!(ids, vec![98, 99]);
    assert_eq!(held.len(), 2);
}

#[test]
fn the_control_service_answers_and_refuses_bad_requests() {
    let names = unique_cell("control");
    let daemon = DaemonNode::new(&names).unwrap();
    let server = daemon.control_server().unwrap();
    // A second server on the same cell is refused by the service itself.
    assert!(daemon.control_server().is_err());
    let serving = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let flag = serving.clone();
    let thread = std::thread::spawn(move || {
        while flag.load(std::sync::atomic::Ordering::Acquire) {
            while let Some(active) = server.receive().unwrap() {
                let request = *active.payload();
                let reply = match Command::decode(&request) {
                    Ok(c) => Reply::ok(serde_json::json!({"echo": format!("{c:?}")})),
                    Err(e) => Reply::error(e),
                };
                active.send_copy(reply.encode(request.kind)).unwrap();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let client = ControlClient::connect(&names).unwrap();
    let reply = client
        .call(
            &Command::MoveToView { view: "top".into() },
            Duration::from_secs(5),
        )
        .unwrap();
    assert!(reply.ok);
    assert_eq!(reply.body["echo"], "MoveToView { view: \"top\" }");

    // A raw request of an unknown kind gets an error answer, not silence or a crash.
    let n = node("test-control-raw").unwrap();
    let factory = control_service(&n, &names, false).unwrap();
    let raw = factory.client_builder().create().unwrap();
    let bad = ControlRequestV1 {
        kind: 999,
        text_len: 0,
        value: f64::NAN,
        text: [0; CONTROL_TEXT_BYTES],
    };
    let pending = raw.send_copy(bad).unwrap();
    let started = std::time::Instant::now();
    let answer = loop {
        if let Some(r) = pending.receive().unwrap() {
            break Reply::decode(r.payload()).unwrap();
        }
        assert!(started.elapsed() < Duration::from_secs(5), "no answer");
        std::thread::sleep(Duration::from_millis(1));
    };
    assert!(!answer.ok);
    assert!(
        answer.body["error"]
            .as_str()
            .unwrap()
            .contains("unknown request kind 999")
    );

    serving.store(false, std::sync::atomic::Ordering::Release);
    thread.join().unwrap();
}

/// The README's list of request kinds is the wire's: a client written from the README sends
/// the numbers the daemon decodes.
#[test]
fn the_readme_lists_the_request_kinds_the_daemon_decodes() {
    let readme = std::fs::read_to_string(crate::common::repo().join("README.md")).unwrap();
    let words: Vec<&str> = readme.split_whitespace().collect();
    let readme = words.join(" ");
    let list = readme
        .split("Kinds: ")
        .nth(1)
        .and_then(|rest| rest.split("`physcell_ControlResponseV1`").next())
        .expect("the README lists the request kinds");
    for (number, name, command) in [
        (kind::STATUS, "status", Command::Status),
        (kind::ESTIMATE, "estimate", Command::Estimate { view: None }),
        (
            kind::MOVE_TO_VIEW,
            "move to view",
            Command::MoveToView { view: "top".into() },
        ),
        (kind::OPEN_GRIPPER, "open gripper", Command::OpenGripper),
        (kind::CLOSE_GRIPPER, "close gripper", Command::CloseGripper),
        (
            kind::START_RECORDING,
            "start recording",
            Command::StartRecording { request: None },
        ),
        (
            kind::STOP_RECORDING,
            "stop recording",
            Command::StopRecording,
        ),
        (
            kind::START_SELF_LEARNING,
            "start self-learning",
            Command::StartSelfLearning { settings: None },
        ),
        (
            kind::STOP_SELF_LEARNING,
            "stop self-learning",
            Command::StopSelfLearning,
        ),
        (
            kind::PICK,
            "pick",
            Command::Pick {
                request: r#"{"object": "cube", "at": [0.1, 0.0]}"#.into(),
            },
        ),
        (kind::STOP, "stop", Command::Stop),
        (
            kind::SIM_SLIP,
            "sim slip",
            Command::SimSlip { when: "now".into() },
        ),
    ] {
        assert!(
            list.contains(&format!("{number} {name}")),
            "the README does not list kind {number} as {name:?}: {list}"
        );
        let request = command.encode().unwrap();
        assert_eq!(request.kind, number, "{command:?}");
        assert_eq!(Command::decode(&request).unwrap(), command);
    }
}

#[test]
fn a_client_without_a_daemon_says_so() {
    let names = unique_cell("nobody");
    match ControlClient::connect(&names) {
        Err(IpcError::NoDaemon { cell, .. }) => assert!(cell.starts_with("test-nobody")),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("connected to nothing"),
    }
}

#[test]
fn bad_names_are_refused() {
    assert!(ServiceNames::new("cell/../x").is_err());
    assert!(ServiceNames::new("").is_err());
    let names = ServiceNames::new("ok-cell").unwrap();
    assert!(names.rgbd("wrist cam").is_err());
    assert_eq!(
        names.rgbd("wrist").unwrap(),
        "physcell/ok-cell/camera/wrist/rgbd"
    );
}

#[test]
fn late_pose_subscribers_get_the_latest_estimate() {
    use physcell::ipc::layout::PoseArrayV1;
    use physcell::ipc::services::pose_service;
    let names = unique_cell("history");
    let daemon = DaemonNode::new(&names).unwrap();
    let publisher = daemon.pose_publisher().unwrap();
    publisher
        .send_copy(PoseArrayV1 {
            estimate_id: 7,
            count: 0,
            ..PoseArrayV1::default()
        })
        .unwrap();
    let n = node("test-history-sub").unwrap();
    let subscriber = pose_service(&n, &names, false)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    publisher.update_connections().unwrap();
    let sample = subscriber.receive().unwrap().expect("history delivered");
    assert_eq!(sample.payload().estimate_id, 7);
}
