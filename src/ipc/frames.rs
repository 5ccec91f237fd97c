//! RGB-D frames over shared memory: the publisher lends the caller the sample's memory to
//! render into, so a frame crosses to every subscriber without a copy.
//!
//! iceoryx2 preallocates the camera's whole frame pool when the publisher is created: every
//! frame that can be in flight at once, [`FramePool`]. The file is sparse (pages are used as
//! frame slots are first written), but once enough slots have been used a file system too small
//! for it kills the daemon with SIGBUS, so the publisher checks the free space first.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use super::Ipc;
use super::layout::FrameHeaderV1;
use super::services::{IpcError, limits, rgbd_service, service_error};

pub use crate::stamp::unix_ns;

/// The planes of a loaned frame, for the camera to fill.
pub struct FramePlanes<'a> {
    /// Header: the size fields are set; the camera fills the rest (`publish_unix_ns` is
    /// stamped at send).
    pub header: &'a mut FrameHeaderV1,
    /// RGB8, `width × height × 3`.
    pub rgb: &'a mut [u8],
    /// Depth units, `width × height`.
    pub depth: &'a mut [u16],
}

/// Where iceoryx2 keeps its shared-memory segments on Linux.
pub const SHARED_MEMORY_DIR: &str = "/dev/shm";

/// iceoryx2's own header in front of each frame, bytes (an upper bound: 56 measured with
/// iceoryx2 0.10 — a 640×480 pool's segment is 52 230 814 bytes for 34 frames).
const SAMPLE_HEADER_BYTES: usize = 64;

/// Shared memory of the daemon's other services, bytes: control (16 clients' requests and
/// responses of 16 kB), poses and joint states — 13.3 MB measured with iceoryx2 0.10, rounded up.
pub const OTHER_SERVICES_BYTES: u64 = 14_000_000;

/// The frames of one camera's service that can be in flight at once, and their size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FramePool {
    /// Frames: every subscriber's queue and borrowed frames, plus the publisher's loans
    /// (`MAX_SUBSCRIBERS × (FRAME_QUEUE + FRAMES_BORROWED) + FRAMES_LOANED`; no history).
    pub frames: usize,
    /// Bytes per frame: the planes, the frame header and iceoryx2's header.
    pub frame_bytes: u64,
}

impl FramePool {
    /// The pool of `width × height` frames.
    pub fn new(width: u32, height: u32) -> Self {
        FramePool {
            frames: limits::MAX_SUBSCRIBERS * (limits::FRAME_QUEUE + limits::FRAMES_BORROWED)
                + limits::FRAMES_LOANED,
            frame_bytes: (FrameHeaderV1::payload_bytes(width, height)
                + std::mem::size_of::<FrameHeaderV1>()
                + SAMPLE_HEADER_BYTES) as u64,
        }
    }

    /// Bytes of shared memory the pool takes once every slot has been used.
    pub fn bytes(&self) -> u64 {
        self.frames as u64 * self.frame_bytes
    }

    /// Bytes a daemon with this camera needs in all: the pool and the other services.
    pub fn daemon_bytes(&self) -> u64 {
        self.bytes() + OTHER_SERVICES_BYTES
    }

    /// How the frame count comes about, for messages.
    pub fn formula() -> String {
        format!(
            "{} subscribers × ({} queued + {} borrowed) + {} loaned by the publisher",
            limits::MAX_SUBSCRIBERS,
            limits::FRAME_QUEUE,
            limits::FRAMES_BORROWED,
            limits::FRAMES_LOANED
        )
    }

    /// Checks that `dir` has room for the pool and the daemon's other services.
    ///
    /// # Errors
    /// [`IpcError::SharedMemory`] naming the size needed, the space free and how to raise it.
    pub fn check_room(&self, service: &str, dir: &std::path::Path) -> Result<(), IpcError> {
        let Some(free) = free_bytes(dir) else {
            // Not a file system we can ask (not Linux, or no such folder): iceoryx2 decides.
            return Ok(());
        };
        if free >= self.daemon_bytes() {
            return Ok(());
        }
        Err(IpcError::SharedMemory {
            service: service.to_owned(),
            needed: self.daemon_bytes(),
            free,
            frames: self.frames,
            frame: self.frame_bytes,
            formula: Self::formula(),
            dir: dir.to_owned(),
        })
    }
}

/// Bytes available to unprivileged writers on the file system holding `dir`.
pub fn free_bytes(dir: &std::path::Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut stats: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `path` is NUL-terminated and `stats` is a valid out-pointer.
    let rc = unsafe { libc::statvfs(path.as_ptr(), &mut stats) };
    (rc == 0).then(|| stats.f_bavail as u64 * stats.f_frsize as u64)
}

/// Publishes the frames of one camera.
pub struct FramePublisher {
    service: String,
    publisher: Publisher<Ipc, [u8], FrameHeaderV1>,
    width: u32,
    height: u32,
}

impl FramePublisher {
    /// Creates (or reopens) the camera's service `service` for `width × height` frames, once
    /// [`SHARED_MEMORY_DIR`] has room for its [`FramePool`].
    ///
    /// # Errors
    /// Too little shared memory, or iceoryx2 refuses the service or the publisher.
    pub fn new(node: &Node<Ipc>, service: &str, width: u32, height: u32) -> Result<Self, IpcError> {
        FramePool::new(width, height)
            .check_room(service, std::path::Path::new(SHARED_MEMORY_DIR))?;
        let factory = rgbd_service(node, service, true)?;
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(FrameHeaderV1::payload_bytes(width, height))
            .max_loaned_samples(limits::FRAMES_LOANED)
            .create()
            .map_err(|e| service_error(service, "publisher", e))?;
        Ok(FramePublisher {
            service: service.to_string(),
            publisher,
            width,
            height,
        })
    }

