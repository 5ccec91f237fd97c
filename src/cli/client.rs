//! `physcell client …`: talk to a running `physcelld` over shared memory.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use serde_json::json;

use physcell::calib::report::{AgainstTruth, CheckReport, HandEyeReport, SurfaceReport, Written};

use physcell::ipc::control::{Command, Reply};
use physcell::ipc::frames::{FrameSubscriber, unix_ns};
use physcell::ipc::layout::PoseArrayV1;
use physcell::ipc::services::pose_service;
use physcell::ipc::{ControlClient, ServiceNames, node};

#[derive(Debug, Args)]
pub struct ClientArgs {
    /// The cell whose daemon to talk to (its `name` is read from the file).
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// The cell's name, instead of reading it from `--cell`.
    #[arg(long)]
    name: Option<String>,
    /// Seconds to wait for the daemon's answer.
    #[arg(long, default_value_t = 120.0, global = true)]
    timeout: f64,
    /// Print JSON instead of text.
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    command: ClientCommand,
}

#[derive(Debug, Subcommand)]
enum ClientCommand {
    /// The daemon's health: uptime, backends, loop jitter, frame rate, last estimate.
    Status,
    /// Estimate the poses now (optionally after moving to a view) and print them.
    Estimate {
        /// Move the camera to this view first.
        #[arg(long)]
        view: Option<String>,
    },
    /// Move the camera to a named view of the cell.
    Move {
        /// The view.
        view: String,
    },
    /// Open or close the gripper.
    Gripper {
        /// `open` or `close`.
        #[arg(value_parser = ["open", "close"])]
        action: String,
    },
    /// Start or stop recording the session to MCAP.
    Record {
        /// `start` or `stop`.
        #[arg(value_parser = ["start", "stop"])]
        action: String,
        /// Where to record (start; default: a new file in the daemon's recording folder).
        #[arg(long)]
        out: Option<PathBuf>,
        /// How messages are encoded (start; default the cell's `[daemon] recording_profile`):
        /// `physcell` (Foxglove's schemas) or `ros2` (CDR, for `ros2 bag`).
        #[arg(long, value_parser = ["physcell", "ros2"])]
        profile: Option<String>,
        /// How images are stored (start; default the cell's `[daemon] recording_images`).
        #[arg(long, value_parser = ["raw", "png", "jpeg"])]
        images: Option<String>,
    },
    /// Start or stop a self-learning session (see the README's "Self-learning").
    Selflearn {
        /// `start` or `stop`.
        #[arg(value_parser = ["start", "stop"])]
        action: String,
        /// The session's settings as JSON (start), e.g. `{"rounds": 5, "out": "/data/s1"}`.
        #[arg(long)]
        settings: Option<String>,
    },
    /// Pick an object and place it: from the latest estimate when it is recent and
    /// confident, else after estimating; verified by estimating again (see the README's
    /// "Pick on request").
    Pick {
        /// The object's name in the cell's library.
        #[arg(
            long,
            required_unless_present = "estimate",
            conflicts_with = "estimate"
        )]
        object: Option<String>,
        /// Which of the estimated objects of that name (the estimate's instance, from 0).
        #[arg(long, requires = "object")]
        instance: Option<u32>,
        /// Pick object `--index` of this estimate (its id).
        #[arg(long, requires = "index")]
        estimate: Option<u64>,
        /// See `--estimate`.
        #[arg(long, requires = "estimate")]
        index: Option<usize>,
        /// Put it at this `[[placements]]` entry of the cell.
        #[arg(long, required_unless_present = "at", conflicts_with = "at")]
        place: Option<String>,
        /// Put it at this point of the surface: `x,y` or `x,y,yaw` (surface frame, m, rad).
        #[arg(long, allow_hyphen_values = true)]
        at: Option<String>,
        /// Estimate from this view (default: the cell's `[pick] view`, else the view the
        /// object was last seen from, then the one looking most directly at it).
        #[arg(long)]
        view: Option<String>,
    },
    /// Calibrate the running cell (see the README's "Calibrating a cell"): the hand-eye,
    /// the resting surface, or the drift check, on the daemon's own arm and camera.
    Calib {
        /// `hand-eye`, `surface` or `check`.
        #[arg(value_parser = ["hand-eye", "surface", "check"])]
        run: String,
        /// Hand-eye: views to capture.
        #[arg(long)]
        poses: Option<usize>,
        /// Hand-eye and check: the target's geometry file (default: the built-in board).
        #[arg(long)]
        target: Option<PathBuf>,
        /// Surface and check: views to look from (repeat; default: every view of the cell).
        #[arg(long)]
        view: Vec<String>,
        /// Seeds the views' directions and the plane search (default: the cell's seed).
        #[arg(long)]
        seed: Option<u64>,
        /// Hand-eye and surface: where the result goes (an existing file is kept beside it,
        /// time-stamped); without it nothing is written.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Stop the arm now and end the pick, calibration or self-learning in progress (the
    /// gripper keeps what it holds).
    Stop,
    /// Simulated cells only: make the gripper slip, to try how a client copes.
    SimSlip {
        /// `next-grasp` (the next grasp closes on nothing) or `now` (the object held falls).
        #[arg(value_parser = ["next-grasp", "now"])]
        when: String,
    },
    /// Subscribe to the pose service and print estimates as they arrive.
    Poses {
        /// Stop after this many estimates.
        #[arg(long, default_value_t = 1)]
        count: usize,
    },
    /// Subscribe to the camera and print frame headers and latency as they arrive.
    Frames {
        /// The camera id.
        #[arg(long, default_value = "wrist")]
        camera: String,
        /// Stop after this many frames.
        #[arg(long, default_value_t = 10)]
        count: usize,
    },
}

