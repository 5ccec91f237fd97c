//! `physcell calib`: the calibration target to print, and a cell's hand-eye, resting surface
//! and drift check.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, Subcommand};
use serde_json::json;

use physcell::assembly::calibration::{SimHandEye, sim_check, sim_hand_eye, sim_surface};
use physcell::calib::procedure::HandEyeOptions;
use physcell::calib::report::{
    AgainstTruth, CheckReport, HandEyeReport, PoseReport, SurfaceReport, Written, answer,
};
use physcell::calib::result_file::check_destination;
use physcell::calib::surface::SurfaceOptions;
use physcell::calib::tags::Tag36h11;
use physcell::calib::target::AprilGrid;
use physcell::cell::Cell;
use physcell::geometry::mesh::Texture;
use physcell::geometry::mesh_io::{encode_png, write_atomically};

#[derive(Debug, Subcommand)]
pub enum CalibCommand {
    /// Write the calibration target to print (PDF at true size, or PNG at `--dpi`) and its
    /// geometry file beside it (`<stem>.toml`, what `--target` reads).
    Target(TargetArgs),
    /// Calibrate the camera on the flange: views of the target from well-spread directions,
    /// AX = XB by two methods, refined by reprojection error; written with its provenance.
    HandEye(HandEyeArgs),
    /// Measure the resting surface from depth (RANSAC, then least squares) at the cell's
    /// views, which must agree; written as `surface.toml` with its provenance.
    Surface(SurfaceArgs),
    /// Has the cell drifted? The target seen from a few views with the current calibration:
    /// how far apart the views put its corners, mm.
    Check(CheckArgs),
}

#[derive(Debug, Args)]
pub struct SurfaceArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// Views to measure from (repeat; default: every view of the cell).
    #[arg(long)]
    view: Vec<String>,
    /// The target's geometry file: the board left out of the fit where a view sees it (it
    /// lies on the surface after a hand-eye run); default: the built-in board.
    #[arg(long)]
    target: Option<PathBuf>,
    /// Where the result goes (an existing file is kept beside it, time-stamped).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seeds the simulated camera's noise and the plane search.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// The target's geometry file; default: the built-in board.
    #[arg(long)]
    target: Option<PathBuf>,
    /// Views to check from (repeat; default: every view of the cell).
    #[arg(long)]
    view: Vec<String>,
    /// Seeds the simulated camera's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
pub struct TargetArgs {
    /// The print: `.pdf` (vector, true size) or `.png`.
    #[arg(long)]
    out: PathBuf,
    /// Rows of tags.
    #[arg(long, default_value_t = AprilGrid::default().rows)]
    rows: usize,
    /// Tags per row.
    #[arg(long, default_value_t = AprilGrid::default().cols)]
    cols: usize,
    /// Side of a tag's black square, m.
    #[arg(long, default_value_t = AprilGrid::default().tag_size)]
    tag_size: f64,
    /// Gap between tags as a fraction of the tag size.
    #[arg(long, default_value_t = AprilGrid::default().spacing_ratio)]
    spacing: f64,
    /// The first tag id.
    #[arg(long, default_value_t = 0)]
    first_id: usize,
    /// Resolution of a PNG, dots per inch.
    #[arg(long, default_value_t = 300.0)]
    dpi: f64,
}

