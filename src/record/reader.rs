//! Reading a physcell recording back: its session, estimates and frames.
//!
//! The file is mapped into memory and streamed from the start, so that a file without its
//! summary (a crashed daemon's) reads up to its last complete chunk, and a recording larger
//! than memory can be read.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use foxglove::messages::{CameraCalibration, RawImage};
use mcap::read::Options;
use prost::Message as _;

use super::{EstimateRecord, FrameRecord, PROFILE, RecordError, SessionInfo, topic};
use crate::camera::RgbdFrame;
use crate::config::{CameraIntrinsics, Distortion};

/// The MCAP magic every file starts with.
const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// A recording opened for reading.
pub struct Recording {
    path: PathBuf,
    data: memmap2::Mmap,
    /// How the file ends, once a scan has read it through (a cut file is scanned once).
    truncation: std::sync::OnceLock<Option<String>>,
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
        match records.next() {
            Some(Ok(mcap::records::Record::Header(h))) if h.profile == PROFILE => {}
            Some(Ok(mcap::records::Record::Header(h))) => {
                return Err(not_ours(format!(
                    "its MCAP profile is {:?} (library {:?}), not {PROFILE:?}",
                    h.profile, h.library
                )));
            }
            _ => return Err(not_ours("it has no MCAP header record".into())),
        }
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
    /// A `/poses` message that does not decode.
    pub fn estimates(&self) -> Result<Vec<EstimateRecord>, RecordError> {
        let mut out = Vec::new();
        self.scan(|m| {
            if m.channel.topic == topic::POSES {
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

    /// The frames of `camera` whose ids are in `wanted` (all when `None`), in order.
    ///
    /// # Errors
    /// A frame's messages that do not decode or do not fit together.
    pub fn frames(
        &self,
        camera: &str,
        wanted: Option<&BTreeSet<u64>>,
    ) -> Result<Vec<RecordedFrame>, RecordError> {
        let (rgb_topic, depth_topic) =
            (topic::camera(camera, "rgb"), topic::camera(camera, "depth"));
        let calibration_topic = topic::camera(camera, "calibration");
        let frame_topic = topic::camera(camera, "frame");
        let mut latest: [Option<mcap::Message<'static>>; 3] = [None, None, None];
        let mut out = Vec::new();
        self.scan(|m| {
            let slot = match m.channel.topic.as_str() {
                t if t == rgb_topic => 0,
                t if t == depth_topic => 1,
                t if t == calibration_topic => 2,
                t if t == frame_topic => {
                    let record: FrameRecord = self.json(&m)?;
                    if wanted.is_none_or(|w| w.contains(&record.frame_id)) {
                        out.push(self.assemble(camera, &m, &record, &latest)?);
                    }
                    return Ok(());
                }
                _ => return Ok(()),
            };
            latest[slot] = Some(m);
            Ok(())
        })?;
        Ok(out)
    }

    /// A frame from its `/frame` record and the latest colour, depth and calibration, which
    /// must carry the same log time.
    fn assemble(
        &self,
        camera: &str,
        frame_message: &mcap::Message<'_>,
        record: &FrameRecord,
        latest: &[Option<mcap::Message<'static>>; 3],
    ) -> Result<RecordedFrame, RecordError> {
        let part = |i: usize, what: &str| {
            latest[i]
                .as_ref()
                .filter(|m| m.log_time == frame_message.log_time)
                .ok_or_else(|| self.bad(frame_message, format!("no {what} message at its time")))
        };
        let rgb_message = part(0, "rgb")?;
        let depth_message = part(1, "depth")?;
        let calibration_message = part(2, "calibration")?;
        let rgb = RawImage::decode(&rgb_message.data[..]).map_err(|e| self.bad(rgb_message, e))?;
        let depth =
            RawImage::decode(&depth_message.data[..]).map_err(|e| self.bad(depth_message, e))?;
        let calibration = CameraCalibration::decode(&calibration_message.data[..])
            .map_err(|e| self.bad(calibration_message, e))?;
        let (w, h) = (calibration.width, calibration.height);
        let n = w as usize * h as usize;
        let shapes_fit = rgb.encoding == "rgb8"
            && depth.encoding == "16UC1"
            && (rgb.width, rgb.height, depth.width, depth.height) == (w, h, w, h)
            && rgb.data.len() == n * 3
            && depth.data.len() == n * 2
            && calibration.k.len() == 9
            && calibration.d.len() == 5;
        if !shapes_fit {
            return Err(self.bad(
                frame_message,
                format!(
                    "images ({} {}×{}, {} {}×{}) do not match the calibration ({w}×{h})",
                    rgb.encoding, rgb.width, rgb.height, depth.encoding, depth.width, depth.height
                ),
            ));
        }
        let k = &calibration.k;
        let mut coefficients = [0.0; 5];
        coefficients.copy_from_slice(&calibration.d);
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
                rgb: rgb.data.to_vec(),
                depth: depth
                    .data
                    .chunks_exact(2)
                    .map(|b| u16::from_le_bytes([b[0], b[1]]))
                    .collect(),
            },
        })
    }
}

/// Streams the messages of `data` from the start (its magic already checked).
fn stream(data: &[u8]) -> mcap::MessageStream<'_> {
    mcap::MessageStream::new_with_options(data, Options::IgnoreEndMagic.into())
        .expect("the magic was checked at open")
}

fn json_of<T: serde::de::DeserializeOwned>(
    path: &Path,
    m: &mcap::Message<'_>,
) -> Result<T, RecordError> {
    serde_json::from_slice(&m.data).map_err(|e| bad_message(path, m, e))
}

fn bad_message(path: &Path, m: &mcap::Message<'_>, reason: impl std::fmt::Display) -> RecordError {
    RecordError::BadMessage {
        path: path.display().to_string(),
        topic: m.channel.topic.clone(),
        sequence: m.sequence,
        reason: reason.to_string(),
    }
}
