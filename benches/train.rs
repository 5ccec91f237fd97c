//! The segmenter's training step (forward, backward, Adam) on a batch of 8 RGB-D inputs at
//! 128×96 with 13 outputs (12 objects + background), width 12, 5 scales — the shipped
//! model's configuration — with and without batch normalisation, and its candle forward
//! pass on one input.
//!
//! `cargo bench --bench train`.

use std::hint::black_box;
use std::time::Duration;

use candle_core::{Device, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use physcell::train::adam::Adam;
use physcell::train::network::{NetworkSpec, Segmenter};
use physcell::train::weighted_cross_entropy;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const OUTPUTS: usize = 13;

fn step(c: &mut Criterion) {
    let (w, h, b) = (128usize, 96usize, 8usize);
    let network = |batch_norm| {
        Segmenter::new(
            NetworkSpec {
                outputs: OUTPUTS,
                width: 12,
                scales: 5,
                depth: 1,
                batch_norm,
            },
            0,
        )
        .unwrap()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let x: Vec<f32> = (0..b * 4 * h * w)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let y: Vec<u32> = (0..b * h * w)
        .map(|_| rng.random_range(0..OUTPUTS as u32))
        .collect();
    let x = Tensor::from_vec(x, (b, 4, h, w), &Device::Cpu).unwrap();
    let y = Tensor::from_vec(y, (b, h, w), &Device::Cpu).unwrap();
    let weights = Tensor::ones(OUTPUTS, candle_core::DType::F32, &Device::Cpu).unwrap();
    let mut g = c.benchmark_group("segmenter");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    for (name, batch_norm) in [
        ("train_step_b8_128x96", false),
        ("train_step_b8_128x96_batch_norm", true),
    ] {
        let net = network(batch_norm);
        let parameters = net.parameters();
        let mut adam = Adam::new(1e-3);
        g.bench_function(name, |bench| {
            bench.iter(|| {
                let loss = weighted_cross_entropy(&net.forward(&x).unwrap(), &y, &weights).unwrap();
                let grads = loss.backward().unwrap();
                adam.step(&parameters, &grads).unwrap();
            })
        });
    }
    let net = network(false);
    let one = x.narrow(0, 0, 1).unwrap();
    g.bench_function("candle_forward_b1_128x96", |bench| {
        bench.iter(|| black_box(net.forward(&one).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, step);
criterion_main!(benches);
