//! `physcell bench daemon`: the cell's cycle time as a client sees it. The daemon runs on a
//! cell in this process, a recording runs beside it, a number of clients ask for its status in
//! a loop, and a client asks for estimates from the cell's views in turn; the report gives the
//! latency from the frame's capture to the published poses, the camera's rate while each
//! estimate ran, the frames the recording dropped, and the CPU time of each daemon thread.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde_json::{Value, json};

use super::estimate::Toggle;
use physcell::assembly::open_backend;
use physcell::daemon::{Daemon, DaemonOptions};
use physcell::ipc::ControlClient;
use physcell::ipc::control::Command;
use physcell::perception::stage_times::{mean, percentile};

/// What `bench daemon` runs.
#[derive(Debug, clap::Args)]
pub struct DaemonBenchArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// Estimates, from the cell's views in turn.
    #[arg(long, default_value_t = 20)]
    estimates: usize,
    /// Clients asking for the status in a loop during the estimates.
    #[arg(long, default_value_t = 8)]
    status_clients: usize,
    /// Record while estimating (`off` to measure without the recording).
    #[arg(long, value_enum, default_value = "on")]
    record: Toggle,
    /// The anytime mode's budget per estimate, s (overrides the cell's
    /// `[daemon] estimate_budget_s`).
    #[arg(long, value_name = "SECONDS")]
    estimate_budget: Option<f64>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

pub fn daemon(args: &DaemonBenchArgs) -> anyhow::Result<i32> {
    let recording =
        std::env::temp_dir().join(format!("physcell-bench-daemon-{}.mcap", std::process::id()));
    let report = measure(args, &recording);
    let _ = std::fs::remove_file(&recording);
    let report = report?;
    if args.json {
        println!("{report}");
    } else {
        println!(
            "{} estimates on {} ({} cores, detector {}): frame → poses p50 {:.2} s, p95 {:.2} s; \
             camera ≥ {:.1} Hz during estimates (mean {:.1}) with {} status clients ({:.0} \
             calls/s); recording {}: {} frames dropped, its thread {:.0} % of a core",
            report["estimates"],
            args.cell.display(),
            report["cores"],
            report["detector"].as_str().unwrap_or("?"),
            report["latency_s"]["p50"].as_f64().unwrap_or(f64::NAN),
            report["latency_s"]["p95"].as_f64().unwrap_or(f64::NAN),
            report["camera_hz"]["min"].as_f64().unwrap_or(f64::NAN),
            report["camera_hz"]["mean"].as_f64().unwrap_or(f64::NAN),
            args.status_clients,
            report["status_calls_per_second"].as_f64().unwrap_or(0.0),
            if args.record == Toggle::On {
                "on"
            } else {
                "off"
            },
            report["dropped_frames"],
            100.0
                * report["thread_cpu_share"]["recorder"]
                    .as_f64()
                    .unwrap_or(0.0),
        );
    }
    Ok(0)
}

