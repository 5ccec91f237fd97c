//! `physcell demo`: the main job on a cell, as far as it is built: move the simulated arm
//! through the cell's camera views and report where the camera is at each, then drop objects
//! on the surface, take the top view's RGB-D frame and find each visible object's pose
//! hypotheses (Alg. 2). The cell's shipped segmenter (`detector/segmenter.onnx` beside the
//! cell file) runs on the same frame and is compared with the rendered truth; the pose
//! hypotheses still start from the simulator's visible masks, so that they test the pose
//! stage alone. Last, it starts the cell daemon (in this process, as `physcelld` would run
//! it), records the session, estimates the objects' poses from the top view through the
//! daemon's control service, and prints where the recording is.

use physcell::assembly::open_backend;
use physcell::sim::SimCell;
use std::path::Path;
use std::time::Duration;

use serde_json::json;

use physcell::cell::Cell;
use physcell::daemon::{Daemon, DaemonOptions};
use physcell::dataset::labels::Listed;
use physcell::dataset::render_scene::{ImageRenderer, ImageSpec};
use physcell::detect::Detection;
use physcell::geometry::{pose_error, quat_wxyz};
use physcell::ipc::ControlClient;
use physcell::ipc::control::Command;
use physcell::objects::{ObjectId, ObjectLibrary};
use physcell::physics::ConvexCache;
use physcell::physics::ObjectSet;
use physcell::pose::cluster::ClusterOptions;
use physcell::pose::hypotheses::{PoseModel, object_hypotheses};
use physcell::pose::segment::{SegmentOptions, extract_segment};
use physcell::pose::shape_symmetry::{error_up_to, shape_symmetries};
use physcell::pose::super4pcs::Super4pcsOptions;
use physcell::pose::surface::surface_plane;
use physcell::robot::{Arm, Gripper};
use physcell::sim::drop::sim_scene;
use physcell::sim::scene::WorldLighting;

pub fn run(cell_path: &Path, recordings: Option<&Path>, json_out: bool) -> anyhow::Result<i32> {
    let cell = Cell::load(cell_path)?;
    for w in &cell.urdf.warnings {
        tracing::warn!("{w}");
    }
    let arm = cell.spawn_sim_arm()?;
    let gripper = cell.sim_gripper();
    gripper.open()?;
    let mut planner = cell.planner();
    let mut views = Vec::new();
    if !json_out {
        println!(
            "cell {:?}: {} viewpoints, robot {:?}",
            cell.config.name,
            cell.views.len(),
            cell.robot.name
        );
    }
    for view in cell.views.iter().chain(std::iter::once(&home_view(&cell))) {
        let here = arm.state().positions().to_vec();
        let trajectory = cell.plan_move(&mut planner, &here, &view.joints)?;
        let duration = trajectory.duration();
        arm.execute(trajectory)?;
        let state = arm.wait_until_at_rest(Duration::from_secs_f64(duration * 2.0 + 2.0))?;
        let camera = cell.camera_pose(state.positions());
        let (dp, dr) = pose_error(&camera, &view.camera_pose);
        let t = camera.translation.vector;
        if !json_out {
            println!(
                "  {:<6} {:.2} s  camera xyz = [{:.4}, {:.4}, {:.4}] m  quat wxyz = {:.4?}  (off target {:.1e} m, {:.1e} rad)",
                view.name,
                duration,
                t.x,
                t.y,
                t.z,
                quat_wxyz(&camera),
                dp,
                dr
            );
        }
        views.push(json!({"view": view.name, "duration_s": duration, "camera_xyz": [t.x, t.y, t.z], "camera_wxyz": quat_wxyz(&camera), "position_error_m": dp, "rotation_error_rad": dr, "joints": state.positions()}));
    }
    let stats = arm.loop_stats();
    drop(arm);
    let (objects, detections) = perceive(&cell, cell_path)?;
    let daemon = run_daemon(cell_path, recordings)?;
    if json_out {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"cell": cell.config.name, "views": views, "control_loop": stats, "objects": objects, "detections": detections, "daemon": daemon})
            )?
        );
    } else {
        println!(
            "control loop: {} ticks at {:.0} Hz, period jitter p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
            stats.ticks,
            cell.config.motion.control_rate_hz,
            stats.jitter_p50_us,
            stats.jitter_p99_us,
            stats.jitter_max_us
        );
        if detections.is_null() {
            println!("no built-in detector next to the cell file ({BUILTIN_DETECTOR})");
        } else {
            println!(
                "detector {} ({}, {:.0} ms): {} of {} visible objects found (box IoU ≥ 0.5)",
                detections["model"].as_str().unwrap_or("?"),
                detections["backend"].as_str().unwrap_or("?"),
                detections["ms"].as_f64().unwrap_or(f64::NAN),
                detections["found"],
                detections["visible_objects"]
            );
            for d in detections["objects"].as_array().into_iter().flatten() {
                println!(
                    "  {:<32} score {:.2}, IoU {:.2}",
                    d["name"].as_str().unwrap_or("?"),
                    d["score"].as_f64().unwrap_or(f64::NAN),
                    d["iou"].as_f64().unwrap_or(f64::NAN)
                );
            }
        }
        println!(
            "pose hypotheses in the {:?} view (visible masks as detections):",
            cell.views[0].name
        );
        for o in &objects {
            println!(
                "  {:<32} {:>3} hypotheses, best {:5.1}° {:5.1} mm, nearest in set {:5.1}° {:5.1} mm",
                o["name"].as_str().unwrap_or("?"),
                o["hypotheses"],
                o["best_rotation_deg"].as_f64().unwrap_or(f64::NAN),
                o["best_translation_mm"].as_f64().unwrap_or(f64::NAN),
                o["set_rotation_deg"].as_f64().unwrap_or(f64::NAN),
                o["set_translation_mm"].as_f64().unwrap_or(f64::NAN),
            );
        }
        print_daemon(&daemon);
    }
    Ok(0)
}