pub fn run(args: ClientArgs) -> anyhow::Result<i32> {
    let name = match &args.name {
        Some(n) => n.clone(),
        None => {
            physcell::config::load_cell_config(&args.cell)
                .with_context(|| format!("reading the cell name from {}", args.cell.display()))?
                .name
        }
    };
    let names = ServiceNames::new(&name)?;
    let timeout = Duration::from_secs_f64(args.timeout);
    let command = match args.command {
        ClientCommand::Status => Command::Status,
        ClientCommand::Estimate { view } => Command::Estimate { view },
        ClientCommand::Move { view } => Command::MoveToView { view },
        ClientCommand::Gripper { action } if action == "open" => Command::OpenGripper,
        ClientCommand::Gripper { .. } => Command::CloseGripper,
        ClientCommand::Record {
            action,
            out,
            profile,
            images,
        } if action == "start" => {
            let path = out.map(|p| absolute(&p).display().to_string());
            let request = serde_json::json!({ "path": path, "profile": profile, "images": images });
            Command::StartRecording {
                request: Some(request.to_string()),
            }
        }
        ClientCommand::Record { .. } => Command::StopRecording,
        ClientCommand::Selflearn { action, settings } if action == "start" => {
            Command::StartSelfLearning { settings }
        }
        ClientCommand::Selflearn { .. } => Command::StopSelfLearning,
        ClientCommand::Pick {
            object,
            instance,
            estimate,
            index,
            place,
            at,
            view,
        } => {
            let at = at.as_deref().map(parse_at).transpose()?;
            let request = json!({
                "object": object, "instance": instance, "estimate": estimate, "index": index,
                "place": place, "at": at, "view": view,
            });
            Command::Pick {
                request: without_nulls(request).to_string(),
            }
        }
        ClientCommand::Calib {
            run,
            poses,
            target,
            view,
            seed,
            out,
        } => {
            let request = json!({
                "run": run, "poses": poses, "seed": seed,
                "target": target.map(|p| absolute(&p)), "out": out.map(|p| absolute(&p)),
                "views": view,
            });
            Command::Calibrate {
                request: without_nulls(request).to_string(),
            }
        }
        ClientCommand::Stop => Command::Stop,
        ClientCommand::SimSlip { when } => Command::SimSlip { when },
        ClientCommand::Poses { count } => return poses(&names, count, timeout, args.json),
        ClientCommand::Frames { camera, count } => {
            return frames(&names, &camera, count, timeout, args.json);
        }
    };
    let client = ControlClient::connect(&names)?;
    let reply = client.call(&command, timeout)?;
    print_reply(&command, &reply, args.json);
    Ok(if reply.ok { 0 } else { 1 })
}

/// A request with its absent options left out, not sent as nulls.
fn without_nulls(request: serde_json::Value) -> serde_json::Value {
    let fields: serde_json::Map<String, serde_json::Value> = request
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(_, v)| !v.is_null())
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    serde_json::Value::Object(fields)
}

/// `x,y` or `x,y,yaw` as numbers.
fn parse_at(text: &str) -> anyhow::Result<Vec<f64>> {
    let values = text
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<Vec<f64>, _>>()
        .with_context(|| format!("--at {text:?}: give x,y or x,y,yaw in numbers"))?;
    if !(2..=3).contains(&values.len()) {
        bail!("--at {text:?}: give x,y or x,y,yaw");
    }
    Ok(values)
}

