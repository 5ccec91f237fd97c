//! Tests of the object library: the built-in catalogue and real meshes (`src/objects`).

mod builtin_library;
mod real_models;
