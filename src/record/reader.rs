//! Reading a physcell recording back: its session, estimates and frames.
//!
//! The file is mapped into memory and streamed from the start, so that a file without its
//! summary (a crashed daemon's) reads up to its last complete chunk, and a recording larger
//! than memory can be read.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use foxglove::messages::{CameraCalibration, CompressedImage, RawImage};
use mcap::read::Options;
use mcap::sans_io::{LinearReaderOptions, MessageReadEvent, MessageReader};
use prost::Message as _;

use super::images::{self, StoredImage};
use super::{EstimateRecord, FrameRecord, Profile, RecordError, SessionInfo, ros2, topic};
use crate::camera::RgbdFrame;
use crate::config::{CameraIntrinsics, Distortion};

/// The longest record read: physcell writes 4 MiB chunks (more only for a message larger
/// than that, a frame of a very large camera at most). A damaged length would otherwise be
/// allocated before it is read.
const MAX_RECORD_BYTES: usize = 1 << 30;

/// The MCAP magic every file starts with.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// A recording opened for reading.
pub struct Recording {
    path: PathBuf,
    data: memmap2::Mmap,
    /// How the file ends, once a scan has read it through (a cut file is scanned once).
    truncation: std::sync::OnceLock<Option<String>>,
    /// How its messages are encoded.
    pub profile: Profile,
    /// Its first message.
    pub session: SessionInfo,
}

/// A frame read back.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedFrame {
    /// The camera id.
    pub camera: String,
    /// When it was recorded, ns since the Unix epoch.
    pub unix_ns: u64,
    /// The frame as captured.
    pub frame: RgbdFrame,
}

/// The magic an MCAP file begins and ends with.
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

