//! `physcell objects info|import|export-bop`: object libraries.

use std::path::{Path, PathBuf};

use clap::Subcommand;
use serde_json::json;

use physcell::assembly::import::{ImportOptions, Units, import_object};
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
    /// Make a mesh a library object: units checked, shape symmetries found, the folder and
    /// its object.toml written, the convex decomposition cached.
    Import {
        /// The mesh (OBJ with its texture, PLY, STL).
        mesh: PathBuf,
        /// The object's name (a-z, 0-9, '_', '-'): its folder and detector class.
        #[arg(long)]
        name: String,
        /// The file's units: mm, m, or auto (mm when the largest side would exceed 2 m).
        #[arg(long, default_value = "auto")]
        units: String,
        /// Mass, kg [default: the volume × 400 kg/m³].
        #[arg(long)]
        mass: Option<f64>,
        /// Coulomb friction.
        #[arg(long, default_value_t = 0.5)]
        friction: f64,
        /// Library folder (created when new).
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
        ObjectsCommand::Import {
            mesh,
            name,
            units,
            mass,
            friction,
            library,
            json,
        } => import(&mesh, &library, name, &units, mass, friction, json),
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

fn import(
    mesh: &Path,
    library: &Path,
    name: String,
    units: &str,
    mass: Option<f64>,
    friction: f64,
    json_out: bool,
) -> anyhow::Result<i32> {
    let units = match units {
        "mm" => Units::Millimetres,
        "m" => Units::Metres,
        "auto" => Units::Auto,
        other => anyhow::bail!("--units {other:?}: expected mm, m or auto"),
    };
    let options = ImportOptions {
        name,
        units,
        mass,
        friction,
    };
    let done = import_object(mesh, library, &options)?;
    let s = &done.symmetries;
    if json_out {
        println!(
            "{}",
            json!({"folder": done.folder.display().to_string(), "id": done.id.0, "scale": done.scale,
                   "size_m": done.size, "mass_kg": done.mass.0, "mass_estimated": done.mass.1,
                   "symmetries_discrete": s.discrete.len(), "symmetries_continuous": s.continuous.len()})
        );
    } else {
        println!(
            "imported {} as object {} in {}: {:.1} × {:.1} × {:.1} mm ({}), {:.3} kg{}, symmetries: {} discrete, {} continuous",
            mesh.display(),
            done.id.0,
            done.folder.display(),
            done.size[0] * 1000.0,
            done.size[1] * 1000.0,
            done.size[2] * 1000.0,
            if done.scale == 1.0 {
                "read as metres"
            } else {
                "read as millimetres"
            },
            done.mass.0,
            if done.mass.1 { " (estimated)" } else { "" },
            s.discrete.len(),
            s.continuous.len()
        );
    }
    Ok(0)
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
