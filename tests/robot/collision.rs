//! Collision checking: plans through the table are rejected, plans around it accepted, and
//! the path-checking resolution bound holds.

use crate::common::*;
use nalgebra::{Point3, Vector3};
use physcell::cell::Cell;
use physcell::robot::{Collision, PlanError};
use rand::RngExt;

fn sim_cell() -> Cell {
    Cell::load(&repo().join("sim/cell.toml")).unwrap()
}

// Two configurations with the open gripper's fingertips 1.7 and 3.3 cm above the resting
// surface. The straight joint-space motion between them drags the fingers through the table.
const LOW_A: [f64; 6] = [2.0430, -1.5430, 2.6482, -0.8541, 1.2069, 2.7821];
const LOW_B: [f64; 6] = [2.7273, -0.8549, 1.4591, 0.2823, 2.0246, -0.9266];

/// Lowest z reached by a fingertip (independent of the collision checker: plain FK).
fn lowest_fingertip(cell: &Cell, arm_q: &[f64]) -> f64 {
    let q = cell.full_configuration(arm_q);
    ["left_finger", "right_finger"]
        .iter()
        .map(|l| {
            let pose = cell.robot.link_pose(&q, cell.robot.link_id(l).unwrap());
            (pose * Point3::new(0.0, 0.0, 0.05)).z
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn plan_through_the_table_is_rejected_and_around_it_accepted() {
    let cell = sim_cell();
    let mut planner = cell.planner();
    let (a, b) = (LOW_A.to_vec(), LOW_B.to_vec());
    for q in [&a, &b] {
        assert!(
            planner
                .checker_mut()
                .check(&cell.full_configuration(q))
                .is_none()
        );
        assert!(lowest_fingertip(&cell, q) > 0.0);
    }
    // Direct: rejected, and FK confirms the fingers go below the table top.
    match planner.plan(&[a.clone(), b.clone()]) {
        Err(PlanError::Collision { collision, time_s }) => {
            assert!(
                matches!(collision.collision, Collision::Environment { ref obstacle, .. } if obstacle == "surface" || obstacle == "table"),
                "{collision:?}"
            );
            assert!(time_s > 0.0);
        }
        other => panic!("direct plan through the table accepted: {other:?}"),
    }
    let mut generator =
        physcell::robot::TrajectoryGenerator::new(cell.limits.clone(), cell.control_dt());
    let straight = generator.point_to_point(&a, &b).unwrap();
    let dip = straight
        .position_samples()
        .map(|q| lowest_fingertip(&cell, q))
        .fold(f64::INFINITY, f64::min);
    assert!(
        dip < 0.0,
        "the direct motion should dip below the table (lowest fingertip {dip})"
    );

    // Around: through home, accepted; fingers stay above the table throughout.
    let around = planner
        .plan(&[a.clone(), cell.home.clone(), b.clone()])
        .expect("plan around the table");
    let lowest = around
        .position_samples()
        .map(|q| lowest_fingertip(&cell, q))
        .fold(f64::INFINITY, f64::min);
    assert!(lowest > 0.0);
    assert_eq!(around.last_position(), &b[..]);
}

#[test]
fn displacement_bound_holds_for_every_shape() {
    // The bound used to space collision checks must exceed the true motion of every point.
    let cell = sim_cell();
    let world = cell.collision.clone();
    let mut rng = rng(30);
    for _ in 0..300 {
        let a = random_configuration(&cell.robot, &mut rng);
        let b: Vec<f64> = a
            .iter()
            .zip(&cell.robot.variables)
            .map(|(q, v)| v.clamp(q + rng.random_range(-0.05..0.05)))
            .collect();
        let bound = world.max_displacement(&a, &b);
        let (pa, pb) = (cell.robot.link_poses(&a), cell.robot.link_poses(&b));
        for s in world.shapes() {
            let l = s.link.0 as usize;
            // Corners of the shape's bounding cube: points at up to `radius` from its origin.
            for corner in 0..8 {
                let d = Vector3::new(
                    if corner & 1 == 0 { -1.0 } else { 1.0 },
                    if corner & 2 == 0 { -1.0 } else { 1.0 },
                    if corner & 4 == 0 { -1.0 } else { 1.0 },
                ) * (s.radius / 3f64.sqrt());
                let p = Point3::from(d);
                let moved = ((pa[l] * s.origin) * p - (pb[l] * s.origin) * p).norm();
                assert!(
                    moved <= bound + 1e-12,
                    "point moved {moved} > bound {bound}"
                );
            }
        }
    }
}

#[test]
fn self_collision_is_detected_and_adjacent_links_are_ignored() {
    let cell = sim_cell();
    let mut checker = cell.collision_checker();
    // Home: adjacent links overlap at their joints, yet nothing is reported.
    assert!(
        checker
            .check(&cell.full_configuration(&cell.home))
            .is_none()
    );
    // Upper arm straight up, elbow folded fully back: the wrist comes down onto the upper
    // arm and shoulder, far above the table.
    let folded = vec![
        std::f64::consts::PI,
        -std::f64::consts::FRAC_PI_2,
        3.0,
        0.0,
        -std::f64::consts::FRAC_PI_2,
        0.0,
    ];
    let hit = checker.check(&cell.full_configuration(&folded));
    assert!(
        matches!(hit, Some(Collision::SelfCollision { .. })),
        "{hit:?}"
    );
    assert!(cell.collision.self_pair_count() > 10);
}

#[test]
fn an_obstacle_with_a_margin_is_kept_that_far_clear_of() {
    use nalgebra::Isometry3;
    use physcell::robot::{CollisionChecker, Obstacle};
    let cell = sim_cell();
    let q = cell.full_configuration(&cell.home);
    // A 2 cm cube under the left fingertip (home points the tool down), its top face 3 mm
    // below it.
    let finger = cell
        .robot
        .link_pose(&q, cell.robot.link_id("left_finger").unwrap());
    let tip = finger * Point3::new(0.0, 0.005, 0.05);
    let cube = Isometry3::translation(tip.x, tip.y, tip.z - 0.003 - 0.01);
    let check = |margin: f64| {
        let obstacle = Obstacle::cuboid("cube", cube, [0.02, 0.02, 0.02]).with_margin(margin);
        let world = std::sync::Arc::new(cell.collision.with(&cell.robot, [obstacle], []));
        CollisionChecker::new(cell.robot.clone(), world).check(&q)
    };
    assert_eq!(check(0.0), None, "3 mm clear");
    assert_eq!(check(0.002), None, "more than 2 mm clear");
    assert!(
        matches!(check(0.005), Some(Collision::Environment { ref obstacle, .. }) if obstacle == "cube"),
        "within 5 mm"
    );
}
