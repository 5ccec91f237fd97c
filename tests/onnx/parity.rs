//! Checks shared by the per-backend test binaries (a process has one ONNX backend, so each
//! backend gets its own binary: `onnx_tract.rs`, `onnx_onnxruntime.rs`).

use std::path::Path;
use std::process::Command;

use candle_core::{Device, Tensor};
use nalgebra::Isometry3;
use physcell::camera::RgbdFrame;
use physcell::config::{CameraIntrinsics, Distortion};
use physcell::detect::contract::{
    KEY_CLASSES, KEY_CONTRACT, KEY_INPUT_SIZE, KEY_NORMALIZATION, Normalization,
    SEGMENTER_CONTRACT, YOLO_CONTRACT,
};
use physcell::detect::onnx::OnnxDetector;
use physcell::detect::{Detector, DetectorInput};
use physcell::objects::ObjectId;
use physcell::onnx::model_file::{Attribute, GraphBuilder};
use physcell::train::network::{NetworkSpec, Segmenter};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const W: usize = 32;
const H: usize = 24;

fn segmenter_metadata(classes: &str) -> Vec<(&'static str, String)> {
    vec![
        (KEY_CONTRACT, SEGMENTER_CONTRACT.to_owned()),
        (KEY_CLASSES, classes.to_owned()),
        (KEY_INPUT_SIZE, format!("{W}x{H}")),
        (
            KEY_NORMALIZATION,
            serde_json::to_string(&Normalization::default()).unwrap(),
        ),
    ]
}

/// A randomly initialised network with non-zero biases (so every term is exercised).
fn network() -> Segmenter {
    let net = Segmenter::new(
        NetworkSpec {
            outputs: 3,
            width: 4,
            scales: 4,
            depth: 2,
            batch_norm: false,
        },
        7,
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for (name, var) in net.parameters() {
        if name.ends_with(".bias") {
            let n = var.elem_count();
            let values: Vec<f32> = (0..n).map(|_| rng.random_range(-0.5..0.5)).collect();
            var.set(&Tensor::from_vec(values, n, &Device::Cpu).unwrap())
                .unwrap();
        }
    }
    net
}

fn write_npy(path: &Path, dims: &[usize], values: &[f32]) {
    let shape: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({},), }}",
        shape.join(", ")
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((header.len() as u16).to_le_bytes());
    bytes.extend(header.as_bytes());
    bytes.extend(values.iter().flat_map(|v| v.to_le_bytes()));
    std::fs::write(path, bytes).unwrap();
}

/// The trainer's network, exported, gives the trainer's outputs on `backend` (≤ 1e-4), and
/// in Python's `onnxruntime` after `onnx.checker` when a Python with both is available.
pub fn exported_model_matches_the_trainer(backend: &str, python_check: bool) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("net.onnx");
    let net = network();
    let bytes = net
        .to_onnx(W, H, &segmenter_metadata(r#"[[4,"a"],[9,"b"]]"#))
        .unwrap();
    std::fs::write(&path, &bytes).unwrap();
    let detector = OnnxDetector::load(&path).unwrap();
    assert_eq!(detector.backend(), Some(backend));
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let input: Vec<f32> = (0..4 * W * H)
        .map(|_| rng.random_range(-2.0..2.0))
        .collect();
    let expected = net
        .forward(&Tensor::from_vec(input.clone(), (1, 4, H, W), &Device::Cpu).unwrap())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let got = detector.run_tensor(input.clone()).unwrap();
    assert_eq!(got.len(), expected.len());
    let worst = got
        .iter()
        .zip(&expected)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst <= 1e-4, "{backend}: largest difference {worst}");
    if !python_check {
        return;
    }
    let python = std::env::var("PHYSCELL_PYTHON").unwrap_or_else(|_| "python3".into());
    let available = Command::new(&python)
        .args(["-c", "import onnx, onnxruntime, numpy"])
        .status()
        .is_ok_and(|s| s.success());
    if !available {
        assert!(
            std::env::var_os("PHYSCELL_REQUIRE_ORT").is_none(),
            "PHYSCELL_REQUIRE_ORT is set but {python} lacks onnx/onnxruntime/numpy"
        );
        eprintln!("skipping the Python check: {python} lacks onnx, onnxruntime or numpy");
        return;
    }
    write_npy(&dir.path().join("input.npy"), &[1, 4, H, W], &input);
    write_npy(&dir.path().join("expected.npy"), &[1, 3, H, W], &expected);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/onnx/check_model.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(&path)
        .arg(dir.path().join("input.npy"))
        .arg(dir.path().join("expected.npy"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A model whose shapes contradict its contract, or a truncated file, is refused at load
/// with a message naming the file and the problem.
pub fn mismatched_models_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wrong.onnx");
    let bytes = network()
        .to_onnx(W, H, &segmenter_metadata(r#"[[1,"a"],[2,"b"],[3,"c"]]"#))
        .unwrap();
    std::fs::write(&path, &bytes).unwrap();
    let err = OnnxDetector::load(&path)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("wrong.onnx") && err.contains("3 classes"),
        "{err}"
    );
    let cut = dir.path().join("cut.onnx");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let err = OnnxDetector::load(&cut).err().expect("refused").to_string();
    assert!(
        err.contains("cut.onnx") && err.contains("not an ONNX model"),
        "{err}"
    );
}

fn frame(width: u32, height: u32) -> RgbdFrame {
    RgbdFrame {
        frame_id: 0,
        timestamp_ns: 0,
        intrinsics: CameraIntrinsics {
            width,
            height,
            fx: 500.0,
            fy: 500.0,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
            depth_scale: 1.0,
            distortion: Distortion::default(),
        },
        camera_pose: Isometry3::identity(),
        rgb: vec![128; (width * height * 3) as usize],
        depth: vec![600; (width * height) as usize],
    }
}

/// A YOLO-style graph (`[1, 4 + C, N]` output, Ultralytics metadata) loads and its box
/// comes back in frame pixels: the graph's output is its bias, one box centred at
/// (16, 16) of size 8 in a 32×32 input, class 0 at 0.9; a 64×64 frame is letterboxed at ½.
pub fn yolo_models_load_and_decode() {
    let mut g = GraphBuilder::new("yolo");
    let x = g.input("images", &[1, 3, 32, 32]);
    let w = g.constant("w", &[6, 3, 1, 1], &[0.0; 18]);
    let b = g.constant("b", &[6], &[16.0, 16.0, 8.0, 8.0, 0.9, 0.1]);
    let conv = g.node(
        "Conv",
        &[&x, &w, &b],
        vec![
            ("kernel_shape", Attribute::Ints(vec![1, 1])),
            ("strides", Attribute::Ints(vec![32, 32])),
        ],
        None,
    );
    let shape = g.constant_i64("shape", &[1, 6, 1]);
    let y = g.node("Reshape", &[&conv, &shape], Vec::new(), None);
    g.output(&y, "output0", &[1, 6, 1]);
    g.metadata("names", "{0: 'mug', 1: 'box'}");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("yolo.onnx");
    std::fs::write(&path, g.finish("test")).unwrap();
    let detector = OnnxDetector::load(&path).unwrap();
    assert_eq!(detector.contract().name(), YOLO_CONTRACT);
    let f = frame(64, 64);
    let found = detector
        .detect(&DetectorInput {
            frame: &f,
            ground_truth: None,
        })
        .unwrap();
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(found[0].object_id, ObjectId(1));
    assert_eq!(found[0].bbox, [24, 24, 16, 16]);
    assert!((found[0].score - 0.9).abs() < 1e-6);
}
