//! ONNX models: the engine that runs them ([`backend`](mod@backend): ONNX Runtime loaded at run time, or
//! tract) and the file format itself ([`model_file`]: read a model's metadata and shapes,
//! write the trainer's graphs).

pub mod backend;
pub mod model_file;

pub use backend::{Backend, BackendError, BackendKind, backend, prefer};
