//! `physcell bench cell-estimates`: the daemon's own estimates judged against the simulator's
//! truth, the way a client sees them. Each world is a daemon started on the cell with its own
//! drop seed; the client asks for an estimate from every view of the cell in turn. Per
//! estimate, each true object's visible fraction from that frame's camera is rendered from the
//! truth; a confident estimate (what the daemon publishes as `ok`) within [`FOUND_WITHIN_M`] of
//! a true instance of the same object finds it (one estimate per instance, nearest first), and
//! a confident estimate that finds nothing is a false object. Reported: the objects at least
//! [`VISIBLE_ENOUGH`] visible that were found, the false objects per 20 estimates, and the
//! found objects' pose errors — the figures of the detector issue's daemon target. The
//! estimates are also replayed at a sweep of detector thresholds (`by_detection_threshold`:
//! what a model calibrated at each would have published), to choose a calibration on a
//! validation run; each estimate keeps its render agreement (`placed_score`,
//! `placed_false_scores`) for the same choice of the daemon's render threshold.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use nalgebra::Isometry3;
use serde_json::{Value, json};

use physcell::assembly::open_backend;
use physcell::camera::RgbdFrame;
use physcell::daemon::perception::CONFIDENT_SCORE;
use physcell::daemon::{Daemon, DaemonOptions, Shared};
use physcell::geometry::Mesh;
use physcell::ipc::ControlClient;
use physcell::ipc::control::Command;
use physcell::perception::stage_times::{mean, percentile};
use physcell::pose::shape_symmetry::{ShapeSymmetries, error_up_to, shape_symmetries};
use physcell::record::ObjectPoseRecord;
use physcell::render::{Instance, Renderer};

/// What `bench cell-estimates` runs.
#[derive(Debug, clap::Args)]
pub struct CellEstimatesBenchArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// Worlds to drop (each estimated from every view).
    #[arg(long, default_value_t = 4)]
    worlds: usize,
    /// Objects dropped per world (default: the cell's `[daemon] sim_objects`).
    #[arg(long)]
    objects: Option<usize>,
    /// Drop seed of the first world; the next ones count up from it.
    #[arg(long, default_value_t = 300)]
    seed: u64,
    /// The detector (overrides the cell's `[daemon] detector`: `onnx:PATH`, `sim-mask`).
    #[arg(long)]
    detector: Option<String>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// A confident estimate this close to a true instance of its object (m) finds it.
pub const FOUND_WITHIN_M: f64 = 0.05;
/// The objects the found rate counts: at least this fraction of them visible.
pub const VISIBLE_ENOUGH: f64 = 0.3;
/// Detector thresholds the report replays the estimates at (`by_detection_threshold`).
const SWEPT_THRESHOLDS: [f64; 9] = [0.0, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9];

