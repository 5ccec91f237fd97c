//! How a recording stores a frame's images: raw or compressed, with depth in ROS units
//! (REP 118) either way, and reading them back into the camera's own units.
//!
//! | storage | colour | depth |
//! |---|---|---|
//! | `raw` | `rgb8` | `16UC1` mm for a millimetre camera, else `32FC1` m: both exact |
//! | `png` | PNG | 16-bit PNG, mm |
//! | `jpeg` | JPEG at the cell's quality | 16-bit PNG, mm |
//!
//! A PNG depth image is lossless for a camera that measures in millimetres (a RealSense's
//! default unit); a finer camera's depth (the simulator's 0.1 mm steps, below its noise) is
//! rounded to the millimetre every ROS tool reads 16-bit depth in. Only `raw` replays a
//! sub-millimetre camera exactly.

use std::borrow::Cow;
use std::io::Cursor;

use crate::camera::RgbdFrame;
use crate::config::recording::ImageStorage;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder, ImageFormat};

/// An uncompressed image as ROS and Foxglove describe one; its pixels borrowed from the
/// frame where they need no conversion (colour), so that a message copies them once.
#[derive(Debug, Clone, PartialEq)]
pub struct RawPixels<'a> {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `rgb8`, `16UC1` or `32FC1`.
    pub encoding: &'static str,
    /// Bytes per row.
    pub step: u32,
    /// Little-endian pixels, row-major.
    pub data: Cow<'a, [u8]>,
}

/// An image as a message carried it, whatever the message's schema family.
#[derive(Debug, Clone, PartialEq)]
pub enum StoredImage {
    /// Uncompressed pixels.
    Raw {
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// The encoding name (`rgb8`, `16UC1`, `32FC1`).
        encoding: String,
        /// The pixels, little-endian.
        data: Vec<u8>,
    },
    /// A compressed file.
    Compressed {
        /// `png` or `jpeg`.
        format: String,
        /// The file's bytes.
        data: Vec<u8>,
    },
}

/// `frame`'s colour, uncompressed.
pub fn colour_raw(frame: &RgbdFrame) -> RawPixels<'_> {
    let k = &frame.intrinsics;
    RawPixels {
        width: k.width,
        height: k.height,
        encoding: "rgb8",
        step: k.width * 3,
        data: Cow::Borrowed(&frame.rgb),
    }
}

/// `frame`'s depth, uncompressed in ROS units: `16UC1` millimetres when the camera measures
/// in millimetres, else `32FC1` metres (exact for any 16-bit camera unit: an `f32` holds
/// 65 535 steps with room to spare). No return stays 0.
pub fn depth_raw(frame: &RgbdFrame) -> RawPixels<'static> {
    let k = &frame.intrinsics;
    if k.depth_scale == 1.0 {
        return RawPixels {
            width: k.width,
            height: k.height,
            encoding: "16UC1",
            step: k.width * 2,
            data: Cow::Owned(frame.depth.iter().flat_map(|d| d.to_le_bytes()).collect()),
        };
    }
    let metres_per_unit = k.depth_scale / 1000.0;
    RawPixels {
        width: k.width,
        height: k.height,
        encoding: "32FC1",
        step: k.width * 4,
        data: Cow::Owned(
            frame
                .depth
                .iter()
                .flat_map(|&d| ((f64::from(d) * metres_per_unit) as f32).to_le_bytes())
                .collect(),
        ),
    }
}

