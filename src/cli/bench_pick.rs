//! `physcell bench pick`: the `pick` request as a client uses it, over fresh drops. Each
//! world is a daemon started on the cell with its own drop seed; the client estimates once
//! from the first view, then picks every visible object (estimated with at least
//! `[pick] min_score`, and real: the simulator's truth has it), one at a time, to the cell's
//! placements in turn (a placement the answer calls taken or out of reach gives way to the
//! next). The report gives the success rate as the daemon verified it (by estimating again)
//! and as the simulator's truth has it, the answers' reasons, the collisions the simulator's
//! audit found, and the cycle time with its estimating part apart.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use serde_json::{Value, json};

use physcell::assembly::open_backend;
use physcell::daemon::{Daemon, DaemonOptions};
use physcell::ipc::ControlClient;
use physcell::ipc::control::Command;
use physcell::perception::stage_times::{mean, percentile};

/// What `bench pick` runs.
#[derive(Debug, clap::Args)]
pub struct PickBenchArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// Picks to run at least (worlds are dropped until there were this many).
    #[arg(long, default_value_t = 50)]
    picks: usize,
    /// Objects dropped per world (default: the cell's `[daemon] sim_objects`).
    #[arg(long)]
    objects: Option<usize>,
    /// Drop seed of the first world; the next ones count up from it.
    #[arg(long, default_value_t = 100)]
    seed: u64,
    /// The anytime mode's budget per estimate, s (overrides the cell's
    /// `[daemon] estimate_budget_s`).
    #[arg(long, value_name = "SECONDS")]
    estimate_budget: Option<f64>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

/// Answers that say the placement, not the object, was the problem: the next one is tried.
const PLACEMENT_REASONS: [&str; 2] = ["placement occupied", "unreachable"];
/// Answers that say the object cannot be picked where it lies: not counted against the rate
/// of graspable objects.
const UNGRASPABLE_REASONS: [&str; 2] = ["no grasp", "supporting"];

pub fn pick(args: &PickBenchArgs) -> anyhow::Result<i32> {
    let bar = super::progress::picks_bar(args.picks);
    let mut answers: Vec<Value> = Vec::new();
    let mut estimated = Vec::new();
    let mut worlds = 0u64;
    let mut detector = Value::Null;
    while answers.len() < args.picks {
        let seed = args.seed + worlds;
        worlds += 1;
        let world = world(args, seed, &bar)?;
        detector = world.detector;
        answers.extend(world.answers);
        estimated.push(world.estimated);
    }
    bar.finish_and_clear();
    let mut report = summary(args, worlds, detector, &answers);
    report["first_estimates"] = json!(estimated);
    if args.json {
        println!("{report}");
    } else {
        println!(
            "{} picks over {} worlds: {:.1} % of graspable objects placed (daemon-verified), \
             {:.1} % by the simulator's truth; {} collisions; cycle p50 {:.1} s ({:.1} s of it \
             estimating); reasons {}",
            report["picks"],
            report["worlds"],
            100.0 * report["success_rate_graspable"].as_f64().unwrap_or(0.0),
            100.0
                * report["truth_success_rate_graspable"]
                    .as_f64()
                    .unwrap_or(0.0),
            report["collisions"],
            report["cycle_s"]["p50"].as_f64().unwrap_or(f64::NAN),
            report["estimate_s"]["p50"].as_f64().unwrap_or(f64::NAN),
            report["reasons"],
        );
    }
    Ok(0)
}

