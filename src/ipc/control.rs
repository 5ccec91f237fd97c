//! The control requests a client sends the daemon, and their wire form
//! ([`ControlRequestV1`] / [`ControlResponseV1`]).
//!
//! A request is a `kind` number with an optional text and number argument; the response is a
//! JSON document. Decoding never panics: an unknown kind, a text that is not UTF-8 or a
//! length past the buffer is a [`BadRequest`] the daemon answers with an error response.

use super::layout::{CONTROL_TEXT_BYTES, ControlRequestV1, ControlResponseV1};

/// The numbers of [`ControlRequestV1::kind`].
pub mod kind {
    /// Daemon health.
    pub const STATUS: u32 = 1;
    /// Estimate the poses now (text: optional view to move to first).
    pub const ESTIMATE: u32 = 2;
    /// Move the camera to a named view (text: the view).
    pub const MOVE_TO_VIEW: u32 = 3;
    /// Open the gripper fully.
    pub const OPEN_GRIPPER: u32 = 4;
    /// Close the gripper (stops on an object).
    pub const CLOSE_GRIPPER: u32 = 5;
    /// Start recording (text: optional MCAP path, or JSON `{"path", "profile": "physcell" |
    /// "ros2", "images": "raw" | "png" | "jpeg"}`; defaults from the cell's `[daemon]`).
    pub const START_RECORDING: u32 = 6;
    /// Stop recording and finish the file.
    pub const STOP_RECORDING: u32 = 7;
    /// Start a self-learning session (text: optional settings JSON).
    pub const START_SELF_LEARNING: u32 = 8;
    /// Stop the self-learning session.
    pub const STOP_SELF_LEARNING: u32 = 9;
    /// Pick an object and place it (text: the request JSON, see the README).
    pub const PICK: u32 = 10;
    /// Stop the arm and end the pick or self-learning in progress (the gripper keeps what it
    /// holds).
    pub const STOP: u32 = 11;
    /// Simulated cells only: make the gripper slip (text: `next-grasp` or `now`).
    pub const SIM_SLIP: u32 = 12;
    /// Calibrate the cell: hand-eye, surface or drift check (text: the request JSON, see
    /// the README).
    pub const CALIBRATE: u32 = 13;
}

/// A control request.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// See [`kind::STATUS`].
    Status,
    /// See [`kind::ESTIMATE`].
    Estimate {
        /// Move here first.
        view: Option<String>,
    },
    /// See [`kind::MOVE_TO_VIEW`].
    MoveToView {
        /// The view's name in the cell file.
        view: String,
    },
    /// See [`kind::OPEN_GRIPPER`].
    OpenGripper,
    /// See [`kind::CLOSE_GRIPPER`].
    CloseGripper,
    /// See [`kind::START_RECORDING`].
    StartRecording {
        /// The MCAP path, or JSON `{"path", "profile", "images"}` (each optional); `None`
        /// for a new file in the recording folder as the cell file says.
        request: Option<String>,
    },
    /// See [`kind::STOP_RECORDING`].
    StopRecording,
    /// See [`kind::START_SELF_LEARNING`].
    StartSelfLearning {
        /// The session's settings as JSON (see the README), `None` for the defaults.
        settings: Option<String>,
    },
    /// See [`kind::STOP_SELF_LEARNING`].
    StopSelfLearning,
    /// See [`kind::PICK`].
    Pick {
        /// The request as JSON.
        request: String,
    },
    /// See [`kind::STOP`].
    Stop,
    /// See [`kind::SIM_SLIP`].
    SimSlip {
        /// `next-grasp` or `now`.
        when: String,
    },
    /// See [`kind::CALIBRATE`].
    Calibrate {
        /// The request as JSON.
        request: String,
    },
}

/// Why a request could not be decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum BadRequest {
    /// No such kind.
    #[error("unknown request kind {0}")]
    UnknownKind(u32),
    /// `text_len` is past the text buffer.
    #[error("text_len {0} exceeds the {CONTROL_TEXT_BYTES}-byte text field")]
    TextTooLong(u32),
    /// The text is not UTF-8.
    #[error("the text argument is not UTF-8")]
    NotUtf8,
    /// The kind needs a text argument.
    #[error("request kind {0} needs a text argument")]
    MissingText(u32),
}

