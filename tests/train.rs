//! The built-in trainer: it learns (a network trained on synthetic coloured boxes finds
//! them, through the ONNX export and the detector), and an interrupted, resumed run ends
//! with the same model as an uninterrupted one.

use indicatif::ProgressBar;
use nalgebra::Isometry3;
use physcell::camera::RgbdFrame;
use physcell::config::{CameraIntrinsics, Distortion};
use physcell::detect::contract::Classes;
use physcell::detect::onnx::OnnxDetector;
use physcell::detect::segmenter::ReducedImage;
use physcell::detect::{Detector, DetectorInput};
use physcell::objects::ObjectId;
use physcell::train::augment::Augmentation;
use physcell::train::data::{Sample, TrainingSet};
use physcell::train::{TrainError, TrainOptions, checkpoint_paths, export_onnx, train};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::atomic::AtomicBool;

const COLOURS: [[u8; 3]; 2] = [[200, 40, 40], [40, 40, 200]];

/// A `width × height` image of a grey table at 600 mm with one red (class 1) and one blue
/// (class 2) box at 550 mm; returns the image, labels and the boxes `[x, y, w, h]`.
fn scene(
    width: usize,
    height: usize,
    rng: &mut ChaCha8Rng,
) -> (ReducedImage, Vec<u8>, [[usize; 4]; 2]) {
    let mut image = ReducedImage {
        width,
        height,
        rgb: vec![120; 3 * width * height],
        depth_mm: vec![600; width * height],
    };
    let mut labels = vec![0u8; width * height];
    let mut boxes = [[0usize; 4]; 2];
    for (k, colour) in COLOURS.iter().enumerate() {
        let (bw, bh) = (width / 4, height / 4);
        // Left half for red, right half for blue, so the two never overlap.
        let x = rng.random_range(k * width / 2..(k + 1) * width / 2 - bw);
        let y = rng.random_range(0..height - bh);
        boxes[k] = [x, y, bw, bh];
        for yy in y..y + bh {
            for xx in x..x + bw {
                let p = yy * width + xx;
                image.rgb[3 * p..3 * p + 3].copy_from_slice(colour);
                image.depth_mm[p] = 550;
                labels[p] = k as u8 + 1;
            }
        }
    }
    (image, labels, boxes)
}

fn synthetic_set(images: usize) -> TrainingSet {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    TrainingSet {
        samples: (0..images)
            .map(|_| {
                let (image, labels, _) = scene(40, 30, &mut rng);
                Sample { image, labels }
            })
            .collect(),
        width: 40,
        height: 30,
        classes: Classes {
            ids: vec![ObjectId(3), ObjectId(8)],
            names: vec!["red".into(), "blue".into()],
        },
        sources: vec![("synthetic".into(), images)],
    }
}

fn options(epochs: usize) -> TrainOptions {
    TrainOptions {
        epochs,
        seed: 42,
        input: (32, 24),
        width: 8,
        scales: 4,
        batch: 4,
        learning_rate: 1e-2,
        augmentation: Augmentation {
            min_crop: 0.9,
            ..Augmentation::default()
        },
        ..TrainOptions::default()
    }
}

fn iou(a: [u32; 4], b: [usize; 4]) -> f64 {
    let (ax1, ay1) = (a[0] as f64 + a[2] as f64, a[1] as f64 + a[3] as f64);
    let (bx1, by1) = ((b[0] + b[2]) as f64, (b[1] + b[3]) as f64);
    let w = (ax1.min(bx1) - (a[0] as f64).max(b[0] as f64)).max(0.0);
    let h = (ay1.min(by1) - (a[1] as f64).max(b[1] as f64)).max(0.0);
    let inter = w * h;
    inter / (a[2] as f64 * a[3] as f64 + (b[2] * b[3]) as f64 - inter)
}

/// No stop request.
fn go() -> AtomicBool {
    AtomicBool::new(false)
}

#[test]
fn a_trained_segmenter_finds_the_objects_it_learned() {
    finds_the_objects_after_training(&options(30));
}

/// Batch normalisation trains with each batch's statistics; the exported model must find
/// the objects with the statistics folded into its convolutions.
#[test]
fn a_segmenter_trained_with_batch_normalisation_finds_the_objects_through_its_export() {
    finds_the_objects_after_training(&TrainOptions {
        batch_norm: true,
        ..options(30)
    });
}

