//! MCAP recordings: what is written reads back through the `mcap` crate with Foxglove's
//! schemas, a file cut short reads up to its last chunk, other files are refused, and a writer
//! that falls behind counts what it drops.

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};
use physcell::camera::RgbdFrame;
use physcell::config::{CameraIntrinsics, Distortion};
use physcell::daemon::recording::{ActiveRecording, RecordItem};
use physcell::record::writer::RecordStats;
use physcell::record::{
    DetectionRecord, EstimateRecord, ImageStorage, JointStatesRecord, ObjectPoseRecord, PoseRecord,
    Profile, RecordError, Recorder, RecorderOptions, Recording, SessionInfo,
};

pub(crate) fn session() -> SessionInfo {
    SessionInfo {
        estimate_budget_s: Some(1.5),
        physcell_version: "test".into(),
        cell: "test-cell".into(),
        cell_file: "sim/cell.toml".into(),
        detector: "sim-mask".into(),
        method: "mcts".into(),
        budget_expansions: 250,
        seed: 3,
        cameras: vec!["wrist".into()],
        start_unix_ns: 1_700_000_000_000_000_000,
    }
}

/// Frame `k`: noise-like content (so chunks do not compress away) and a pose of its own.
fn frame(k: u64) -> RgbdFrame {
    let (w, h) = (64u32, 48u32);
    let n = (w * h) as usize;
    let mut x = k.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    RgbdFrame {
        frame_id: k,
        timestamp_ns: k * 33_333_333,
        intrinsics: CameraIntrinsics {
            width: w,
            height: h,
            fx: 60.0,
            fy: 61.0,
            cx: 31.5,
            cy: 23.5,
            depth_scale: 0.1,
            distortion: Distortion {
                coefficients: [0.01, -0.02, 0.0, 0.0, 0.003],
            },
        },
        camera_pose: Isometry3::new(
            Vector3::new(0.5, 0.0, 0.4 + k as f64 * 1e-3),
            Vector3::new(3.0, 0.1 * k as f64, 0.0),
        ),
        rgb: (0..n * 3).map(|_| next() as u8).collect(),
        depth: (0..n).map(|_| next() as u16).collect(),
    }
}

pub(crate) fn estimate(frame_id: u64) -> EstimateRecord {
    let pose = Isometry3::new(Vector3::new(0.6, 0.1, 0.02), Vector3::new(0.0, 0.0, 0.7));
    EstimateRecord {
        dropped: Vec::new(),
        stages: [("detect".to_owned(), 0.05), ("hypotheses".to_owned(), 0.3)].into(),
        budget_cuts: physcell::record::BudgetCutsRecord {
            matching: 2,
            search: true,
        },
        estimate_id: 1,
        camera: "wrist".into(),
        frame_id,
        seconds: 0.5,
        detections: vec![DetectionRecord {
            object_id: 3,
            score: 0.9,
            bbox: [10, 12, 20, 15],
        }],
        objects: vec![ObjectPoseRecord {
            object_id: 3,
            name: "box".into(),
            instance: 0,
            score: 0.8,
            detection_score: 0.9,
            confident: true,
            world: PoseRecord::from(&pose),
            camera: PoseRecord::from(&pose),
        }],
    }
}

/// Frame `k` of a camera facing a tilted plane: smooth colour, depth [`plane_depth`] (what
/// PNG and JPEG are for), and one pixel without a return.
fn plane_frame(k: u64) -> RgbdFrame {
    let mut f = frame(k);
    let w = f.intrinsics.width as usize;
    f.rgb = (0..f.rgb.len())
        .map(|i| {
            let (x, y) = ((i / 3) % w, (i / 3) / w);
            [x * 4, y * 5, (x + y + k as usize) * 2][i % 3] as u8
        })
        .collect();
    f.depth = (0..f.depth.len())
        .map(|p| plane_depth(p % w, p / w))
        .collect();
    f
}

/// The plane's depth at pixel `(x, y)` in the camera's units (0.1 mm); none at (0, 0).
fn plane_depth(x: usize, y: usize) -> u16 {
    if (x, y) == (0, 0) {
        0
    } else {
        (6000 + 37 * x + 11 * y) as u16
    }
}

/// Writes `frames` frames with joint states between them and one estimate of frame 2.
pub(crate) fn write(path: &std::path::Path, frames: u64, options: &RecorderOptions) -> RecordStats {
    write_frames(path, frames, options, frame)
}

