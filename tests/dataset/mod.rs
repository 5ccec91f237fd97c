//! Tests of BOP datasets: reading, checking, models and generation (`src/dataset`).

mod bop;
mod bop_models;
mod check;
mod generate;
