//! Cell-foundation benchmarks: FK (ours and k's), IK, ruckig planning, collision checking.

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use physcell::cell::Cell;
use physcell::robot::{IkOptions, IkSolver, TrajectoryGenerator};
use rand::{RngExt, SeedableRng};

fn cell() -> Cell {
    Cell::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sim/cell.toml"
    )))
    .expect("sim cell")
}

fn random_arm_configurations(cell: &Cell, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            cell.limits
                .lower
                .iter()
                .zip(&cell.limits.upper)
                .map(|(lo, hi)| rng.random_range(*lo..=*hi))
                .collect()
        })
        .collect()
}

fn kinematics(c: &mut Criterion) {
    let cell = cell();
    let configs: Vec<Vec<f64>> = random_arm_configurations(&cell, 256, 1)
        .iter()
        .map(|q| cell.full_configuration(q))
        .collect();
    let mut i = 0;
    c.bench_function("fk_flange", |b| {
        b.iter(|| {
            i = (i + 1) % configs.len();
            black_box(cell.robot.link_pose(black_box(&configs[i]), cell.flange))
        })
    });
    let mut poses = vec![nalgebra::Isometry3::identity(); cell.robot.links.len()];
    c.bench_function("fk_all_links", |b| {
        b.iter(|| {
            i = (i + 1) % configs.len();
            cell.robot
                .link_poses_into(black_box(&configs[i]), &mut poses);
            black_box(&poses);
        })
    });
    // The same with the `k` crate, for comparison (it is the reference in the tests).
    let chain: k::Chain<f64> = k::Chain::from(&cell.urdf.robot);
    let flange = chain.find_link("flange").expect("k flange").clone();
    let names: Vec<String> = cell
        .robot
        .variables
        .iter()
        .map(|v| v.name.clone())
        .collect();
    let nodes: Vec<_> = names
        .iter()
        .map(|n| chain.find(n).expect("k joint").clone())
        .collect();
    c.bench_function("fk_flange_k_crate", |b| {
        b.iter(|| {
            i = (i + 1) % configs.len();
            for (node, q) in nodes.iter().zip(&configs[i]) {
                node.set_joint_position_unchecked(*q);
            }
            chain.update_transforms();
            black_box(flange.world_transform())
        })
    });

    let ik = IkSolver::new(&cell.robot, cell.flange);
    let targets: Vec<_> = configs
        .iter()
        .map(|q| cell.robot.link_pose(q, cell.flange))
        .collect();
    let seed = cell.full_configuration(&cell.home);
    let options = IkOptions::default();
    c.bench_function("ik_ur5e_from_home", |b| {
        b.iter(|| {
            i = (i + 1) % targets.len();
            black_box(ik.solve(&cell.robot, &targets[i], &seed, &options, |_| true))
        })
    });
}

fn motion(c: &mut Criterion) {
    let cell = cell();
    let configs = random_arm_configurations(&cell, 256, 2);
    let mut generator = TrajectoryGenerator::new(cell.limits.clone(), cell.control_dt());
    let mut i = 0;
    c.bench_function("ruckig_plan_6dof", |b| {
        b.iter(|| {
            i = (i + 1) % (configs.len() - 1);
            black_box(
                generator
                    .compute(&configs[i], &configs[i + 1])
                    .expect("plan"),
            )
        })
    });
    c.bench_function("ruckig_plan_and_sample_500hz", |b| {
        b.iter(|| {
            i = (i + 1) % (configs.len() - 1);
            black_box(
                generator
                    .point_to_point(&configs[i], &configs[i + 1])
                    .expect("plan"),
            )
        })
    });
}

fn collision(c: &mut Criterion) {
    let cell = cell();
    let mut checker = cell.collision_checker();
    let mut planner_checker = cell.collision_checker();
    // Collision-free configurations over the table (the common case: every pair is tested).
    let free: Vec<Vec<f64>> = random_arm_configurations(&cell, 4000, 3)
        .into_iter()
        .map(|q| cell.full_configuration(&q))
        .filter(|q| planner_checker.check(q).is_none())
        .take(256)
        .collect();
    let mut i = 0;
    c.bench_function("collision_check_free_config", |b| {
        b.iter(|| {
            i = (i + 1) % free.len();
            black_box(checker.check(black_box(&free[i])))
        })
    });
}

criterion_group!(benches, kinematics, motion, collision);
criterion_main!(benches);