/// [`write`] with frames of `make`.
fn write_frames(
    path: &std::path::Path,
    frames: u64,
    options: &RecorderOptions,
    make: fn(u64) -> RgbdFrame,
) -> RecordStats {
    let mut r = Recorder::create(path, &session(), options).unwrap();
    let t0 = session().start_unix_ns;
    r.robot_description(t0, "<robot name=\"r\"/>").unwrap();
    for k in 0..frames {
        let t = t0 + k * 33_333_333;
        r.frame("wrist", t, &make(k)).unwrap();
        let joints = JointStatesRecord {
            names: vec!["j1".into(), "j2".into()],
            positions: vec![0.1 * k as f64, -0.2],
            velocities: vec![0.0, 0.0],
            gripper_width: 0.08,
        };
        r.joint_states(
            t + 1,
            &joints,
            &[("world".into(), "base".into(), Isometry3::identity())],
        )
        .unwrap();
        if k == 2 {
            r.estimate(t + 2, &estimate(2), |_| None).unwrap();
        }
    }
    r.finish().unwrap()
}

#[test]
fn a_recording_reads_back_through_the_mcap_crate_with_foxglove_schemas() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    let stats = write(&path, 5, &RecorderOptions::default());
    assert_eq!(
        (stats.frames, stats.estimates, stats.joint_states),
        (5, 1, 5)
    );

    // Straight through the mcap crate, as any other tool would read it.
    let data = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&data)
        .unwrap()
        .expect("a finished file has a summary");
    assert!(!summary.chunk_indexes.is_empty(), "messages are chunked");
    let mut schemas: BTreeMap<String, (String, String)> = BTreeMap::new();
    for m in mcap::MessageStream::new(&data).unwrap() {
        let m = m.unwrap();
        let s = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        schemas.insert(
            m.channel.topic.clone(),
            (s.name.clone(), m.channel.message_encoding.clone()),
        );
    }
    let expect = [
        ("/camera/wrist/rgb", "foxglove.RawImage", "protobuf"),
        ("/camera/wrist/depth", "foxglove.RawImage", "protobuf"),
        (
            "/camera/wrist/calibration",
            "foxglove.CameraCalibration",
            "protobuf",
        ),
        (
            "/camera/wrist/detections",
            "foxglove.ImageAnnotations",
            "protobuf",
        ),
        ("/tf", "foxglove.FrameTransforms", "protobuf"),
        ("/scene", "foxglove.SceneUpdate", "protobuf"),
        ("/poses", "physcell.PoseEstimates", "json"),
        ("/joint_states", "physcell.JointStates", "json"),
        ("/physcell/session", "physcell.Session", "json"),
        ("/robot_description", "std_msgs/msg/String", "json"),
    ];
    for (topic, schema, encoding) in expect {
        assert_eq!(
            schemas.get(topic),
            Some(&(schema.to_string(), encoding.to_string())),
            "{topic}"
        );
    }

    // And through the reader: the frames and the estimate are what was written.
    let recording = Recording::open(&path).unwrap();
    assert_eq!(recording.session, session());
    assert!(recording.truncated().is_none());
    let frames = recording.frames("wrist", None).unwrap();
    assert_eq!(frames.len(), 5);
    for (k, f) in frames.iter().enumerate() {
        let original = frame(k as u64);
        assert_eq!(f.frame.rgb, original.rgb);
        assert_eq!(f.frame.depth, original.depth);
        assert_eq!(f.frame.intrinsics, original.intrinsics);
        let dp = (f.frame.camera_pose.translation.vector - original.camera_pose.translation.vector)
            .norm();
        assert!(
            dp < 1e-12
                && f.frame
                    .camera_pose
                    .rotation
                    .angle_to(&original.camera_pose.rotation)
                    < 1e-9
        );
    }
    assert_eq!(recording.estimates().unwrap(), vec![estimate(2)]);
}

