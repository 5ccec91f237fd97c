//! The hardware seam: an arm and a camera implemented here, outside `sim/`, are handed to the
//! daemon without touching daemon code. They wrap the simulated ones behind the traits and
//! count what the daemon asks of them; the daemon moves, captures, estimates and reports
//! through them, and, with no ground truth handed over, reports no truth errors.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use crate::common::test_cell;
use physcell::backend::{Backend, BackendError, CameraSource};
use physcell::camera::{Camera, CameraError, CaptureInfo, FrameBuffers, RgbdFrame};
use physcell::config::CameraIntrinsics;
use physcell::daemon::{Daemon, DaemonOptions};
use physcell::ipc::control::Command;
use physcell::ipc::services::ControlClient;
use physcell::perception::pipeline::Method;
use physcell::robot::{Arm, ArmError, ArmState, JointTrajectory};
use physcell::sim::backend::SimBackend;

/// An arm that forwards to another and counts the trajectories it is given.
struct CountingArm {
    inner: Arc<dyn Arm>,
    trajectories: AtomicUsize,
}

impl Arm for CountingArm {
    fn dof(&self) -> usize {
        self.inner.dof()
    }

    fn state(&self) -> ArmState {
        self.inner.state()
    }

    fn execute(&self, trajectory: JointTrajectory) -> Result<(), ArmError> {
        self.trajectories.fetch_add(1, Ordering::Relaxed);
        self.inner.execute(trajectory)
    }

    fn servo(&self, target: &[f64]) -> Result<(), ArmError> {
        self.inner.servo(target)
    }

    fn stop(&self) {
        self.inner.stop();
    }
}

/// Camera streams that forward to others and count the frames captured.
struct CountingCameras {
    inner: Arc<dyn CameraSource>,
    frames: Arc<AtomicUsize>,
}

impl CameraSource for CountingCameras {
    fn open(&self, fps: f64, seed: u64) -> Box<dyn Camera> {
        Box::new(CountingCamera {
            inner: self.inner.open(fps, seed),
            frames: self.frames.clone(),
        })
    }
}

struct CountingCamera {
    inner: Box<dyn Camera>,
    frames: Arc<AtomicUsize>,
}

impl Camera for CountingCamera {
    fn intrinsics(&self) -> &CameraIntrinsics {
        self.inner.intrinsics()
    }

    fn capture_into(&mut self, out: FrameBuffers<'_>) -> Result<CaptureInfo, CameraError> {
        self.frames.fetch_add(1, Ordering::Relaxed);
        self.inner.capture_into(out)
    }

    fn capture(&mut self) -> Result<RgbdFrame, CameraError> {
        self.frames.fetch_add(1, Ordering::Relaxed);
        self.inner.capture()
    }
}

#[test]
fn an_arm_and_camera_from_outside_sim_drive_the_daemon() {
    let cell = test_cell("wrapped", Some(10.0));
    let arm = Arc::new(std::sync::OnceLock::<Arc<CountingArm>>::new());
    let frames = Arc::new(AtomicUsize::new(0));
    let options = DaemonOptions {
        sim_objects: Some(3),
        method: Method::Single,
        ..DaemonOptions::new(cell.path.clone())
    };
    let (arm_slot, frame_count) = (arm.clone(), frames.clone());
    let daemon = Daemon::start(&options, move |cell, config| {
        let sim = SimBackend::start(cell, config.sim_objects, config.seed)?.into_backend();
        let counting = Arc::new(CountingArm {
            inner: sim.arm,
            trajectories: AtomicUsize::new(0),
        });
        arm_slot
            .set(counting.clone())
            .map_err(|_| BackendError::new("test", "opened twice"))?;
        Ok(Backend {
            kind: "wrapped".into(),
            arm: counting,
            gripper: sim.gripper,
            cameras: Arc::new(CountingCameras {
                inner: sim.cameras,
                frames: frame_count,
            }),
            truth: None,
        })
    })
    .unwrap()
    .serve_in_background()
    .unwrap();
    let client =
        ControlClient::connect_within(&daemon.shared.names, Duration::from_secs(30)).unwrap();
    let call = |command: Command| {
        let reply = client.call(&command, Duration::from_secs(300)).unwrap();
        assert!(reply.ok, "{command:?}: {}", reply.body);
        reply.body
    };

    let status = call(Command::Status);
    assert_eq!(status["backend"], "wrapped");
    // The wrapper measures no control loop: the trait's answer, not the simulator's.
    assert!(status["arm"]["control_loop"].is_null(), "{status}");

    let moved = call(Command::MoveToView { view: "top".into() });
    assert_eq!(moved["view"], "top");
    let arm = arm.get().expect("the backend was opened");
    assert_eq!(arm.trajectories.load(Ordering::Relaxed), 1);

    let before = frames.load(Ordering::Relaxed);
    let estimate = call(Command::Estimate { view: None });
    assert!(
        frames.load(Ordering::Relaxed) > before,
        "frames come through the wrapper"
    );
    let objects = estimate["objects"].as_array().unwrap();
    assert!(!objects.is_empty(), "{estimate}");
    // No ground truth was handed over: the daemon has none to compare with.
    assert!(
        objects.iter().all(|o| o["sim_truth_error"].is_null()),
        "{estimate}"
    );

    daemon.stop().unwrap();
}
