//! The ROS 2 messages of the `ros2` recording profile: their `ros2msg` schemas (the text
//! rosbag2 writes, so that `ros2 bag`, Foxglove and bag libraries decode them) and their CDR
//! bytes.
//!
//! Definitions are those of ROS 2 Humble's `common_interfaces` and `vision_msgs` 4, with
//! every type name fully qualified; a schema is the message, then each type it uses after a
//! separator line.

use nalgebra::Isometry3;

use super::PoseRecord;
use super::cdr::{CdrReader, CdrWriter};
use super::images::{RawPixels, StoredImage};
use crate::config::CameraIntrinsics;

/// A message type: its ROS name and its `ros2msg` schema text.
#[derive(Debug, Clone, PartialEq)]
pub struct Ros2Type {
    /// `package/msg/Type`.
    pub name: &'static str,
    /// The schema.
    pub definition: String,
}

const SEPARATOR: &str =
    "================================================================================";

const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec");
const HEADER: (&str, &str) = (
    "std_msgs/Header",
    "builtin_interfaces/Time stamp\nstring frame_id",
);
const POINT: (&str, &str) = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z");
const VECTOR3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z");
const QUATERNION: (&str, &str) = (
    "geometry_msgs/Quaternion",
    "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
);
const POSE: (&str, &str) = (
    "geometry_msgs/Pose",
    "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
);
const TRANSFORM: (&str, &str) = (
    "geometry_msgs/Transform",
    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation",
);
const TRANSFORM_STAMPED: (&str, &str) = (
    "geometry_msgs/TransformStamped",
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform",
);
const POSE_WITH_COVARIANCE: (&str, &str) = (
    "geometry_msgs/PoseWithCovariance",
    "geometry_msgs/Pose pose\nfloat64[36] covariance",
);
const REGION_OF_INTEREST: (&str, &str) = (
    "sensor_msgs/RegionOfInterest",
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify",
);
const OBJECT_HYPOTHESIS: (&str, &str) = (
    "vision_msgs/ObjectHypothesis",
    "string class_id\nfloat64 score",
);
const OBJECT_HYPOTHESIS_WITH_POSE: (&str, &str) = (
    "vision_msgs/ObjectHypothesisWithPose",
    "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose",
);
const BOUNDING_BOX_3D: (&str, &str) = (
    "vision_msgs/BoundingBox3D",
    "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size",
);
const DETECTION_3D: (&str, &str) = (
    "vision_msgs/Detection3D",
    "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n\
     vision_msgs/BoundingBox3D bbox\nstring id",
);

fn schema(name: &'static str, body: &str, uses: &[(&str, &str)]) -> Ros2Type {
    let mut definition = body.to_string();
    for (used, text) in uses {
        definition.push_str(&format!("\n{SEPARATOR}\nMSG: {used}\n{text}"));
    }
    definition.push('\n');
    Ros2Type { name, definition }
}

/// `std_msgs/msg/String`.
pub fn string_type() -> Ros2Type {
    schema("std_msgs/msg/String", "string data", &[])
}

/// `sensor_msgs/msg/Image`.
pub fn image_type() -> Ros2Type {
    schema(
        "sensor_msgs/msg/Image",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n\
         uint8 is_bigendian\nuint32 step\nuint8[] data",
        &[HEADER, TIME],
    )
}

/// `sensor_msgs/msg/CompressedImage`.
pub fn compressed_image_type() -> Ros2Type {
    schema(
        "sensor_msgs/msg/CompressedImage",
        "std_msgs/Header header\nstring format\nuint8[] data",
        &[HEADER, TIME],
    )
}

/// `sensor_msgs/msg/CameraInfo`.
pub fn camera_info_type() -> Ros2Type {
    schema(
        "sensor_msgs/msg/CameraInfo",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n\
         float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n\
         uint32 binning_y\nsensor_msgs/RegionOfInterest roi",
        &[HEADER, TIME, REGION_OF_INTEREST],
    )
}

/// `sensor_msgs/msg/JointState`.
pub fn joint_state_type() -> Ros2Type {
    schema(
        "sensor_msgs/msg/JointState",
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n\
         float64[] effort",
        &[HEADER, TIME],
    )
}

/// `tf2_msgs/msg/TFMessage`.
pub fn tf_message_type() -> Ros2Type {
    schema(
        "tf2_msgs/msg/TFMessage",
        "geometry_msgs/TransformStamped[] transforms",
        &[
            TRANSFORM_STAMPED,
            HEADER,
            TIME,
            TRANSFORM,
            VECTOR3,
            QUATERNION,
        ],
    )
}