#[derive(Debug, Args)]
pub struct HandEyeArgs {
    /// Cell description.
    #[arg(long, env = "PHYSCELL_CELL", default_value = "sim/cell.toml")]
    cell: PathBuf,
    /// Views to capture.
    #[arg(long, default_value_t = 15)]
    poses: usize,
    /// The target's geometry file (`calib target` writes one); default: the built-in board.
    #[arg(long)]
    target: Option<PathBuf>,
    /// Where the result goes (an existing file is kept beside it, time-stamped); without it
    /// nothing is written.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seeds the views and the simulated camera's noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// How the board lies on the simulated surface: turned by this much, degrees.
    #[arg(long, default_value_t = 0.0)]
    board_yaw: f64,
    /// The board the simulated world holds, if not the one `--target` describes (a way to
    /// see what a wrong target file does).
    #[arg(long)]
    sim_board: Option<PathBuf>,
    /// Write each view as `view-NN.png` here: the detected corners in green, where the
    /// result puts them in red (a refused view framed in red).
    #[arg(long)]
    images: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(command: CalibCommand) -> anyhow::Result<i32> {
    match command {
        CalibCommand::Target(args) => target(&args),
        CalibCommand::HandEye(args) => hand_eye(&args),
        CalibCommand::Surface(args) => surface(&args),
        CalibCommand::Check(args) => check(&args),
    }
}

/// The cell, refused unless it runs on the simulator (the only backend this build has).
fn sim_cell(path: &Path) -> anyhow::Result<Cell> {
    let cell = Cell::load(path)?;
    if cell.config.daemon.backend != "sim" {
        bail!(
            "{}: calibrating runs on the simulated cell only in this build ([daemon] backend = {:?})",
            path.display(),
            cell.config.daemon.backend
        );
    }
    Ok(cell)
}

/// The board `path` describes; the built-in one without it.
fn target_grid(path: &Option<PathBuf>) -> anyhow::Result<AprilGrid> {
    Ok(match path {
        Some(path) => AprilGrid::load(path)?,
        None => AprilGrid::default(),
    })
}

fn surface(args: &SurfaceArgs) -> anyhow::Result<i32> {
    let cell = sim_cell(&args.cell)?;
    if let Some(out) = &args.out {
        check_destination(out).context("--out")?;
    }
    let mut options = SurfaceOptions::default();
    options.plane.seed = args.seed;
    let result = sim_surface(
        &cell,
        &target_grid(&args.target)?,
        &args.view,
        &options,
        args.seed,
    )?;
    let report = SurfaceReport::of(&result.run);
    let written = report.write(
        args.out.as_deref(),
        &result.run.surface_pose,
        "physcell calib surface",
        &args.cell,
    )?;
    let truth = json!({
        "surface": PoseReport::from(&result.truth),
        "before": result.before,
        "after": result.after,
    });
    let against = AgainstTruth {
        before: result.before,
        after: result.after,
    };
    print_result(&report, truth, &against, &written, args.json);
    Ok(0)
}

fn check(args: &CheckArgs) -> anyhow::Result<i32> {
    let cell = sim_cell(&args.cell)?;
    let grid = target_grid(&args.target)?;
    let report = CheckReport::of(&sim_check(&cell, &grid, &args.view, args.seed)?);
    if args.json {
        println!("{}", serde_json::to_value(&report)?);
    } else {
        println!("{report}");
    }
    Ok(0)
}

fn target(args: &TargetArgs) -> anyhow::Result<i32> {
    let grid = AprilGrid {
        rows: args.rows,
        cols: args.cols,
        tag_size: args.tag_size,
        spacing_ratio: args.spacing,
        first_id: args.first_id,
    }
    .validated("the command line")?;
    let family = Tag36h11::new();
    let extension = args
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let print = match extension.as_deref() {
        Some("pdf") => grid.pdf(&family),
        Some("png") => {
            if !(args.dpi.is_finite() && (30.0..=2400.0).contains(&args.dpi)) {
                bail!("--dpi {}: must be 30 to 2400", args.dpi);
            }
            let (width, height, grey) = grid.raster(&family, args.dpi / 0.0254);
            encode_png(&Texture {
                width: width as u32,
                height: height as u32,
                rgb: grey.iter().flat_map(|&g| [g; 3]).collect(),
            })?
        }
        _ => bail!(
            "--out {}: the print is a .pdf or a .png",
            args.out.display()
        ),
    };
    let geometry = args.out.with_extension("toml");
    write_atomically(&args.out, |w| w.write_all(&print))
        .with_context(|| args.out.display().to_string())?;
    write_atomically(&geometry, |w| w.write_all(grid.to_toml().as_bytes()))
        .with_context(|| geometry.display().to_string())?;
    let (lo, hi) = grid.bounds();
    println!(
        "{}: {}×{} tag36h11 tags of {:.1} mm (ids {}–{}), board {:.0} × {:.0} mm; geometry in {}",
        args.out.display(),
        grid.rows,
        grid.cols,
        grid.tag_size * 1000.0,
        grid.ids().start,
        grid.ids().end - 1,
        (hi[0] - lo[0]) * 1000.0,
        (hi[1] - lo[1]) * 1000.0,
        geometry.display()
    );
    Ok(0)
}

fn hand_eye(args: &HandEyeArgs) -> anyhow::Result<i32> {
    let cell = sim_cell(&args.cell)?;
    let grid = target_grid(&args.target)?;
    let printed = match &args.sim_board {
        Some(_) => target_grid(&args.sim_board)?,
        None => grid,
    };
    if let Some(out) = &args.out {
        check_destination(out).context("--out")?;
    }
    if args.poses < 3 {
        bail!(
            "--poses {}: at least 3 views are needed (two motions)",
            args.poses
        );
    }
    let options = HandEyeOptions {
        poses: args.poses,
        seed: args.seed,
        ..HandEyeOptions::default()
    };
    let bar = super::progress::views_bar(args.poses);
    let result = sim_hand_eye(
        &cell,
        &grid,
        &printed,
        args.board_yaw.to_radians(),
        &options,
        args.seed,
        |done, _| bar.set_position(done as u64),
    )?;
    bar.finish_and_clear();
    if let Some(dir) = &args.images {
        write_overlays(dir, &cell, &result)?;
    }
    let report = HandEyeReport::of(&result.run);
    let written = report.write(
        args.out.as_deref(),
        &result.run.refined.flange_camera,
        "physcell calib hand-eye",
        &args.cell,
    )?;
    let truth = json!({
        "flange_camera": PoseReport::from(&result.true_hand_eye),
        "before": result.before,
        "after": result.after,
        "target_after": result.target_error,
    });
    let against = AgainstTruth {
        before: result.before,
        after: result.after,
    };
    print_result(&report, truth, &against, &written, args.json);
    Ok(0)
}

/// `view-NN.png` for each capture: the grey image, detected corners as green crosses, the
/// corners where the refined hand-eye and board pose put them as red dots; a refused view
/// framed in red.
fn write_overlays(dir: &Path, cell: &Cell, result: &SimHandEye) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    let run = &result.run;
    let k = physcell::calib::pnp::Intrinsics::from(&cell.config.camera);
    for (i, capture) in run.captures.iter().enumerate() {
        let (w, h) = capture.size;
        let mut rgb: Vec<u8> = capture.gray.iter().flat_map(|&g| [g; 3]).collect();
        let mut put = |x: i64, y: i64, c: [u8; 3]| {
            if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                let o = 3 * (y as usize * w + x as usize);
                rgb[o..o + 3].copy_from_slice(&c);
            }
        };
        match &capture.view {
            Ok(view) => {
                let camera_target = (capture.base_flange * run.refined.flange_camera).inverse()
                    * run.refined.base_target;
                for c in &view.correspondences {
                    let (x, y) = (c.image.x.round() as i64, c.image.y.round() as i64);
                    for d in -3..=3 {
                        put(x + d, y, [0, 220, 0]);
                        put(x, y + d, [0, 220, 0]);
                    }
                    if let Some(p) = physcell::calib::pnp::project(&k, &(camera_target * c.target))
                    {
                        let (x, y) = (p.x.round() as i64, p.y.round() as i64);
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            put(x + dx, y + dy, [230, 0, 0]);
                        }
                    }
                }
            }
            Err(_) => {
                for x in 0..w as i64 {
                    for t in 0..4 {
                        put(x, t, [230, 0, 0]);
                        put(x, h as i64 - 1 - t, [230, 0, 0]);
                    }
                }
                for y in 0..h as i64 {
                    for t in 0..4 {
                        put(t, y, [230, 0, 0]);
                        put(w as i64 - 1 - t, y, [230, 0, 0]);
                    }
                }
            }
        }
        let png = encode_png(&Texture {
            width: w as u32,
            height: h as u32,
            rgb,
        })?;
        let path = dir.join(format!("view-{i:02}.png"));
        write_atomically(&path, |out| out.write_all(&png))
            .with_context(|| path.display().to_string())?;
    }
    Ok(())
}

/// A run's result: as JSON with the simulator's `truth` and where it went, or as lines.
fn print_result(
    report: &(impl serde::Serialize + std::fmt::Display),
    truth: serde_json::Value,
    against: &AgainstTruth,
    written: &Written,
    json_out: bool,
) {
    if json_out {
        println!("{}", answer(report, Some(truth), written));
        return;
    }
    println!("{report}\n{against}");
    if written.written.is_some() {
        println!("{written}");
    }
}