pub fn cell_estimates(args: &CellEstimatesBenchArgs) -> anyhow::Result<i32> {
    let bar = super::progress::worlds_bar(args.worlds);
    let mut estimates = Vec::new();
    let mut detector = Value::Null;
    for w in 0..args.worlds {
        let seed = args.seed + w as u64;
        let (world, used) = world(args, seed, &bar)?;
        detector = used;
        estimates.extend(world);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let report = summary(args, detector, estimates);
    if args.json {
        println!("{report}");
    } else {
        println!(
            "{} estimates over {} worlds: {:.1} % of the objects ≥ {:.0} % visible found; {} \
             false objects published as confident ({:.2} per 20 estimates); found: rotation \
             p50 {:.1}°, translation p50 {:.1} mm",
            report["estimates"],
            args.worlds,
            100.0 * report["found_rate"].as_f64().unwrap_or(0.0),
            100.0 * VISIBLE_ENOUGH,
            report["false_objects"],
            report["false_per_20_estimates"]
                .as_f64()
                .unwrap_or(f64::NAN),
            report["rotation_deg"]["p50"].as_f64().unwrap_or(f64::NAN),
            report["translation_mm"]["p50"].as_f64().unwrap_or(f64::NAN),
        );
    }
    Ok(0)
}

/// Drops world `seed` and estimates it from every view: one judged estimate per view, and
/// the detector the daemon used.
fn world(
    args: &CellEstimatesBenchArgs,
    seed: u64,
    bar: &indicatif::ProgressBar,
) -> anyhow::Result<(Vec<Value>, Value)> {
    let options = DaemonOptions {
        detector: args.detector.clone(),
        sim_objects: args.objects,
        seed: Some(seed),
        ..DaemonOptions::new(args.cell.clone())
    };
    let daemon = Daemon::start(&options, open_backend)?.serve_in_background()?;
    let shared = daemon.shared.clone();
    let client = ControlClient::connect_within(&shared.names, Duration::from_secs(60))?;
    let mut judged = Vec::new();
    let mut renderer = Renderer::new();
    let mut symmetries = BTreeMap::new();
    for view in &shared.cell.views {
        bar.set_message(format!("world {seed}, view {}", view.name));
        let reply = client.call(
            &Command::Estimate {
                view: Some(view.name.clone()),
            },
            Duration::from_secs(600),
        )?;
        anyhow::ensure!(
            reply.ok,
            "estimate from {}: {}",
            view.name,
            reply.body["error"]
        );
        let id = reply.body["estimate_id"].as_u64().unwrap_or_default();
        let kept = shared.estimates.lock().expect("estimates lock").find(id);
        let kept = kept.ok_or_else(|| anyhow::anyhow!("estimate {id} is no longer kept"))?;
        let mut one = judge(
            &shared,
            &kept.record.objects,
            &kept.frame,
            &mut renderer,
            &mut symmetries,
        )?;
        one["world_seed"] = json!(seed);
        one["view"] = json!(view.name);
        one["seconds"] = reply.body["seconds"].clone();
        judged.push(one);
    }
    let status = client.call(&Command::Status, Duration::from_secs(60))?;
    drop(client);
    daemon.stop()?;
    Ok((judged, status.body["detector"].clone()))
}

/// One true object as the estimate's camera saw it.
struct Seen {
    object_id: u32,
    pose: Isometry3<f64>,
    visible: f64,
}

/// The truth's objects with their visible fraction from `frame`'s camera, and the estimate's
/// confident objects matched to them (each object's shape symmetries computed once, kept in
/// `symmetries`).
fn judge(
    shared: &Shared,
    objects: &[ObjectPoseRecord],
    frame: &RgbdFrame,
    renderer: &mut Renderer,
    symmetries: &mut BTreeMap<u32, ShapeSymmetries>,
) -> anyhow::Result<Value> {
    let truth = shared
        .backend
        .truth
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("the cell has no simulator truth to judge against"))?;
    let scene = truth.scene();
    let seen = visibility(shared, &scene.objects, frame, renderer)?;
    let confident: Vec<&ObjectPoseRecord> = objects.iter().filter(|o| o.confident).collect();
    let (estimate_used, truth_found) = pair(&confident, &seen);
    // The same over every estimate the render agreement alone would publish, with each
    // one's detection score: what any detector threshold would have published, to choose
    // one on a validation run (a threshold only removes objects from this set).
    let placed: Vec<&ObjectPoseRecord> = objects
        .iter()
        .filter(|o| o.score >= CONFIDENT_SCORE)
        .collect();
    let (placed_used, placed_found) = pair(&placed, &seen);
    let mut truths = Vec::new();
    for (t, (s, found)) in seen.iter().zip(&truth_found).enumerate() {
        let mut entry =
            json!({"object_id": s.object_id, "visible": s.visible, "found": found.is_some()});
        entry["placed_detection_score"] = json!(placed_found[t].map(|e| placed[e].detection_score));
        entry["placed_score"] = json!(placed_found[t].map(|e| placed[e].score));
        if let Some(e) = found
            && let Some(mesh) = shared.meshes.get(&s.object_id)
        {
            let symmetries = symmetries
                .entry(s.object_id)
                .or_insert_with(|| shape_symmetries(mesh, 0.002));
            let (rot, trans) = error_up_to(&confident[*e].world.to_isometry(), &s.pose, symmetries);
            entry["rotation_deg"] = json!(rot.to_degrees());
            entry["translation_mm"] = json!(trans * 1000.0);
        }
        truths.push(entry);
    }
    let false_objects: Vec<Value> = confident
        .iter()
        .zip(&estimate_used)
        .filter(|(_, used)| !**used)
        .map(|(o, _)| json!({"name": o.name, "score": o.score, "detection_score": o.detection_score}))
        .collect();
    let placed_false: Vec<f64> = placed
        .iter()
        .zip(&placed_used)
        .filter(|(_, used)| !**used)
        .map(|(o, _)| o.detection_score)
        .collect();
    let placed_false_render: Vec<f64> = placed
        .iter()
        .zip(&placed_used)
        .filter(|(_, used)| !**used)
        .map(|(o, _)| o.score)
        .collect();
    Ok(json!({
        "published": objects.len(),
        "confident": confident.len(),
        "false_objects": false_objects,
        "truth": truths,
        "placed_false_detection_scores": placed_false,
        "placed_false_scores": placed_false_render,
    }))
}

