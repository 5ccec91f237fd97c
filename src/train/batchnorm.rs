//! Batch normalisation of a convolution's output, then a ReLU, as one candle operation with
//! its own gradient.
//!
//! Without normalisation a plain network of this depth fits slowly: the shipped model's loss
//! was still falling after 17 epochs and it scored 65 % on its own training images
//! (EXPERIMENTS.md). Normalising each channel over the batch keeps every layer's input at
//! one scale while the weights move. Built from candle's reductions and broadcasts, each
//! would be a graph node with an activation-sized gradient, and candle runs channel
//! reductions on one thread ([`super::epilogue`] has the measurements); here the forward
//! pass reads the input twice (statistics, then output) and the backward pass three times.
//!
//! Training normalises with the batch's own statistics. The exported network has none of
//! this: after training, statistics gathered over training batches
//! ([`ChannelMoments`]) are folded into each convolution's weights and bias
//! ([`super::network::Segmenter::folded`]), so inference stays plain Conv + Relu.

use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Storage, Tensor};
use rayon::prelude::*;

use super::im2col::f32_data;

/// Added to the variance before its square root, as in ONNX BatchNormalization's default.
pub const EPSILON: f64 = 1e-5;

/// `x` `[B, C, H, W]`, `gamma` `[C]`, `beta` `[C]` →
/// `act(gamma[c] · (x − mean[c]) / sqrt(var[c] + ε) + beta[c])`, the mean and (biased)
/// variance taken over the batch and the pixels of channel `c`; `act` the ReLU or the
/// identity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchNorm {
    /// Whether a ReLU follows.
    pub relu: bool,
}

impl BatchNorm {
    /// The normalisation of `x` with scale `gamma` and shift `beta`.
    ///
    /// # Errors
    /// `x` not `[B, C, H, W]`, `gamma` or `beta` not `[C]`, data that is not f32.
    pub fn apply(&self, x: &Tensor, gamma: &Tensor, beta: &Tensor) -> candle_core::Result<Tensor> {
        x.contiguous()?
            .apply_op3(&gamma.contiguous()?, &beta.contiguous()?, *self)
    }
}

/// `(batch, channels, plane)` of `[B, C, H, W]` dims, checked against per-channel
/// parameters of `parameters` values.
fn layout_of(dims: &[usize], parameters: usize) -> candle_core::Result<(usize, usize, usize)> {
    let &[batch, channels, h, w] = dims else {
        candle_core::bail!("batch norm: expected [B, C, H, W], got {dims:?}");
    };
    if parameters != channels {
        candle_core::bail!("batch norm: {parameters} scales or shifts for {channels} channels");
    }
    Ok((batch, channels, h * w))
}

/// Each channel's mean and 1 / sqrt(variance + ε) over `[B, C, plane]` data.
fn normalisers(data: &[f32], batch: usize, channels: usize, plane: usize) -> Vec<(f32, f32)> {
    (0..channels)
        .into_par_iter()
        .map(|c| {
            let planes = || (0..batch).map(move |b| &data[(b * channels + c) * plane..][..plane]);
            let n = (batch * plane) as f64;
            // Two passes in f64: a channel holds up to ~10⁶ values.
            let mean = planes().flatten().map(|&v| f64::from(v)).sum::<f64>() / n;
            let var = planes()
                .flatten()
                .map(|&v| (f64::from(v) - mean).powi(2))
                .sum::<f64>()
                / n;
            (mean as f32, (1.0 / (var + EPSILON).sqrt()) as f32)
        })
        .collect()
}

