//! Tests of the `physcell` command line end to end (`src/cli`).

mod bench;
mod commands;
mod detect;
mod train;
