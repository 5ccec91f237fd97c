//! `physcell bench …`: measurements that criterion cannot make (real-time behaviour).

use physcell::sim::SimCell;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::Subcommand;
use serde_json::json;

use physcell::cell::Cell;
use physcell::robot::Arm;

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Control-loop period jitter of the simulated arm while it moves between the views.
    Control {
        /// Cell description.
        #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
        cell: PathBuf,
        /// How long to run, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Publish → receive latency of RGB-D frames over iceoryx2 against a Unix socket, at three
    /// frame sizes.
    Ipc {
        /// Frames per size and transport.
        #[arg(long, default_value_t = 2000)]
        samples: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run the daemon on a cell, record for a while with estimates, report dropped frames.
    Record {
        /// Cell description.
        #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
        cell: PathBuf,
        /// How long to record, s.
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
        /// Seconds between estimates (each from the next view).
        #[arg(long, default_value_t = 10.0)]
        estimate_every: f64,
        /// The recording.
        #[arg(long)]
        out: PathBuf,
        /// `physcell` or `ros2` (default: the cell's `[daemon] recording_profile`).
        #[arg(long, value_parser = ["physcell", "ros2"])]
        profile: Option<String>,
        /// `raw`, `png` or `jpeg` (default: the cell's `[daemon] recording_images`).
        #[arg(long, value_parser = ["raw", "png", "jpeg"])]
        images: Option<String>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Per-call IK time over random reachable targets of the cell's arm.
    Ik {
        /// Cell description.
        #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
        cell: PathBuf,
        /// Number of targets.
        #[arg(long, default_value_t = 2000)]
        targets: usize,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// The daemon's estimate latency (frame captured → poses published) p50/p95 over a number
    /// of estimates, with a recording and status clients beside them; the camera's rate, the
    /// recording's dropped frames and each daemon thread's CPU share.
    Daemon(super::bench_daemon::DaemonBenchArgs),
    /// The `pick` request over fresh drops: success rate (verified by the daemon's
    /// re-estimate and by the simulator's truth), reasons, collisions, cycle time with the
    /// estimates apart.
    Pick(super::bench_pick::PickBenchArgs),
    /// The daemon's own estimates from every view over fresh drops, judged by the simulator's
    /// truth: objects found (of those at least 30 % visible), false objects published as
    /// confident, the found objects' pose errors.
    CellEstimates(super::bench_cell_estimates::CellEstimatesBenchArgs),
    /// Seconds per stage of `estimate` (mean and p95 per image) on a fixed set of BOP scenes,
    /// with the machine's core count: where a cell's cycle time goes.
    Estimate {
        /// BOP scenes (default: another simulator's 18 images of 3 objects).
        #[arg(long, default_value = "../shared/data/pybullet_val")]
        scenes: PathBuf,
        /// Method (`single`, `heuristic`, `mcts`).
        #[arg(long, default_value = "mcts")]
        method: String,
        /// Detector (`gt-bbox`, `gt-mask`, `onnx:PATH`).
        #[arg(long, default_value = "gt-bbox")]
        detector: String,
        /// At most this many images per scene.
        #[arg(long)]
        max_images: Option<usize>,
        /// `on` or `off` (default): the matcher's early stop (`estimate --early-stop`).
        #[arg(long, default_value = "off")]
        early_stop: String,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// `estimate`'s arguments, parsed from a command line (the bench runs `estimate` as a user
/// would).
#[derive(clap::Parser)]
struct EstimateCommand {
    #[command(flatten)]
    args: super::estimate::EstimateArgs,
}

pub fn run(command: BenchCommand) -> anyhow::Result<i32> {
    match command {
        BenchCommand::Control {
            cell,
            seconds,
            json,
        } => control(&cell, seconds, json),
        BenchCommand::Ik {
            cell,
            targets,
            json,
        } => ik(&cell, targets, json),
        BenchCommand::Ipc { samples, json } => super::bench_ipc::ipc(samples, json),
        BenchCommand::Daemon(args) => super::bench_daemon::daemon(&args),
        BenchCommand::Pick(args) => super::bench_pick::pick(&args),
        BenchCommand::CellEstimates(args) => super::bench_cell_estimates::cell_estimates(&args),
        BenchCommand::Record {
            cell,
            seconds,
            estimate_every,
            out,
            profile,
            images,
            json,
        } => {
            let request = serde_json::json!({
                "path": std::path::absolute(&out)?,
                "profile": profile,
                "images": images,
            });
            super::bench_ipc::record(&cell, seconds, estimate_every, &request, json)
        }
        BenchCommand::Estimate {
            scenes,
            method,
            detector,
            max_images,
            early_stop,
            json,
        } => {
            let out = std::env::temp_dir().join(format!(
                "physcell-bench-estimate-{}.csv",
                std::process::id()
            ));
            let mut line: Vec<String> = [
                "estimate",
                "--scenes",
                &scenes.to_string_lossy(),
                "--method",
                &method,
                "--detector",
                &detector,
                "--early-stop",
                &early_stop,
                "--out",
                &out.to_string_lossy(),
            ]
            .map(String::from)
            .to_vec();
            if let Some(n) = max_images {
                line.extend(["--max-images".into(), n.to_string()]);
            }
            let command = <EstimateCommand as clap::Parser>::try_parse_from(line)?;
            let summary = super::estimate::estimate_set(&command.args);
            let _ = std::fs::remove_file(&out);
            let summary = summary?;
            let report = json!({
                "scenes": scenes, "method": method, "detector": detector,
                "early_stop": early_stop, "cores": num_cpus(),
                "threads": summary["threads"], "images": summary["images"],
                "detections": summary["detections"], "estimated": summary["estimated"],
                "seconds_per_image": summary["seconds_per_image"],
                "hypotheses_seconds_per_object": summary["hypotheses_seconds_per_object"],
                "stages": summary["stages"],
            });
            if json {
                println!("{report}");
            } else {
                println!("{}", serde_json::to_string_pretty(&report)?);
            }
            Ok(0)
        }
    }
}

/// Cores the machine offers this process.
fn num_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

fn control(cell_path: &std::path::Path, seconds: f64, json_out: bool) -> anyhow::Result<i32> {
    let cell = Cell::load(cell_path)?;
    let arm = cell.spawn_sim_arm()?;
    let mut planner = cell.planner();
    let start = Instant::now();
    let mut moves = 0;
    let targets: Vec<&Vec<f64>> = cell
        .views
        .iter()
        .map(|v| &v.joints)
        .chain(std::iter::once(&cell.home))
        .collect();
    while start.elapsed().as_secs_f64() < seconds {
        let here = arm.state().positions().to_vec();
        let goal = targets[moves % targets.len()];
        let trajectory = planner.plan(&[here.clone(), cell.home.clone(), goal.clone()])?;
        arm.execute(trajectory)?;
        while !arm.state().status.is_at_rest() && start.elapsed().as_secs_f64() < seconds {
            std::thread::sleep(Duration::from_millis(5));
        }
        arm.stop();
        arm.wait_until_at_rest(Duration::from_secs(5))?;
        moves += 1;
    }
    let stats = arm.loop_stats();
    if json_out {
        println!(
            "{}",
            json!({"rate_hz": cell.config.motion.control_rate_hz, "seconds": seconds, "moves": moves, "ticks": stats.ticks, "jitter_p50_us": stats.jitter_p50_us, "jitter_p99_us": stats.jitter_p99_us, "jitter_max_us": stats.jitter_max_us, "realtime_priority": stats.realtime_priority})
        );
    } else {
        println!(
            "{} ticks at {} Hz over {seconds} s ({moves} moves): jitter p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
            stats.ticks,
            cell.config.motion.control_rate_hz,
            stats.jitter_p50_us,
            stats.jitter_p99_us,
            stats.jitter_max_us
        );
    }
    Ok(0)
}

/// Per-call IK timing (criterion reports means of batches; the target is a per-call median).
fn ik(cell_path: &std::path::Path, n: usize, json_out: bool) -> anyhow::Result<i32> {
    use physcell::robot::{IkOptions, IkSolver};
    use rand::{RngExt, SeedableRng};
    let cell = Cell::load(cell_path)?;
    let solver = IkSolver::new(&cell.robot, cell.flange);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
    let seed = cell.full_configuration(&cell.home);
    let mut times = Vec::with_capacity(n);
    let mut solved = 0;
    for i in 0..n {
        let arm: Vec<f64> = cell
            .limits
            .lower
            .iter()
            .zip(&cell.limits.upper)
            .map(|(lo, hi)| rng.random_range(*lo..=*hi))
            .collect();
        let target = cell
            .robot
            .link_pose(&cell.full_configuration(&arm), cell.flange);
        let start = Instant::now();
        let sol = solver.solve(
            &cell.robot,
            &target,
            &seed,
            &IkOptions::default().with_seed(i as u64),
            |_| true,
        );
        times.push(start.elapsed().as_secs_f64() * 1e6);
        solved += sol.success as usize;
    }
    times.sort_by(f64::total_cmp);
    let q = |p: f64| times[((times.len() as f64 * p) as usize).min(times.len() - 1)];
    let (p50, p99, max) = (q(0.5), q(0.99), times[times.len() - 1]);
    if json_out {
        println!(
            "{}",
            json!({"targets": n, "solved": solved, "p50_us": p50, "p99_us": p99, "max_us": max})
        );
    } else {
        println!(
            "IK (UR5e flange, seeded at home) over {n} random reachable targets: {solved} solved, p50 {p50:.1} µs, p99 {p99:.1} µs, max {max:.1} µs"
        );
    }
    Ok(0)
}
