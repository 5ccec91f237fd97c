//! BOP I/O: round trips, data written by other tools, and clear errors for malformed files.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use physcell::dataset::bop::*;

fn pose(x: f64, y: f64, z: f64, r: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, -r / 2.0, r / 3.0),
    )
}

#[test]
fn annotations_round_trip_in_metres() {
    let dir = tempfile::tempdir().unwrap();
    let mut a = SceneAnnotations::default();
    for im in 0..3u32 {
        a.camera.insert(
            im,
            CameraEntry {
                cam_k: [615.0, 0.0, 319.5, 0.0, 615.0, 239.5, 0.0, 0.0, 1.0],
                depth_scale: 0.1,
                cam_r_w2c: None,
                cam_t_w2c: None,
            },
        );
        // Two instances of object 3 and one of object 7.
        a.gt.insert(
            im,
            vec![
                GtEntry::from_pose(3, &pose(0.1, 0.0, 0.6, 0.3)),
                GtEntry::from_pose(3, &pose(-0.1, 0.05, 0.62, 1.2)),
                GtEntry::from_pose(7, &pose(0.0, 0.1, 0.55, -0.7)),
            ],
        );
    }
    write_scene_annotations(dir.path(), &a).unwrap();
    let back = read_scene_annotations(dir.path()).unwrap();
    assert_eq!(back.camera, a.camera);
    for (im, entries) in &a.gt {
        for (e, b) in entries.iter().zip(&back.gt[im]) {
            assert_eq!(e.obj_id, b.obj_id);
            let (dp, dr) = physcell::geometry::pose_error(&e.pose(), &b.pose());
            assert!(dp < 1e-9 && dr < 1e-9);
        }
    }
    assert!(back.gt_info.is_empty(), "scene_gt_info.json is optional");
}

/// Files as other tools write them: integer-valued floats, depth_scale 0.1, camera extrinsics.
#[test]
fn reads_scenes_written_by_other_tools() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("scene_camera.json"), r#"{"0": {"cam_K": [572.4114, 0.0, 325.2611, 0.0, 573.57043, 242.04899, 0.0, 0.0, 1.0], "cam_R_w2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_w2c": [0, 0, 0], "depth_scale": 0.1}}"#).unwrap();
    std::fs::write(dir.path().join("scene_gt.json"), r#"{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [10, -20, 800], "obj_id": 2}, {"cam_R_m2c": [0, -1, 0, 1, 0, 0, 0, 0, 1], "cam_t_m2c": [100, 20, 850], "obj_id": 2}]}"#).unwrap();
    let a = read_scene_annotations(dir.path()).unwrap();
    assert_eq!(a.gt[&0].len(), 2);
    assert!((a.gt[&0][0].pose().translation.z - 0.8).abs() < 1e-12);
    assert_eq!(a.camera[&0].depth_scale, 0.1);
    assert!(a.camera[&0].camera_from_world().is_some());
}

fn write_scene(dir: &Path, camera: &str, gt: &str) {
    std::fs::write(dir.join("scene_camera.json"), camera).unwrap();
    std::fs::write(dir.join("scene_gt.json"), gt).unwrap();
}

#[test]
fn malformed_scenes_name_file_and_entry() {
    let cam = r#"{"0": {"cam_K": [600, 0, 320, 0, 600, 240, 0, 0, 1], "depth_scale": 1.0}}"#;
    let cases = [
        (
            cam,
            r#"{"0": [{"cam_R_m2c": [2, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 500], "obj_id": 1}]}"#,
            "scene_gt.json: image \"0\", instance 0: cam_R_m2c: not a rotation",
        ),
        (
            cam,
            r#"{"1": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 500], "obj_id": 1}]}"#,
            "scene_gt.json: image \"1\" has no entry in scene_camera.json",
        ),
        (
            cam,
            r#"{"x": []}"#,
            "scene_gt.json: key \"x\" is not an image id",
        ),
        (
            cam,
            r#"{"0": [{"cam_R_m2c": [1, 0, 0], "cam_t_m2c": [0, 0, 500], "obj_id": 1}]}"#,
            "scene_gt.json: line 1 column 30: invalid length 3, expected an array of length 9 (image \"0\", instance 0)",
        ),
        (
            cam,
            r#"{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0"#,
            "scene_gt.json: line 1 column 68: EOF while parsing a list (the file is truncated)",
        ),
        (
            cam,
            "{\n  \"0\": [\n    {\"cam_R_m2c\": [1, 0, 0, 0, 1, 0, 0, 0, 1], \"cam_t_m2c\": [0, 0, 500], \"obj_id\": 1},\n    {\"cam_R_m2c\": [1, 0, 0, 0, 1, 0, 0, 0, 1], \"cam_t_m2c\": [0, 0, 500], \"obj_id\": -2}\n  ]\n}",
            "scene_gt.json: line 4 column 85: invalid value: integer `-2`, expected u32 (image \"0\", instance 1)",
        ),
        (
            cam,
            r#"{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, NaN, 500], "obj_id": 1}]}"#,
            "scene_gt.json: line 1 column 68: expected value",
        ),
        (
            cam,
            r#"{"0": [{"cam_R_m2c": [1, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 500], "obj_id": 0}]}"#,
            "scene_gt.json: image \"0\", instance 0: obj_id 0",
        ),
        (cam, "\n", "scene_gt.json: the file is empty"),
        (
            r#"{"0": {"cam_K": [600, 0, 320, 0, 600, 240, 0, 0, 1]}}"#,
            r#"{}"#,
            "scene_camera.json: line 1 column 52: missing field `depth_scale` (image \"0\")",
        ),
        (
            r#"{"0": {"cam_K": [-600, 0, 320, 0, 600, 240, 0, 0, 1], "depth_scale": 1.0}}"#,
            r#"{}"#,
            "scene_camera.json: image \"0\": cam_K",
        ),
    ];
    for (camera, gt, expect) in cases {
        let dir = tempfile::tempdir().unwrap();
        write_scene(dir.path(), camera, gt);
        let e = read_scene_annotations(dir.path()).unwrap_err().to_string();
        assert!(e.contains(expect), "{e:?} lacks {expect:?}");
    }
    let dir = tempfile::tempdir().unwrap();
    let e = read_scene_annotations(dir.path()).unwrap_err().to_string();
    assert!(e.contains("scene_camera.json"), "{e}");
}

