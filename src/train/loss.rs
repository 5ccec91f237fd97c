//! The training loss — class-weighted per-pixel cross-entropy — as one candle operation
//! with its own gradient.
//!
//! From candle's operations it was a log-softmax (a max, a subtraction, an exponential, a
//! sum, a logarithm), a gather, an index-select and a product, each a graph node over the
//! `[B, C, H, W]` logits, and the gather's backward pass a zero-filled logits-sized tensor
//! and a scatter. Here the forward pass reads the logits once and the backward pass writes
//! `(softmax − one-hot) · weight / total` once.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

use super::im2col::f32_data;

/// Per-pixel cross-entropy of `logits` `[B, C, H, W]` against `labels` `[B, H, W]` (u32),
/// each pixel weighted by its class's weight, normalised by the total weight. A label of
/// `C` or more (an ignored pixel) weighs 0; a batch of ignored pixels only has loss 0.
///
/// # Errors
/// Mismatched shapes, `weights` not `[C]`.
pub fn weighted_cross_entropy(
    logits: &Tensor,
    labels: &Tensor,
    weights: &Tensor,
) -> candle_core::Result<Tensor> {
    let (batch, classes, h, w) = logits.dims4()?;
    if labels.dims() != [batch, h, w] {
        candle_core::bail!(
            "cross-entropy: labels {:?} for logits {:?}",
            labels.dims(),
            logits.dims()
        );
    }
    let weights = weights.to_vec1::<f32>()?;
    if weights.len() != classes {
        candle_core::bail!(
            "cross-entropy: {} class weights for {classes} classes",
            weights.len()
        );
    }
    let labels = labels.flatten_all()?.to_vec1::<u32>()?;
    let weight_of = |l: u32| weights.get(l as usize).copied().unwrap_or(0.0);
    let total: f64 = labels.iter().map(|&l| f64::from(weight_of(l))).sum();
    // Each pixel's weight over the total, 0 for ignored pixels: what the loss and its
    // gradient multiply by.
    let share: Vec<f32> = labels
        .iter()
        .map(|&l| {
            if total > 0.0 {
                (f64::from(weight_of(l)) / total) as f32
            } else {
                0.0
            }
        })
        .collect();
    logits
        .contiguous()?
        .apply_op1(CrossEntropy { labels, share })
}

/// The loss's labels and weight shares per pixel, in `[B, H, W]` order.
struct CrossEntropy {
    labels: Vec<u32>,
    share: Vec<f32>,
}

impl CrossEntropy {
    /// For each pixel of image `b`: the class probabilities' maximum logit and the log of
    /// their normaliser, in the image's pixel order.
    fn visit(
        logits: &[f32],
        classes: usize,
        plane: usize,
        b: usize,
        mut each: impl FnMut(usize, f32, f32),
    ) {
        let image = &logits[b * classes * plane..][..classes * plane];
        for p in 0..plane {
            let at = |c: usize| image[c * plane + p];
            let max = (0..classes).map(at).fold(f32::NEG_INFINITY, f32::max);
            let sum: f32 = (0..classes).map(|c| (at(c) - max).exp()).sum();
            each(p, max, sum.ln());
        }
    }
}