/// Starts the cell daemon, records while it estimates the objects' poses from the top view
/// (through its control service, as any client would), and stops it.
fn run_daemon(cell_path: &Path, recordings: Option<&Path>) -> anyhow::Result<serde_json::Value> {
    let options = DaemonOptions {
        recordings: recordings.map(Path::to_path_buf),
        ..DaemonOptions::new(cell_path.to_path_buf())
    };
    let daemon = Daemon::start(&options, open_backend)?.serve_in_background()?;
    let client = ControlClient::connect_within(&daemon.shared.names, Duration::from_secs(60))?;
    let timeout = Duration::from_secs(300);
    let call = |command: Command| -> anyhow::Result<serde_json::Value> {
        let reply = client.call(&command, timeout)?;
        anyhow::ensure!(reply.ok, "{command:?}: {}", reply.body["error"]);
        Ok(reply.body)
    };
    let view = daemon.shared.cell.views[0].name.clone();
    call(Command::StartRecording { path: None })?;
    let estimate = call(Command::Estimate { view: Some(view) })?;
    let recording = call(Command::StopRecording)?;
    let status = call(Command::Status)?;
    let services = json!({
        "control": daemon.shared.names.control(),
        "poses": daemon.shared.names.poses(),
        "joint_states": daemon.shared.names.joint_states(),
        "rgbd": daemon.shared.names.rgbd(&daemon.shared.camera_id)?,
    });
    daemon.stop()?;
    Ok(
        json!({"estimate": estimate, "recording": recording, "services": services,
              "frame_rate_hz": status["camera"]["frame_rate_hz"],
              "control_loop": status["arm"]["control_loop"]}),
    )
}

fn print_daemon(d: &serde_json::Value) {
    let e = &d["estimate"];
    println!(
        "daemon (services {}/…): estimate {} from the {} view on frame {}, {:.2} s, detector + scene search:",
        d["services"]["control"]
            .as_str()
            .unwrap_or("?")
            .trim_end_matches("/control"),
        e["estimate_id"],
        e["moved"]["view"].as_str().unwrap_or("?"),
        e["frame_id"],
        e["seconds"].as_f64().unwrap_or(f64::NAN)
    );
    for line in super::client::estimate_lines(e) {
        println!("  {line}");
    }
    let r = &d["recording"];
    println!(
        "recording: {} ({} frames at {:.1} Hz, {} dropped, {:.0} MB) — open it in Foxglove, or `physcell replay` it",
        r["path"].as_str().unwrap_or("?"),
        r["stats"]["frames"],
        d["frame_rate_hz"].as_f64().unwrap_or(f64::NAN),
        r["dropped_frames"],
        r["bytes"].as_f64().unwrap_or(0.0) / 1e6
    );
}

