//! Zero-copy shared-memory services between the daemon and its clients (iceoryx2).
//!
//! | service | pattern | payload |
//! |---|---|---|
//! | `physcell/<cell>/camera/<id>/rgbd` | publish-subscribe | `[u8]` with a [`layout::FrameHeaderV1`] user header |
//! | `physcell/<cell>/joint_states` | publish-subscribe | [`layout::JointStatesV1`] |
//! | `physcell/<cell>/poses` | publish-subscribe (history 1) | [`layout::PoseArrayV1`] |
//! | `physcell/<cell>/control` | request-response | [`layout::ControlRequestV1`] → [`layout::ControlResponseV1`] |
//!
//! Publishers never wait for subscribers: a full subscriber queue drops its oldest sample
//! (safe overflow), so a slow or dead client cannot stall the camera or the control loop.
//! Nodes are made with iceoryx2's signal handling off (the daemon owns SIGINT/SIGTERM) and
//! clean up what dead processes left behind before opening anything.

pub mod control;
pub mod frames;
pub mod layout;
pub mod services;

pub use services::{ControlClient, IpcError, ServiceNames, node};

/// The iceoryx2 service flavour everything here uses: inter-process, ports shareable
/// between threads (the daemon hands them to its worker threads).
pub type Ipc = iceoryx2::service::ipc_threadsafe::Service;
