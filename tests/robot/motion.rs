//! Jerk-limited trajectories respect every limit at every control tick, and the simulated
//! arm follows them to the target.

use physcell::sim::SimCell;
use std::time::Duration;

use crate::common::*;
use physcell::cell::Cell;
use physcell::robot::{Arm, JointTrajectory, MotionLimits, TrajectoryGenerator};
use rand::RngExt;

fn sim_cell() -> Cell {
    Cell::load(&repo().join("sim/cell.toml")).unwrap_or_else(|e| panic!("{e}"))
}

/// Checks position, velocity, acceleration and (finite-difference) jerk limits at each tick.
fn assert_within_limits(t: &JointTrajectory, l: &MotionLimits, target: &[f64]) {
    const REL: f64 = 1e-6;
    for k in 0..t.len() {
        for j in 0..t.dof() {
            let (p, v, a) = (t.position(k)[j], t.velocity(k)[j], t.acceleration(k)[j]);
            assert!(
                p >= l.lower[j] - 1e-12 && p <= l.upper[j] + 1e-12,
                "tick {k} joint {j}: position {p}"
            );
            assert!(
                v.abs() <= l.max_velocity[j] * (1.0 + REL),
                "tick {k} joint {j}: velocity {v}"
            );
            assert!(
                a.abs() <= l.max_acceleration[j] * (1.0 + REL),
                "tick {k} joint {j}: acceleration {a}"
            );
            if k > 0 {
                let jerk = (a - t.acceleration(k - 1)[j]) / t.dt();
                assert!(
                    jerk.abs() <= l.max_jerk[j] * (1.0 + REL) + 1e-9,
                    "tick {k} joint {j}: jerk {jerk}"
                );
                // Velocity is the derivative of position (within one tick of acceleration).
                let dp = t.position(k)[j] - t.position(k - 1)[j];
                assert!(dp.abs() <= l.max_velocity[j] * t.dt() * (1.0 + REL));
            }
        }
    }
    assert_eq!(t.last_position(), target, "ends exactly at the target");
    assert!(t.velocity(t.len() - 1).iter().all(|v| *v == 0.0));
}

#[test]
fn random_trajectories_respect_limits_at_every_tick() {
    let cell = sim_cell();
    let mut generator = TrajectoryGenerator::new(cell.limits.clone(), cell.control_dt());
    let mut rng = rng(20);
    for _ in 0..200 {
        let pick = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f64> {
            cell.limits
                .lower
                .iter()
                .zip(&cell.limits.upper)
                .map(|(lo, hi)| rng.random_range(*lo..=*hi))
                .collect()
        };
        let (a, b) = (pick(&mut rng), pick(&mut rng));
        let t = generator.point_to_point(&a, &b).unwrap();
        assert_within_limits(&t, &cell.limits, &b);
        assert_eq!(t.position(0), &a[..]);
    }
}

#[test]
fn chained_segments_stop_at_each_waypoint() {
    let cell = sim_cell();
    let mut generator = TrajectoryGenerator::new(cell.limits.clone(), cell.control_dt());
    let waypoints: Vec<Vec<f64>> = std::iter::once(cell.home.clone())
        .chain(cell.views.iter().map(|v| v.joints.clone()))
        .collect();
    let t = generator.through(&waypoints).unwrap();
    assert_within_limits(&t, &cell.limits, waypoints.last().unwrap());
    // Every waypoint is passed at rest.
    for w in &waypoints {
        let at_rest = (0..t.len())
            .any(|k| t.position(k) == &w[..] && t.velocity(k).iter().all(|v| *v == 0.0));
        assert!(at_rest, "waypoint {w:?} not reached at rest");
    }
}

#[test]
fn bad_trajectory_inputs_are_errors() {
    let cell = sim_cell();
    let mut generator = TrajectoryGenerator::new(cell.limits.clone(), cell.control_dt());
    let mut nan = cell.home.clone();
    nan[2] = f64::NAN;
    assert!(generator.point_to_point(&cell.home, &nan).is_err());
    let mut out = cell.home.clone();
    out[2] = 10.0;
    assert!(
        generator
            .point_to_point(&cell.home, &out)
            .unwrap_err()
            .to_string()
            .contains("outside")
    );
    assert!(
        generator
            .point_to_point(&cell.home, &cell.home[..5])
            .is_err()
    );
}

#[test]
fn simulated_arm_reaches_each_view_within_1e4_rad() {
    let cell = sim_cell();
    let arm = cell.spawn_sim_arm().unwrap();
    let mut planner = cell.planner();
    for view in &cell.views {
        let here = arm.state().positions().to_vec();
        let t = planner
            .plan(&[here, cell.home.clone(), view.joints.clone()])
            .unwrap();
        let timeout = Duration::from_secs_f64(t.duration() * 3.0 + 2.0);
        arm.execute(t).unwrap();
        let end = arm.wait_until_at_rest(timeout).unwrap();
        for (a, b) in end.positions().iter().zip(&view.joints) {
            assert!((a - b).abs() <= 1e-4, "view {}: {a} vs {b}", view.name);
        }
    }
}
