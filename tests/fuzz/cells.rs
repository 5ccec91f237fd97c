//! Cell files: the built-in cell's TOML (with every path made absolute, so a mutation that
//! parses goes on to load the robot, calibration and objects), mutated and loaded
//! (`Cell::load`).

use physcell::cell::Cell;
use proptest::prelude::*;

use super::{edits, mutate};
use crate::common::seeded;

proptest! {
    #![proptest_config(seeded(48))]

    #[test]
    fn mutated_cell_files_never_panic((e, t) in edits()) {
        let cell = crate::common::test_cell("fuzz", None);
        let text = std::fs::read(&cell.path).unwrap();
        let mutated = cell.path.with_file_name("mutated.toml");
        std::fs::write(&mutated, mutate(&text, &e, t)).unwrap();
        let _ = Cell::load(&mutated);
    }
}