/// Trains on coloured boxes with `opts`, exports, and finds both boxes of a new scene
/// through the ONNX detector.
fn finds_the_objects_after_training(opts: &TrainOptions) {
    assert!(physcell::onnx::prefer("tract"));
    let set = synthetic_set(24);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("model.onnx");
    let trained = train(&set, opts, &out, false, &go(), &ProgressBar::hidden()).unwrap();
    assert_eq!(trained.provenance.batch_norm, opts.batch_norm);
    let losses = &trained.provenance.epoch_losses;
    assert!(
        losses.last().unwrap() < &(losses[0] * 0.3),
        "the loss did not fall: {losses:?}"
    );
    std::fs::write(&out, export_onnx(&trained, &set, opts).unwrap()).unwrap();
    let detector = OnnxDetector::load(&out).unwrap();
    // A new scene at 4× the input resolution, as a camera frame.
    let (small, _, boxes) = scene(32, 24, &mut ChaCha8Rng::seed_from_u64(99));
    let (w, h) = (128usize, 96usize);
    let mut frame = RgbdFrame {
        frame_id: 0,
        timestamp_ns: 0,
        intrinsics: CameraIntrinsics {
            width: w as u32,
            height: h as u32,
            fx: 100.0,
            fy: 100.0,
            cx: 64.0,
            cy: 48.0,
            depth_scale: 1.0,
            distortion: Distortion::default(),
        },
        camera_pose: Isometry3::identity(),
        rgb: vec![0; 3 * w * h],
        depth: vec![0; w * h],
    };
    for p in 0..w * h {
        let q = (p / w / 4) * 32 + (p % w) / 4;
        frame.rgb[3 * p..3 * p + 3].copy_from_slice(&small.rgb[3 * q..3 * q + 3]);
        frame.depth[p] = small.depth_mm[q];
    }
    let found = detector
        .detect(&DetectorInput {
            frame: &frame,
            ground_truth: None,
        })
        .unwrap();
    for (k, id) in [ObjectId(3), ObjectId(8)].iter().enumerate() {
        let truth = boxes[k].map(|v| v * 4);
        let best = found
            .iter()
            .filter(|d| d.object_id == *id)
            .map(|d| iou(d.bbox, truth))
            .fold(0.0, f64::max);
        assert!(best > 0.7, "object {id:?}: best IoU {best:.2} in {found:?}");
    }
}

#[test]
fn a_resumed_run_ends_with_the_same_model() {
    resumed_run_ends_with_the_same_model(false);
}

/// The checkpoint holds the normalisation's scales and shifts, and the statistics folded
/// at export are drawn the same way after a resume.
#[test]
fn a_resumed_run_with_batch_normalisation_ends_with_the_same_model() {
    resumed_run_ends_with_the_same_model(true);
}

fn resumed_run_ends_with_the_same_model(batch_norm: bool) {
    let options = |epochs| TrainOptions {
        batch_norm,
        ..options(epochs)
    };
    let set = synthetic_set(8);
    let dir = tempfile::tempdir().unwrap();
    let straight = dir.path().join("straight.onnx");
    let resumed = dir.path().join("resumed.onnx");
    let hidden = ProgressBar::hidden();
    let full = train(&set, &options(3), &straight, false, &go(), &hidden).unwrap();
    let first = train(&set, &options(1), &resumed, false, &go(), &hidden).unwrap();
    assert_eq!(first.epochs_run, 1);
    assert!(checkpoint_paths(&resumed).0.exists());
    // A stop request ends a run before its next step, and the checkpoint keeps what was done.
    let stop = AtomicBool::new(true);
    let err = train(&set, &options(3), &resumed, true, &stop, &hidden)
        .err()
        .unwrap();
    assert!(
        matches!(err, TrainError::Stopped { epochs_done: 1 }),
        "{err}"
    );
    let rest = train(&set, &options(3), &resumed, true, &go(), &hidden).unwrap();
    assert_eq!(rest.epochs_run, 2, "resumed after the first epoch");
    assert_eq!(
        export_onnx(&full, &set, &options(3)).unwrap(),
        export_onnx(&rest, &set, &options(3)).unwrap(),
        "the resumed model differs from the uninterrupted one"
    );
    // A checkpoint of other settings is refused, not silently mixed in.
    let other = TrainOptions {
        seed: 1,
        ..options(3)
    };
    let err = train(&set, &other, &resumed, true, &go(), &hidden)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("checkpoint") && err.contains("other"), "{err}");
}