/// The daemon may run in another folder: the paths a request names are made absolute here.
fn absolute(path: &std::path::Path) -> PathBuf {
    std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf())
}

fn print_reply(command: &Command, reply: &Reply, json_out: bool) {
    if json_out || !reply.ok {
        let text = serde_json::to_string_pretty(&reply.body).unwrap_or_default();
        if reply.ok {
            println!("{text}");
        } else {
            let error = reply.body["error"].as_str().unwrap_or(text.as_str());
            match reply.body["reason"].as_str() {
                // A pick that ran: its reason, and the whole report for a client to read.
                Some(reason) if !json_out => eprintln!("error ({reason}): {error}"),
                Some(_) => println!("{text}"),
                None => eprintln!("error: {error}"),
            }
        }
        return;
    }
    let b = &reply.body;
    match command {
        Command::Estimate { .. } => {
            println!(
                "estimate {} on frame {}: {} objects in {:.2} s",
                b["estimate_id"],
                b["frame_id"],
                b["objects"].as_array().map_or(0, Vec::len),
                b["seconds"].as_f64().unwrap_or(f64::NAN)
            );
            for line in estimate_lines(b) {
                println!("  {line}");
            }
        }
        Command::Pick { .. } => {
            let o = &b["object"];
            println!(
                "placed {} (estimate {}, score {:.2}) at {}: {:.1} mm from the release, cycle {:.1} s ({:.1} s estimating)",
                o["name"].as_str().unwrap_or("?"),
                o["estimate_id"],
                b["object"]["score"].as_f64().unwrap_or(f64::NAN),
                b["placement"].as_str().unwrap_or("?"),
                1000.0 * b["placement_offset_m"].as_f64().unwrap_or(f64::NAN),
                b["cycle_s"].as_f64().unwrap_or(f64::NAN),
                b["estimate_s"].as_f64().unwrap_or(f64::NAN),
            );
            for p in b["phases"].as_array().into_iter().flatten() {
                println!(
                    "  {:<14} {:.2} s",
                    p["name"].as_str().unwrap_or("?"),
                    p["seconds"].as_f64().unwrap_or(f64::NAN)
                );
            }
        }
        Command::Calibrate { request } => print_calibration(request, b),
        _ => println!("{}", serde_json::to_string_pretty(b).unwrap_or_default()),
    }
}

/// A calibration's answer in the words `physcell calib` prints.
fn print_calibration(request: &str, answer: &serde_json::Value) {
    let run = serde_json::from_str::<serde_json::Value>(request).unwrap_or_default()["run"]
        .as_str()
        .unwrap_or_default()
        .to_owned();
    let report = match run.as_str() {
        "hand-eye" => {
            serde_json::from_value::<HandEyeReport>(answer.clone()).map(|r| r.to_string())
        }
        "surface" => serde_json::from_value::<SurfaceReport>(answer.clone()).map(|r| r.to_string()),
        _ => serde_json::from_value::<CheckReport>(answer.clone()).map(|r| r.to_string()),
    };
    match report {
        Ok(text) => println!("{text}"),
        Err(_) => println!(
            "{}",
            serde_json::to_string_pretty(answer).unwrap_or_default()
        ),
    }
    if let Ok(truth) = serde_json::from_value::<AgainstTruth>(answer["truth"].clone()) {
        println!("{truth}");
    }
    if let Ok(written) = serde_json::from_value::<Written>(answer.clone())
        && written.written.is_some()
    {
        println!("{written}");
        if let Some(note) = answer["in_use"].as_str() {
            println!("{note}");
        }
    }
}

/// One line per object of an estimate reply: name, score, position and — on a simulated
/// cell — the error against the simulator's truth.
pub fn estimate_lines(reply: &serde_json::Value) -> Vec<String> {
    let number = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    reply["objects"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|o| {
            let t = &o["translation"];
            let err = &o["sim_truth_error"];
            let truth = if err.is_null() {
                "no such object in the simulated world (a false detection)".to_string()
            } else {
                format!(
                    "{:.1}° {:.1} mm from the simulator's truth",
                    number(&err["rotation_deg"]),
                    number(&err["translation_mm"])
                )
            };
            format!(
                "{:<32} score {:.2}  xyz [{:.3}, {:.3}, {:.3}] m  {truth}",
                o["name"].as_str().unwrap_or("?"),
                number(&o["score"]),
                number(&t[0]),
                number(&t[1]),
                number(&t[2]),
            )
        })
        .collect()
}

