//! Reading BOP datasets and checking them: small datasets made with the project's own writers
//! and renderer (a box model, two instances of it per image, occluding each other), first
//! consistent, then with one corruption each, which the check must report against the right
//! file; and datasets as other tools write them (BOP toolkit boxes, depth_scale 0.1, JPEG
//! colour, optional files absent).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use physcell::config::CameraIntrinsics;
use physcell::dataset::bop::*;
use physcell::dataset::check::{CheckOptions, CheckReport, check_dataset};
use physcell::dataset::reader::{BopDataset, SceneReader};
use physcell::geometry::primitives::box_mesh;
use physcell::geometry::{Mesh, pose_error};
use physcell::objects::{ObjectId, ObjectLibrary, ObjectModel, Symmetries};
use physcell::render::{Instance, Renderer};

const W: u32 = 160;
const H: u32 = 120;
const BOX: [f64; 3] = [0.06, 0.04, 0.03];

fn pose(x: f64, y: f64, z: f64, r: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r[0], r[1], r[2]),
    )
}

/// Two images, each with two instances of object 1, the second partly hidden by the first.
fn default_images() -> Vec<Vec<Isometry3<f64>>> {
    vec![
        vec![
            pose(-0.01, 0.0, 0.5, [0.3, 0.2, 0.1]),
            pose(0.025, 0.008, 0.56, [-0.2, 0.4, 1.0]),
        ],
        vec![
            pose(0.02, -0.01, 0.45, [0.1, -0.3, 0.5]),
            pose(-0.015, 0.0, 0.52, [0.5, 0.1, -0.4]),
        ],
    ]
}

/// How a test dataset is written.
#[derive(Clone)]
struct Spec {
    /// Our generator's layout and definitions (`dataset_info.json`, class images), else the
    /// BOP toolkit's (boxes `x_max − x_min`, counts over a 3× canvas).
    ours: bool,
    depth_scale: f64,
    rgb_ext: &'static str,
    images: Vec<Vec<Isometry3<f64>>>,
    /// Write `scene_gt_info.json` and the mask folders.
    labels: bool,
}

impl Default for Spec {
    fn default() -> Self {
        Spec {
            ours: true,
            depth_scale: 1.0,
            rgb_ext: "png",
            images: default_images(),
            labels: true,
        }
    }
}

fn camera(depth_scale: f64) -> CameraIntrinsics {
    CameraIntrinsics {
        width: W,
        height: H,
        fx: 200.0,
        fy: 200.0,
        cx: 79.5,
        cy: 59.5,
        depth_scale,
        distortion: Default::default(),
    }
}

fn box_model() -> Mesh {
    box_mesh(BOX, [200, 120, 40])
}

fn write_models(root: &Path) {
    let object = ObjectModel {
        id: ObjectId(1),
        name: "box".into(),
        mesh: box_model(),
        mass: 0.1,
        friction: 0.5,
        restitution: 0.0,
        symmetries: Symmetries::none(),
        diameter: BOX.iter().map(|s| s * s).sum::<f64>().sqrt(),
        source: PathBuf::new(),
    };
    ObjectLibrary::from_models(vec![object])
        .unwrap()
        .export_bop(root)
        .unwrap();
}

/// Inclusive extent of the pixels where `inside` holds, on a `w`-wide grid.
fn extent(inside: impl Iterator<Item = bool>, w: u32) -> Option<[i64; 4]> {
    let mut e: Option<[i64; 4]> = None;
    for (i, _) in inside.enumerate().filter(|(_, p)| *p) {
        let (x, y) = ((i as u32 % w) as i64, (i as u32 / w) as i64);
        e = Some(match e {
            None => [x, y, x, y],
            Some([x0, y0, x1, y1]) => [x0.min(x), y0.min(y), x1.max(x), y1.max(y)],
        });
    }
    e
}

fn mask_png(mask: &[bool]) -> Vec<u8> {
    let bytes: Vec<u8> = mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
    encode_png_u8(W, H, 1, &bytes)
}

