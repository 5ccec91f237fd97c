//! The simulated arm and gripper pass the backend conformance suite.

use physcell::sim::SimCell;
use std::time::Duration;

use crate::common::*;
use physcell::cell::Cell;
use physcell::robot::{TrajectoryGenerator, conformance};

fn setup() -> (Cell, TrajectoryGenerator) {
    let cell = Cell::load(&repo().join("sim/cell.toml")).unwrap();
    let generator = TrajectoryGenerator::new(cell.limits.clone(), cell.control_dt());
    (cell, generator)
}

#[test]
fn sim_arm_executes_trajectories() {
    let (cell, mut generator) = setup();
    let arm = cell.spawn_sim_arm().unwrap();
    conformance::arm_executes_trajectories(&arm, &mut generator, 0.3, 1e-4);
}

#[test]
fn sim_arm_is_busy_from_execute_to_rest() {
    let (cell, mut generator) = setup();
    let arm = cell.spawn_sim_arm().unwrap();
    conformance::arm_is_busy_from_execute_to_rest(&arm, &mut generator, 50, 1e-4);
}

#[test]
fn sim_arm_rejects_bad_commands() {
    let (cell, mut generator) = setup();
    let arm = cell.spawn_sim_arm().unwrap();
    conformance::arm_rejects_bad_commands(&arm, &mut generator);
}

#[test]
fn sim_arm_stops_on_request() {
    let (cell, mut generator) = setup();
    let arm = cell.spawn_sim_arm().unwrap();
    conformance::arm_stops_on_request(&arm, &mut generator, 0.8);
}

#[test]
fn sim_arm_watchdog_stops_a_silent_stream() {
    let (cell, _) = setup();
    let arm = cell.spawn_sim_arm().unwrap();
    conformance::arm_watchdog_stops_silent_stream(
        &arm,
        Duration::from_secs_f64(cell.config.motion.watchdog_timeout_s),
    );
}

#[test]
fn sim_gripper_opens_and_closes() {
    let (cell, _) = setup();
    conformance::gripper_opens_and_closes(&cell.sim_gripper(), Duration::from_secs(5));
}

#[test]
fn sim_gripper_holds_an_object_between_its_fingers() {
    use physcell::robot::Gripper;
    let (cell, _) = setup();
    let g = cell.sim_gripper();
    g.set_obstruction(Some(0.03));
    g.close().unwrap();
    std::thread::sleep(Duration::from_millis(600));
    let s = g.status();
    assert!(s.holding && (s.width - 0.03).abs() < 1e-9, "{s:?}");
}