/// `frame`'s colour compressed as `storage` says: `(format, file bytes)`.
///
/// # Errors
/// `storage` is `raw`, or the encoder failed.
pub fn colour_compressed(
    frame: &RgbdFrame,
    storage: ImageStorage,
    jpeg_quality: u8,
) -> Result<(&'static str, Vec<u8>), String> {
    let k = &frame.intrinsics;
    let mut out = Vec::with_capacity(frame.rgb.len() / 4);
    match storage {
        ImageStorage::Raw => return Err("raw images are not compressed".into()),
        ImageStorage::Png => {
            PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Sub)
                .write_image(&frame.rgb, k.width, k.height, ExtendedColorType::Rgb8)
                .map(|()| "png")
                .map_err(|e| e.to_string())
        }
        ImageStorage::Jpeg => {
            let (width, height) = (u16::try_from(k.width), u16::try_from(k.height));
            let (Ok(width), Ok(height)) = (width, height) else {
                return Err(format!(
                    "JPEG holds at most 65535×65535, not {}×{}",
                    k.width, k.height
                ));
            };
            // 4:2:0, as cameras and ROS's image_transport encode: a third smaller than 4:4:4
            // at the same quality, and about 5 ms a 640×480 frame.
            let mut encoder = jpeg_encoder::Encoder::new(&mut out, jpeg_quality);
            encoder.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_2_0);
            encoder
                .encode(&frame.rgb, width, height, jpeg_encoder::ColorType::Rgb)
                .map(|()| "jpeg")
                .map_err(|e| e.to_string())
        }
    }
    .map(|format| (format, out))
    .map_err(|e| format!("compressing colour: {e}"))
}

/// `frame`'s depth as `16UC1` millimetres, rounded (0 = no return): what a viewer shows.
pub fn depth_millimetres(frame: &RgbdFrame) -> RawPixels<'static> {
    let k = &frame.intrinsics;
    RawPixels {
        width: k.width,
        height: k.height,
        encoding: "16UC1",
        step: k.width * 2,
        data: Cow::Owned(millimetres(frame).flat_map(u16::to_le_bytes).collect()),
    }
}

fn millimetres(frame: &RgbdFrame) -> impl Iterator<Item = u16> + '_ {
    let scale = frame.intrinsics.depth_scale;
    frame
        .depth
        .iter()
        .map(move |&d| (f64::from(d) * scale).round().min(f64::from(u16::MAX)) as u16)
}

/// `frame`'s depth as a 16-bit greyscale PNG in millimetres (rounded; 0 = no return).
///
/// # Errors
/// The encoder failed.
pub fn depth_png(frame: &RgbdFrame) -> Result<Vec<u8>, String> {
    let k = &frame.intrinsics;
    // The encoder takes 16-bit samples in native order (and stores them big-endian).
    let samples: Vec<u8> = millimetres(frame).flat_map(u16::to_ne_bytes).collect();
    let mut out = Vec::with_capacity(samples.len() / 3);
    // Measured on the simulated camera's noisy depth (BENCHMARKS, "Recording with compressed
    // images"): deflate level 2 unfiltered is 200 kB in 9 ms; the fast mode 250 kB in 3 ms,
    // level 3 187 kB in 19 ms. Filters lose on noise: most of the high bytes repeat as they are.
    PngEncoder::new_with_quality(&mut out, CompressionType::Level(2), FilterType::NoFilter)
        .write_image(&samples, k.width, k.height, ExtendedColorType::L16)
        .map_err(|e| format!("compressing depth: {e}"))?;
    Ok(out)
}

/// The colour of a `width`×`height` frame as `rgb8` bytes.
///
/// # Errors
/// An encoding other than `rgb8`, a compressed file that does not decode, or a size that
/// is not the frame's.
pub fn decode_colour(image: StoredImage, width: u32, height: u32) -> Result<Vec<u8>, String> {
    let n = width as usize * height as usize;
    match image {
        StoredImage::Raw {
            width: w,
            height: h,
            encoding,
            data,
        } => {
            if encoding != "rgb8" || (w, h) != (width, height) || data.len() != n * 3 {
                return Err(format!(
                    "colour is {encoding} {w}×{h} ({} bytes), not rgb8 {width}×{height}",
                    data.len()
                ));
            }
            Ok(data)
        }
        StoredImage::Compressed { format, data } => {
            let decoded = decode_file("colour", &format, &data, (width, height))?;
            Ok(decoded.into_rgb8().into_raw())
        }
    }
}