/// Prints `count` estimates from the pose service (the latest one first: the service keeps
/// it for late subscribers).
fn poses(
    names: &ServiceNames,
    count: usize,
    timeout: Duration,
    json_out: bool,
) -> anyhow::Result<i32> {
    let node = node(&format!("physcell-poses-{}", std::process::id()))?;
    let service = pose_service(&node, names, false)
        .with_context(|| format!("no daemon publishes {}", names.poses()))?;
    let subscriber = service
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{}: subscriber: {e:?}", names.poses()))?;
    take(
        count,
        timeout,
        &names.poses(),
        "estimates",
        Duration::from_millis(2),
        || {
            let sample = subscriber
                .receive()
                .map_err(|e| anyhow::anyhow!("{}: receive: {e:?}", names.poses()))?;
            Ok(sample.map(|s| print_poses(s.payload(), json_out)).is_some())
        },
    )?;
    Ok(0)
}

/// Calls `next` until it has handled `count` items (it returns whether it handled one),
/// sleeping `poll` between empty calls; fails after `timeout`, naming `service` and how many
/// `what` arrived.
fn take(
    count: usize,
    timeout: Duration,
    service: &str,
    what: &str,
    poll: Duration,
    mut next: impl FnMut() -> anyhow::Result<bool>,
) -> anyhow::Result<()> {
    let started = Instant::now();
    let mut seen = 0;
    while seen < count {
        if next()? {
            seen += 1;
        } else if started.elapsed() > timeout {
            bail!("{service}: {seen} of {count} {what} within {timeout:?}");
        } else {
            std::thread::sleep(poll);
        }
    }
    Ok(())
}

fn print_poses(p: &PoseArrayV1, json_out: bool) {
    if json_out {
        let poses: Vec<_> = p
            .used()
            .iter()
            .map(|e| {
                json!({
                    "object_id": e.object_id, "instance": e.instance, "status": e.status,
                    "score": e.score, "frame_id": e.frame_id,
                    "world": {"translation": e.world.translation, "rotation_xyzw": e.world.rotation_xyzw},
                    "camera": {"translation": e.camera.translation, "rotation_xyzw": e.camera.rotation_xyzw},
                })
            })
            .collect();
        println!(
            "{}",
            json!({"estimate_id": p.estimate_id, "frame_id": p.frame_id, "seconds": p.seconds, "poses": poses})
        );
        return;
    }
    println!(
        "estimate {} (frame {}, {:.2} s): {} poses",
        p.estimate_id, p.frame_id, p.seconds, p.count
    );
    for e in p.used() {
        let [x, y, z] = e.world.translation;
        println!(
            "  object {:>3} #{}  score {:.2}  status {}  world xyz [{x:.4}, {y:.4}, {z:.4}]",
            e.object_id, e.instance, e.score, e.status
        );
    }
}

/// Prints `count` frame headers with their publish → receive latency.
fn frames(
    names: &ServiceNames,
    camera: &str,
    count: usize,
    timeout: Duration,
    json_out: bool,
) -> anyhow::Result<i32> {
    let node = node(&format!("physcell-frames-{}", std::process::id()))?;
    let service = names.rgbd(camera)?;
    let subscriber = FrameSubscriber::new(&node, &service)
        .with_context(|| format!("no daemon publishes {service}"))?;
    take(
        count,
        timeout,
        &service,
        "frames",
        Duration::from_micros(200),
        || {
            let Some(frame) = subscriber.receive()? else {
                return Ok(false);
            };
            let latency_us = unix_ns().saturating_sub(frame.header().publish_unix_ns) as f64 / 1e3;
            let h = *frame.header();
            let valid_depth = frame
                .depth()
                .map_or(0, |d| d.iter().filter(|&&v| v > 0).count());
            if json_out {
                println!(
                    "{}",
                    json!({"frame_id": h.frame_id, "width": h.width, "height": h.height,
                       "latency_us": latency_us, "valid_depth_pixels": valid_depth,
                       "camera_translation": h.camera_pose.translation})
                );
            } else {
                println!(
                    "frame {:>5}  {}×{}  {valid_depth} depth pixels  latency {latency_us:.0} µs",
                    h.frame_id, h.width, h.height
                );
            }
            Ok(true)
        },
    )?;
    Ok(0)
}