/// `geometry_msgs/msg/PoseArray`.
pub fn pose_array_type() -> Ros2Type {
    schema(
        "geometry_msgs/msg/PoseArray",
        "std_msgs/Header header\ngeometry_msgs/Pose[] poses",
        &[HEADER, TIME, POSE, POINT, QUATERNION],
    )
}

/// `vision_msgs/msg/Detection3DArray`.
pub fn detection_3d_array_type() -> Ros2Type {
    schema(
        "vision_msgs/msg/Detection3DArray",
        "std_msgs/Header header\nvision_msgs/Detection3D[] detections",
        &[
            HEADER,
            TIME,
            DETECTION_3D,
            OBJECT_HYPOTHESIS_WITH_POSE,
            OBJECT_HYPOTHESIS,
            POSE_WITH_COVARIANCE,
            POSE,
            POINT,
            QUATERNION,
            BOUNDING_BOX_3D,
            VECTOR3,
        ],
    )
}

fn header(w: &mut CdrWriter, unix_ns: u64, frame_id: &str) {
    w.i32((unix_ns / 1_000_000_000) as i32)
        .u32((unix_ns % 1_000_000_000) as u32)
        .string(frame_id);
}

fn pose(w: &mut CdrWriter, p: &Isometry3<f64>) {
    let r = PoseRecord::from(p);
    for v in r.translation.into_iter().chain(r.rotation_xyzw) {
        w.f64(v);
    }
}

/// A `std_msgs/msg/String`.
pub fn string(data: &str) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.string(data);
    w.finish()
}

/// A `sensor_msgs/msg/Image`.
pub fn image(unix_ns: u64, frame_id: &str, pixels: &RawPixels<'_>) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, unix_ns, frame_id);
    w.u32(pixels.height)
        .u32(pixels.width)
        .string(pixels.encoding)
        .u8(0)
        .u32(pixels.step)
        .bytes(&pixels.data);
    w.finish()
}

/// A `sensor_msgs/msg/CompressedImage` of `format` (`png`, `jpeg`).
pub fn compressed_image(unix_ns: u64, frame_id: &str, format: &str, data: &[u8]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, unix_ns, frame_id);
    w.string(format).bytes(data);
    w.finish()
}

/// A `sensor_msgs/msg/CameraInfo` of `k` (plumb bob, no rectification).
pub fn camera_info(unix_ns: u64, frame_id: &str, k: &CameraIntrinsics) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, unix_ns, frame_id);
    w.u32(k.height)
        .u32(k.width)
        .string("plumb_bob")
        .f64s(&k.distortion.coefficients, false)
        .f64s(&[k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0], true)
        .f64s(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], true)
        .f64s(
            &[
                k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            true,
        )
        .u32(0)
        .u32(0);
    // The region of interest: none (the whole image).
    w.u32(0).u32(0).u32(0).u32(0).u8(0);
    w.finish()
}

/// A `sensor_msgs/msg/JointState` (no efforts).
pub fn joint_state(
    unix_ns: u64,
    names: &[String],
    positions: &[f64],
    velocities: &[f64],
) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, unix_ns, "");
    w.strings(names)
        .f64s(positions, false)
        .f64s(velocities, false)
        .f64s(&[], false);
    w.finish()
}

/// A `tf2_msgs/msg/TFMessage` of `(parent, child, T_parent_child)`.
pub fn tf_message(unix_ns: u64, transforms: &[(String, String, Isometry3<f64>)]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.count(transforms.len());
    for (parent, child, t) in transforms {
        header(&mut w, unix_ns, parent);
        w.string(child);
        pose(&mut w, t);
    }
    w.finish()
}

/// A `geometry_msgs/msg/PoseArray` in `frame_id`.
pub fn pose_array(unix_ns: u64, frame_id: &str, poses: &[Isometry3<f64>]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, unix_ns, frame_id);
    w.count(poses.len());
    for p in poses {
        pose(&mut w, p);
    }
    w.finish()
}

/// One object of a `vision_msgs/msg/Detection3DArray`.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection3D {
    /// The hypothesis' class: the object's name.
    pub class_id: String,
    /// Confidence in [0, 1].
    pub score: f64,
    /// The object in the array's frame.
    pub pose: Isometry3<f64>,
    /// Its bounding box's centre in the array's frame (axes the object's).
    pub box_center: Isometry3<f64>,
    /// The box's side lengths, m.
    pub size: [f64; 3],
    /// The instance's id (its `/tf` frame).
    pub id: String,
}

/// A `vision_msgs/msg/Detection3DArray` in `frame_id` (no pose covariance: zeros).
pub fn detection_3d_array(unix_ns: u64, frame_id: &str, detections: &[Detection3D]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    header(&mut w, unix_ns, frame_id);
    w.count(detections.len());
    for d in detections {
        header(&mut w, unix_ns, frame_id);
        w.count(1).string(&d.class_id).f64(d.score);
        pose(&mut w, &d.pose);
        w.f64s(&[0.0; 36], true);
        pose(&mut w, &d.box_center);
        for s in d.size {
            w.f64(s);
        }
        w.string(&d.id);
    }
    w.finish()
}