/// The depth of a `width`×`height` frame in the camera's units (`depth_scale_mm` each).
/// `ros_units` says the image holds REP 118 units; recordings from before them held the
/// camera's own units in `16UC1`.
///
/// # Errors
/// An unknown encoding, a compressed file that is not 16-bit greyscale, or a size that is
/// not the frame's.
pub fn decode_depth(
    image: StoredImage,
    width: u32,
    height: u32,
    depth_scale_mm: f64,
    ros_units: bool,
) -> Result<Vec<u16>, String> {
    let n = width as usize * height as usize;
    let from_mm = |mm: f64| {
        (mm / depth_scale_mm)
            .round()
            .clamp(0.0, f64::from(u16::MAX)) as u16
    };
    match image {
        StoredImage::Raw {
            width: w,
            height: h,
            encoding,
            data,
        } => {
            let bytes = match encoding.as_str() {
                "16UC1" => 2,
                "32FC1" => 4,
                other => return Err(format!("depth encoding {other:?} is not 16UC1 or 32FC1")),
            };
            if (w, h) != (width, height) || data.len() != n * bytes {
                return Err(format!(
                    "depth is {encoding} {w}×{h} ({} bytes), not {width}×{height}",
                    data.len()
                ));
            }
            Ok(match (bytes, ros_units) {
                (2, false) => data
                    .chunks_exact(2)
                    .map(|b| u16::from_le_bytes([b[0], b[1]]))
                    .collect(),
                (2, true) => data
                    .chunks_exact(2)
                    .map(|b| from_mm(f64::from(u16::from_le_bytes([b[0], b[1]]))))
                    .collect(),
                _ => data
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .map(|m| {
                        if m.is_finite() {
                            from_mm(f64::from(m) * 1000.0)
                        } else {
                            0
                        }
                    })
                    .collect(),
            })
        }
        StoredImage::Compressed { format, data } => {
            let decoded = match decode_file("depth", &format, &data, (width, height))? {
                image::DynamicImage::ImageLuma16(d) => d,
                other => {
                    return Err(format!(
                        "depth {format} holds {:?}, not 16-bit greyscale",
                        other.color()
                    ));
                }
            };
            Ok(decoded
                .into_raw()
                .into_iter()
                .map(|mm| from_mm(f64::from(mm)))
                .collect())
        }
    }
}

