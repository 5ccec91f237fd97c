//! Tests of the cell description and its loaded, checked form (`src/config`, `src/cell.rs`).

mod cell;
mod errors;
