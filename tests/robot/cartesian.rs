//! Cartesian straight-line approaches: sampled through IK, continuous, on the line.

use nalgebra::{Isometry3, Translation3};
use physcell::cell::Cell;
use physcell::robot::{IkSolver, PlanError};

#[test]
fn vertical_approach_keeps_the_tool_on_the_line() {
    let cell = Cell::load(&crate::common::repo().join("sim/cell.toml")).unwrap();
    let mut planner = cell.planner();
    let ik = IkSolver::new(&cell.robot, cell.tool);
    let start = cell.home.clone();
    let from = cell
        .robot
        .link_pose(&cell.full_configuration(&start), cell.tool);
    // Straight down by 15 cm, same orientation (a pre-grasp → grasp approach).
    let target = Translation3::new(0.0, 0.0, -0.15) * from;
    let t = planner
        .plan_cartesian(&ik, &start, &target)
        .expect("approach");
    let end = cell
        .robot
        .link_pose(&cell.full_configuration(t.last_position()), cell.tool);
    assert!((end.translation.vector - target.translation.vector).norm() < 1e-6);
    assert!(end.rotation.angle_to(&target.rotation) < 1e-5);
    let (a, d) = (
        from.translation.vector,
        target.translation.vector - from.translation.vector,
    );
    for q in t.position_samples() {
        let x = cell
            .robot
            .link_pose(&cell.full_configuration(q), cell.tool)
            .translation
            .vector;
        let s = ((x - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
        let off = (x - (a + d * s)).norm();
        assert!(
            off <= planner.options().cartesian_tolerance + 1e-9,
            "tool {off} m off the line"
        );
    }
}

#[test]
fn approach_into_the_table_or_out_of_reach_is_rejected() {
    let cell = Cell::load(&crate::common::repo().join("sim/cell.toml")).unwrap();
    let mut planner = cell.planner();
    let ik = IkSolver::new(&cell.robot, cell.tool);
    let from = cell
        .robot
        .link_pose(&cell.full_configuration(&cell.home), cell.tool);
    let into_table = Translation3::new(0.0, 0.0, -0.40) * from;
    assert!(matches!(
        planner.plan_cartesian(&ik, &cell.home, &into_table),
        Err(PlanError::Collision { .. })
    ));
    let far: Isometry3<f64> = Translation3::new(1.5, 0.0, 0.0) * from;
    let e = planner.plan_cartesian(&ik, &cell.home, &far).unwrap_err();
    assert!(
        matches!(
            e,
            PlanError::Unreachable { .. } | PlanError::Discontinuous { .. }
        ),
        "{e}"
    );
}
