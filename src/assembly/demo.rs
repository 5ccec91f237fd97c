//! The demo's scenario, the main job on a simulated cell as far as it is built: move the
//! simulated arm through the cell's camera views and measure where the camera is at each; drop
//! objects on the surface, take the first view's RGB-D frame and perceive it with the
//! simulator's visible masks as detections (each object's pose hypotheses, Alg. 2, and the
//! scene search's poses, Alg. 3–5, against the truth); run the cell's shipped segmenter on
//! the same frame against the rendered truth; then start the cell daemon in this process, record
//! while it estimates the objects from the first view through its control service, and stop it.
//! `physcell demo` prints what this returns.

use std::path::Path;
use std::time::Duration;

use nalgebra::Isometry3;
use serde_json::{Value, json};

use super::{JobError, at, open_backend};
use crate::cell::Cell;
use crate::daemon::{Daemon, DaemonOptions};
use crate::dataset::labels::{InstanceLabel, Listed};
use crate::dataset::render_scene::{ImageRenderer, ImageSpec};
use crate::detect::{GroundTruthInstance, OracleDetector, OracleKind};
use crate::geometry::{pose_error, quat_wxyz};
use crate::ipc::ControlClient;
use crate::ipc::control::Command;
use crate::objects::{ObjectId, ObjectLibrary};
use crate::perception::pipeline::Method;
use crate::perception::{Perceiver, Settings};
use crate::pose::shape_symmetry::{error_up_to, shape_symmetries};
use crate::robot::{Arm, Gripper};
use crate::sim::SimCell;
use crate::sim::drop::sim_scene;
use crate::sim::scene::WorldLighting;
use crate::sim::snapshot::DroppedObjects;

/// Runs the demo on the cell at `cell_path` (the daemon's recording goes to `recordings`, or
/// the cell's folder for them) and returns what `physcell demo --json` prints: the views, the
/// control loop, the hypotheses per object, the detector's check and the daemon's estimate.
///
/// # Errors
/// The step that failed and why.
pub fn run_demo(cell_path: &Path, recordings: Option<&Path>) -> Result<Value, JobError> {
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
        let state = arm.follow(trajectory).map_err(at(moving()))?;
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
    call(Command::StartRecording { request: None })?;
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

/// Search expansions per dependency tree of the demo's estimate (the daemon's default).
const DEMO_EXPANSIONS: usize = 250;

/// Drops four library objects, renders the first viewpoint with the cell's camera domain, and
/// perceives it through the deterministic preset with the visible masks of the well-visible
/// objects (≥ 50 % and 1500 px) resting on the surface as detections: per object, the pose
/// hypotheses (Alg. 2) it entered the scene search with and the search's pose (Alg. 3–5), each
/// against the truth up to the shape's symmetries.
fn perceive(cell: &Cell, cell_path: &Path) -> Result<(Vec<Value>, Value), JobError> {
    let step = "the pose hypotheses";
    let DroppedObjects {
        library,
        set,
        placements,
    } = DroppedObjects::new(cell, 4, 0).map_err(at(step))?;
    let supports = cell.supports();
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
    let detections = run_builtin_detector(cell_path, &frame, &image.labels.instances, &library)
        .map_err(at(step))?;
    // Objects that rolled off the resting area lie below its plane: not this cell's job.
    let on_surface = |instance: u16| placements[usize::from(instance) - 1].resting;
    let labels: Vec<&InstanceLabel> = image
        .labels
        .instances
        .iter()
        .filter(|l| {
            l.info.visib_fract >= 0.5 && l.info.px_count_visib >= 1500 && on_surface(l.instance)
        })
        .collect();
    let truth: Vec<GroundTruthInstance> = labels
        .iter()
        .map(|l| GroundTruthInstance {
            object_id: ObjectId(l.obj_id),
            width: frame.intrinsics.width,
            visible: l.mask_visib.iter().map(|&m| m > 0).collect(),
        })
        .collect();
    let oracle = OracleDetector {
        kind: OracleKind::Mask,
        min_visible_pixels: 1,
    };
    let settings = Settings::for_cell(&cell.config, Method::Mcts, DEMO_EXPANSIONS, 0);
    let perceiver =
        Perceiver::new(Box::new(oracle), "gt-mask", &library, settings).map_err(at(step))?;
    let estimate = perceiver
        .perceive(&frame, Some(&truth))
        .map_err(at(step))?
        .estimate;
    let mut out = Vec::new();
    for (i, label) in labels.iter().enumerate() {
        let Some(object) = library.get(ObjectId(label.obj_id)) else {
            continue;
        };
        let shape = shape_symmetries(&object.mesh, 0.002);
        let error = |p: &Isometry3<f64>| error_up_to(p, &label.pose, &shape);
        let hypotheses: Vec<_> = estimate
            .candidates
            .iter()
            .filter(|c| c.detection == i)
            .collect();
        let best = hypotheses
            .iter()
            .max_by(|a, b| a.score.total_cmp(&b.score))
            .map(|h| error(&h.pose));
        let nearest = hypotheses
            .iter()
            .map(|h| error(&h.pose))
            .min_by(|a, b| (a.0 + 5.0 * a.1).total_cmp(&(b.0 + 5.0 * b.1)));
        let searched = estimate.estimates.iter().find(|e| e.detection == i);
        let deg = |e: Option<(f64, f64)>| e.map(|e| e.0.to_degrees());
        let mm = |e: Option<(f64, f64)>| e.map(|e| e.1 * 1000.0);
        let search = searched.map(|e| error(&e.pose));
        out.push(json!({
            "name": object.name,
            "obj_id": label.obj_id,
            "visib_fract": label.info.visib_fract,
            "visible_pixels": label.info.px_count_visib,
            "hypotheses": hypotheses.len(),
            "best_rotation_deg": deg(best),
            "best_translation_mm": mm(best),
            "set_rotation_deg": deg(nearest),
            "set_translation_mm": mm(nearest),
            "search_score": searched.map(|e| e.score),
            "search_rotation_deg": deg(search),
            "search_translation_mm": mm(search),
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
) -> Result<Value, JobError> {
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