/// Every parameter's values, in order.
fn weights(trained: &physcell::train::Trained) -> Vec<Vec<f32>> {
    trained
        .network
        .parameters()
        .iter()
        .map(|(_, v)| v.as_tensor().flatten_all().unwrap().to_vec1().unwrap())
        .collect()
}

#[test]
fn a_run_started_from_a_model_continues_from_its_weights() {
    let set = synthetic_set(8);
    let dir = tempfile::tempdir().unwrap();
    let hidden = ProgressBar::hidden();
    let base = dir.path().join("base.onnx");
    let trained = train(&set, &options(6), &base, false, &go(), &hidden).unwrap();
    std::fs::write(&base, export_onnx(&trained, &set, &options(6)).unwrap()).unwrap();
    // With a zero step size the run keeps the model's weights exactly: all were read.
    let frozen = TrainOptions {
        init: Some(base.clone()),
        learning_rate: 0.0,
        ..options(1)
    };
    let run = |opts: &TrainOptions, name: &str| {
        train(&set, opts, &dir.path().join(name), false, &go(), &hidden).unwrap()
    };
    let kept = run(&frozen, "kept.onnx");
    assert_eq!(weights(&kept), weights(&trained));
    assert_eq!(
        kept.provenance.init.as_deref(),
        Some(base.display().to_string().as_str())
    );
    // Fine-tuning starts where the model's training ended, far below a fresh start.
    let scratch = run(&options(1), "s.onnx").provenance.epoch_losses[0];
    let tuned = TrainOptions {
        init: Some(base.clone()),
        ..options(1)
    };
    let tuned = run(&tuned, "t.onnx");
    let first = tuned.provenance.epoch_losses[0];
    let last = *trained.provenance.epoch_losses.last().unwrap();
    assert!(
        first < scratch * 0.5 && first < last * 1.5,
        "fine-tuning's first loss {first:.3}; the model ended at {last:.3}, scratch starts at \
         {scratch:.3}"
    );
}

#[test]
fn a_model_that_does_not_fit_the_run_is_refused_as_a_start() {
    let set = synthetic_set(4);
    let dir = tempfile::tempdir().unwrap();
    let hidden = ProgressBar::hidden();
    let base = dir.path().join("base.onnx");
    let trained = train(&set, &options(1), &base, false, &go(), &hidden).unwrap();
    std::fs::write(&base, export_onnx(&trained, &set, &options(1)).unwrap()).unwrap();
    let refusal = |set: &TrainingSet, opts: &TrainOptions| {
        train(
            set,
            opts,
            &dir.path().join("out.onnx"),
            false,
            &go(),
            &hidden,
        )
        .err()
        .expect("refused")
        .to_string()
    };
    let start = |set: &TrainingSet, init: &std::path::Path, width: usize| {
        let opts = TrainOptions {
            init: Some(init.to_path_buf()),
            width,
            ..options(1)
        };
        refusal(set, &opts)
    };
    let mut swapped = synthetic_set(4);
    swapped.classes.ids.reverse();
    swapped.classes.names.reverse();
    let err = start(&swapped, &base, 8);
    assert!(
        err.contains("base.onnx") && err.contains("classes"),
        "{err}"
    );
    let err = start(&set, &base, 10);
    assert!(
        err.contains("e1.weight") && err.contains("--width"),
        "{err}"
    );
    let missing = dir.path().join("missing.onnx");
    let err = start(&set, &missing, 8);
    assert!(err.contains("missing.onnx"), "{err}");
    let truncated = dir.path().join("truncated.onnx");
    let bytes = std::fs::read(&base).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let err = start(&set, &truncated, 8);
    assert!(
        err.contains("truncated.onnx") && err.contains("not an ONNX model"),
        "{err}"
    );
    // An exported model's normalisation is folded into its weights: it cannot start a
    // normalised network.
    let normalised = TrainOptions {
        init: Some(base.clone()),
        batch_norm: true,
        ..options(1)
    };
    let err = refusal(&set, &normalised);
    assert!(
        err.contains("--init") && err.contains("--batch-norm"),
        "{err}"
    );
}
