//! Tensors for the unit tests of the trainer's operations: seeded random values, and the
//! largest difference between two results.

use std::ops::Range;

use candle_core::{Device, Tensor};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A tensor of `dims` with values drawn uniformly from `range` by `seed`.
pub fn random(dims: &[usize], seed: u64, range: Range<f32>) -> Tensor {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = dims.iter().product();
    let values: Vec<f32> = (0..n).map(|_| rng.random_range(range.clone())).collect();
    Tensor::from_vec(values, dims, &Device::Cpu).unwrap()
}

/// The largest absolute element-wise difference of `a` and `b`.
pub fn max_difference(a: &Tensor, b: &Tensor) -> f32 {
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap()
}