#[test]
fn a_recording_cut_by_a_crash_reads_up_to_its_last_chunk() {
    let dir = tempfile::tempdir().unwrap();
    for profile in [Profile::Physcell, Profile::Ros2] {
        let path = dir.path().join(format!("cut-{}.mcap", profile.name()));
        // Small chunks: about one frame each.
        let options = RecorderOptions {
            chunk_bytes: 16 << 10,
            profile,
            ..RecorderOptions::default()
        };
        write(&path, 12, &options);
        let full = std::fs::read(&path).unwrap();
        let cut = dir
            .path()
            .join(format!("cut-short-{}.mcap", profile.name()));
        std::fs::write(&cut, &full[..full.len() * 6 / 10]).unwrap();
        let recording = Recording::open(&cut).unwrap();
        assert!(recording.truncated().is_some(), "the cut is reported");
        let frames = recording.frames("wrist", None).unwrap();
        assert!(
            (3..12).contains(&frames.len()),
            "{}: {} frames survive the cut",
            profile.name(),
            frames.len()
        );
        for (k, f) in frames.iter().enumerate() {
            assert_eq!(f.frame.frame_id, k as u64);
            assert_eq!(f.frame.depth, frame(k as u64).depth, "frame {k} intact");
        }
    }
}

#[test]
fn files_that_are_not_physcell_recordings_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    for (profile, why) in [("ros1", "\"ros1\""), ("ros2", "no messages")] {
        let other = dir.path().join(format!("other-{profile}.mcap"));
        let mut w = mcap::WriteOptions::new()
            .profile(profile)
            .create(std::io::BufWriter::new(
                std::fs::File::create(&other).unwrap(),
            ))
            .unwrap();
        w.finish().unwrap();
        drop(w);
        let err = Recording::open(&other).err().expect("refused");
        assert!(matches!(err, RecordError::NotPhyscell { .. }), "{err}");
        assert!(err.to_string().contains(why), "{err}");
    }

    let png = dir.path().join("image.mcap");
    std::fs::write(&png, b"\x89PNG\r\n\x1a\n not an mcap").unwrap();
    let err = Recording::open(&png).err().expect("refused");
    assert!(err.to_string().contains("MCAP magic"), "{err}");

    let missing = dir.path().join("missing.mcap");
    assert!(matches!(
        Recording::open(&missing),
        Err(RecordError::Io { .. })
    ));
}

/// A writer that falls behind drops what does not fit in its queue and counts it: every frame
/// offered is either in the file or counted as dropped, and the file reads back whole.
#[test]
fn a_recording_that_falls_behind_counts_every_frame_it_drops() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("behind.mcap");
    let recording = ActiveRecording::start_with_queue(
        &path,
        &session(),
        Default::default(),
        "",
        &Default::default(),
        1,
    )
    .unwrap();
    let offered = 300;
    let t0 = session().start_unix_ns;
    let frames: Vec<Arc<RgbdFrame>> = (0..offered).map(|k| Arc::new(frame(k))).collect();
    // Offered in a few microseconds, far faster than one frame is compressed and written.
    for (k, f) in (0..).zip(frames) {
        recording.offer(RecordItem::Frame(t0 + k * 33_333_333, f));
    }
    let summary = recording.stop().unwrap();
    assert!(summary.dropped_frames > 0, "nothing dropped: {summary:?}");
    assert!(summary.stats.frames > 0, "nothing written: {summary:?}");
    assert_eq!(summary.stats.frames + summary.dropped_frames, offered);
    let read = Recording::open(&path).unwrap();
    assert!(read.truncated().is_none());
    assert_eq!(
        read.frames("wrist", None).unwrap().len() as u64,
        summary.stats.frames
    );
}

/// Each profile with each image storage reads back the frames it recorded (exactly where
/// it is lossless: raw images, PNG colour; depth within half a millimetre where it is PNG)
/// and the estimate exactly.
#[test]
fn every_profile_and_image_storage_reads_back_what_it_recorded() {
    let dir = tempfile::tempdir().unwrap();
    for profile in [Profile::Physcell, Profile::Ros2] {
        for images in [ImageStorage::Raw, ImageStorage::Png, ImageStorage::Jpeg] {
            let case = format!("{} {}", profile.name(), images.name());
            let path = dir
                .path()
                .join(format!("{}-{}.mcap", profile.name(), images.name()));
            let options = RecorderOptions {
                profile,
                images,
                ..RecorderOptions::default()
            };
            write_frames(&path, 4, &options, plane_frame);
            let recording = Recording::open(&path).unwrap();
            assert_eq!(recording.profile, profile);
            assert_eq!(recording.session, session());
            let topics = recording.topic_counts();
            let compressed = images != ImageStorage::Raw;
            assert_eq!(
                topics.contains_key("/camera/wrist/depth/compressed"),
                compressed,
                "{case}: {topics:?}"
            );
            assert_eq!(
                topics.contains_key("/camera/wrist/rgb"),
                !compressed,
                "{case}"
            );
            let frames = recording.frames("wrist", None).unwrap();
            assert_eq!(frames.len(), 4, "{case}");
            for (k, f) in frames.iter().enumerate() {
                let original = plane_frame(k as u64);
                assert_eq!(f.frame.intrinsics, original.intrinsics, "{case}");
                assert_eq!(f.frame.frame_id, k as u64);
                if images == ImageStorage::Jpeg {
                    let error: u64 = (f.frame.rgb.iter().zip(&original.rgb))
                        .map(|(a, b)| u64::from(a.abs_diff(*b)))
                        .sum();
                    let mean = error as f64 / original.rgb.len() as f64;
                    assert!(mean < 3.0, "{case}: JPEG colour off by {mean} on average");
                } else {
                    assert_eq!(f.frame.rgb, original.rgb, "{case}");
                }
                if compressed {
                    for (got, want) in f.frame.depth.iter().zip(&original.depth) {
                        assert!(got.abs_diff(*want) <= 5, "{case}: depth {got} vs {want}");
                        assert_eq!(*got == 0, *want == 0, "{case}: no return stays none");
                    }
                } else {
                    assert_eq!(f.frame.depth, original.depth, "{case}");
                }
            }
            assert_eq!(recording.estimates().unwrap(), vec![estimate(2)], "{case}");
        }
    }
}