impl CustomOp3 for BatchNorm {
    fn name(&self) -> &'static str {
        "batch-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_data(s1, l1, "batch norm")?;
        let gamma = f32_data(s2, l2, "batch norm scale")?;
        let beta = f32_data(s3, l3, "batch norm shift")?;
        let (batch, channels, plane) = layout_of(l1.dims(), gamma.len())?;
        layout_of(l1.dims(), beta.len())?;
        let stats = normalisers(x, batch, channels, plane);
        let mut out = vec![0.0f32; x.len()];
        out.par_chunks_mut(plane)
            .zip(x.par_chunks(plane))
            .enumerate()
            .for_each(|(bc, (dst, src))| {
                let c = bc % channels;
                let (mean, inv_std) = stats[c];
                let scale = gamma[c] * inv_std;
                let shift = beta[c] - mean * scale;
                for (d, &s) in dst.iter_mut().zip(src) {
                    let v = s * scale + shift;
                    *d = if self.relu { v.max(0.0) } else { v };
                }
            });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        beta: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (x, gamma, beta, grad) = (
            x.contiguous()?,
            gamma.contiguous()?,
            beta.contiguous()?,
            grad_res.contiguous()?,
        );
        let (xs, xl) = x.storage_and_layout();
        let (gs, gl) = gamma.storage_and_layout();
        let (bs, bl) = beta.storage_and_layout();
        let (ds, dl) = grad.storage_and_layout();
        let (Storage::Cpu(xs), Storage::Cpu(gs), Storage::Cpu(bs), Storage::Cpu(ds)) =
            (&*xs, &*gs, &*bs, &*ds)
        else {
            candle_core::bail!("batch norm gradient: CPU tensors only");
        };
        let data = f32_data(xs, xl, "batch norm gradient")?;
        let gamma_v = f32_data(gs, gl, "batch norm gradient")?;
        let beta_v = f32_data(bs, bl, "batch norm gradient")?;
        let dy = f32_data(ds, dl, "batch norm gradient")?;
        let (batch, channels, plane) = layout_of(xl.dims(), gamma_v.len())?;
        if dy.len() != data.len() {
            candle_core::bail!("batch norm gradient: {:?} for {:?}", dl.dims(), xl.dims());
        }
        let stats = normalisers(data, batch, channels, plane);
        // The gradient reaching the normalised value: the ReLU passes it where its input
        // was positive.
        let pass = |c: usize, x: f32, g: f32| {
            let (mean, inv_std) = stats[c];
            let normalised = (x - mean) * inv_std;
            let open = !self.relu || gamma_v[c] * normalised + beta_v[c] > 0.0;
            (normalised, if open { g } else { 0.0 })
        };
        // Per channel: Σ g (the shift's gradient) and Σ g · x̂ (the scale's).
        let sums: Vec<(f64, f64)> = (0..channels)
            .into_par_iter()
            .map(|c| {
                let (mut sum, mut sum_x) = (0.0f64, 0.0f64);
                for b in 0..batch {
                    let at = (b * channels + c) * plane;
                    for (&x, &g) in data[at..][..plane].iter().zip(&dy[at..][..plane]) {
                        let (normalised, g) = pass(c, x, g);
                        sum += f64::from(g);
                        sum_x += f64::from(g * normalised);
                    }
                }
                (sum, sum_x)
            })
            .collect();
        let n = (batch * plane) as f64;
        let mut dx = vec![0.0f32; data.len()];
        dx.par_chunks_mut(plane).enumerate().for_each(|(bc, dst)| {
            let c = bc % channels;
            let at = bc * plane;
            let factor = gamma_v[c] * stats[c].1;
            let (mean_g, mean_gx) = ((sums[c].0 / n) as f32, (sums[c].1 / n) as f32);
            for ((d, &x), &g) in dst
                .iter_mut()
                .zip(&data[at..][..plane])
                .zip(&dy[at..][..plane])
            {
                let (normalised, g) = pass(c, x, g);
                *d = factor * (g - mean_g - normalised * mean_gx);
            }
        });
        let device = x.device();
        let d_gamma: Vec<f32> = sums.iter().map(|s| s.1 as f32).collect();
        let d_beta: Vec<f32> = sums.iter().map(|s| s.0 as f32).collect();
        Ok((
            Some(Tensor::from_vec(dx, xl.shape(), device)?),
            Some(Tensor::from_vec(d_gamma, channels, device)?),
            Some(Tensor::from_vec(d_beta, channels, device)?),
        ))
    }
}

/// A layer's output statistics gathered over calibration batches, per channel: what the
/// exported network normalises with in place of each batch's own.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ChannelMoments {
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    count: usize,
}

impl ChannelMoments {
    /// Adds the values of `x` `[B, C, H, W]`.
    ///
    /// # Errors
    /// `x` not `[B, C, H, W]` f32, or of other channels than added before.
    pub fn add(&mut self, x: &Tensor) -> candle_core::Result<()> {
        let (batch, channels, h, w) = x.dims4()?;
        let plane = h * w;
        if self.count == 0 {
            *self = Self {
                sum: vec![0.0; channels],
                sum_sq: vec![0.0; channels],
                count: 0,
            };
        } else if self.sum.len() != channels {
            candle_core::bail!(
                "batch norm statistics: {channels} channels after {}",
                self.sum.len()
            );
        }
        let data = x.flatten_all()?.to_vec1::<f32>()?;
        for (bc, chunk) in data.chunks(plane).enumerate() {
            let c = bc % channels;
            for &v in chunk {
                self.sum[c] += f64::from(v);
                self.sum_sq[c] += f64::from(v) * f64::from(v);
            }
        }
        self.count += batch * plane;
        Ok(())
    }

