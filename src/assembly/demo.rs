//! The demo's scenario, the main job on a simulated cell as far as it is built: move the
//! simulated arm through the cell's camera views and measure where the camera is at each; drop
//! objects on the surface, take the first view's RGB-D frame and find each visible object's pose
//! hypotheses (Alg. 2) from the simulator's visible masks; run the cell's shipped segmenter on
//! the same frame against the rendered truth; then start the cell daemon in this process, record
//! while it estimates the objects from the first view through its control service, and stop it.
//! `physcell demo` prints what this returns.

use std::path::Path;
use std::time::Duration;

use serde_json::{Value, json};

use super::open_backend;
use crate::cell::Cell;
use crate::daemon::{Daemon, DaemonOptions};
use crate::dataset::labels::Listed;
use crate::dataset::render_scene::{ImageRenderer, ImageSpec};
use crate::detect::Detection;
use crate::geometry::{pose_error, quat_wxyz};
use crate::ipc::ControlClient;
use crate::ipc::control::Command;
use crate::objects::{ObjectId, ObjectLibrary};
use crate::physics::{ConvexCache, ObjectSet};
use crate::pose::cluster::ClusterOptions;
use crate::pose::hypotheses::{PoseModel, object_hypotheses};
use crate::pose::segment::{SegmentOptions, extract_segment};
use crate::pose::shape_symmetry::{error_up_to, shape_symmetries};
use crate::pose::super4pcs::Super4pcsOptions;
use crate::pose::surface::surface_plane;
use crate::robot::{Arm, Gripper};
use crate::sim::SimCell;
use crate::sim::drop::sim_scene;
use crate::sim::scene::WorldLighting;

/// A step of the demo that failed, and why.
#[derive(Debug, thiserror::Error)]
#[error("{step}: {reason}")]
pub struct DemoError {
    /// The step (`moving to view "top"`, `the daemon`, …).
    pub step: String,
    /// Why.
    pub reason: String,
}

/// `step` failed because of the error it maps.
fn at<E: std::fmt::Display>(step: impl Into<String>) -> impl FnOnce(E) -> DemoError {
    let step = step.into();
    move |e| DemoError {
        step,
        reason: e.to_string(),
    }
}

/// Runs the demo on the cell at `cell_path` (the daemon's recording goes to `recordings`, or
/// the cell's folder for them) and returns what `physcell demo --json` prints: the views, the
/// control loop, the hypotheses per object, the detector's check and the daemon's estimate.
///
/// # Errors
/// The step that failed and why.
pub fn run_demo(cell_path: &Path, recordings: Option<&Path>) -> Result<Value, DemoError> {
    let cell = Cell::load(cell_path).map_err(at("loading the cell"))?;
    for w in &cell.urdf.warnings {
        tracing::warn!("{w}");
    }
    let arm = cell.spawn_sim_arm().map_err(at("the simulated arm"))?;
    let gripper = cell.sim_gripper();
    gripper.open().map_err(at("the simulated gripper"))?;
    let mut planner = cell.planner();
    let mut views = Vec::new();
    for view in cell.views.iter().chain(std::iter::once(&home_view(&cell))) {
        let moving = || format!("moving to view {:?}", view.name);
        let here = arm.state().positions().to_vec();
        let trajectory = cell
            .plan_move(&mut planner, &here, &view.joints)
            .map_err(at(moving()))?;
        let duration = trajectory.duration();
        arm.execute(trajectory).map_err(at(moving()))?;
        let state = arm
            .wait_until_at_rest(Duration::from_secs_f64(duration * 2.0 + 2.0))
            .map_err(at(moving()))?;
        let camera = cell.camera_pose(state.positions());
        let (dp, dr) = pose_error(&camera, &view.camera_pose);
        let t = camera.translation.vector;
        views.push(json!({"view": view.name, "duration_s": duration, "camera_xyz": [t.x, t.y, t.z], "camera_wxyz": quat_wxyz(&camera), "position_error_m": dp, "rotation_error_rad": dr, "joints": state.positions()}));
    }
    let stats = arm.loop_stats();
    drop(arm);
    let (objects, detections) = perceive(&cell, cell_path)?;
    let daemon = run_daemon(cell_path, recordings).map_err(at("the daemon"))?;
    Ok(
        json!({"cell": cell.config.name, "robot": cell.robot.name, "control_rate_hz": cell.config.motion.control_rate_hz,
              "views": views, "control_loop": stats, "objects": objects, "detections": detections, "daemon": daemon}),
    )
}