impl CustomOp1 for CrossEntropy {
    fn name(&self) -> &'static str {
        "weighted-cross-entropy"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let logits = f32_data(s1, l1, "cross-entropy")?;
        let (batch, classes, h, w) = l1.shape().dims4()?;
        let plane = h * w;
        if self.labels.len() != batch * plane {
            candle_core::bail!(
                "cross-entropy: {} labels for {:?}",
                self.labels.len(),
                l1.dims()
            );
        }
        let loss: f64 = (0..batch)
            .into_par_iter()
            .map(|b| {
                let mut sum = 0.0f64;
                Self::visit(logits, classes, plane, b, |p, max, log_norm| {
                    let i = b * plane + p;
                    let share = self.share[i];
                    if share > 0.0 {
                        let z = logits[(b * classes + self.labels[i] as usize) * plane + p];
                        sum -= f64::from(share) * f64::from(z - max - log_norm);
                    }
                });
                sum
            })
            .sum();
        Ok((CpuStorage::F32(vec![loss as f32]), Shape::from(())))
    }

    fn bwd(
        &self,
        logits: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let g = grad_res.to_scalar::<f32>()?;
        let (batch, classes, h, w) = logits.dims4()?;
        let plane = h * w;
        let data = logits.flatten_all()?.to_vec1::<f32>()?;
        let mut grad = vec![0.0f32; data.len()];
        grad.par_chunks_mut(classes * plane)
            .enumerate()
            .for_each(|(b, dst)| {
                Self::visit(&data, classes, plane, b, |p, max, log_norm| {
                    let i = b * plane + p;
                    let share = g * self.share[i];
                    if share == 0.0 {
                        return;
                    }
                    let label = self.labels[i] as usize;
                    for c in 0..classes {
                        let z = data[(b * classes + c) * plane + p];
                        let probability = (z - max - log_norm).exp();
                        let target = if c == label { 1.0 } else { 0.0 };
                        dst[c * plane + p] = share * (probability - target);
                    }
                });
            });
        debug_assert_eq!(grad.len(), batch * classes * plane);
        Ok(Some(Tensor::from_vec(
            grad,
            logits.shape(),
            logits.device(),
        )?))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::super::test_tensors::max_difference;
    use super::*;

    /// The loss from candle's own operations (the trainer's first implementation).
    fn reference(logits: &Tensor, labels: &Tensor, weights: &Tensor) -> Tensor {
        let classes = logits.dim(1).unwrap();
        let log_p = candle_nn::ops::log_softmax(logits, 1).unwrap();
        let ignored = labels.ge(classes as u32).unwrap();
        let gather_at = ignored
            .where_cond(&labels.zeros_like().unwrap(), labels)
            .unwrap();
        let weight_at = ignored
            .where_cond(
                &Tensor::full(classes as u32, labels.shape(), labels.device()).unwrap(),
                labels,
            )
            .unwrap();
        let picked = log_p
            .gather(&gather_at.unsqueeze(1).unwrap(), 1)
            .unwrap()
            .squeeze(1)
            .unwrap();
        let padded = Tensor::cat(
            &[
                weights,
                &Tensor::zeros(1, weights.dtype(), weights.device()).unwrap(),
            ],
            0,
        )
        .unwrap();
        let w = padded
            .index_select(&weight_at.flatten_all().unwrap(), 0)
            .unwrap()
            .reshape(picked.shape())
            .unwrap();
        let total = w.sum_all().unwrap().to_scalar::<f32>().unwrap();
        ((picked * &w).unwrap().sum_all().unwrap() / f64::from(total))
            .unwrap()
            .neg()
            .unwrap()
    }

    #[test]
    fn matches_candles_operations_and_their_gradient() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (b, c, h, w) = (2, 5, 3, 4);
        let logits: Vec<f32> = (0..b * c * h * w)
            .map(|_| rng.random_range(-4.0..4.0))
            .collect();
        // Labels of every class and some ignored (≥ C).
        let labels: Vec<u32> = (0..b * h * w)
            .map(|_| rng.random_range(0..c as u32 + 2))
            .collect();
        let logits =
            Var::from_tensor(&Tensor::from_vec(logits, (b, c, h, w), &Device::Cpu).unwrap())
                .unwrap();
        let labels = Tensor::from_vec(labels, (b, h, w), &Device::Cpu).unwrap();
        let weights = Tensor::new(&[0.5f32, 1.0, 2.0, 0.7, 1.3], &Device::Cpu).unwrap();
        let ours = weighted_cross_entropy(&logits, &labels, &weights).unwrap();
        let theirs = reference(&logits, &labels, &weights);
        let (a, e) = (
            ours.to_scalar::<f32>().unwrap(),
            theirs.to_scalar::<f32>().unwrap(),
        );
        assert!((a - e).abs() < 1e-5, "{a} vs {e}");
        let (g_ours, g_theirs) = (ours.backward().unwrap(), theirs.backward().unwrap());
        let diff = max_difference(g_ours.get(&logits).unwrap(), g_theirs.get(&logits).unwrap());
        assert!(diff < 1e-6, "gradient differs by {diff}");
    }

    #[test]
    fn rejects_labels_or_weights_of_other_shapes() {
        let logits = Tensor::zeros((1, 3, 2, 2), candle_core::DType::F32, &Device::Cpu).unwrap();
        let labels = Tensor::zeros((1, 2, 3), candle_core::DType::U32, &Device::Cpu).unwrap();
        let weights = Tensor::ones(3, candle_core::DType::F32, &Device::Cpu).unwrap();
        let err = weighted_cross_entropy(&logits, &labels, &weights).unwrap_err();
        assert!(err.to_string().contains("labels [1, 2, 3]"), "{err}");
        let labels = Tensor::zeros((1, 2, 2), candle_core::DType::U32, &Device::Cpu).unwrap();
        let err = weighted_cross_entropy(&logits, &labels, &weights.narrow(0, 0, 2).unwrap())
            .unwrap_err();
        assert!(err.to_string().contains("2 class weights for 3"), "{err}");
    }
}
