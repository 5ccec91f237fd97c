//! `physcell sim render|drop`: the simulated world from the command line.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Subcommand;
use serde_json::json;

use super::args::numbers_n;
use physcell::cell::Cell;
use physcell::config::Domain;
use physcell::dataset::bop::{encode_png_u8, encode_png_u16, write_atomic, write_json_atomic};
use physcell::geometry::{matrix_row_major, quat_wxyz};
use physcell::sim::snapshot::{DroppedObjects, Snapshot, SnapshotError, snapshot};

#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Drop objects on the cell's surface and render what the wrist camera sees.
    Render(RenderArgs),
    /// Drop objects on the cell's surface and write where they came to rest.
    Drop(DropArgs),
}

#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// Arm joints `q1,...` (rad), or `--view`.
    #[arg(long, allow_hyphen_values = true, conflicts_with = "view")]
    joints: Option<String>,
    /// A named viewpoint of the cell (default: the first).
    #[arg(long)]
    view: Option<String>,
    /// Number of objects dropped (a random subset of the library).
    #[arg(long, default_value_t = 5)]
    objects: usize,
    /// Seed of the drop, lighting and sensor noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Sensor domain file (default: the cell's `[sim] camera_domain`).
    #[arg(long)]
    domain: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Print what was written as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, clap::Args)]
pub struct DropArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// Number of objects dropped.
    #[arg(long, default_value_t = 5)]
    objects: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output JSON file.
    #[arg(long)]
    out: PathBuf,
    /// Also print the poses as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(command: SimCommand) -> anyhow::Result<i32> {
    match command {
        SimCommand::Render(args) => render(&args),
        SimCommand::Drop(args) => drop_command(&args),
    }
}

fn placements_json(dropped: &DroppedObjects) -> Vec<serde_json::Value> {
    dropped
        .placements
        .iter()
        .zip(dropped.names())
        .enumerate()
        .map(|(i, (p, name))| {
            let t = p.pose.translation.vector;
            json!({"instance": i + 1, "obj_id": p.object_id.0, "name": name, "resting": p.resting, "xyz": [t.x, t.y, t.z], "wxyz": quat_wxyz(&p.pose), "T_world_object": matrix_row_major(&p.pose).to_vec()})
        })
        .collect()
}

fn drop_command(args: &DropArgs) -> anyhow::Result<i32> {
    let cell = Cell::load(&args.cell)?;
    let dropped = DroppedObjects::new(&cell, args.objects, args.seed)?;
    let resting = dropped.placements.iter().filter(|p| p.resting).count();
    let poses =
        json!({"cell": cell.config.name, "seed": args.seed, "objects": placements_json(&dropped)});
    write_json_atomic(&args.out, &poses)?;
    if args.json {
        println!("{poses}");
    } else {
        println!(
            "dropped {} objects, {resting} at rest on the surface; poses in {}",
            dropped.placements.len(),
            args.out.display()
        );
    }
    Ok(0)
}

fn render(args: &RenderArgs) -> anyhow::Result<i32> {
    let out = &args.out;
    let cell = Cell::load(&args.cell)?;
    let arm_q = match (args.joints.as_deref(), args.view.as_deref()) {
        (Some(j), _) => numbers_n(
            "--joints",
            j,
            cell.arm_variables.len(),
            "one value per arm joint",
        )?,
        (None, Some(name)) => match cell.view(name) {
            Some(v) => v.joints.clone(),
            None => bail!(
                "--view: no viewpoint {name:?}; viewpoints are: {}",
                cell.views
                    .iter()
                    .map(|v| v.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        },
        (None, None) => cell.views[0].joints.clone(),
    };
    let domain = match &args.domain {
        Some(p) => Domain::load(p)?,
        None => cell.camera_domain.clone(),
    };
    let Snapshot {
        frame,
        instances,
        dropped,
    } = match snapshot(&cell, &arm_q, args.objects, args.seed, domain) {
        Err(e @ SnapshotError::Collision(_)) => bail!("--joints: {e}"),
        other => other?,
    };
    let (w, h) = (frame.intrinsics.width, frame.intrinsics.height);
    let colour: Vec<u8> = instances
        .iter()
        .flat_map(|&id| instance_colour(id))
        .collect();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    write_atomic(&out.join("rgb.png"), &encode_png_u8(w, h, 3, &frame.rgb))?;
    write_atomic(&out.join("depth.png"), &encode_png_u16(w, h, &frame.depth))?;
    write_atomic(&out.join("instance.png"), &encode_png_u16(w, h, &instances))?;
    write_atomic(
        &out.join("instance_color.png"),
        &encode_png_u8(w, h, 3, &colour),
    )?;
    write_atomic(
        &out.join("depth_color.png"),
        &encode_png_u8(w, h, 1, &depth_grey(&frame.depth)),
    )?;
    let k = &frame.intrinsics;
    write_json_atomic(
        &out.join("camera.json"),
        &json!({"width": w, "height": h, "cam_K": k.k_matrix().to_vec(), "depth_scale": k.depth_scale, "T_world_camera": matrix_row_major(&frame.camera_pose).to_vec(), "joints": arm_q}),
    )?;
    write_json_atomic(
        &out.join("scene.json"),
        &json!({"cell": cell.config.name, "seed": args.seed, "objects": placements_json(&dropped)}),
    )?;
    let from = args.view.as_deref().unwrap_or(if args.joints.is_some() {
        "joints"
    } else {
        cell.views[0].name.as_str()
    });
    if args.json {
        println!(
            "{}",
            json!({"out": out.display().to_string(), "view": from, "objects": dropped.placements.len(),
                   "files": ["rgb.png", "depth.png", "instance.png", "instance_color.png", "depth_color.png", "camera.json", "scene.json"],
                   "depth_scale": k.depth_scale})
        );
    } else {
        println!(
            "rendered {} objects from {from:?}; wrote rgb.png, depth.png (depth_mm = value × {}), instance.png, instance_color.png, depth_color.png, camera.json, scene.json to {}",
            dropped.placements.len(),
            k.depth_scale,
            out.display()
        );
    }
    Ok(0)
}

/// Depth as an 8-bit image for people: near = bright, far = dark, no return = black, scaled
/// between the 1st and 99th percentile of the valid depths.
fn depth_grey(depth: &[u16]) -> Vec<u8> {
    let mut valid: Vec<u16> = depth.iter().copied().filter(|&d| d > 0).collect();
    if valid.is_empty() {
        return vec![0; depth.len()];
    }
    valid.sort_unstable();
    let (lo, hi) = (
        valid[valid.len() / 100] as f64,
        valid[valid.len() * 99 / 100].max(valid[0] + 1) as f64,
    );
    depth
        .iter()
        .map(|&d| {
            if d == 0 {
                0
            } else {
                (255.0 - 215.0 * ((d as f64 - lo) / (hi - lo)).clamp(0.0, 1.0)) as u8
            }
        })
        .collect()
}

/// A distinct, stable colour per instance id (0 = black).
fn instance_colour(id: u16) -> [u8; 3] {
    if id == 0 {
        return [0; 3];
    }
    let h = (id as u32).wrapping_mul(2_654_435_761);
    [
        (h >> 24) as u8 | 0x40,
        (h >> 16) as u8 | 0x40,
        (h >> 8) as u8 | 0x40,
    ]
}