/// `estimates` matched to `seen` (same object, within [`FOUND_WITHIN_M`]), nearest pairs
/// first, each true instance and each estimate used once: whether each estimate found an
/// instance, and the estimate that found each instance.
fn pair(estimates: &[&ObjectPoseRecord], seen: &[Seen]) -> (Vec<bool>, Vec<Option<usize>>) {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (e, o) in estimates.iter().enumerate() {
        let at = o.world.to_isometry();
        for (t, s) in seen.iter().enumerate() {
            let d = (at.translation.vector - s.pose.translation.vector).norm();
            if s.object_id == o.object_id && d <= FOUND_WITHIN_M {
                pairs.push((d, e, t));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut used, mut found) = (vec![false; estimates.len()], vec![None; seen.len()]);
    for (_, e, t) in pairs {
        if !used[e] && found[t].is_none() {
            used[e] = true;
            found[t] = Some(e);
        }
    }
    (used, found)
}

/// Each true object's visible fraction from `frame`'s camera: its pixels rendered with every
/// object over its pixels rendered alone (the supports are left out: from above they hide
/// nothing resting on them).
fn visibility(
    shared: &Shared,
    objects: &[physcell::backend::TrueObject],
    frame: &RgbdFrame,
    renderer: &mut Renderer,
) -> anyhow::Result<Vec<Seen>> {
    let to_camera = frame.camera_pose.inverse();
    let mesh = |id: u32| -> anyhow::Result<&Mesh> {
        shared
            .meshes
            .get(&id)
            .map(|m| m.as_ref())
            .ok_or_else(|| anyhow::anyhow!("object {id} has no mesh"))
    };
    let mut all = Vec::new();
    for (k, o) in objects.iter().enumerate() {
        all.push(Instance::new(
            mesh(o.object_id.0)?,
            to_camera * o.pose,
            k as u16 + 1,
        ));
    }
    renderer.render_depth(&frame.intrinsics, &all, None)?;
    let mut visible: BTreeMap<u16, usize> = BTreeMap::new();
    for &id in renderer.ids() {
        *visible.entry(id).or_default() += 1;
    }
    let mut seen = Vec::new();
    for (k, o) in objects.iter().enumerate() {
        let alone = [all[k]];
        renderer.render_depth(&frame.intrinsics, &alone, None)?;
        let pixels = renderer.ids().iter().filter(|&&id| id != 0).count();
        let shown = visible.get(&(k as u16 + 1)).copied().unwrap_or(0);
        seen.push(Seen {
            object_id: o.object_id.0,
            pose: o.pose,
            visible: if pixels == 0 {
                0.0
            } else {
                shown as f64 / pixels as f64
            },
        });
    }
    Ok(seen)
}

/// The report over every judged estimate.
fn summary(args: &CellEstimatesBenchArgs, detector: Value, estimates: Vec<Value>) -> Value {
    let truths: Vec<&Value> = estimates
        .iter()
        .flat_map(|e| e["truth"].as_array().into_iter().flatten())
        .collect();
    let counted: Vec<&&Value> = truths
        .iter()
        .filter(|t| t["visible"].as_f64().unwrap_or(0.0) >= VISIBLE_ENOUGH)
        .collect();
    let found = counted.iter().filter(|t| t["found"] == true).count();
    let false_objects: usize = estimates
        .iter()
        .map(|e| e["false_objects"].as_array().map_or(0, Vec::len))
        .sum();
    let numbers =
        |key: &str| -> Vec<f64> { truths.iter().filter_map(|t| t[key].as_f64()).collect() };
    let spread =
        |v: &[f64]| json!({"p50": percentile(v, 0.5), "p95": percentile(v, 0.95), "mean": mean(v)});
    let mut per_view: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for e in &estimates {
        let entry = per_view
            .entry(e["view"].as_str().unwrap_or_default().to_owned())
            .or_default();
        for t in e["truth"].as_array().into_iter().flatten() {
            if t["visible"].as_f64().unwrap_or(0.0) >= VISIBLE_ENOUGH {
                entry.1 += 1;
                entry.0 += usize::from(t["found"] == true);
            }
        }
    }
    let n = estimates.len();
    // What each detector threshold would have published (see `judge`).
    let placed_false: Vec<f64> = estimates
        .iter()
        .flat_map(|e| {
            e["placed_false_detection_scores"]
                .as_array()
                .into_iter()
                .flatten()
        })
        .filter_map(Value::as_f64)
        .collect();
    let by_threshold: Vec<Value> = SWEPT_THRESHOLDS
        .iter()
        .map(|&t| {
            let found = counted
                .iter()
                .filter(|x| x["placed_detection_score"].as_f64().is_some_and(|s| s >= t))
                .count();
            let false_objects = placed_false.iter().filter(|&&s| s >= t).count();
            json!({
                "threshold": t,
                "found_rate": if counted.is_empty() { 0.0 } else { found as f64 / counted.len() as f64 },
                "false_per_20_estimates": if n == 0 { 0.0 } else { 20.0 * false_objects as f64 / n as f64 },
            })
        })
        .collect();
    json!({
        "by_detection_threshold": by_threshold,
        "cell": args.cell, "detector": detector, "worlds": args.worlds, "first_seed": args.seed,
        "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "estimates": n,
        "visible_enough": VISIBLE_ENOUGH, "found_within_m": FOUND_WITHIN_M,
        "objects_counted": counted.len(), "found": found,
        "found_rate": if counted.is_empty() { 0.0 } else { found as f64 / counted.len() as f64 },
        "false_objects": false_objects,
        "false_per_20_estimates": if n == 0 { 0.0 } else { 20.0 * false_objects as f64 / n as f64 },
        "found_by_view": per_view.iter().map(|(v, (f, c))| (v.clone(), json!({"found": f, "of": c}))).collect::<BTreeMap<_, _>>(),
        "rotation_deg": spread(&numbers("rotation_deg")),
        "translation_mm": spread(&numbers("translation_mm")),
        "estimate_s": spread(&estimates.iter().filter_map(|e| e["seconds"].as_f64()).collect::<Vec<_>>()),
        "per_estimate": estimates,
    })
}