fn measure(args: &DaemonBenchArgs, recording: &std::path::Path) -> anyhow::Result<Value> {
    let options = DaemonOptions {
        estimate_budget_s: args.estimate_budget,
        ..DaemonOptions::new(args.cell.clone())
    };
    let daemon = Daemon::start(&options, open_backend)?.serve_in_background()?;
    let shared = daemon.shared.clone();
    let client = ControlClient::connect_within(&shared.names, Duration::from_secs(60))?;
    let timeout = Duration::from_secs(300);
    let call = |command: Command| -> anyhow::Result<Value> {
        let reply = client.call(&command, timeout)?;
        anyhow::ensure!(reply.ok, "{command:?}: {}", reply.body["error"]);
        Ok(reply.body)
    };
    // A first estimate warms the detector and the caches; it is not counted.
    call(Command::Estimate {
        view: Some(shared.cell.views[0].name.clone()),
    })?;
    if args.record == Toggle::On {
        call(Command::StartRecording {
            request: Some(std::path::absolute(recording)?.display().to_string()),
        })?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let status_calls = Arc::new(AtomicU64::new(0));
    let clients: Vec<std::thread::JoinHandle<anyhow::Result<()>>> = (0..args.status_clients)
        .map(|_| {
            let (names, stop, calls) = (shared.names.clone(), stop.clone(), status_calls.clone());
            std::thread::Builder::new()
                .name("status-client".into())
                .spawn(move || -> anyhow::Result<()> {
                    let client = ControlClient::connect_within(&names, Duration::from_secs(60))?;
                    while !stop.load(Ordering::Relaxed) {
                        let reply = client.call(&Command::Status, Duration::from_secs(30))?;
                        anyhow::ensure!(reply.ok, "status: {}", reply.body);
                        calls.fetch_add(1, Ordering::Relaxed);
                    }
                    Ok(())
                })
        })
        .collect::<Result<_, _>>()?;
    let cpu_before = thread_cpu_seconds();
    let began = Instant::now();
    let (mut latency, mut seconds, mut camera_hz) = (Vec::new(), Vec::new(), Vec::new());
    let mut replies = Vec::new();
    // The simulator's truth: each estimated object's error to its nearest true instance.
    let (mut rotation_deg, mut translation_mm) = (Vec::new(), Vec::new());
    for i in 0..args.estimates {
        let view = shared.cell.views[i % shared.cell.views.len()].name.clone();
        let frames = shared.health.frames.load(Ordering::Relaxed);
        let started = Instant::now();
        let reply = call(Command::Estimate { view: Some(view) })?;
        let elapsed = started.elapsed().as_secs_f64();
        let published = shared.health.frames.load(Ordering::Relaxed) - frames;
        camera_hz.push(published as f64 / elapsed);
        latency.push(
            reply["latency_s"]
                .as_f64()
                .context("reply without latency_s")?,
        );
        seconds.push(reply["seconds"].as_f64().unwrap_or(0.0));
        for o in reply["objects"].as_array().into_iter().flatten() {
            let error = &o["sim_truth_error"];
            if let (Some(r), Some(t)) = (
                error["rotation_deg"].as_f64(),
                error["translation_mm"].as_f64(),
            ) {
                rotation_deg.push(r);
                translation_mm.push(t);
            }
        }
        replies.push(json!({"latency_s": reply["latency_s"], "objects": reply["objects"].as_array().map_or(0, Vec::len),
                            "stages": reply["stages"], "budget_cuts": reply["budget_cuts"]}));
    }
    let wall = began.elapsed().as_secs_f64();
    let cpu_after = thread_cpu_seconds();
    stop.store(true, Ordering::Relaxed);
    for c in clients {
        c.join()
            .map_err(|_| anyhow::anyhow!("a status client panicked"))??;
    }
    let recorded = if args.record == Toggle::On {
        Some(call(Command::StopRecording)?)
    } else {
        None
    };
    let status = call(Command::Status)?;
    daemon.stop()?;
    let share: BTreeMap<String, f64> = cpu_after
        .iter()
        .map(|(name, after)| {
            let before = cpu_before.get(name).copied().unwrap_or(0.0);
            (name.clone(), (after - before).max(0.0) / wall)
        })
        .collect();
    let summary = |v: &[f64]| json!({"p50": percentile(v, 0.5), "p95": percentile(v, 0.95), "max": percentile(v, 1.0), "mean": mean(v)});
    Ok(json!({
        "cell": args.cell, "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "detector": status["detector"], "onnx_backend": physcell::onnx::backend::backend().map_or("none", |b| b.kind.name()),
        "estimate_budget_s": args.estimate_budget,
        "estimates": args.estimates, "status_clients": args.status_clients,
        "recording": args.record == Toggle::On,
        "latency_s": summary(&latency), "pipeline_s": summary(&seconds),
        "camera_hz": {"min": camera_hz.iter().copied().fold(f64::INFINITY, f64::min), "mean": mean(&camera_hz)},
        "capture_ms": status["camera"]["capture_ms"],
        "status_calls_per_second": status_calls.load(Ordering::Relaxed) as f64 / wall,
        "dropped_frames": recorded.as_ref().map(|r| r["dropped_frames"].clone()),
        "frames_recorded": recorded.as_ref().map(|r| r["stats"]["frames"].clone()),
        "thread_cpu_share": share,
        "sim_truth_error": {"objects": rotation_deg.len(), "rotation_deg": summary(&rotation_deg), "translation_mm": summary(&translation_mm)},
        "per_estimate": replies,
    }))
}

/// CPU seconds (user + system) of this process' threads, summed by thread name: the
/// daemon names its threads (`capture`, `recorder`, `joint-states`, …), rayon's are
/// `rayon-…`-less numbered workers, grouped under their common name.
pub(crate) fn thread_cpu_seconds() -> BTreeMap<String, f64> {
    let ticks = clock_ticks_per_second();
    let mut by_name = BTreeMap::new();
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return by_name;
    };
    for task in tasks.flatten() {
        let Ok(stat) = std::fs::read_to_string(task.path().join("stat")) else {
            continue;
        };
        // `pid (comm) state …`: the name may hold spaces, the fields after it do not.
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = stat[open + 1..close].trim_end_matches(|c: char| c.is_ascii_digit());
        let fields: Vec<&str> = stat[close + 1..].split_whitespace().collect();
        let cpu = |k: usize| {
            fields
                .get(k)
                .and_then(|f| f.parse::<f64>().ok())
                .unwrap_or(0.0)
        };
        // Fields 14 and 15 of proc(5), utime and stime, are the 12th and 13th after the name.
        *by_name.entry(name.to_owned()).or_insert(0.0) += (cpu(11) + cpu(12)) / ticks;
    }
    by_name
}

fn clock_ticks_per_second() -> f64 {
    // SAFETY: sysconf only reads a configuration value.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if ticks > 0 { ticks as f64 } else { 100.0 }
}