impl Command {
    /// The request's kind number.
    pub fn kind(&self) -> u32 {
        match self {
            Command::Status => kind::STATUS,
            Command::Estimate { .. } => kind::ESTIMATE,
            Command::MoveToView { .. } => kind::MOVE_TO_VIEW,
            Command::OpenGripper => kind::OPEN_GRIPPER,
            Command::CloseGripper => kind::CLOSE_GRIPPER,
            Command::StartRecording { .. } => kind::START_RECORDING,
            Command::StopRecording => kind::STOP_RECORDING,
            Command::StartSelfLearning { .. } => kind::START_SELF_LEARNING,
            Command::StopSelfLearning => kind::STOP_SELF_LEARNING,
            Command::Pick { .. } => kind::PICK,
            Command::Stop => kind::STOP,
            Command::SimSlip { .. } => kind::SIM_SLIP,
            Command::Calibrate { .. } => kind::CALIBRATE,
        }
    }

    fn text(&self) -> Option<&str> {
        match self {
            Command::Estimate { view } => view.as_deref(),
            Command::MoveToView { view } => Some(view),
            Command::StartRecording { request } => request.as_deref(),
            Command::StartSelfLearning { settings } => settings.as_deref(),
            Command::Pick { request } => Some(request),
            Command::SimSlip { when } => Some(when),
            Command::Calibrate { request } => Some(request),
            _ => None,
        }
    }

    /// The wire form.
    ///
    /// # Errors
    /// A text argument longer than the field.
    pub fn encode(&self) -> Result<ControlRequestV1, BadRequest> {
        let mut request = ControlRequestV1 {
            kind: self.kind(),
            text_len: 0,
            value: f64::NAN,
            text: [0; CONTROL_TEXT_BYTES],
        };
        if let Some(text) = self.text() {
            let bytes = text.as_bytes();
            if bytes.len() > CONTROL_TEXT_BYTES {
                return Err(BadRequest::TextTooLong(bytes.len() as u32));
            }
            request.text[..bytes.len()].copy_from_slice(bytes);
            request.text_len = bytes.len() as u32;
        }
        Ok(request)
    }

    /// Reads a request.
    ///
    /// # Errors
    /// See [`BadRequest`].
    pub fn decode(request: &ControlRequestV1) -> Result<Command, BadRequest> {
        let text = text_of(&request.text, request.text_len)?;
        let optional = || (!text.is_empty()).then(|| text.to_string());
        let required = || optional().ok_or(BadRequest::MissingText(request.kind));
        Ok(match request.kind {
            kind::STATUS => Command::Status,
            kind::ESTIMATE => Command::Estimate { view: optional() },
            kind::MOVE_TO_VIEW => Command::MoveToView { view: required()? },
            kind::OPEN_GRIPPER => Command::OpenGripper,
            kind::CLOSE_GRIPPER => Command::CloseGripper,
            kind::START_RECORDING => Command::StartRecording {
                request: optional(),
            },
            kind::STOP_RECORDING => Command::StopRecording,
            kind::START_SELF_LEARNING => Command::StartSelfLearning {
                settings: optional(),
            },
            kind::STOP_SELF_LEARNING => Command::StopSelfLearning,
            kind::PICK => Command::Pick {
                request: required()?,
            },
            kind::STOP => Command::Stop,
            kind::SIM_SLIP => Command::SimSlip { when: required()? },
            kind::CALIBRATE => Command::Calibrate {
                request: required()?,
            },
            other => return Err(BadRequest::UnknownKind(other)),
        })
    }
}

fn text_of(buffer: &[u8; CONTROL_TEXT_BYTES], len: u32) -> Result<&str, BadRequest> {
    let bytes = buffer
        .get(..len as usize)
        .ok_or(BadRequest::TextTooLong(len))?;
    std::str::from_utf8(bytes).map_err(|_| BadRequest::NotUtf8)
}

/// A decoded response: success and its JSON document.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    /// The request succeeded.
    pub ok: bool,
    /// The result, or `{"error": "…"}`.
    pub body: serde_json::Value,
}

impl Reply {
    /// A success with `body`.
    pub fn ok(body: serde_json::Value) -> Self {
        Reply { ok: true, body }
    }

