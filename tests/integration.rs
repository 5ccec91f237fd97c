//! The integration tests, one module per area of the crate, in one binary: a test binary
//! links the whole crate, so one binary keeps CI's link time and disk down, and libtest
//! spreads the whole suite over the cores rather than one area's tests at a time.
//!
//! Tests that need a process of their own have their own binaries: `allocations` (a counting
//! global allocator), and `onnx_tract`, `onnx_onnxruntime` and `train` (the ONNX engine is
//! chosen once per process).

mod common;

mod architecture;
mod calib;
mod cli;
mod config;
mod daemon;
mod dataset;
mod eval;
mod fuzz;
mod ipc;
mod objects;
mod physics;
mod pose;
mod render;
mod robot;
mod scene_search;
mod selflearn;
mod sim;
