//! How recordings are written (`[daemon] recording_profile`, `recording_images`): the
//! choices, named as cell files and requests name them. `crate::record` writes them.

use serde::{Deserialize, Serialize};

/// How a recording encodes its messages (`[daemon] recording_profile`), named by the MCAP
/// header's profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Foxglove's protobuf schemas, physcell's records as JSON.
    #[default]
    Physcell,
    /// ROS 2 messages in CDR; physcell's records as JSON in `std_msgs/msg/String`.
    Ros2,
}

impl Profile {
    /// The MCAP profile name.
    pub fn name(self) -> &'static str {
        match self {
            Profile::Physcell => "physcell",
            Profile::Ros2 => "ros2",
        }
    }

    /// Parses a name of [`Profile::name`].
    pub fn parse(name: &str) -> Option<Self> {
        [Profile::Physcell, Profile::Ros2]
            .into_iter()
            .find(|p| p.name() == name)
    }
}

/// How colour and depth are stored (`[daemon] recording_images`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageStorage {
    /// Uncompressed: exact, ~1.5 MB a 640×480 frame before zstd.
    #[default]
    Raw,
    /// PNG colour and depth: lossless colour.
    Png,
    /// JPEG colour, PNG depth: the smallest.
    Jpeg,
}

impl ImageStorage {
    /// The name in cell files and requests.
    pub fn name(self) -> &'static str {
        match self {
            ImageStorage::Raw => "raw",
            ImageStorage::Png => "png",
            ImageStorage::Jpeg => "jpeg",
        }
    }

    /// Parses a name of [`ImageStorage::name`].
    pub fn parse(name: &str) -> Option<Self> {
        [ImageStorage::Raw, ImageStorage::Png, ImageStorage::Jpeg]
            .into_iter()
            .find(|s| s.name() == name)
    }
}
