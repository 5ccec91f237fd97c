//! IPC control requests: any bytes a client may put in a `ControlRequestV1` (any kind, any
//! length field, any text, any number) decode to a command or a `BadRequest`.

use physcell::ipc::control::Command;
use physcell::ipc::layout::{CONTROL_TEXT_BYTES, ControlRequestV1};
use proptest::prelude::*;

use crate::common::seeded;

proptest! {
    #![proptest_config(seeded(512))]

    #[test]
    fn any_request_decodes_or_is_refused(
        kind in prop_oneof![0u32..12, any::<u32>()],
        text_len in prop_oneof![0u32..80, any::<u32>()],
        value in any::<f64>(),
        text in prop::collection::vec(any::<u8>(), 0..80),
        json in any::<bool>(),
    ) {
        let mut request = ControlRequestV1 {
            kind,
            text_len,
            value,
            text: [0; CONTROL_TEXT_BYTES],
        };
        // Half the time the text is a JSON-looking document, as a settings argument would be.
        let text = if json {
            let mut t = b"{\"rounds\": ".to_vec();
            t.extend_from_slice(&text);
            t
        } else {
            text
        };
        request.text[..text.len()].copy_from_slice(&text);
        let _ = Command::decode(&request);
    }
}
