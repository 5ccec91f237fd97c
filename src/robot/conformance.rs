//! The conformance suite every [`Arm`] and [`Gripper`] backend must pass.
//!
//! The simulated backends run it in the tests; a hardware driver runs the same functions
//! against its device (on a test bench, with the arm clear of obstacles). Each check panics
//! with a message naming what failed.

use std::time::{Duration, Instant};

use super::backend::{Arm, ArmError, ArmStatus, Gripper, StopReason};
use super::motion::TrajectoryGenerator;

/// Executes a rest-to-rest move of `delta` rad on every joint and back; checks that the arm
/// reports `Executing`, ends within `tolerance` of each target and at rest.
pub fn arm_executes_trajectories(
    arm: &dyn Arm,
    generator: &mut TrajectoryGenerator,
    delta: f64,
    tolerance: f64,
) {
    let start = arm.state().positions().to_vec();
    let target: Vec<f64> = start.iter().map(|q| q + delta).collect();
    for (from, to) in [(&start, &target), (&target, &start)] {
        let trajectory = generator.point_to_point(from, to).expect("trajectory");
        let timeout = Duration::from_secs_f64(trajectory.duration() * 3.0 + 2.0);
        arm.execute(trajectory).expect("execute accepted");
        assert!(
            !arm.state().status.is_at_rest(),
            "arm reports rest right after execute"
        );
        let end = arm.wait_until_at_rest(timeout).expect("arm comes to rest");
        assert_eq!(end.status, ArmStatus::Idle, "arm ends a trajectory Idle");
        for (i, (a, b)) in end.positions().iter().zip(to.iter()).enumerate() {
            assert!(
                (a - b).abs() <= tolerance,
                "joint {i} ended at {a}, target {b}"
            );
        }
        assert!(
            end.velocities().iter().all(|v| *v == 0.0),
            "arm at rest has zero velocity"
        );
    }
}

/// Stays busy from `execute` until the move is done, also for many short moves in a row:
/// each wait for rest returns at the move's target. A status published by the control loop
/// between `execute` and the loop taking the command must not read as rest (a wait would
/// return at once, before the arm moved).
pub fn arm_is_busy_from_execute_to_rest(
    arm: &dyn Arm,
    generator: &mut TrajectoryGenerator,
    moves: usize,
    tolerance: f64,
) {
    let start = arm.state().positions().to_vec();
    let target: Vec<f64> = start.iter().map(|q| q + 0.002).collect();
    for m in 0..moves {
        let (from, to) = if m % 2 == 0 {
            (&start, &target)
        } else {
            (&target, &start)
        };
        let trajectory = generator.point_to_point(from, to).expect("trajectory");
        let timeout = Duration::from_secs_f64(trajectory.duration() * 3.0 + 2.0);
        arm.execute(trajectory).expect("execute accepted");
        let end = arm.wait_until_at_rest(timeout).expect("arm comes to rest");
        for (i, (a, b)) in end.positions().iter().zip(to.iter()).enumerate() {
            assert!(
                (a - b).abs() <= tolerance,
                "move {m}: at rest with joint {i} at {a}, target {b}"
            );
        }
    }
}

/// Refuses bad commands without moving: wrong joint count, NaN, a trajectory that does not
/// start at the arm's position.
pub fn arm_rejects_bad_commands(arm: &dyn Arm, generator: &mut TrajectoryGenerator) {
    let here = arm.state().positions().to_vec();
    let short = vec![0.0; here.len() - 1];
    assert!(matches!(
        arm.servo(&short),
        Err(ArmError::DofMismatch { .. })
    ));
    let mut nan = here.clone();
    nan[0] = f64::NAN;
    assert!(matches!(
        arm.servo(&nan),
        Err(ArmError::NonFinite { joint: 0 })
    ));
    let elsewhere: Vec<f64> = here.iter().map(|q| q + 0.2).collect();
    let back: Vec<f64> = here.iter().map(|q| q + 0.1).collect();
    let t = generator
        .point_to_point(&elsewhere, &back)
        .expect("trajectory");
    assert!(matches!(
        arm.execute(t),
        Err(ArmError::StartMismatch { .. })
    ));
    std::thread::sleep(Duration::from_millis(20));
    assert_eq!(
        arm.state().positions(),
        &here[..],
        "a refused command moved the arm"
    );
}

/// `stop()` during a motion brings the arm to rest early, reporting `Stopped(Requested)`.
pub fn arm_stops_on_request(arm: &dyn Arm, generator: &mut TrajectoryGenerator, delta: f64) {
    let start = arm.state().positions().to_vec();
    let target: Vec<f64> = start.iter().map(|q| q + delta).collect();
    let trajectory = generator
        .point_to_point(&start, &target)
        .expect("trajectory");
    let duration = trajectory.duration();
    arm.execute(trajectory).expect("execute");
    std::thread::sleep(Duration::from_secs_f64(duration * 0.3));
    arm.stop();
    let end = arm
        .wait_until_at_rest(Duration::from_secs(5))
        .expect("stops");
    assert_eq!(end.status, ArmStatus::Stopped(StopReason::Requested));
    let short_of_target = end
        .positions()
        .iter()
        .zip(&target)
        .any(|(a, b)| (a - b).abs() > 1e-3);
    assert!(short_of_target, "stop did not interrupt the motion");
}

/// Streamed setpoints move the arm; when they stop, it is the watchdog that stops it (how
/// soon is the control loop's benchmark's concern; the wait here only bounds a hang).
pub fn arm_watchdog_stops_silent_stream(arm: &dyn Arm, watchdog: Duration) {
    let start = arm.state().positions().to_vec();
    let target: Vec<f64> = start.iter().map(|q| q + 0.05).collect();
    for _ in 0..10 {
        arm.servo(&target).expect("servo");
        std::thread::sleep(Duration::from_millis(10));
    }
    let moved = arm
        .state()
        .positions()
        .iter()
        .zip(&start)
        .any(|(a, b)| (a - b).abs() > 1e-4);
    assert!(moved, "servo setpoints did not move the arm");
    let end = arm
        .wait_until_at_rest(watchdog * 10 + Duration::from_secs(1))
        .expect("watchdog stops the arm");
    assert_eq!(end.status, ArmStatus::Stopped(StopReason::Watchdog));
}

/// Opening and closing reach the stroke ends; status reports motion in between.
pub fn gripper_opens_and_closes(gripper: &dyn Gripper, timeout: Duration) {
    let wait = |target: f64| {
        let start = Instant::now();
        loop {
            let s = gripper.status();
            if !s.moving {
                return s;
            }
            assert!(start.elapsed() < timeout, "gripper did not reach {target}");
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    gripper.open().expect("open");
    let s = wait(gripper.max_width());
    assert!((s.width - gripper.max_width()).abs() < 1e-9);
    gripper.close().expect("close");
    assert!(gripper.status().moving, "closing gripper reports motion");
    let s = wait(0.0);
    assert!(s.width.abs() < 1e-9 && !s.holding);
    assert!(
        gripper.move_to(gripper.max_width() * 2.0).is_err(),
        "over-range width accepted"
    );
    assert!(gripper.move_to(f64::NAN).is_err(), "NaN width accepted");
}
