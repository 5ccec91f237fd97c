//! MCAP recordings: a real recording (frames, joint states, an estimate), mutated, opened
//! and read back (`Recording::open`, its frames, estimates and topics).

use std::collections::BTreeSet;
use std::sync::OnceLock;

use physcell::record::{RecorderOptions, Recording};
use proptest::prelude::*;

use super::{edits, mutate};
use crate::common::seeded;

fn recording() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        crate::ipc::record::write(&path, 4, &RecorderOptions::default());
        std::fs::read(&path).unwrap()
    })
}

proptest! {
    #![proptest_config(seeded(64))]

    #[test]
    fn mutated_recordings_never_panic((e, t) in edits()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.mcap");
        std::fs::write(&path, mutate(recording(), &e, t)).unwrap();
        if let Ok(r) = Recording::open(&path) {
            let _ = r.topic_counts();
            let _ = r.estimates();
            let _ = r.frames("wrist", None::<&BTreeSet<u64>>);
        }
    }
}