/// Starts the cell daemon, records while it estimates the objects' poses from the top view
/// (through its control service, as any client would), and stops it.
fn run_daemon(
    cell_path: &Path,
    recordings: Option<&Path>,
) -> Result<Value, Box<dyn std::error::Error + Send + Sync>> {
    let options = DaemonOptions {
        recordings: recordings.map(Path::to_path_buf),
        ..DaemonOptions::new(cell_path.to_path_buf())
    };
    let daemon = Daemon::start(&options, open_backend)?.serve_in_background()?;
    let client = ControlClient::connect_within(&daemon.shared.names, Duration::from_secs(60))?;
    let timeout = Duration::from_secs(300);
    let call = |command: Command| -> Result<Value, Box<dyn std::error::Error + Send + Sync>> {
        let reply = client.call(&command, timeout)?;
        if !reply.ok {
            return Err(format!("{command:?}: {}", reply.body["error"]).into());
        }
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

/// Drops four library objects, renders the first viewpoint with the cell's camera domain, and
/// runs Alg. 2 on each well-visible object (≥ 50 % and 1500 px) resting on the surface;
/// errors are up to the shape's symmetries.
fn perceive(cell: &Cell, cell_path: &Path) -> Result<(Vec<Value>, Value), DemoError> {
    let step = "the pose hypotheses";
    let library = ObjectLibrary::load(&cell.config.objects_dir).map_err(at(step))?;
    let set = ObjectSet::new(&library, &ConvexCache::default_location()).map_err(at(step))?;
    let supports = cell.supports();
    let placements = cell.drop_objects(&set, 4, 0).map_err(at(step))?;
    let lighting = WorldLighting::constant(&cell.config.surface_pose);
    let world = sim_scene(&set, &placements, &supports, lighting.clone());
    let view = &cell.views[0];
    let image = ImageRenderer::new()
        .render(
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
        )
        .map_err(at(step))?;
    let frame = image.to_frame(&cell.config.camera, 0);
    let options = SegmentOptions {
        surface: Some(surface_plane(&view.camera_pose, &cell.config.surface_pose)),
        ..SegmentOptions::default()
    };
    // Objects that rolled off the resting area lie below its plane: not this cell's job.
    let on_surface = |instance: u16| placements[usize::from(instance) - 1].resting;
    let detections = run_builtin_detector(cell_path, &frame, &image.labels.instances, &library)
        .map_err(at(step))?;
    let mut out = Vec::new();
    for label in image.labels.instances.iter().filter(|l| {
        l.info.visib_fract >= 0.5 && l.info.px_count_visib >= 1500 && on_surface(l.instance)
    }) {
        let Some(object) = library.get(ObjectId(label.obj_id)) else {
            continue;
        };
        let mask = label.mask_visib.iter().map(|&m| m > 0).collect();
        let segment =
            extract_segment(&frame, &Detection::Mask(mask), &options).map_err(at(step))?;
        // A fixed amount of work instead of the matcher's wall-clock budget: the demo gives
        // the same output on every machine.
        let matcher = Super4pcsOptions {
            time_budget: None,
            max_bases: Some(400),
            max_candidates: 2000,
            ..Super4pcsOptions::for_object_diameter(object.diameter)
        };
        let model = PoseModel::from_object(object, Some(matcher)).map_err(at(step))?;
        let h = object_hypotheses(&model, &segment.cloud, &ClusterOptions::default())
            .map_err(at(step))?;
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
pub const BUILTIN_DETECTOR: &str = "detector/segmenter.onnx";

/// Runs the cell's shipped segmenter on the frame and compares each object it finds with
/// the rendered truth (box IoU of the visible part); `null` when the cell ships none.
fn run_builtin_detector(
    cell_path: &Path,
    frame: &crate::camera::RgbdFrame,
    truth: &[crate::dataset::labels::InstanceLabel],
    library: &ObjectLibrary,
) -> Result<Value, DemoError> {
    use crate::detect::{Detector, DetectorInput, most_likely_per_object};
    use crate::eval::average_precision::iou;
    let step = "the built-in detector";

    let path = cell_path
        .parent()
        .unwrap_or(Path::new("."))
        .join(BUILTIN_DETECTOR);
    if !path.exists() {
        return Ok(Value::Null);
    }
    let detector = crate::detect::onnx::OnnxDetector::load(&path).map_err(at(step))?;
    let started = std::time::Instant::now();
    let found = detector
        .detect(&DetectorInput {
            frame,
            ground_truth: None,
        })
        .map_err(at(step))?;
    let ms = started.elapsed().as_secs_f64() * 1000.0;
    let visible: Vec<_> = truth
        .iter()
        .filter(|l| l.info.px_count_visib >= 500)
        .collect();
    let known: Vec<ObjectId> = visible.iter().map(|l| ObjectId(l.obj_id)).collect();
    let objects: Vec<Value> = most_likely_per_object(&found, &known)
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

fn home_view(cell: &Cell) -> crate::cell::SolvedView {
    crate::cell::SolvedView {
        name: "home".into(),
        camera_pose: cell.camera_pose(&cell.home),
        joints: cell.home.clone(),
    }
}
