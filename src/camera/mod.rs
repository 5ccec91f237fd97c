//! RGB-D cameras: the frame type, the `Camera` trait, and the sensor domains and model the
//! simulated camera uses.

pub mod domain;
pub mod frame;
mod gaussian;
pub mod sensor;
pub mod sim;

pub use domain::Domain;
pub use frame::{Camera, CameraError, CaptureInfo, FrameBuffers, RgbdFrame, check_buffers};
pub use sensor::{
    CleanImages, SensorGeometry, apply_sensor_model, apply_sensor_model_with, object_of_instance,
};
pub use sim::{PoseSource, SimCamera, render_intrinsics};