/// Writes `<root>/<split>/<scene_id:06>` (and the models) as the spec says; returns the scene
/// folder.
fn write_scene(root: &Path, split: &str, scene_id: u32, spec: &Spec) -> PathBuf {
    write_models(root);
    if spec.ours {
        std::fs::write(
            root.join("dataset_info.json"),
            r#"{"generator": "tests/dataset_check.rs"}"#,
        )
        .unwrap();
    }
    let dir = root.join(split).join(format!("{scene_id:06}"));
    let cam = camera(spec.depth_scale);
    let k = cam;
    let mut large = k;
    (large.width, large.height, large.cx, large.cy) =
        (3 * W, 3 * H, k.cx + W as f64, k.cy + H as f64);
    let mesh = box_model();
    let mut renderer = Renderer::new();
    let mut a = SceneAnnotations::default();
    for (im, poses) in spec.images.iter().enumerate() {
        let im = im as u32;
        a.camera.insert(
            im,
            CameraEntry {
                cam_k: [cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0],
                depth_scale: spec.depth_scale,
                cam_r_w2c: None,
                cam_t_w2c: None,
            },
        );
        a.gt.insert(im, poses.iter().map(|p| GtEntry::from_pose(1, p)).collect());
        let instances: Vec<Instance<'_>> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| Instance::new(&mesh, *p, i as u16 + 1))
            .collect();
        renderer.render_depth(&k, &instances, None).unwrap();
        let depth_m = renderer.depth().to_vec();
        let ids = renderer.ids().to_vec();
        let raw: Vec<u16> = depth_m
            .iter()
            .map(|&d| (f64::from(d) * 1000.0 / spec.depth_scale).round() as u16)
            .collect();
        write_atomic(
            &dir.join(format!("depth/{im:06}.png")),
            &encode_png_u16(W, H, &raw),
        )
        .unwrap();
        let rgb: Vec<u8> = ids
            .iter()
            .flat_map(|&i| if i > 0 { [200, 120, 40] } else { [90, 90, 90] })
            .collect();
        let rgb_path = dir.join(format!("rgb/{im:06}.{}", spec.rgb_ext));
        if spec.rgb_ext == "jpg" {
            std::fs::create_dir_all(rgb_path.parent().unwrap()).unwrap();
            image::RgbImage::from_raw(W, H, rgb)
                .unwrap()
                .save(&rgb_path)
                .unwrap();
        } else {
            write_atomic(&rgb_path, &encode_png_u8(W, H, 3, &rgb)).unwrap();
        }
        if spec.ours {
            let class: Vec<u16> = ids.iter().map(|&i| u16::from(i > 0)).collect();
            write_atomic(
                &dir.join(format!("class/{im:06}.png")),
                &encode_png_u16(W, H, &class),
            )
            .unwrap();
        }
        if !spec.labels {
            continue;
        }
        let mut infos = Vec::new();
        for (kk, p) in poses.iter().enumerate() {
            let visib: Vec<bool> = ids.iter().map(|&i| i as usize == kk + 1).collect();
            renderer
                .render_depth(&k, &[Instance::new(&mesh, *p, 1)], None)
                .unwrap();
            let mask: Vec<bool> = renderer.depth().iter().map(|&d| d > 0.0).collect();
            write_atomic(
                &dir.join(format!("mask/{im:06}_{kk:06}.png")),
                &mask_png(&mask),
            )
            .unwrap();
            write_atomic(
                &dir.join(format!("mask_visib/{im:06}_{kk:06}.png")),
                &mask_png(&visib),
            )
            .unwrap();
            let count = |m: &[bool]| m.iter().filter(|&&b| b).count() as u64;
            let px_count_visib = count(&visib);
            let px_count_valid = mask
                .iter()
                .zip(&raw)
                .filter(|(m, d)| **m && **d > 0)
                .count() as u64;
            let (bbox_obj, bbox_visib, px_count_all) = if spec.ours {
                let b = |m: &[bool]| {
                    extent(m.iter().copied(), W).map_or([-1; 4], |[x0, y0, x1, y1]| {
                        [x0, y0, x1 - x0 + 1, y1 - y0 + 1]
                    })
                };
                (b(&mask), b(&visib), count(&mask))
            } else {
                // As the BOP toolkit's calc_gt_info.py: the whole silhouette on a canvas three
                // times the image, boxes x_max − x_min wide.
                renderer
                    .render_depth(&large, &[Instance::new(&mesh, *p, 1)], None)
                    .unwrap();
                let big: Vec<bool> = renderer.depth().iter().map(|&d| d > 0.0).collect();
                let toolkit = |e: Option<[i64; 4]>, dx: i64, dy: i64| {
                    e.filter(|_| px_count_visib > 0)
                        .map_or([-1; 4], |[x0, y0, x1, y1]| {
                            [x0 - dx, y0 - dy, x1 - x0, y1 - y0]
                        })
                };
                (
                    toolkit(extent(big.iter().copied(), 3 * W), W as i64, H as i64),
                    toolkit(extent(visib.iter().copied(), W), 0, 0),
                    count(&big),
                )
            };
            infos.push(GtInfoEntry {
                bbox_obj,
                bbox_visib,
                px_count_all,
                px_count_valid,
                px_count_visib,
                visib_fract: if px_count_all > 0 {
                    px_count_visib as f64 / px_count_all as f64
                } else {
                    0.0
                },
            });
        }
        a.gt_info.insert(im, infos);
    }
    write_scene_annotations(&dir, &a).unwrap();
    dir
}