#[test]
fn depth_png_round_trip_and_truncated_png_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let data: Vec<u16> = (0..64 * 48).map(|i| (i * 13 % 65535) as u16).collect();
    let p = dir.path().join("000000.png");
    write_atomic(&p, &encode_png_u16(64, 48, &data)).unwrap();
    assert_eq!(read_depth_png(&p).unwrap(), (64, 48, data));
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = read_depth_png(&p).unwrap_err().to_string();
    assert!(e.contains("000000.png: cannot decode depth image"), "{e}");
    // An 8-bit image is not a depth image.
    write_atomic(&p, &encode_png_u8(4, 4, 1, &[7u8; 16])).unwrap();
    assert!(
        read_depth_png(&p)
            .unwrap_err()
            .to_string()
            .contains("16-bit")
    );
}

#[test]
fn gt_info_must_follow_scene_gt() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(
        dir.path(),
        r#"{"0": {"cam_K": [600, 0, 320, 0, 600, 240, 0, 0, 1], "depth_scale": 1.0}}"#,
        r#"{"0": []}"#,
    );
    let info = r#"{"bbox_obj": [1, 2, 3, 4], "bbox_visib": [1, 2, 3, 4], "px_count_all": 12, "px_count_valid": 12, "px_count_visib": 12, "visib_fract": 1.0}"#;
    std::fs::write(
        dir.path().join("scene_gt_info.json"),
        format!(r#"{{"0": [], "2": [{info}]}}"#),
    )
    .unwrap();
    let e = read_scene_annotations(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("scene_gt_info.json: image \"2\" has no entry in scene_gt.json"),
        "{e}"
    );
    std::fs::write(
        dir.path().join("scene_gt_info.json"),
        format!(r#"{{"0": [{info}]}}"#),
    )
    .unwrap();
    let e = read_scene_annotations(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("image \"0\": 1 entries, scene_gt.json has 0"),
        "{e}"
    );
}

#[test]
fn class_png_and_missing_images() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("class/000000.png");
    let ids: Vec<u16> = (0..12).map(|i| i % 3).collect();
    write_atomic(&p, &encode_png_u16(4, 3, &ids)).unwrap();
    assert_eq!(read_class_png(&p).unwrap(), (4, 3, ids));
    write_atomic(&p, &encode_png_u8(4, 3, 1, &[1; 12])).unwrap();
    let e = read_class_png(&p).unwrap_err().to_string();
    assert!(e.contains("class image must be a 16-bit"), "{e}");
    // A missing file is an I/O error naming it, not a decoding error.
    let absent = dir.path().join("mask/000000_000000.png");
    match read_mask_png(&absent) {
        Err(BopError::Io { path, source }) => {
            assert_eq!(path, absent);
            assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
        }
        other => panic!("{other:?}"),
    }
}

/// Another simulator's BOP scenes (`pybullet_val`: Bullet physics, TinyRenderer, written by
/// another tool's code) read consistently through physcell's reader: every image's visible
/// masks have the pixel counts its `scene_gt_info.json` states, and the depth inside a
/// visible mask lies around its object's labeled position (depth scale and pose units read
/// right), within the object's size.
#[test]
fn another_simulators_scenes_read_consistently() {
    let Some(corpus) = crate::common::full_corpus("reading pybullet_val") else {
        return;
    };
    let data = physcell::dataset::reader::BopDataset::open(corpus.join("pybullet_val")).unwrap();
    let mut instances = 0;
    for &scene in data.scenes("test") {
        let reader = data.open_scene("test", scene).unwrap();
        for image in reader.image_ids().collect::<Vec<_>>() {
            let frame = reader.load_frame(image).unwrap();
            let info = &reader.annotations().gt_info[&image];
            for (k, label) in reader.annotations().gt[&image].iter().enumerate() {
                let visib = reader.load_masks(image, k).unwrap().visib.unwrap();
                assert_eq!(
                    visib.count(),
                    info[k].px_count_visib,
                    "scene {scene} image {image} instance {k}"
                );
                if visib.count() < 200 {
                    continue;
                }
                let depths: Vec<f64> = (0..frame.intrinsics.height)
                    .flat_map(|y| (0..frame.intrinsics.width).map(move |x| (x, y)))
                    .filter(|&(x, y)| visib.pixels[(y * visib.width + x) as usize])
                    .filter_map(|(x, y)| frame.depth_m(x, y))
                    .collect();
                let mean = depths.iter().sum::<f64>() / depths.len() as f64;
                let z = label.pose().translation.z;
                assert!(
                    (mean - z).abs() < 0.15,
                    "scene {scene} image {image} instance {k}: depth {mean:.3} m, label at {z:.3} m"
                );
                instances += 1;
            }
        }
    }
    assert!(instances >= 30, "{instances} instances checked");
}
