//! `physcell objects info|export-bop`: object libraries.

use std::path::{Path, PathBuf};

use clap::Subcommand;
use serde_json::json;

use physcell::objects::ObjectLibrary;

#[derive(Debug, Subcommand)]
pub enum ObjectsCommand {
    /// List a library's objects (id, name, size, mass, symmetries) and loading warnings.
    Info {
        /// Library folder (`*/object.toml`).
        #[arg(long, default_value = "sim/objects")]
        library: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Write the library as BOP `models/` (PLY in mm + models_info.json).
    ExportBop {
        /// Library folder.
        #[arg(long, default_value = "sim/objects")]
        library: PathBuf,
        /// Output folder (a `models/` folder is written inside).
        #[arg(long)]
        out: PathBuf,
        /// Print what was written as JSON.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: ObjectsCommand) -> anyhow::Result<i32> {
    match command {
        ObjectsCommand::Info { library, json } => info(&library, json),
        ObjectsCommand::ExportBop { library, out, json } => {
            let lib = ObjectLibrary::load(&library)?;
            lib.export_bop(&out)?;
            let models = out.join("models");
            if json {
                println!(
                    "{}",
                    json!({"models": models.display().to_string(), "objects": lib.objects().len()})
                );
            } else {
                println!(
                    "exported {} objects to {}",
                    lib.objects().len(),
                    models.display()
                );
            }
            Ok(0)
        }
    }
}

fn info(dir: &Path, json_out: bool) -> anyhow::Result<i32> {
    let lib = ObjectLibrary::load(dir)?;
    let rows: Vec<_> = lib
        .objects()
        .iter()
        .map(|o| json!({"id": o.id.0, "name": o.name, "diameter_m": o.diameter, "mass_kg": o.mass, "friction": o.friction, "triangles": o.mesh.triangles.len(), "symmetries_discrete": o.symmetries.discrete.len(), "symmetries_continuous": o.symmetries.continuous.len()}))
        .collect();
    if json_out {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({"objects": rows, "warnings": lib.warnings()}))?
        );
    } else {
        for o in lib.objects() {
            println!(
                "{:>3} {:<32} diameter {:>6.1} mm  {:>5.3} kg  {:>5} triangles  symmetries: {} discrete, {} continuous",
                o.id.0,
                o.name,
                o.diameter * 1000.0,
                o.mass,
                o.mesh.triangles.len(),
                o.symmetries.discrete.len(),
                o.symmetries.continuous.len()
            );
        }
        for w in lib.warnings() {
            println!("warning: {w}");
        }
    }
    Ok(0)
}