/// Drops world `seed` and picks each visible object in it (the final answer per object,
/// with the request and world added).
fn world(args: &PickBenchArgs, seed: u64, bar: &indicatif::ProgressBar) -> anyhow::Result<World> {
    let options = DaemonOptions {
        estimate_budget_s: args.estimate_budget,
        sim_objects: args.objects,
        seed: Some(seed),
        ..DaemonOptions::new(args.cell.clone())
    };
    let daemon = Daemon::start(&options, open_backend)?.serve_in_background()?;
    let shared = daemon.shared.clone();
    let client = ControlClient::connect_within(&shared.names, Duration::from_secs(60))?;
    let call = |command: &Command| client.call(command, Duration::from_secs(600));
    let estimate = call(&Command::Estimate {
        view: Some(shared.cell.views[0].name.clone()),
    })?;
    anyhow::ensure!(estimate.ok, "estimate: {}", estimate.body["error"]);
    let placements: Vec<String> = shared
        .cell
        .config
        .placements
        .iter()
        .map(|p| p.name.clone())
        .collect();
    anyhow::ensure!(!placements.is_empty(), "the cell has no [[placements]]");
    let mut answers = Vec::new();
    let mut next_placement = 0;
    // The visible objects: estimated confidently enough for a pick to take the estimate
    // (published as confident and scored at least `[pick] min_score`) and real (near an object of the simulator's truth). Each name
    // once: instances are numbered per estimate, and a second pick by name could take the
    // instance already placed.
    let min_score = shared.cell.config.pick.min_score;
    let estimated = estimate.body["objects"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let visible = |o: &&Value| {
        o["confident"].as_bool() == Some(true)
            && o["score"].as_f64().is_some_and(|s| s >= min_score)
            && !o["sim_truth_error"].is_null()
    };
    let mut names: Vec<String> = estimated
        .iter()
        .filter(visible)
        .filter_map(|o| o["name"].as_str().map(str::to_owned))
        .collect();
    names.sort();
    names.dedup();
    let skipped = json!({
        "world_seed": seed,
        "estimated": estimated.len(),
        "low_score": estimated.iter().filter(|o| o["confident"].as_bool() != Some(true) || o["score"].as_f64().is_none_or(|s| s < min_score)).count(),
        "false_detections": estimated.iter().filter(|o| o["sim_truth_error"].is_null()).count(),
        "true_objects": shared.backend.truth.as_ref().map(|t| t.scene().objects.len()),
    });
    for name in names {
        let mut answer = Value::Null;
        for _ in 0..placements.len() {
            let place = &placements[next_placement % placements.len()];
            next_placement += 1;
            let request = json!({"object": name, "place": place});
            let reply = call(&Command::Pick {
                request: request.to_string(),
            })?;
            answer = reply.body;
            answer["world_seed"] = json!(seed);
            answer["request"] = request;
            let reason = answer["reason"].as_str().unwrap_or_default();
            if !PLACEMENT_REASONS.contains(&reason) {
                break;
            }
        }
        bar.inc(1);
        bar.set_message(format!(
            "world {seed}: {name} {}",
            answer["reason"].as_str().unwrap_or("placed")
        ));
        answers.push(answer);
    }
    let status = call(&Command::Status)?;
    drop(client);
    daemon.stop()?;
    Ok(World {
        answers,
        estimated: skipped,
        detector: status.body["detector"].clone(),
    })
}

/// What one world gave.
struct World {
    /// The final answer per object picked.
    answers: Vec<Value>,
    /// What its first estimate held: objects, low-scored, false, and the true count.
    estimated: Value,
    /// The detector the daemon used.
    detector: Value,
}

/// The report over every answer.
fn summary(args: &PickBenchArgs, worlds: u64, detector: Value, answers: &[Value]) -> Value {
    let reason = |a: &Value| a["reason"].as_str().unwrap_or("placed").to_owned();
    let mut reasons: BTreeMap<String, usize> = BTreeMap::new();
    for a in answers {
        *reasons.entry(reason(a)).or_default() += 1;
    }
    let graspable: Vec<&Value> = answers
        .iter()
        .filter(|a| !UNGRASPABLE_REASONS.contains(&reason(a).as_str()))
        .collect();
    let placed = |a: &Value| a["ok"] == true;
    let truly_placed = |a: &Value| a["sim_truth_offset_m"].as_f64().is_some_and(|d| d <= 0.03);
    let rate = |n: usize, of: usize| if of == 0 { 0.0 } else { n as f64 / of as f64 };
    let ok: Vec<&Value> = answers.iter().filter(|a| placed(a)).collect();
    let numbers = |key: &str| -> Vec<f64> { ok.iter().filter_map(|a| a[key].as_f64()).collect() };
    let cycle = numbers("cycle_s");
    let estimating = numbers("estimate_s");
    let moving: Vec<f64> = cycle.iter().zip(&estimating).map(|(c, e)| c - e).collect();
    let summary = |v: &[f64]| json!({"p50": percentile(v, 0.5), "p95": percentile(v, 0.95), "max": percentile(v, 1.0), "mean": mean(v)});
    let collisions: usize = answers
        .iter()
        .map(|a| a["collisions"].as_array().map_or(0, Vec::len))
        .sum();
    let mut stages: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for a in &ok {
        for e in a["estimates"].as_array().into_iter().flatten() {
            if e["reused"] == false {
                for (k, v) in e["stages"].as_object().into_iter().flatten() {
                    stages
                        .entry(k.clone())
                        .or_default()
                        .push(v.as_f64().unwrap_or(0.0));
                }
            }
        }
    }
    let placement_offset_mm: Vec<f64> = numbers("placement_offset_m")
        .iter()
        .map(|d| 1000.0 * d)
        .collect();
    json!({
        "cell": args.cell, "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "detector": detector, "estimate_budget_s": args.estimate_budget,
        "worlds": worlds, "first_seed": args.seed, "picks": answers.len(),
        "reasons": reasons,
        "graspable": graspable.len(),
        "success_rate": rate(ok.len(), answers.len()),
        "success_rate_graspable": rate(graspable.iter().filter(|a| placed(a)).count(), graspable.len()),
        "truth_success_rate_graspable": rate(graspable.iter().filter(|a| truly_placed(a)).count(), graspable.len()),
        "collisions": collisions,
        "cycle_s": summary(&cycle), "estimate_s": summary(&estimating), "motion_and_planning_s": summary(&moving),
        "estimate_stage_s_mean": stages.iter().map(|(k, v)| (k.clone(), mean(v))).collect::<BTreeMap<_, _>>(),
        "placement_offset_mm": summary(&placement_offset_mm),
        "answers": answers,
    })
}