/// A consistent dataset of ours: one scene in `train`.
fn ours() -> (tempfile::TempDir, PathBuf) {
    let root = tempfile::tempdir().unwrap();
    let dir = write_scene(root.path(), "train", 0, &Spec::default());
    (root, dir)
}

fn check(root: &Path) -> CheckReport {
    check_dataset(root, &CheckOptions::default()).unwrap()
}

/// The report has exactly one problem, in `path`, saying `says`.
fn assert_one_problem(report: &CheckReport, path: &Path, says: &str) {
    assert_eq!(report.problems.len(), 1, "{report}");
    let p = &report.problems[0];
    assert_eq!(p.path, path, "{report}");
    assert!(p.message.contains(says), "{p} lacks {says:?}");
}

fn edit_info(dir: &Path, edit: impl FnOnce(&mut SceneAnnotations)) {
    let mut a = read_scene_annotations(dir).unwrap();
    edit(&mut a);
    write_scene_annotations(dir, &a).unwrap();
}

#[test]
fn consistent_dataset_passes() {
    let (root, _) = ours();
    let t = std::time::Instant::now();
    let report = check(root.path());
    eprintln!("check took {:?}", t.elapsed());
    assert!(report.is_ok(), "{report}");
    assert_eq!((report.scenes, report.images, report.instances), (1, 2, 4));
    assert_eq!((report.poses_checked, report.poses_skipped), (4, 0));
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["problems"], serde_json::json!([]));
    assert!(report.to_string().contains("no problems found"));
}

#[test]
fn bbox_off_by_one_is_reported() {
    let (root, dir) = ours();
    edit_info(&dir, |a| {
        a.gt_info.get_mut(&0).unwrap()[1].bbox_visib[2] += 1
    });
    let report = check(root.path());
    assert_one_problem(
        &report,
        &dir.join("scene_gt_info.json"),
        "image \"0\", instance 1: bbox_visib",
    );
    let (root, dir) = ours();
    edit_info(&dir, |a| a.gt_info.get_mut(&1).unwrap()[0].bbox_obj[0] -= 1);
    assert_one_problem(
        &check(root.path()),
        &dir.join("scene_gt_info.json"),
        "image \"1\", instance 0: bbox_obj",
    );
}

#[test]
fn wrong_visib_fract_is_reported() {
    let (root, dir) = ours();
    edit_info(&dir, |a| {
        a.gt_info.get_mut(&1).unwrap()[1].visib_fract = 0.5
    });
    assert_one_problem(
        &check(root.path()),
        &dir.join("scene_gt_info.json"),
        "image \"1\", instance 1: visib_fract 0.5",
    );
}

#[test]
fn missing_mask_is_reported() {
    let (root, dir) = ours();
    let mask = dir.join("mask/000001_000000.png");
    std::fs::remove_file(&mask).unwrap();
    assert_one_problem(&check(root.path()), &mask, "missing");
}

