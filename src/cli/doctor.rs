//! `physcell doctor`: what this machine gives physcell — the ONNX engine and its library, the
//! shared memory a daemon's frame pool needs, the cell the commands would load and the test
//! corpus — so that a new setup's problems show before a job fails on them.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use physcell::cell::Cell;
use physcell::ipc::frames::{FramePool, SHARED_MEMORY_DIR, free_bytes};
use physcell::onnx::backend::{LIBRARY_VARIABLES, library_candidates};

/// Where the tests look for the full corpus, relative to the repository.
const CORPUS: &str = "../shared/data";

pub fn run(cell_path: &Path, json_out: bool) -> anyhow::Result<i32> {
    let cell = Cell::load(cell_path);
    // The frame pool of the cell's camera; a 640×480 one when the cell does not load.
    let camera = cell.as_ref().map_or((640, 480), |c| {
        (c.config.camera.width, c.config.camera.height)
    });
    let report = json!({
        "version": env!("CARGO_PKG_VERSION"),
        "onnx": onnx(),
        "cell": cell_report(cell_path, &cell),
        "shared_memory": shared_memory(camera),
        "corpus": corpus(),
    });
    if json_out {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_text(&report);
    }
    Ok(0)
}

/// The engine `physcell` would use, the library it loaded (or why none), and where it looked.
fn onnx() -> Value {
    let named: Vec<Value> = LIBRARY_VARIABLES
        .iter()
        .filter_map(|v| {
            std::env::var(v)
                .ok()
                .map(|p| json!({"variable": v, "path": p}))
        })
        .collect();
    let candidates: Vec<String> = library_candidates()
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    match physcell::onnx::backend() {
        Ok(b) => json!({
            "engine": b.kind.name(),
            "library": match &b.kind {
                physcell::onnx::BackendKind::OnnxRuntime(path) => json!(path.display().to_string()),
                physcell::onnx::BackendKind::Tract => Value::Null,
            },
            "named": named,
            "found": candidates,
        }),
        Err(e) => {
            json!({"engine": null, "error": e.to_string(), "named": named, "found": candidates})
        }
    }
}

/// The cell the commands would load (`--cell`, `PHYSCELL_CELL`, or the built-in one).
fn cell_report(path: &Path, cell: &Result<Cell, physcell::cell::CellError>) -> Value {
    match cell {
        Ok(cell) => json!({
            "path": path.display().to_string(),
            "name": cell.config.name,
            "camera": [cell.config.camera.width, cell.config.camera.height],
            "views": cell.views.len(),
        }),
        Err(e) => json!({"path": path.display().to_string(), "error": e.to_string()}),
    }
}

/// The free space of the shared-memory file system against what a daemon with a
/// `width × height` camera needs.
fn shared_memory((width, height): (u32, u32)) -> Value {
    let pool = FramePool::new(width, height);
    let free = free_bytes(Path::new(SHARED_MEMORY_DIR));
    json!({
        "dir": SHARED_MEMORY_DIR,
        "free_bytes": free,
        "frame_pool_bytes": pool.bytes(),
        "frame_pool": format!("{} frames of {width}×{height}: {}", pool.frames, FramePool::formula()),
        "daemon_bytes": pool.daemon_bytes(),
        "enough": free.map(|f| f >= pool.daemon_bytes()),
    })
}

/// Whether the full test corpus is beside the repository.
fn corpus() -> Value {
    let path = PathBuf::from(CORPUS);
    json!({"path": CORPUS, "found": path.is_dir()})
}

fn print_text(r: &Value) {
    let s = |v: &Value| v.as_str().unwrap_or("?").to_owned();
    println!("physcell {}", s(&r["version"]));
    let onnx = &r["onnx"];
    match onnx["engine"].as_str() {
        Some("onnxruntime") => println!("ONNX: ONNX Runtime, {}", s(&onnx["library"])),
        Some(engine) => println!(
            "ONNX: {engine} (no ONNX Runtime library found; models run, ~10× slower: see the README's Requirements)"
        ),
        None => println!("ONNX: none: {}", s(&onnx["error"])),
    }
    let cell = &r["cell"];
    match cell["error"].as_str() {
        Some(e) => println!("cell {}: does not load: {e}", s(&cell["path"])),
        None => println!(
            "cell {} ({}): camera {}×{}, {} views",
            s(&cell["name"]),
            s(&cell["path"]),
            cell["camera"][0],
            cell["camera"][1],
            cell["views"]
        ),
    }
    let shm = &r["shared_memory"];
    let mb = |v: &Value| {
        v.as_f64()
            .map_or("?".into(), |b| format!("{:.0} MB", b / 1e6))
    };
    println!(
        "shared memory {}: {} free, a daemon needs {} (its frame pool {}: {}){}",
        s(&shm["dir"]),
        mb(&shm["free_bytes"]),
        mb(&shm["daemon_bytes"]),
        mb(&shm["frame_pool_bytes"]),
        s(&shm["frame_pool"]),
        if shm["enough"] == json!(false) {
            " — TOO LITTLE: physcelld will refuse to start"
        } else {
            ""
        }
    );
    println!(
        "test corpus {}: {}",
        s(&r["corpus"]["path"]),
        if r["corpus"]["found"] == json!(true) {
            "found"
        } else {
            "not found (the tests that need it say so and skip)"
        }
    );
}
