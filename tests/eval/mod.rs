//! Tests of scoring estimates and the evaluation scenes (`src/eval`).

mod scenes;
mod scores;