#[test]
fn truncated_png_is_reported() {
    let (root, dir) = ours();
    let depth = dir.join("depth/000000.png");
    let bytes = std::fs::read(&depth).unwrap();
    std::fs::write(&depth, &bytes[..bytes.len() / 2]).unwrap();
    let report = check(root.path());
    assert!(
        report
            .problems
            .iter()
            .any(|p| p.path == depth && p.message.contains("cannot decode depth image")),
        "{report}"
    );
    // Nothing else is blamed for the broken depth image (its counts cannot be checked).
    assert_eq!(report.problems.len(), 1, "{report}");
}

#[test]
fn pose_off_by_3_cm_is_reported() {
    for shift in [Vector3::new(0.0, 0.0, 0.03), Vector3::new(0.03, 0.0, 0.0)] {
        let (root, dir) = ours();
        edit_info(&dir, |a| {
            let e = &mut a.gt.get_mut(&1).unwrap()[0];
            let mut p = e.pose();
            p.translation.vector += shift;
            *e = GtEntry::from_pose(1, &p);
        });
        let report = check(root.path());
        assert!(!report.problems.is_empty(), "{shift:?} not found");
        for p in &report.problems {
            assert_eq!(p.path, dir.join("scene_gt.json"), "{report}");
            assert!(p.message.contains("image \"1\", instance 0"), "{report}");
        }
    }
}

#[test]
fn depth_tolerance_is_configurable() {
    let (root, dir) = ours();
    edit_info(&dir, |a| {
        let e = &mut a.gt.get_mut(&0).unwrap()[0];
        e.cam_t_m2c[2] += 5.0;
    });
    assert!(
        check(root.path()).is_ok(),
        "5 mm is within the default 1 cm"
    );
    let strict = CheckOptions::default().with_depth_tolerance_m(0.002);
    let report = check_dataset(root.path(), &strict).unwrap();
    assert_one_problem(&report, &dir.join("scene_gt.json"), "median");
}

#[test]
fn nan_in_scene_gt_is_reported() {
    let (root, dir) = ours();
    let gt = dir.join("scene_gt.json");
    let text = std::fs::read_to_string(&gt).unwrap();
    let at = text.find("\"cam_t_m2c\": [").unwrap() + "\"cam_t_m2c\": [".len();
    let line = text[..at].lines().count();
    let mut broken = text.clone();
    let end = at + text[at..].find(',').unwrap();
    broken.replace_range(at..end, "NaN");
    std::fs::write(&gt, broken).unwrap();
    let report = check(root.path());
    assert_one_problem(&report, &gt, &format!("line {line} column"));
}

#[test]
fn depth_of_the_wrong_size_is_reported() {
    let (root, dir) = ours();
    let depth = dir.join("depth/000001.png");
    write_atomic(
        &depth,
        &encode_png_u16(W / 2, H / 2, &vec![500; (W * H / 4) as usize]),
    )
    .unwrap();
    let report = check(root.path());
    assert_one_problem(
        &report,
        &depth,
        "80×60 px, but the frame's colour image is 160×120",
    );
}

#[test]
fn class_image_must_match_the_visible_masks() {
    let (root, dir) = ours();
    let class = dir.join("class/000000.png");
    write_atomic(&class, &encode_png_u16(W, H, &vec![0; (W * H) as usize])).unwrap();
    assert_one_problem(
        &check(root.path()),
        &class,
        "pixels disagree with the visible masks",
    );
}

#[test]
fn unknown_object_and_missing_rgb_are_reported() {
    let (root, dir) = ours();
    let rgb = dir.join("rgb/000001.png");
    std::fs::remove_file(&rgb).unwrap();
    let models = root.path().join("models/models_info.json");
    let text = std::fs::read_to_string(&models).unwrap();
    std::fs::write(&models, text.replace("\"1\":", "\"2\":")).unwrap();
    let report = check(root.path());
    let paths: Vec<&Path> = report.problems.iter().map(|p| p.path.as_path()).collect();
    assert_eq!(report.problems.len(), 5, "{report}");
    assert!(paths.contains(&rgb.as_path()), "{report}");
    assert_eq!(
        paths
            .iter()
            .filter(|p| **p == dir.join("scene_gt.json"))
            .count(),
        4,
        "{report}"
    );
    assert!(report.to_string().contains("obj_id 1 is not in"));
}

