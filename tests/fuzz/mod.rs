//! Seeded never-panic properties for every reader a user's file reaches: meshes, MCAP
//! recordings, ONNX models, BOP scenes, cell files, object folders and IPC requests. Each
//! mutates a real file (truncations, byte edits, insertions, deletions) and asks the reader for
//! it: `Ok` or `Err` are both fine, a panic fails the property.

use proptest::prelude::*;

mod cells;
mod meshes;
mod models;
mod objects;
mod recordings;
mod requests;
mod scenes;

/// One edit: where (a fraction of the file, or of its first 512 bytes where the headers and
/// counts live), a byte value, and what to do.
#[derive(Debug, Clone)]
pub struct Edit {
    in_header: bool,
    at: f64,
    value: u8,
    kind: u8,
}

pub fn edits() -> impl Strategy<Value = (Vec<Edit>, Option<f64>)> {
    let edit = (any::<bool>(), 0.0..1.0f64, any::<u8>(), 0u8..4).prop_map(
        |(in_header, at, value, kind)| Edit {
            in_header,
            at,
            value,
            kind,
        },
    );
    (
        prop::collection::vec(edit, 0..6),
        prop::option::of(0.0..1.0f64),
    )
}

pub fn mutate(original: &[u8], edits: &[Edit], truncate: Option<f64>) -> Vec<u8> {
    let mut bytes = original.to_vec();
    for e in edits {
        if bytes.is_empty() {
            break;
        }
        let span = if e.in_header {
            bytes.len().min(512)
        } else {
            bytes.len()
        };
        let i = ((e.at * span as f64) as usize).min(bytes.len() - 1);
        match e.kind {
            0 => bytes[i] = e.value,
            1 => bytes[i] ^= 1 << (e.value % 8),
            2 => bytes.insert(i, e.value),
            _ => {
                let end = (i + 1 + e.value as usize / 8).min(bytes.len());
                bytes.drain(i..end);
            }
        }
    }
    if let Some(t) = truncate {
        bytes.truncate((t * bytes.len() as f64) as usize);
    }
    bytes
}