    /// Each channel's `(mean, variance)` (biased) over everything added.
    pub fn mean_variance(&self) -> Vec<(f64, f64)> {
        let n = self.count.max(1) as f64;
        self.sum
            .iter()
            .zip(&self.sum_sq)
            .map(|(&s, &q)| {
                let mean = s / n;
                (mean, (q / n - mean * mean).max(0.0))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use candle_core::Var;

    use super::super::test_tensors::{max_difference, random};
    use super::*;

    /// The same normalisation from candle's own operations.
    fn reference(x: &Tensor, gamma: &Tensor, beta: &Tensor, relu: bool) -> Tensor {
        let c = gamma.dims()[0];
        let channel_mean = |t: &Tensor| {
            t.mean_keepdim(3)
                .unwrap()
                .mean_keepdim(2)
                .unwrap()
                .mean_keepdim(0)
                .unwrap()
        };
        let centred = x.broadcast_sub(&channel_mean(x)).unwrap();
        let var = channel_mean(&centred.sqr().unwrap());
        let y = centred
            .broadcast_div(&(var + EPSILON).unwrap().sqrt().unwrap())
            .unwrap()
            .broadcast_mul(&gamma.reshape((1, c, 1, 1)).unwrap())
            .unwrap()
            .broadcast_add(&beta.reshape((1, c, 1, 1)).unwrap())
            .unwrap();
        if relu { y.relu().unwrap() } else { y }
    }

    #[test]
    fn matches_candles_operations_and_their_gradients() {
        for relu in [true, false] {
            // Off-centre, unit-less inputs: the normalisation must remove both.
            let x = Var::from_tensor(&random(&[3, 4, 5, 6], 1, -2.0..7.0)).unwrap();
            let gamma = Var::from_tensor(&random(&[4], 2, 0.5..2.0)).unwrap();
            let beta = Var::from_tensor(&random(&[4], 3, -0.5..0.5)).unwrap();
            let op = BatchNorm { relu };
            let ours = op.apply(&x, &gamma, &beta).unwrap();
            let theirs = reference(&x, &gamma, &beta, relu);
            assert!(
                max_difference(&ours, &theirs) < 1e-5,
                "forward, relu {relu}"
            );
            let r = random(ours.dims(), 4, -1.0..1.0);
            let grads = |t: &Tensor| (t * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let (g_ours, g_theirs) = (grads(&ours), grads(&theirs));
            for (v, what) in [(&x, "input"), (&gamma, "scale"), (&beta, "shift")] {
                let (a, b) = (g_ours.get(v).unwrap(), g_theirs.get(v).unwrap());
                assert!(max_difference(a, b) < 1e-4, "{what} gradient, relu {relu}");
            }
        }
    }

    #[test]
    fn moments_over_batches_are_those_of_all_their_values() {
        let (a, b) = (
            random(&[2, 3, 4, 4], 5, -1.0..3.0),
            random(&[1, 3, 4, 4], 6, 0.0..9.0),
        );
        let mut moments = ChannelMoments::default();
        moments.add(&a).unwrap();
        moments.add(&b).unwrap();
        let all = Tensor::cat(&[&a, &b], 0).unwrap();
        let expected = normalisers(&all.flatten_all().unwrap().to_vec1().unwrap(), 3, 3, 16);
        for ((mean, var), (m, s)) in moments.mean_variance().into_iter().zip(expected) {
            assert!((mean - f64::from(m)).abs() < 1e-5);
            assert!((1.0 / (var + EPSILON).sqrt() - f64::from(s)).abs() < 1e-4);
        }
        let err = moments
            .add(&random(&[1, 2, 4, 4], 7, 0.0..1.0))
            .unwrap_err();
        assert!(err.to_string().contains("2 channels after 3"), "{err}");
    }

    #[test]
    fn rejects_parameters_of_other_channels() {
        let x = random(&[1, 3, 2, 2], 0, 0.0..1.0);
        let err = BatchNorm { relu: true }
            .apply(&x, &random(&[2], 1, 0.0..1.0), &random(&[3], 2, 0.0..1.0))
            .unwrap_err();
        assert!(
            err.to_string()
                .contains("2 scales or shifts for 3 channels"),
            "{err}"
        );
    }
}