/// What the BOP toolkit writes: a truncated object whose bbox_obj and px_count_all reach past
/// the image, boxes `x_max − x_min` wide, depth in 0.1 mm, no class images, no
/// dataset_info.json, and a scene being written beside (`.partial`).
#[test]
fn foreign_dataset_with_truncated_object_passes() {
    let root = tempfile::tempdir().unwrap();
    let mut images = default_images();
    images[1][1] = pose(-0.2, 0.0, 0.5, [0.2, 0.3, 0.1]);
    let spec = Spec {
        ours: false,
        depth_scale: 0.1,
        images,
        ..Spec::default()
    };
    let dir = write_scene(root.path(), "test", 3, &spec);
    std::fs::create_dir_all(root.path().join("test/000004.partial")).unwrap();
    let info = read_scene_annotations(&dir).unwrap().gt_info[&1][1].clone();
    assert!(
        info.bbox_obj[0] < 0,
        "the fixture's object is truncated: {info:?}"
    );
    let report = check(root.path());
    assert!(report.is_ok(), "{report}");
    assert_eq!((report.scenes, report.instances), (1, 4));
    // The same box in our definitions would be wrong: ours never leave the image.
    std::fs::write(root.path().join("dataset_info.json"), "{}").unwrap();
    assert!(!check(root.path()).is_ok());
}

#[test]
fn optional_files_may_be_absent() {
    let root = tempfile::tempdir().unwrap();
    let spec = Spec {
        ours: false,
        labels: false,
        ..Spec::default()
    };
    let dir = write_scene(root.path(), "val", 0, &spec);
    std::fs::remove_file(root.path().join("models/models_info.json")).unwrap();
    let ds = BopDataset::open(root.path()).unwrap();
    assert!(ds.models_info().is_none() && ds.dataset_info().is_none());
    let scene = ds.open_scene("val", 0).unwrap();
    assert!(scene.annotations().gt_info.is_empty());
    let masks = scene.load_masks(0, 1).unwrap();
    assert!(masks.mask.is_none() && masks.visib.is_none());
    assert!(scene.load_class(0).unwrap().is_none());
    let frame = scene.load_frame(1).unwrap();
    assert_eq!(frame.camera_pose, Isometry3::identity());
    let report = check(root.path());
    assert!(report.is_ok(), "{report}");
    assert_eq!(
        report.poses_skipped, 4,
        "no mask_visib: nothing to compare depth on"
    );
    assert_eq!(dir, ds.scene_dir("val", 0));
}

#[test]
fn ours_requires_labels() {
    let root = tempfile::tempdir().unwrap();
    let spec = Spec {
        labels: false,
        ..Spec::default()
    };
    let dir = write_scene(root.path(), "train", 0, &spec);
    let report = check(root.path());
    let missing: Vec<PathBuf> = ["scene_gt_info.json", "mask", "mask_visib"]
        .iter()
        .map(|n| dir.join(n))
        .collect();
    let found: Vec<PathBuf> = report.problems.iter().map(|p| p.path.clone()).collect();
    assert_eq!(found, missing, "{report}");
}

#[test]
fn depth_scale_is_respected() {
    let load = |depth_scale: f64| {
        let root = tempfile::tempdir().unwrap();
        let spec = Spec {
            depth_scale,
            ..Spec::default()
        };
        write_scene(root.path(), "train", 0, &spec);
        let scene = BopDataset::open(root.path())
            .unwrap()
            .open_scene("train", 0)
            .unwrap();
        scene.load_frame(0).unwrap()
    };
    let (mm, tenth) = (load(1.0), load(0.1));
    assert_eq!(tenth.intrinsics.depth_scale, 0.1);
    let mut compared = 0;
    for y in 0..H {
        for x in 0..W {
            match (mm.depth_m(x, y), tenth.depth_m(x, y)) {
                (Some(a), Some(b)) => {
                    assert!((a - b).abs() <= 0.00056, "({x}, {y}): {a} vs {b}");
                    compared += 1;
                }
                (None, None) => {}
                other => panic!("({x}, {y}): {other:?}"),
            }
        }
    }
    assert!(compared > 300);
    let i = mm.depth.iter().position(|&d| d > 0).unwrap();
    assert!((f64::from(tenth.depth[i]) / f64::from(mm.depth[i]) - 10.0).abs() < 0.02);
}

