//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

use physcell::robot::{RobotModel, ValidatedUrdf, load_urdf};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `../shared/data`, the corpus of real robots and meshes from other projects.
pub fn shared_data() -> PathBuf {
    repo().join("../shared/data")
}

/// The six real URDFs of the test corpus.
pub fn urdf_corpus() -> Vec<PathBuf> {
    [
        "ur5e.urdf",
        "motoman_sia20d.urdf",
        "kuka_iiwa14.urdf",
        "pybullet_panda.urdf",
        "pybullet_kuka_iiwa.urdf",
        "pybullet_xarm6.urdf",
    ]
    .iter()
    .map(|f| shared_data().join("urdf").join(f))
    .collect()
}

/// Our UR5e.
pub fn ur5e_path() -> PathBuf {
    repo().join("robots/ur5e/ur5e.urdf")
}

pub fn load(path: &std::path::Path) -> (ValidatedUrdf, RobotModel) {
    let urdf = load_urdf(path).unwrap_or_else(|e| panic!("{e}"));
    let model = RobotModel::from_urdf(&urdf);
    (urdf, model)
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A random configuration inside the limits.
pub fn random_configuration(model: &RobotModel, rng: &mut ChaCha8Rng) -> Vec<f64> {
    model
        .variables
        .iter()
        .map(|v| {
            let (lo, hi) = v.sampling_range();
            rng.random_range(lo..=hi)
        })
        .collect()
}