/// The text of a `std_msgs/msg/String`.
///
/// # Errors
/// The bytes are not one.
pub fn decode_string(bytes: &[u8]) -> Result<String, String> {
    CdrReader::new(bytes)?.string()
}

fn skip_header(r: &mut CdrReader<'_>) -> Result<(), String> {
    r.i32()?;
    r.u32()?;
    r.string()?;
    Ok(())
}

/// A `sensor_msgs/msg/Image`'s pixels.
///
/// # Errors
/// The bytes are not one, or big-endian pixels (physcell writes little-endian).
pub fn decode_image(bytes: &[u8]) -> Result<StoredImage, String> {
    let mut r = CdrReader::new(bytes)?;
    skip_header(&mut r)?;
    let height = r.u32()?;
    let width = r.u32()?;
    let encoding = r.string()?;
    if r.u8()? != 0 {
        return Err("big-endian pixels".into());
    }
    r.u32()?;
    Ok(StoredImage::Raw {
        width,
        height,
        encoding,
        data: r.bytes()?.to_vec(),
    })
}

/// A `sensor_msgs/msg/CompressedImage`'s file.
///
/// # Errors
/// The bytes are not one.
pub fn decode_compressed_image(bytes: &[u8]) -> Result<StoredImage, String> {
    let mut r = CdrReader::new(bytes)?;
    skip_header(&mut r)?;
    Ok(StoredImage::Compressed {
        format: r.string()?,
        data: r.bytes()?.to_vec(),
    })
}

/// A `sensor_msgs/msg/CameraInfo`'s size, `k` (row-major 3×3) and `d`.
///
/// # Errors
/// The bytes are not one.
pub fn decode_camera_info(bytes: &[u8]) -> Result<(u32, u32, Vec<f64>, Vec<f64>), String> {
    let mut r = CdrReader::new(bytes)?;
    skip_header(&mut r)?;
    let height = r.u32()?;
    let width = r.u32()?;
    r.string()?;
    let d = r.f64s(None)?;
    let k = r.f64s(Some(9))?;
    Ok((width, height, k, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schemas_name_every_type_they_use_once() {
        for t in [
            string_type(),
            image_type(),
            compressed_image_type(),
            camera_info_type(),
            joint_state_type(),
            tf_message_type(),
            pose_array_type(),
            detection_3d_array_type(),
        ] {
            let sections: Vec<&str> = t.definition.split(SEPARATOR).collect();
            let declared: Vec<&str> = sections[1..]
                .iter()
                .map(|s| s.trim().lines().next().unwrap().trim_start_matches("MSG: "))
                .collect();
            let mut unique = declared.clone();
            unique.sort();
            unique.dedup();
            assert_eq!(unique.len(), declared.len(), "{}", t.name);
            for section in &sections {
                for line in section.lines().filter(|l| !l.starts_with("MSG:")) {
                    let field_type = line.split_whitespace().next().unwrap_or("");
                    let used = field_type.split('[').next().unwrap();
                    if used.contains('/') {
                        assert!(declared.contains(&used), "{}: {used} not declared", t.name);
                    }
                }
            }
        }
    }

    #[test]
    fn images_and_camera_info_read_back() {
        let pixels = RawPixels {
            width: 2,
            height: 1,
            encoding: "16UC1",
            step: 4,
            data: vec![1, 2, 3, 4].into(),
        };
        let back = decode_image(&image(5_000_000_007, "camera_wrist", &pixels)).unwrap();
        assert_eq!(
            back,
            StoredImage::Raw {
                width: 2,
                height: 1,
                encoding: "16UC1".into(),
                data: vec![1, 2, 3, 4]
            }
        );
        let png = compressed_image(1, "c", "png", &[9, 8]);
        assert_eq!(
            decode_compressed_image(&png).unwrap(),
            StoredImage::Compressed {
                format: "png".into(),
                data: vec![9, 8]
            }
        );
        let k = CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 600.0,
            fy: 601.0,
            cx: 320.5,
            cy: 240.5,
            depth_scale: 0.1,
            distortion: Default::default(),
        };
        let (w, h, kk, d) = decode_camera_info(&camera_info(1, "c", &k)).unwrap();
        assert_eq!(
            (w, h, kk[0], kk[2], kk[4], kk[5], d.len()),
            (640, 480, 600.0, 320.5, 601.0, 240.5, 5)
        );
        assert_eq!(decode_string(&string("{\"a\":1}")).unwrap(), "{\"a\":1}");
        assert!(decode_image(&string("x")).is_err());
    }
}