#[test]
fn reads_jpeg_colour_and_intrinsics() {
    let root = tempfile::tempdir().unwrap();
    let spec = Spec {
        rgb_ext: "jpg",
        ..Spec::default()
    };
    let dir = write_scene(root.path(), "train", 7, &spec);
    let scene = SceneReader::open(&dir).unwrap();
    assert_eq!(scene.rgb_path(0), Some(dir.join("rgb/000000.jpg")));
    let frame = scene.load_frame(0).unwrap();
    assert_eq!(frame.rgb.len(), (W * H * 3) as usize);
    assert_eq!(frame.intrinsics, camera(1.0));
    assert_eq!(frame.frame_id, 0);
    assert!(check(root.path()).is_ok());
}

#[test]
fn scenes_and_splits_are_found_and_annotations_read() {
    let root = tempfile::tempdir().unwrap();
    write_scene(root.path(), "train_pbr", 2, &Spec::default());
    write_scene(root.path(), "train_pbr", 0, &Spec::default());
    write_scene(root.path(), "test", 1, &Spec::default());
    std::fs::create_dir_all(root.path().join("train_pbr/000005.partial")).unwrap();
    std::fs::create_dir_all(root.path().join("train_pbr/notes")).unwrap();
    std::fs::create_dir_all(root.path().join("docs")).unwrap();
    let ds = BopDataset::open(root.path()).unwrap();
    assert_eq!(ds.splits().collect::<Vec<_>>(), ["test", "train_pbr"]);
    assert_eq!(ds.scenes("train_pbr"), [0, 2]);
    assert!(ds.scenes("val").is_empty());
    assert!(ds.models_info().unwrap().contains_key(&ObjectId(1)));
    assert!(ds.dataset_info().is_some());
    let scene = ds.open_scene("test", 1).unwrap();
    let gt = &scene.annotations().gt[&0];
    assert_eq!(gt.len(), 2);
    let (dp, dr) = pose_error(&gt[1].pose(), &default_images()[0][1]);
    assert!(dp < 1e-9 && dr < 1e-9);
    let masks = scene.load_masks(0, 1).unwrap();
    assert!(
        masks.mask.unwrap().count() > masks.visib.unwrap().count(),
        "instance 1 is occluded"
    );
    let report = check(root.path());
    assert!(report.is_ok(), "{report}");
    assert_eq!((report.scenes, report.images, report.instances), (3, 6, 12));
}

#[test]
fn camera_extrinsics_give_the_camera_pose() {
    let (root, dir) = ours();
    let world_camera = pose(0.1, -0.2, 0.7, [3.0, 0.2, -0.5]);
    edit_info(&dir, |a| {
        let (r, t) = pose_to_bop(&world_camera.inverse());
        let c = a.camera.get_mut(&1).unwrap();
        (c.cam_r_w2c, c.cam_t_w2c) = (Some(r), Some(t));
    });
    let frame = SceneReader::open(&dir).unwrap().load_frame(1).unwrap();
    let (dp, dr) = pose_error(&frame.camera_pose, &world_camera);
    assert!(dp < 1e-9 && dr < 1e-9);
    drop(root);
}

#[test]
fn root_that_is_not_a_dataset() {
    let (root, dir) = ours();
    let report = check(&dir);
    assert_one_problem(&report, &dir, "this is a scene folder");
    assert!(check_dataset(&root.path().join("absent"), &CheckOptions::default()).is_err());
    // A malformed models_info.json is one problem among others, not a failure of the check.
    let models = root.path().join("models/models_info.json");
    std::fs::write(&models, "{\"1\": {\"diameter\": 3").unwrap();
    let report = check(root.path());
    assert_one_problem(&report, &models, "line 1 column");
    assert!(BopDataset::open(root.path()).is_err());
}