/// The `what` image (`colour`, `depth`) of a compressed file, which must be `size`.
fn decode_file(
    what: &str,
    format: &str,
    data: &[u8],
    size: (u32, u32),
) -> Result<image::DynamicImage, String> {
    let kind = match format {
        "png" => ImageFormat::Png,
        "jpeg" | "jpg" => ImageFormat::Jpeg,
        other => return Err(format!("{what} format {other:?} is not png or jpeg")),
    };
    let decoded = image::ImageReader::with_format(Cursor::new(data), kind)
        .decode()
        .map_err(|e| format!("{what} {format} image: {e}"))?;
    if (decoded.width(), decoded.height()) != size {
        return Err(format!(
            "{what} {format} is {}×{}, not {}×{}",
            decoded.width(),
            decoded.height(),
            size.0,
            size.1
        ));
    }
    Ok(decoded)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::CameraIntrinsics;

    fn frame(depth_scale: f64) -> RgbdFrame {
        let (width, height) = (8, 6);
        let n = (width * height) as usize;
        RgbdFrame {
            frame_id: 3,
            timestamp_ns: 0,
            intrinsics: CameraIntrinsics {
                width,
                height,
                fx: 10.0,
                fy: 10.0,
                cx: 4.0,
                cy: 3.0,
                depth_scale,
                distortion: Default::default(),
            },
            camera_pose: nalgebra::Isometry3::identity(),
            rgb: (0..n * 3).map(|i| (i * 37 % 251) as u8).collect(),
            depth: (0..n as u16).map(|i| i * 1237 % 60_000).collect(),
        }
    }

    fn stored(p: RawPixels) -> StoredImage {
        StoredImage::Raw {
            width: p.width,
            height: p.height,
            encoding: p.encoding.into(),
            data: p.data.into_owned(),
        }
    }

    #[test]
    fn raw_depth_is_exact_in_ros_units_for_millimetre_and_finer_cameras() {
        for (scale, encoding) in [(1.0, "16UC1"), (0.1, "32FC1"), (0.25, "32FC1")] {
            let f = frame(scale);
            let raw = depth_raw(&f);
            assert_eq!(raw.encoding, encoding);
            let back = decode_depth(stored(raw), 8, 6, scale, true).unwrap();
            assert_eq!(back, f.depth, "depth scale {scale}");
        }
        let f = frame(0.1);
        let metres = depth_raw(&f).data;
        let m = f32::from_le_bytes([metres[4], metres[5], metres[6], metres[7]]);
        assert!((f64::from(m) - f64::from(f.depth[1]) * 1e-4).abs() < 1e-7);
    }

    #[test]
    fn png_depth_holds_millimetres_and_is_exact_for_a_millimetre_camera() {
        let f = frame(1.0);
        let png = StoredImage::Compressed {
            format: "png".into(),
            data: depth_png(&f).unwrap(),
        };
        assert_eq!(decode_depth(png, 8, 6, 1.0, true).unwrap(), f.depth);
        let fine = frame(0.1);
        let png = StoredImage::Compressed {
            format: "png".into(),
            data: depth_png(&fine).unwrap(),
        };
        let back = decode_depth(png.clone(), 8, 6, 0.1, true).unwrap();
        for (b, d) in back.iter().zip(&fine.depth) {
            assert!((f64::from(*b) - f64::from(*d)).abs() <= 5.0, "{b} vs {d}");
        }
        let decoded = image::load_from_memory(match &png {
            StoredImage::Compressed { data, .. } => data,
            StoredImage::Raw { .. } => unreachable!(),
        })
        .unwrap()
        .into_luma16();
        assert_eq!(
            decoded.get_pixel(1, 0).0[0],
            (f64::from(fine.depth[1]) * 0.1).round() as u16
        );
    }

    #[test]
    fn png_colour_is_lossless_and_jpeg_close() {
        let f = frame(1.0);
        let (format, data) = colour_compressed(&f, ImageStorage::Png, 90).unwrap();
        let png = StoredImage::Compressed {
            format: format.into(),
            data,
        };
        assert_eq!(decode_colour(png, 8, 6).unwrap(), f.rgb);
        let (format, data) = colour_compressed(&f, ImageStorage::Jpeg, 90).unwrap();
        assert_eq!(format, "jpeg");
        let jpeg = StoredImage::Compressed {
            format: format.into(),
            data,
        };
        assert_eq!(
            decode_colour(jpeg.clone(), 8, 6).unwrap().len(),
            f.rgb.len()
        );
        assert!(decode_colour(jpeg, 6, 8).is_err());
    }

    #[test]
    fn images_that_do_not_fit_the_frame_are_refused_with_what_they_are() {
        let wrong = StoredImage::Raw {
            width: 8,
            height: 6,
            encoding: "bgr8".into(),
            data: vec![0; 144],
        };
        assert!(decode_colour(wrong, 8, 6).unwrap_err().contains("bgr8"));
        let short = StoredImage::Raw {
            width: 8,
            height: 6,
            encoding: "32FC1".into(),
            data: vec![0; 10],
        };
        assert!(
            decode_depth(short, 8, 6, 1.0, true)
                .unwrap_err()
                .contains("10 bytes")
        );
        let truncated = StoredImage::Compressed {
            format: "png".into(),
            data: depth_png(&frame(1.0)).unwrap()[..40].to_vec(),
        };
        assert!(decode_depth(truncated, 8, 6, 1.0, true).is_err());
        assert!(ImageStorage::parse("webp").is_none());
        assert_eq!(ImageStorage::parse("jpeg"), Some(ImageStorage::Jpeg));
    }
}
