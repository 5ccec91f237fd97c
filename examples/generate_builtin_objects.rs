//! Regenerates the built-in object library with the committed seed:
//! `cargo run --example generate_builtin_objects [OUT_DIR]` (default: `sim/objects`).

use std::path::PathBuf;

use physcell::objects::{BUILTIN_SEED, generate_builtin_library};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("sim/objects"));
    generate_builtin_library(&out, BUILTIN_SEED)?;
    println!("wrote {}", out.display());
    Ok(())
}
