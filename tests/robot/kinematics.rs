//! Forward kinematics against independent references: the UR5e's published DH parameters,
//! and the `k` crate on every robot of the corpus.

use std::f64::consts::FRAC_PI_2;

use crate::common::*;
use nalgebra::{Isometry3, Matrix4};
use physcell::geometry::matrix_row_major;

/// Standard DH: T_i = Rz(θ) Tz(d) Tx(a) Rx(α), written out by hand.
fn dh_transform(theta: f64, d: f64, a: f64, alpha: f64) -> Matrix4<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = alpha.sin_cos();
    Matrix4::new(
        ct,
        -st * ca,
        st * sa,
        a * ct, //
        st,
        ct * ca,
        -ct * sa,
        a * st, //
        0.0,
        sa,
        ca,
        d, //
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

fn ur5e_dh(q: &[f64]) -> Matrix4<f64> {
    const D: [f64; 6] = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996];
    const A: [f64; 6] = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0];
    const ALPHA: [f64; 6] = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
    (0..6).fold(Matrix4::identity(), |t, i| {
        t * dh_transform(q[i], D[i], A[i], ALPHA[i])
    })
}

#[test]
fn ur5e_flange_matches_published_dh_parameters() {
    let (_, model) = load(&ur5e_path());
    let flange = model.link_id("flange").unwrap();
    let arm = model.variables_to(flange);
    assert_eq!(arm.len(), 6);
    let mut rng = rng(1);
    for _ in 0..1000 {
        let q = random_configuration(&model, &mut rng);
        let arm_q: Vec<f64> = arm.iter().map(|&v| q[v]).collect();
        let ours = model.link_pose(&q, flange).to_homogeneous();
        let dh = ur5e_dh(&arm_q);
        let err = (ours - dh).abs().max();
        assert!(err < 1e-9, "q = {arm_q:?}: FK differs from DH by {err:e}");
    }
}

fn k_link_poses(
    chain: &k::Chain<f64>,
    model: &physcell::robot::RobotModel,
    q: &[f64],
) -> Vec<(String, [f64; 16])> {
    for (v, var) in model.variables.iter().enumerate() {
        let node = chain.find(&var.name).expect("k has the joint");
        node.set_joint_position(q[v]).expect("within limits");
    }
    chain.update_transforms();
    chain
        .iter()
        .filter_map(|node| {
            let link = node.link().as_ref()?.name.clone();
            let m = node.world_transform()?.to_homogeneous();
            let mut out = [0.0; 16];
            for r in 0..4 {
                for c in 0..4 {
                    out[r * 4 + c] = m[(r, c)];
                }
            }
            Some((link, out))
        })
        .collect()
}

#[test]
fn every_link_of_every_corpus_robot_matches_k() {
    let mut paths = urdf_corpus();
    paths.push(ur5e_path());
    let mut rng = rng(2);
    for path in paths {
        let (urdf, model) = load(&path);
        let chain: k::Chain<f64> = k::Chain::from(&urdf.robot);
        for _ in 0..100 {
            let q = random_configuration(&model, &mut rng);
            let ours = model.link_poses(&q);
            let theirs = k_link_poses(&chain, &model, &q);
            assert!(!theirs.is_empty());
            for (name, m) in theirs {
                let id = model.link_id(&name).unwrap();
                let mine = matrix_row_major(&ours[id.0 as usize]);
                let err = mine
                    .iter()
                    .zip(&m)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(
                    err < 1e-9,
                    "{}: link {name}: FK differs from k by {err:e}",
                    path.display()
                );
            }
        }
    }
}

#[test]
fn single_link_fk_equals_whole_tree_fk() {
    let (_, model) = load(&vendored().join("urdf/pybullet_panda.urdf"));
    let mut rng = rng(3);
    let q = random_configuration(&model, &mut rng);
    let all = model.link_poses(&q);
    for (i, link) in model.links.iter().enumerate() {
        let one: Isometry3<f64> = model.link_pose(&q, model.link_id(&link.name).unwrap());
        assert!((one.to_homogeneous() - all[i].to_homogeneous()).abs().max() < 1e-12);
    }
}

#[test]
fn mimic_finger_follows_its_master() {
    let (_, model) = load(&ur5e_path());
    let finger = model.variable_index("finger_joint").unwrap();
    let left = model.link_id("left_finger").unwrap();
    let right = model.link_id("right_finger").unwrap();
    let mut q = model.neutral_configuration();
    q[finger] = 0.03;
    let gap = |q: &[f64]| {
        (model.link_pose(q, left).translation.vector - model.link_pose(q, right).translation.vector)
            .norm()
    };
    let closed = gap(&model.neutral_configuration());
    assert!(
        (gap(&q) - closed - 0.06).abs() < 1e-12,
        "both fingers move 3 cm apart"
    );
}