impl Recording {
    /// Opens `path` and checks it is a physcell recording.
    ///
    /// # Errors
    /// The file cannot be read, is not MCAP, is not physcell's, or has no session message.
    pub fn open(path: &Path) -> Result<Self, RecordError> {
        let io = |source| RecordError::Io {
            path: path.display().to_string(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: recordings are written once and not modified while read; a file truncated
        // under the reader would fault, which is the documented limit of mapped reading.
        let data = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        let not_ours = |reason: String| RecordError::NotPhyscell {
            path: path.display().to_string(),
            reason,
        };
        if !data.starts_with(MAGIC) {
            return Err(not_ours("it does not start with the MCAP magic".into()));
        }
        let mut records =
            mcap::read::LinearReader::new_with_options(&data, Options::IgnoreEndMagic.into())
                .map_err(|e| not_ours(format!("unreadable MCAP: {e}")))?;
        let profile = match records.next() {
            Some(Ok(mcap::records::Record::Header(h))) => {
                Profile::parse(&h.profile).ok_or_else(|| {
                    not_ours(format!(
                        "its MCAP profile is {:?} (library {:?}), not \"physcell\" or \"ros2\"",
                        h.profile, h.library
                    ))
                })?
            }
            _ => return Err(not_ours("it has no MCAP header record".into())),
        };
        let first = stream(&data)
            .next()
            .ok_or_else(|| not_ours("it holds no messages".into()))?
            .map_err(|e| not_ours(format!("unreadable first message: {e}")))?;
        if first.channel.topic != topic::SESSION {
            return Err(not_ours(format!(
                "its first message is on {:?}, not {}",
                first.channel.topic,
                topic::SESSION
            )));
        }
        let session = json_of(path, &first)?;
        Ok(Recording {
            path: path.to_path_buf(),
            data,
            truncation: std::sync::OnceLock::new(),
            profile,
            session,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Streams every message through `visit`, in file order, up to the end or to where a
    /// cut file stops. Returns `Some(reason)` when the file ends before its summary (a
    /// recording cut by a crash). Messages are decompressed chunk by chunk: a recording
    /// larger than memory can be scanned.
    ///
    /// # Errors
    /// Whatever `visit` returns.
    pub fn scan(
        &self,
        mut visit: impl FnMut(mcap::Message<'static>) -> Result<(), RecordError>,
    ) -> Result<Option<String>, RecordError> {
        let mut end = None;
        for m in stream(&self.data) {
            match m {
                Ok(m) => visit(m)?,
                Err(e) => {
                    end = Some(e.to_string());
                    break;
                }
            }
        }
        // A cut that falls between two records reads cleanly up to it: only the missing
        // closing magic says the file ended early.
        if end.is_none() && !self.data.ends_with(MCAP_MAGIC) {
            end = Some("the file ends before its footer (cut between two records)".into());
        }
        let _ = self.truncation.set(end.clone());
        Ok(end)
    }

    /// `Some(reason)` when the file ends before its summary; see [`Self::scan`]. Free after
    /// any other full scan.
    pub fn truncated(&self) -> Option<String> {
        if let Some(end) = self.truncation.get() {
            return end.clone();
        }
        self.scan(|_| Ok(())).unwrap_or(None)
    }

    /// Messages per topic.
    pub fn topic_counts(&self) -> BTreeMap<String, u64> {
        let mut counts = BTreeMap::new();
        let _ = self.scan(|m| {
            *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
            Ok(())
        });
        counts
    }

    fn json<T: serde::de::DeserializeOwned>(
        &self,
        m: &mcap::Message<'_>,
    ) -> Result<T, RecordError> {
        json_of(&self.path, m)
    }

    fn bad(&self, m: &mcap::Message<'_>, reason: impl std::fmt::Display) -> RecordError {
        bad_message(&self.path, m, reason)
    }

    /// The scene estimates, in order.
    ///
    /// # Errors
    /// An estimate message that does not decode.
    pub fn estimates(&self) -> Result<Vec<EstimateRecord>, RecordError> {
        let estimates = match self.profile {
            Profile::Physcell => topic::POSES,
            Profile::Ros2 => topic::ESTIMATES,
        };
        let mut out = Vec::new();
        self.scan(|m| {
            if m.channel.topic == estimates {
                out.push(self.json(&m)?);
            }
            Ok(())
        })?;
        Ok(out)
    }

    /// The picks' answers (`/physcell/pick`), in order.
    ///
    /// # Errors
    /// A message that is not JSON.
    pub fn picks(&self) -> Result<Vec<serde_json::Value>, RecordError> {
        let mut out = Vec::new();
        self.scan(|m| {
            if m.channel.topic == topic::PICK {
                out.push(self.json(&m)?);
            }
            Ok(())
        })?;
        Ok(out)
    }

    /// The frames of `camera` whose ids are in `wanted` (all when `None`), in order, with
    /// raw or compressed images.
    ///
    /// # Errors
    /// A frame's messages that do not decode or do not fit together.
    pub fn frames(
        &self,
        camera: &str,
        wanted: Option<&BTreeSet<u64>>,
    ) -> Result<Vec<RecordedFrame>, RecordError> {
        let (rgb, depth) = (topic::camera(camera, "rgb"), topic::camera(camera, "depth"));
        let parts = [
            rgb.clone(),
            format!("{rgb}/compressed"),
            depth.clone(),
            format!("{depth}/compressed"),
            topic::camera(camera, "calibration"),
        ];
        let frame_topic = topic::camera(camera, "frame");
        let mut latest: [Option<mcap::Message<'static>>; 5] = Default::default();
        let mut out = Vec::new();
        self.scan(|m| {
            if m.channel.topic == frame_topic {
                let record: FrameRecord = self.json(&m)?;
                if wanted.is_none_or(|w| w.contains(&record.frame_id)) {
                    out.push(self.assemble(camera, &m, &record, &latest)?);
                }
            } else if let Some(slot) = parts.iter().position(|t| *t == m.channel.topic) {
                latest[slot] = Some(m);
            }
            Ok(())
        })?;
        Ok(out)
    }

    /// A frame from its `/frame` record and the latest colour, depth (raw or compressed)
    /// and calibration, which must carry the same log time.
    fn assemble(
        &self,
        camera: &str,
        frame_message: &mcap::Message<'_>,
        record: &FrameRecord,
        latest: &[Option<mcap::Message<'static>>; 5],
    ) -> Result<RecordedFrame, RecordError> {
        let at_its_time = |i: usize| {
            latest[i]
                .as_ref()
                .filter(|m| m.log_time == frame_message.log_time)
        };
        let missing =
            |what: &str| self.bad(frame_message, format!("no {what} message at its time"));
        let rgb = at_its_time(0)
            .or(at_its_time(1))
            .ok_or_else(|| missing("rgb"))?;
        let depth = at_its_time(2)
            .or(at_its_time(3))
            .ok_or_else(|| missing("depth"))?;
        let calibration = at_its_time(4).ok_or_else(|| missing("calibration"))?;
        let (w, h, k, d) = self.calibration(calibration)?;
        let (k, d): (&[f64], &[f64]) = (&k, &d);
        if k.len() != 9 || d.len() != 5 {
            return Err(self.bad(
                calibration,
                format!("k has {} values and d {} (want 9 and 5)", k.len(), d.len()),
            ));
        }
        let rgb_pixels =
            images::decode_colour(self.image(rgb)?, w, h).map_err(|e| self.bad(rgb, e))?;
        let depth_pixels = images::decode_depth(
            self.image(depth)?,
            w,
            h,
            record.depth_scale_mm,
            record.depth_in_ros_units,
        )
        .map_err(|e| self.bad(depth, e))?;
        let mut coefficients = [0.0; 5];
        coefficients.copy_from_slice(d);
        let intrinsics = CameraIntrinsics {
            width: w,
            height: h,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            depth_scale: record.depth_scale_mm,
            distortion: Distortion { coefficients },
        };
        Ok(RecordedFrame {
            camera: camera.to_string(),
            unix_ns: frame_message.log_time,
            frame: RgbdFrame {
                frame_id: record.frame_id,
                timestamp_ns: record.capture_ns,
                intrinsics,
                camera_pose: record.camera_pose.to_isometry(),
                rgb: rgb_pixels,
                depth: depth_pixels,
            },
        })
    }

    /// An image message of either profile, raw or compressed, by its schema.
    fn image(&self, m: &mcap::Message<'_>) -> Result<StoredImage, RecordError> {
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        match schema {
            "foxglove.RawImage" => RawImage::decode(&m.data[..])
                .map(|i| StoredImage::Raw {
                    width: i.width,
                    height: i.height,
                    encoding: i.encoding,
                    data: i.data.into(),
                })
                .map_err(|e| self.bad(m, e)),
            "foxglove.CompressedImage" => CompressedImage::decode(&m.data[..])
                .map(|i| StoredImage::Compressed {
                    format: i.format,
                    data: i.data.into(),
                })
                .map_err(|e| self.bad(m, e)),
            "sensor_msgs/msg/Image" => ros2::decode_image(&m.data).map_err(|e| self.bad(m, e)),
            "sensor_msgs/msg/CompressedImage" => {
                ros2::decode_compressed_image(&m.data).map_err(|e| self.bad(m, e))
            }
            other => Err(self.bad(m, format!("schema {other:?} is not an image"))),
        }
    }

    /// A calibration message of either profile, by its schema: size, `k` and `d`.
    fn calibration(
        &self,
        m: &mcap::Message<'_>,
    ) -> Result<(u32, u32, Vec<f64>, Vec<f64>), RecordError> {
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        match schema {
            "foxglove.CameraCalibration" => CameraCalibration::decode(&m.data[..])
                .map(|c| (c.width, c.height, c.k, c.d))
                .map_err(|e| self.bad(m, e)),
            "sensor_msgs/msg/CameraInfo" => {
                ros2::decode_camera_info(&m.data).map_err(|e| self.bad(m, e))
            }
            other => Err(self.bad(m, format!("schema {other:?} is not a calibration"))),
        }
    }
}

/// Streams the messages of `data` from the start (its magic already checked) to its data
/// end, or to where a cut or damaged file stops (an error then).
fn stream(
    data: &[u8],
) -> impl Iterator<Item = Result<mcap::Message<'static>, mcap::McapError>> + '_ {
    let options = LinearReaderOptions::default()
        .with_skip_end_magic(true)
        .with_record_length_limit(MAX_RECORD_BYTES);
    let mut reader = MessageReader::new_with_options(options);
    let mut at = 0;
    std::iter::from_fn(move || {
        loop {
            match reader.next_event()? {
                Ok(MessageReadEvent::ReadRequest(n)) => {
                    let n = n.min(data.len() - at);
                    reader.insert(n).copy_from_slice(&data[at..at + n]);
                    reader.notify_read(n);
                    at += n;
                }
                Ok(MessageReadEvent::Message(m)) => return Some(Ok(m)),
                Err(e) => return Some(Err(e)),
            }
        }
    })
}

/// One of physcell's own records: JSON, or (`ros2` profile) JSON in a `std_msgs/msg/String`.
fn json_of<T: serde::de::DeserializeOwned>(
    path: &Path,
    m: &mcap::Message<'_>,
) -> Result<T, RecordError> {
    let parsed = if m.channel.message_encoding == "cdr" {
        let text = ros2::decode_string(&m.data).map_err(|e| bad_message(path, m, e))?;
        serde_json::from_str(&text)
    } else {
        serde_json::from_slice(&m.data)
    };
    parsed.map_err(|e| bad_message(path, m, e))
}

fn bad_message(path: &Path, m: &mcap::Message<'_>, reason: impl std::fmt::Display) -> RecordError {
    RecordError::BadMessage {
        path: path.display().to_string(),
        topic: m.channel.topic.clone(),
        sequence: m.sequence,
        reason: reason.to_string(),
    }
}