    /// A failure saying `message`.
    pub fn error(message: impl std::fmt::Display) -> Self {
        Reply {
            ok: false,
            body: serde_json::json!({ "error": message.to_string() }),
        }
    }

    /// The wire form for a request of `kind`. A body too long for the field is replaced by an
    /// error saying so (the response is never cut into invalid JSON).
    pub fn encode(&self, kind: u32) -> ControlResponseV1 {
        let mut text = self.body.to_string();
        let mut ok = self.ok;
        if text.len() > CONTROL_TEXT_BYTES {
            text = Reply::error(format!(
                "response of {} bytes exceeds the {CONTROL_TEXT_BYTES}-byte field",
                text.len()
            ))
            .body
            .to_string();
            ok = false;
        }
        let mut response = ControlResponseV1 {
            kind,
            ok: u32::from(ok),
            text_len: text.len() as u32,
            reserved: 0,
            text: [0; CONTROL_TEXT_BYTES],
        };
        response.text[..text.len()].copy_from_slice(text.as_bytes());
        response
    }

    /// Reads a response.
    ///
    /// # Errors
    /// A text that is not UTF-8 JSON.
    pub fn decode(response: &ControlResponseV1) -> Result<Reply, String> {
        let text = text_of(&response.text, response.text_len).map_err(|e| e.to_string())?;
        let body = serde_json::from_str(text).map_err(|e| format!("response is not JSON: {e}"))?;
        Ok(Reply {
            ok: response.ok == 1,
            body,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_command_round_trips() {
        let commands = [
            Command::Status,
            Command::Estimate { view: None },
            Command::Estimate {
                view: Some("top".into()),
            },
            Command::MoveToView {
                view: "left".into(),
            },
            Command::OpenGripper,
            Command::CloseGripper,
            Command::StartRecording { request: None },
            Command::StartRecording {
                request: Some("/tmp/ä.mcap".into()),
            },
            Command::StopRecording,
            Command::StartSelfLearning { settings: None },
            Command::StartSelfLearning {
                settings: Some(r#"{"rounds": 2}"#.into()),
            },
            Command::StopSelfLearning,
            Command::Pick {
                request: r#"{"object": "cube", "place": "left"}"#.into(),
            },
            Command::Stop,
            Command::SimSlip {
                when: "next-grasp".into(),
            },
            Command::Calibrate {
                request: r#"{"run": "hand-eye", "poses": 15}"#.into(),
            },
        ];
        for c in commands {
            assert_eq!(Command::decode(&c.encode().unwrap()).unwrap(), c);
        }
    }

    #[test]
    fn malformed_requests_are_refused_not_trusted() {
        let mut r = Command::Status.encode().unwrap();
        r.kind = 99;
        assert_eq!(Command::decode(&r), Err(BadRequest::UnknownKind(99)));
        let mut r = Command::MoveToView { view: "x".into() }.encode().unwrap();
        r.text_len = CONTROL_TEXT_BYTES as u32 + 1;
        assert!(matches!(
            Command::decode(&r),
            Err(BadRequest::TextTooLong(_))
        ));
        r.text_len = 2;
        r.text[..2].copy_from_slice(&[0xff, 0xfe]);
        assert_eq!(Command::decode(&r), Err(BadRequest::NotUtf8));
        r.text_len = 0;
        assert_eq!(
            Command::decode(&r),
            Err(BadRequest::MissingText(kind::MOVE_TO_VIEW))
        );
        let long = "x".repeat(CONTROL_TEXT_BYTES + 1);
        assert!(Command::MoveToView { view: long }.encode().is_err());
    }

    #[test]
    fn replies_round_trip_and_oversized_bodies_become_errors() {
        let reply = Reply::ok(serde_json::json!({"poses": 3}));
        assert_eq!(Reply::decode(&reply.encode(2)).unwrap(), reply);
        let huge = Reply::ok(serde_json::json!({"text": "y".repeat(CONTROL_TEXT_BYTES)}));
        let back = Reply::decode(&huge.encode(2)).unwrap();
        assert!(!back.ok);
        assert!(back.body["error"].as_str().unwrap().contains("exceeds"));
    }
}
