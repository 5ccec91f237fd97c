//! The simulated arm's control loop does not allocate after start: a counting global
//! allocator sees no allocation while the loop executes a trajectory, takes a new command,
//! servos, hits its watchdog and stops.

use std::sync::atomic::Ordering;
use std::time::Duration;

use physcell::cell::Cell;
use physcell::robot::{Arm, ArmStatus, StopReason, TrajectoryGenerator};
use physcell::sim::SimCell;

use crate::counting::ALLOCATIONS;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    f();
    ALLOCATIONS.load(Ordering::SeqCst) - before
}

pub fn control_loop_does_not_allocate_after_start() {
    let cell = Cell::load(&crate::common::repo().join("sim/cell.toml")).unwrap();
    let mut generator = TrajectoryGenerator::new(cell.limits.clone(), cell.control_dt());
    let arm = cell.spawn_sim_arm().unwrap();
    let view = cell.views[0].joints.clone();
    // Everything the caller needs is built before the window.
    let first = generator.point_to_point(&cell.home, &view).unwrap();
    let back = generator.point_to_point(&view, &cell.home).unwrap();
    let servo_target: Vec<f64> = cell.home.iter().map(|q| q + 0.02).collect();
    std::thread::sleep(Duration::from_millis(50)); // loop warmed up

    let executing = allocations_during(|| {
        arm.execute(first).unwrap();
        std::thread::sleep(Duration::from_millis(300));
    });
    assert_eq!(executing, 0, "allocations while executing a trajectory");

    arm.wait_until_at_rest(Duration::from_secs(10)).unwrap();
    let swapping = allocations_during(|| {
        arm.execute(back).unwrap(); // the loop swaps it in; the old one stays in the slot
        std::thread::sleep(Duration::from_millis(300));
        arm.stop();
        std::thread::sleep(Duration::from_millis(300));
    });
    // `execute` frees the superseded trajectory on this thread (a free, not an allocation).
    assert_eq!(
        swapping, 0,
        "allocations while swapping trajectories and stopping"
    );

    arm.wait_until_at_rest(Duration::from_secs(10)).unwrap();
    let here = arm.state().positions().to_vec();
    let target: Vec<f64> = here
        .iter()
        .zip(&servo_target)
        .map(|(h, _)| h + 0.02)
        .collect();
    let servoing = allocations_during(|| {
        for _ in 0..20 {
            arm.servo(&target).unwrap();
            std::thread::sleep(Duration::from_millis(5));
        }
        std::thread::sleep(Duration::from_millis(400)); // watchdog fires and the arm stops
    });
    assert_eq!(
        servoing, 0,
        "allocations while servoing and on watchdog stop"
    );
    // What stopped it was the watchdog (not a fault, not a stop request).
    let end = arm.wait_until_at_rest(Duration::from_secs(10)).unwrap();
    assert_eq!(end.status, ArmStatus::Stopped(StopReason::Watchdog));
}