/// Drops four library objects, renders the first viewpoint with the cell's camera domain, and
/// runs Alg. 2 on each well-visible object (≥ 50 % and 1500 px) resting on the surface;
/// errors are up to the shape's symmetries.
fn perceive(
    cell: &Cell,
    cell_path: &Path,
) -> anyhow::Result<(Vec<serde_json::Value>, serde_json::Value)> {
    let library = ObjectLibrary::load(&cell.config.objects_dir)?;
    let set = ObjectSet::new(&library, &ConvexCache::default_location())?;
    let supports = cell.supports();
    let placements = cell.drop_objects(&set, 4, 0)?;
    let lighting = WorldLighting::constant(&cell.config.surface_pose);
    let world = sim_scene(&set, &placements, &supports, lighting.clone());
    let view = &cell.views[0];
    let image = ImageRenderer::new().render(
        &world,
        &view.camera_pose,
        &ImageSpec {
            camera: &cell.config.camera,
            domain: &cell.camera_domain,
            lighting: &lighting,
            albedo_gains: &[],
            sensor_seed: 0,
            listed: Listed::Seen,
        },
    )?;
    let frame = image.to_frame(&cell.config.camera, 0);
    let options = SegmentOptions {
        surface: Some(surface_plane(&view.camera_pose, &cell.config.surface_pose)),
        ..SegmentOptions::default()
    };
    // Objects that rolled off the resting area lie below its plane: not this cell's job.
    let on_surface = |instance: u16| placements[usize::from(instance) - 1].resting;
    let detections = run_builtin_detector(cell_path, &frame, &image.labels.instances, &library)?;
    let mut out = Vec::new();
    for label in image.labels.instances.iter().filter(|l| {
        l.info.visib_fract >= 0.5 && l.info.px_count_visib >= 1500 && on_surface(l.instance)
    }) {
        let Some(object) = library.get(ObjectId(label.obj_id)) else {
            continue;
        };
        let mask = label.mask_visib.iter().map(|&m| m > 0).collect();
        let segment = extract_segment(&frame, &Detection::Mask(mask), &options)?;
        // A fixed amount of work instead of the matcher's wall-clock budget: the demo gives
        // the same output on every machine.
        let matcher = Super4pcsOptions {
            time_budget: None,
            max_bases: Some(400),
            max_candidates: 2000,
            ..Super4pcsOptions::for_object_diameter(object.diameter)
        };
        let model = PoseModel::from_object(object, Some(matcher))?;
        let h = object_hypotheses(&model, &segment.cloud, &ClusterOptions::default())?;
        let shape = shape_symmetries(&object.mesh, 0.002);
        let error = |p: &nalgebra::Isometry3<f64>| error_up_to(p, &label.pose, &shape);
        let best = h.hypotheses.first().map(|x| error(&x.pose));
        let nearest = h
            .hypotheses
            .iter()
            .map(|x| error(&x.pose))
            .min_by(|a, b| (a.0 + 5.0 * a.1).total_cmp(&(b.0 + 5.0 * b.1)));
        let deg = |e: Option<(f64, f64)>| e.map(|e| e.0.to_degrees());
        let mm = |e: Option<(f64, f64)>| e.map(|e| e.1 * 1000.0);
        out.push(json!({
            "name": object.name,
            "obj_id": label.obj_id,
            "visib_fract": label.info.visib_fract,
            "segment_points": segment.cloud.len(),
            "visible_pixels": label.info.px_count_visib,
            "candidates": h.candidates.len(),
            "hypotheses": h.hypotheses.len(),
            "best_rotation_deg": deg(best),
            "best_translation_mm": mm(best),
            "set_rotation_deg": deg(nearest),
            "set_translation_mm": mm(nearest),
        }));
    }
    Ok((out, detections))
}

/// The built-in detector, relative to the cell file's folder.
const BUILTIN_DETECTOR: &str = "detector/segmenter.onnx";

/// Runs the cell's shipped segmenter on the frame and compares each object it finds with
/// the rendered truth (box IoU of the visible part); `null` when the cell ships none.
fn run_builtin_detector(
    cell_path: &Path,
    frame: &physcell::camera::RgbdFrame,
    truth: &[physcell::dataset::labels::InstanceLabel],
    library: &ObjectLibrary,
) -> anyhow::Result<serde_json::Value> {
    use physcell::detect::{Detector, DetectorInput, most_likely_per_object};
    use physcell::eval::average_precision::iou;

    let path = cell_path
        .parent()
        .unwrap_or(Path::new("."))
        .join(BUILTIN_DETECTOR);
    if !path.exists() {
        return Ok(serde_json::Value::Null);
    }
    let detector = physcell::detect::onnx::OnnxDetector::load(&path)?;
    let started = std::time::Instant::now();
    let found = detector.detect(&DetectorInput {
        frame,
        ground_truth: None,
    })?;
    let ms = started.elapsed().as_secs_f64() * 1000.0;
    let visible: Vec<_> = truth
        .iter()
        .filter(|l| l.info.px_count_visib >= 500)
        .collect();
    let known: Vec<ObjectId> = visible.iter().map(|l| ObjectId(l.obj_id)).collect();
    let objects: Vec<serde_json::Value> = most_likely_per_object(&found, &known)
        .iter()
        .map(|d| {
            let overlap = visible
                .iter()
                .filter(|l| l.obj_id == d.object_id.0)
                .map(|l| iou(d.bbox.map(i64::from), l.info.bbox_visib))
                .fold(0.0, f64::max);
            let name = library.get(d.object_id).map_or("?", |o| o.name.as_str());
            json!({"name": name, "obj_id": d.object_id.0, "score": d.score, "box": d.bbox, "iou": overlap})
        })
        .collect();
    Ok(json!({
        "model": path.display().to_string(),
        "backend": detector.backend(),
        "ms": ms,
        "visible_objects": visible.len(),
        "found": objects.iter().filter(|o| o["iou"].as_f64().unwrap_or(0.0) >= 0.5).count(),
        "objects": objects,
    }))
}

fn home_view(cell: &Cell) -> physcell::cell::SolvedView {
    physcell::cell::SolvedView {
        name: "home".into(),
        camera_pose: cell.camera_pose(&cell.home),
        joints: cell.home.clone(),
    }
}
