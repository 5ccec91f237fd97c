//! `physcell bench …`: measurements that criterion cannot make (real-time behaviour).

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
        #[arg(long, default_value = "sim/cell.toml")]
        cell: PathBuf,
        /// How long to run, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: BenchCommand) -> anyhow::Result<i32> {
    match command {
        BenchCommand::Control {
            cell,
            seconds,
            json,
        } => control(&cell, seconds, json),
    }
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
            json!({"rate_hz": cell.config.motion.control_rate_hz, "seconds": seconds, "moves": moves, "ticks": stats.ticks, "jitter_p50_us": stats.jitter_p50_us, "jitter_p99_us": stats.jitter_p99_us, "jitter_max_us": stats.jitter_max_us})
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