/// A `ros2` recording opens in two independent ROS 2 bag readers (rosbags and the PyPI
/// mcap reader with its ROS 2 decoder): every message deserialises, the schemas of ROS 2
/// Humble's types match Humble's own definitions, and the depth reads as the plane's
/// millimetres.
#[test]
fn a_ros2_recording_is_read_by_rosbags_and_the_mcap_ros2_reader() {
    let Some(python) = crate::common::python_with("rosbags, mcap_ros2, PIL, numpy") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for images in [ImageStorage::Raw, ImageStorage::Png] {
        let path = dir.path().join(format!("ros2-{}.mcap", images.name()));
        let options = RecorderOptions {
            profile: Profile::Ros2,
            images,
            ..RecorderOptions::default()
        };
        write_frames(&path, 3, &options, plane_frame);
        let script = crate::common::repo().join("tests/ipc/read_ros2_recording.py");
        let out = std::process::Command::new(&python)
            .arg(&script)
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let ours: serde_json::Value =
            serde_json::to_value(Recording::open(&path).unwrap().topic_counts()).unwrap();
        assert_eq!(
            report["rosbags"]["counts"], ours,
            "rosbags read every message"
        );
        assert_eq!(
            report["mcap_ros2"]["counts"], ours,
            "mcap read every message"
        );
        assert_eq!(report["mcap_ros2"]["profile"], "ros2");
        for humble_type in [
            "sensor_msgs/msg/CameraInfo",
            "sensor_msgs/msg/JointState",
            "tf2_msgs/msg/TFMessage",
            "geometry_msgs/msg/PoseArray",
            "std_msgs/msg/String",
            if images == ImageStorage::Raw {
                "sensor_msgs/msg/Image"
            } else {
                "sensor_msgs/msg/CompressedImage"
            },
        ] {
            assert!(
                report["humble_checked"]
                    .as_array()
                    .unwrap()
                    .contains(&humble_type.into()),
                "{humble_type} not checked against Humble: {}",
                report["humble_checked"]
            );
        }
        assert_eq!(report["session_cell"], "test-cell");
        for child in ["camera_wrist", "base", "object_3_0"] {
            assert!(
                report["tf_children"]
                    .as_array()
                    .unwrap()
                    .contains(&child.into()),
                "{child} not on /tf: {}",
                report["tf_children"]
            );
        }
        assert_eq!(
            report["objects"],
            serde_json::json!([["box", 0.8, "object_3_0"]])
        );
        let depth = &report["depth"];
        assert_eq!(depth["frame_id"], "camera_wrist");
        let (encoding, tolerance) = match images {
            ImageStorage::Raw => ("32FC1", 1e-4),
            _ => ("png:I;16", 0.5),
        };
        assert_eq!(depth["encoding"], encoding);
        let mm: Vec<f64> = serde_json::from_value(depth["mm"].clone()).unwrap();
        assert_eq!(mm.len(), 64 * 48);
        for (p, got) in mm.iter().enumerate() {
            let want = f64::from(plane_depth(p % 64, p / 64)) * 0.1;
            assert!(
                (got - want).abs() <= tolerance,
                "{encoding}: pixel {p} reads {got} mm, the plane is at {want} mm"
            );
        }
    }
}