    /// Loans a sample, lets `fill` write the frame into it, and sends it. Returns what `fill`
    /// returned; nothing is sent when `fill` fails.
    ///
    /// # Errors
    /// The loan or the send failed (`Ok(Err(_))`: `fill` failed).
    pub fn publish_with<T, E>(
        &self,
        fill: impl FnOnce(FramePlanes<'_>) -> Result<T, E>,
    ) -> Result<Result<T, E>, IpcError> {
        let bytes = FrameHeaderV1::payload_bytes(self.width, self.height);
        let mut sample = self
            .publisher
            .loan_slice(bytes)
            .map_err(|e| service_error(&self.service, "loan", e))?;
        let header = sample.user_header_mut();
        header.set_size(self.width, self.height);
        let header = *header;
        let payload = sample.payload_mut();
        let (rgb, rest) = payload.split_at_mut(header.depth_offset as usize);
        let (prefix, depth, _) = unsafe { rest.align_to_mut::<u16>() };
        // The payload is 8-byte aligned and depth_offset a multiple of 8.
        assert!(prefix.is_empty(), "frame depth plane is not u16-aligned");
        let rgb = &mut rgb[..header.rgb_bytes as usize];
        let depth = &mut depth[..(header.depth_bytes / 2) as usize];
        let mut filled_header = header;
        let result = fill(FramePlanes {
            header: &mut filled_header,
            rgb,
            depth,
        });
        if result.is_err() {
            return Ok(result);
        }
        filled_header.publish_unix_ns = unix_ns();
        *sample.user_header_mut() = filled_header;
        sample
            .send()
            .map_err(|e| service_error(&self.service, "send", e))?;
        Ok(result)
    }
}

/// A received frame, borrowed from shared memory until dropped.
pub struct ReceivedFrame {
    sample: Sample<Ipc, [u8], FrameHeaderV1>,
}

impl ReceivedFrame {
    /// Its header.
    pub fn header(&self) -> &FrameHeaderV1 {
        self.sample.user_header()
    }

    /// RGB8 plane; `None` when the header's offsets do not fit the payload.
    pub fn rgb(&self) -> Option<&[u8]> {
        let h = self.header();
        let start = h.rgb_offset as usize;
        self.sample
            .payload()
            .get(start..start.checked_add(h.rgb_bytes as usize)?)
    }

    /// Depth plane; `None` when the header's offsets do not fit the payload or are unaligned.
    pub fn depth(&self) -> Option<&[u16]> {
        let h = self.header();
        let start = h.depth_offset as usize;
        let bytes = self
            .sample
            .payload()
            .get(start..start.checked_add(h.depth_bytes as usize)?)?;
        let (prefix, depth, suffix) = unsafe { bytes.align_to::<u16>() };
        (prefix.is_empty() && suffix.is_empty()).then_some(depth)
    }
}

/// Receives the frames of one camera.
pub struct FrameSubscriber {
    service: String,
    subscriber: Subscriber<Ipc, [u8], FrameHeaderV1>,
}

impl FrameSubscriber {
    /// Opens the camera's service `service` (it must exist: a daemon publishes it).
    ///
    /// # Errors
    /// No such service, or other types.
    pub fn new(node: &Node<Ipc>, service: &str) -> Result<Self, IpcError> {
        let factory = rgbd_service(node, service, false)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(limits::FRAME_QUEUE)
            .create()
            .map_err(|e| service_error(service, "subscriber", e))?;
        Ok(FrameSubscriber {
            service: service.to_string(),
            subscriber,
        })
    }

    /// The next frame, if one arrived.
    ///
    /// # Errors
    /// iceoryx2 failed to receive.
    pub fn receive(&self) -> Result<Option<ReceivedFrame>, IpcError> {
        Ok(self
            .subscriber
            .receive()
            .map_err(|e| service_error(&self.service, "receive", e))?
            .map(|sample| ReceivedFrame { sample }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pool of a 640×480 camera: 34 frames of the planes and headers (the segment iceoryx2
    /// made for it measured 52 230 814 bytes, within this bound by 258).
    #[test]
    fn the_pool_holds_every_frame_in_flight() {
        let pool = FramePool::new(640, 480);
        assert_eq!(pool.frames, 8 * (2 + 2) + 2);
        assert_eq!(pool.frame_bytes, 640 * 480 * 5 + 144 + 64);
        assert_eq!(pool.bytes(), 52_231_072);
    }

    /// A pool larger than the file system's free space is refused with the size it needs and
    /// the space there is; a folder that cannot be asked is left to iceoryx2.
    #[test]
    fn too_little_shared_memory_is_a_clear_error() {
        let dir = std::env::temp_dir();
        let free = free_bytes(&dir).expect("the temporary folder's file system answers");
        let pool = FramePool {
            frames: 34,
            frame_bytes: free / 10 + 1,
        };
        let err = pool
            .check_room("physcell/c/camera/wrist/rgbd", &dir)
            .unwrap_err();
        let text = err.to_string();
        assert!(
            matches!(err, IpcError::SharedMemory { needed, .. } if needed > free),
            "{text}"
        );
        assert!(
            text.contains("--shm-size") && text.contains("34 frames"),
            "{text}"
        );
        let small = FramePool {
            frames: 1,
            frame_bytes: 1,
        };
        assert!(small.check_room("s", &dir).is_ok());
        assert!(
            pool.check_room("s", std::path::Path::new("/nonexistent/shm"))
                .is_ok()
        );
    }
}
