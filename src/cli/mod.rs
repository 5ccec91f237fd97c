//! The `physcell` command line. Each subcommand is a thin layer over the library.

mod args;
mod bench;
mod bench_cell_estimates;
mod bench_daemon;
mod bench_ipc;
mod bench_pick;
mod calib;
mod client;
mod dataset;
mod demo;
mod detect;
mod doctor;
mod estimate;
mod eval;
mod objects;
mod pose;
mod progress;
mod replay;
mod robot;
mod scenes;
mod selflearn;
mod sim;
mod train;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

/// physcell — robot cell controller: finds the 6-DoF poses of known objects in clutter.
#[derive(Debug, Parser)]
#[command(name = "physcell", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the main job on a cell (default: the built-in simulated cell).
    Demo {
        /// Cell description.
        #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
        cell: PathBuf,
        /// Where the session recording goes (default: the cell's `[daemon] recordings`).
        #[arg(long)]
        recordings: Option<PathBuf>,
        /// Print a JSON summary instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Calibrating a cell: the target to print, the camera on the flange (hand-eye).
    Calib {
        #[command(subcommand)]
        command: calib::CalibCommand,
    },
    /// Robot description, kinematics and planning.
    Robot {
        #[command(subcommand)]
        command: robot::RobotCommand,
    },
    /// Object libraries: list, export to BOP.
    Objects {
        #[command(subcommand)]
        command: objects::ObjectsCommand,
    },
    /// The simulated world: drop objects, render the wrist camera.
    Sim {
        #[command(subcommand)]
        command: sim::SimCommand,
    },
    /// Synthetic training datasets in the BOP format.
    Dataset {
        #[command(subcommand)]
        command: dataset::DatasetCommand,
    },
    /// Pose hypotheses and the single-object baseline, evaluated on a BOP dataset.
    Pose {
        #[command(subcommand)]
        command: pose::PoseCommand,
    },
    /// Evaluation scenes with ground truth in the BOP format.
    Scenes {
        #[command(subcommand)]
        command: scenes::ScenesCommand,
    },
    /// Detectors: evaluate one on a BOP split (box AP at IoU 0.5, inference time).
    Detect {
        #[command(subcommand)]
        command: detect::DetectCommand,
    },
    /// Estimate the poses of every image of a BOP split (scene search or single-object
    /// baseline) and write them as a BOP results CSV.
    Estimate(estimate::EstimateArgs),
    /// Score a BOP results CSV against a dataset's ground truth (rotation, translation,
    /// ADD-S, VSD; per dependency category and overall), with the paper's Table 4 and overlays.
    Eval(eval::EvalArgs),
    /// Train the built-in segmenter on BOP datasets and export it to ONNX.
    Train(train::TrainArgs),
    /// Talk to a running physcelld: status, estimate, move, gripper, record, selflearn, poses,
    /// frames.
    Client(client::ClientArgs),
    /// Re-run perception on a recording's frames and compare with the recorded poses.
    Replay(replay::ReplayArgs),
    /// Self-learning sessions on the simulated cell: labeling rounds, pick-and-place between
    /// them, retraining and the hot swap (`selflearn label`: one labeling round alone).
    Selflearn(selflearn::SelflearnArgs),
    /// What this machine gives physcell: the ONNX engine and library, shared memory for the
    /// daemon's frame pool, the cell the commands load, the test corpus.
    Doctor {
        /// Cell description.
        #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
        cell: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Measure a component and print the figures.
    Bench {
        #[command(subcommand)]
        command: bench::BenchCommand,
    },
}

/// Runs the parsed command line; returns the process exit code.
pub fn run(cli: Cli) -> anyhow::Result<i32> {
    match cli.command {
        Command::Demo {
            cell,
            recordings,
            json,
        } => demo::run(&cell, recordings.as_deref(), json),
        Command::Calib { command } => calib::run(command),
        Command::Robot { command } => robot::run(command),
        Command::Objects { command } => objects::run(command),
        Command::Sim { command } => sim::run(command),
        Command::Dataset { command } => dataset::run(command),
        Command::Scenes { command } => scenes::run(command),
        Command::Pose { command } => pose::run(command),
        Command::Detect { command } => detect::run(command),
        Command::Estimate(args) => estimate::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Train(args) => train::run(args),
        Command::Client(args) => client::run(args),
        Command::Selflearn(args) => selflearn::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Bench { command } => bench::run(command),
        Command::Doctor { cell, json } => doctor::run(&cell, json),
    }
}
