//! Inverse kinematics round trips and honest failure.

use crate::common::*;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use physcell::geometry::pose_error;
use physcell::robot::{IkOptions, IkSolver};

#[test]
fn ur5e_round_trip_recovers_99_percent_of_random_reachable_targets() {
    let (_, model) = load(&ur5e_path());
    let flange = model.link_id("flange").unwrap();
    let solver = IkSolver::new(&model, flange);
    let mut rng = rng(10);
    let seed = model.neutral_configuration();
    let (mut ok, n) = (0, 1000);
    for i in 0..n {
        let truth = random_configuration(&model, &mut rng);
        let target = model.link_pose(&truth, flange);
        let sol = solver.solve(
            &model,
            &target,
            &seed,
            &IkOptions::default().with_seed(i),
            |_| true,
        );
        let (pe, re) = pose_error(&model.link_pose(&sol.q, flange), &target);
        if sol.success {
            // A reported success is always a true one, within the README's tolerances.
            assert!(
                pe <= 1e-7 && re <= 1e-6,
                "success reported with error {pe:e} m / {re:e} rad"
            );
            ok += 1;
        }
    }
    assert!(ok * 100 >= n * 99, "only {ok}/{n} targets solved");
}

#[test]
fn redundant_arms_solve_too() {
    for file in [
        "kuka_iiwa14.urdf",
        "pybullet_panda.urdf",
        "pybullet_xarm6.urdf",
    ] {
        let (_, model) = load(&vendored().join("urdf").join(file));
        let tip = model.default_tip();
        let solver = IkSolver::new(&model, tip);
        let mut rng = rng(11);
        let mut ok = 0;
        for i in 0..100 {
            let truth = random_configuration(&model, &mut rng);
            let target = model.link_pose(&truth, tip);
            let sol = solver.solve(
                &model,
                &target,
                &model.neutral_configuration(),
                &IkOptions::default().with_seed(i),
                |_| true,
            );
            ok += sol.success as usize;
        }
        assert!(ok >= 97, "{file}: {ok}/100 solved");
    }
}

#[test]
fn unreachable_target_is_reported_as_failure() {
    let (_, model) = load(&ur5e_path());
    let flange = model.link_id("flange").unwrap();
    let solver = IkSolver::new(&model, flange);
    let far = Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.5), UnitQuaternion::identity());
    let sol = solver.solve(
        &model,
        &far,
        &model.neutral_configuration(),
        &IkOptions::default().with_restarts(5),
        |_| true,
    );
    assert!(!sol.success);
    assert!(
        sol.position_error > 0.5,
        "best error {} for a target 1 m out of reach",
        sol.position_error
    );
}

#[test]
fn acceptance_test_rejects_solutions_and_solutions_respect_limits() {
    let (_, model) = load(&ur5e_path());
    let flange = model.link_id("flange").unwrap();
    let solver = IkSolver::new(&model, flange);
    let mut rng = rng(12);
    let truth = random_configuration(&model, &mut rng);
    let target = model.link_pose(&truth, flange);
    let never = solver.solve(
        &model,
        &target,
        &model.neutral_configuration(),
        &IkOptions::default().with_restarts(3),
        |_| false,
    );
    assert!(
        !never.success,
        "a solution the caller rejects is not a success"
    );
    let sol = solver.solve(
        &model,
        &target,
        &model.neutral_configuration(),
        &IkOptions::default(),
        |_| true,
    );
    for (v, q) in model.variables.iter().zip(&sol.q) {
        assert!(
            *q >= v.lower && *q <= v.upper,
            "{} = {q} outside limits",
            v.name
        );
    }
}

#[test]
fn same_seed_same_answer() {
    let (_, model) = load(&ur5e_path());
    let flange = model.link_id("flange").unwrap();
    let solver = IkSolver::new(&model, flange);
    let mut rng = rng(13);
    let target = model.link_pose(&random_configuration(&model, &mut rng), flange);
    let a = solver.solve(
        &model,
        &target,
        &model.neutral_configuration(),
        &IkOptions::default().with_seed(5),
        |_| true,
    );
    let b = solver.solve(
        &model,
        &target,
        &model.neutral_configuration(),
        &IkOptions::default().with_seed(5),
        |_| true,
    );
    assert_eq!(a.q, b.q);
}
