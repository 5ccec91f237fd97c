//! `physcell replay FILE.mcap`: re-runs perception on the frames a recording's estimates
//! were made on, with the recorded detector, method, budget and seed, and compares the poses
//! with the recorded ones.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use nalgebra::Isometry3;
use serde_json::json;

use physcell::camera::RgbdFrame;

use physcell::backend::open_detector;
use physcell::config::load_cell_config;
use physcell::daemon::parse_method;
use physcell::objects::ObjectLibrary;
use physcell::perception::pipeline::instance_numbers;
use physcell::perception::{Perceived, Perceiver, Settings};
use physcell::record::{EstimateRecord, Recording};

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording.
    file: PathBuf,
    /// Cell file whose object library to use (default: the one recorded).
    #[arg(long)]
    cell: Option<PathBuf>,
    /// Detector (default: the one recorded).
    #[arg(long)]
    detector: Option<String>,
    /// Largest translation difference (m) still counted as the same pose.
    #[arg(long, default_value_t = 1e-6)]
    tolerance_m: f64,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: ReplayArgs) -> anyhow::Result<i32> {
    let recording = Recording::open(&args.file)?;
    let session = recording.session.clone();
    let method = parse_method(&session.method).with_context(|| {
        format!(
            "{}: unknown method {:?}",
            args.file.display(),
            session.method
        )
    })?;
    let cell_file = args
        .cell
        .clone()
        .unwrap_or(PathBuf::from(&session.cell_file));
    let config = load_cell_config(&cell_file)
        .with_context(|| format!("the recording's cell {} (pass --cell)", cell_file.display()))?;
    let library = ObjectLibrary::load(&config.objects_dir)?;
    let detector = args.detector.clone().unwrap_or(session.detector.clone());
    let perceiver = Perceiver::new(
        open_detector(&detector, None).with_context(|| format!("detector {detector:?}"))?,
        &detector,
        &library,
        Settings::for_cell(&config, method, session.budget_expansions, session.seed),
    )?;
    let estimates = recording.estimates()?;
    let truncated = recording.truncated();
    if estimates.is_empty() {
        bail!(
            "{}: the recording holds no estimates to replay",
            args.file.display()
        );
    }
    let mut by_camera: BTreeMap<&str, BTreeSet<u64>> = BTreeMap::new();
    for e in &estimates {
        by_camera.entry(&e.camera).or_default().insert(e.frame_id);
    }
    let mut frames = BTreeMap::new();
    for (camera, ids) in &by_camera {
        for f in recording.frames(camera, Some(ids))? {
            frames.insert((camera.to_string(), f.frame.frame_id), f.frame);
        }
    }
    let mut rows = Vec::new();
    for recorded in &estimates {
        let Some(frame) = frames.get(&(recorded.camera.clone(), recorded.frame_id)) else {
            rows.push(
                json!({"estimate_id": recorded.estimate_id, "frame_id": recorded.frame_id,
                             "reproduced": false, "why": "its frame is not in the recording"}),
            );
            continue;
        };
        let replayed = perceiver.perceive(frame, None)?;
        rows.push(compare(
            recorded,
            &world_poses(&replayed, frame),
            args.tolerance_m,
        ));
    }
    let reproduced = rows.iter().filter(|r| r["reproduced"] == true).count();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "file": args.file.display().to_string(), "detector": detector,
                "method": session.method, "seed": session.seed,
                "recorded_budget_s": session.estimate_budget_s,
                "truncated": truncated, "estimates": rows.len(), "reproduced": reproduced,
                "rows": rows,
            }))?
        );
    } else {
        if let Some(budget) = session.estimate_budget_s {
            println!(
                "note: the daemon estimated in the anytime mode ({budget} s per estimate); \
                 replay runs the deterministic mode, so poses may differ"
            );
        }
        if let Some(why) = &truncated {
            println!("note: the recording ends early ({why}); replaying what it holds");
        }
        for r in &rows {
            println!(
                "estimate {} (frame {}): {}",
                r["estimate_id"],
                r["frame_id"],
                if r["reproduced"] == true {
                    format!(
                        "reproduced ({} objects, max difference {:.2e} m, {:.2e} rad)",
                        r["objects"],
                        r["max_translation_m"].as_f64().unwrap_or(0.0),
                        r["max_rotation_rad"].as_f64().unwrap_or(0.0)
                    )
                } else {
                    format!("differs: {}", r["why"].as_str().unwrap_or("?"))
                }
            );
        }
        println!("{reproduced} of {} estimates reproduced", rows.len());
    }
    Ok(if reproduced == rows.len() { 0 } else { 1 })
}

/// An object estimated: its id, its instance number among the estimates of that id (as
/// recordings number them) and `T_world_object`.
type WorldPose = (u32, u32, Isometry3<f64>);

/// The estimates of `perceived` in the world frame of `frame`, numbered as the daemon's
/// records number them.
fn world_poses(perceived: &Perceived, frame: &RgbdFrame) -> Vec<WorldPose> {
    let estimates = &perceived.estimate.estimates;
    estimates
        .iter()
        .zip(instance_numbers(estimates))
        .map(|(e, instance)| (e.object_id.0, instance, frame.camera_pose * e.pose))
        .collect()
}

/// Whether `replayed` has the same objects as `recorded` with poses within `tolerance_m`
/// (and the same angle to 1e-6 rad).
fn compare(
    recorded: &EstimateRecord,
    replayed: &[WorldPose],
    tolerance_m: f64,
) -> serde_json::Value {
    let base = json!({"estimate_id": recorded.estimate_id, "frame_id": recorded.frame_id});
    let with = |mut v: serde_json::Value, extra: serde_json::Value| {
        for (k, x) in extra.as_object().into_iter().flatten() {
            v[k] = x.clone();
        }
        v
    };
    let recorded_ids: Vec<(u32, u32)> = recorded
        .objects
        .iter()
        .map(|o| (o.object_id, o.instance))
        .collect();
    let replayed_ids: Vec<(u32, u32)> = replayed.iter().map(|&(id, k, _)| (id, k)).collect();
    if recorded_ids != replayed_ids {
        return with(
            base,
            json!({"reproduced": false, "why": format!(
            "objects {recorded_ids:?} recorded, {replayed_ids:?} replayed")}),
        );
    }
    let (mut dt, mut dr) = (0.0f64, 0.0f64);
    for (a, (_, _, pb)) in recorded.objects.iter().zip(replayed) {
        let pa = a.world.to_isometry();
        dt = dt.max((pa.translation.vector - pb.translation.vector).norm());
        dr = dr.max(pa.rotation.angle_to(&pb.rotation));
    }
    let same = dt <= tolerance_m && dr <= 1e-6;
    with(
        base,
        json!({"reproduced": same, "objects": recorded.objects.len(),
        "max_translation_m": dt, "max_rotation_rad": dr,
        "why": if same { "" } else { "poses differ" }}),
    )
}
