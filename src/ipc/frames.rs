//! RGB-D frames over shared memory: the publisher lends the caller the sample's memory to
//! render into, so a frame crosses to every subscriber without a copy.

use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use super::Ipc;
use super::layout::FrameHeaderV1;
use super::services::{IpcError, limits, rgbd_service, service_error};

/// Nanoseconds since the Unix epoch, now.
pub fn unix_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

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

/// Publishes the frames of one camera.
pub struct FramePublisher {
    service: String,
    publisher: Publisher<Ipc, [u8], FrameHeaderV1>,
    width: u32,
    height: u32,
}

impl FramePublisher {
    /// Creates (or reopens) the camera's service `service` for `width × height` frames.
    ///
    /// # Errors
    /// iceoryx2 refuses the service or the publisher.
    pub fn new(node: &Node<Ipc>, service: &str, width: u32, height: u32) -> Result<Self, IpcError> {
        let factory = rgbd_service(node, service, true)?;
        let publisher = factory
            .publisher_builder()
            .initial_max_slice_len(FrameHeaderV1::payload_bytes(width, height))
            .max_loaned_samples(2)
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
