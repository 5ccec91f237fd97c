//! What follows a convolution's matrix product — the pixel shuffle of a transposed
//! convolution, the bias and the ReLU — as one candle operation with its own gradient.
//!
//! Built from candle's `reshape`, `permute`, `broadcast_add` and `relu`, each of those is a
//! node of the graph, and candle's backward pass gives every node an activation-sized
//! zero-filled gradient and an addition; the bias's gradient is a `sum_keepdim` over the
//! batch and pixel axes, which candle runs on one thread with per-element indexing. Those
//! were over a third of a training step (BENCHMARKS.md). Here the forward pass reads and
//! writes each activation once, and the backward pass masks the gradient in one pass and
//! sums the bias's gradient in another.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Shape, Tensor};
use rayon::prelude::*;

/// `[B, C·f·f, H·W]` (a matrix product's output, row `(c·f + dy)·f + dx` holding channel `c`
/// at sub-pixel `(dy, dx)`) and a bias `[C]` → `[B, C, H·f, W·f]`:
/// `out[b, c, y·f + dy, x·f + dx] = act(in[b, (c·f + dy)·f + dx, y·W + x] + bias[c])`,
/// with `act` the ReLU or the identity. `f` = 1 for a convolution, the kernel side for a
/// transposed convolution whose stride equals its kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Epilogue {
    /// Sub-pixel factor `f`.
    pub factor: usize,
    /// Height `H` of the input grid.
    pub height: usize,
    /// Width `W` of the input grid.
    pub width: usize,
    /// Whether a ReLU follows the bias.
    pub relu: bool,
}

impl Epilogue {
    /// The epilogue on `product` `[B, C·f·f, H·W]` with `bias` `[C]`.
    ///
    /// # Errors
    /// Shapes that do not fit the factor and grid, or data that is not f32.
    pub fn apply(&self, product: &Tensor, bias: &Tensor) -> candle_core::Result<Tensor> {
        product.contiguous()?.apply_op2(&bias.contiguous()?, *self)
    }

    /// `(batch, channels)` of a product of `dims`, checked against the grid.
    fn batch_channels(&self, dims: &[usize]) -> candle_core::Result<(usize, usize)> {
        let ff = self.factor * self.factor;
        match *dims {
            [b, rows, n] if ff > 0 && rows % ff == 0 && n == self.height * self.width => {
                Ok((b, rows / ff))
            }
            _ => candle_core::bail!(
                "epilogue: {dims:?} is not [B, C·{ff}, {}·{}]",
                self.height,
                self.width
            ),
        }
    }

    /// For each output pixel of one channel plane, in output order, the index it comes from
    /// in that channel's `f·f` input rows (laid out one after the other).
    fn sources(&self) -> impl Iterator<Item = usize> + '_ {
        let (f, h, w) = (self.factor, self.height, self.width);
        (0..h * f).flat_map(move |oy| {
            (0..w * f).map(move |ox| {
                let (y, dy, x, dx) = (oy / f, oy % f, ox / f, ox % f);
                (dy * f + dx) * h * w + y * w + x
            })
        })
    }
}

/// Contiguous f32 data of a storage, or an error naming `op`.
fn f32_data<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
    op: &str,
) -> candle_core::Result<&'a [f32]> {
    let (CpuStorage::F32(data), Some((start, end))) = (storage, layout.contiguous_offsets()) else {
        candle_core::bail!("{op}: expected contiguous f32");
    };
    Ok(&data[start..end])
}

impl CustomOp2 for Epilogue {
    fn name(&self) -> &'static str {
        "conv-epilogue"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let input = f32_data(s1, l1, "epilogue")?;
        let bias = f32_data(s2, l2, "epilogue bias")?;
        let (batch, channels) = self.batch_channels(l1.dims())?;
        if bias.len() != channels {
            candle_core::bail!("epilogue: {} biases for {channels} channels", bias.len());
        }
        let f = self.factor;
        let plane = self.height * self.width * f * f;
        let mut out = vec![0.0f32; batch * channels * plane];
        out.par_chunks_mut(plane)
            .enumerate()
            .for_each(|(bc, dst)| {
                let b = bias[bc % channels];
                let src = &input[bc * plane..][..plane];
                let act = |v: f32| if self.relu { v.max(0.0) } else { v };
                if f == 1 {
                    for (d, s) in dst.iter_mut().zip(src) {
                        *d = act(s + b);
                    }
                } else {
                    for (d, i) in dst.iter_mut().zip(self.sources()) {
                        *d = act(src[i] + b);
                    }
                }
            });
        let shape = Shape::from((
            batch,
            channels,
            self.height * self.factor,
            self.width * self.factor,
        ));
        Ok((CpuStorage::F32(out), shape))
    }

    fn bwd(
        &self,
        product: &Tensor,
        _bias: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let grad_product = grad_res
            .contiguous()?
            .apply_op2_no_bwd(&res.contiguous()?, &EpilogueGrad(*self))?
            .reshape(product.shape())?;
        let grad_bias = grad_product.apply_op1_no_bwd(&ChannelSum {
            group: self.factor * self.factor,
        })?;
        Ok((Some(grad_product), Some(grad_bias)))
    }
}

/// The gradient of an [`Epilogue`]'s input: the output's gradient where the output is
/// positive (everywhere without a ReLU), moved back to the input's layout.
struct EpilogueGrad(Epilogue);

impl CustomOp2 for EpilogueGrad {
    fn name(&self) -> &'static str {
        "conv-epilogue-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let e = self.0;
        let grad = f32_data(s1, l1, "epilogue gradient")?;
        let out = f32_data(s2, l2, "epilogue output")?;
        let f = e.factor;
        let plane = e.height * e.width * f * f;
        if grad.len() != out.len() || grad.len() % plane != 0 {
            candle_core::bail!("epilogue gradient: {:?} for {:?}", l1.dims(), l2.dims());
        }
        let planes = grad.len() / plane;
        let mut input = vec![0.0f32; grad.len()];
        input
            .par_chunks_mut(plane)
            .enumerate()
            .for_each(|(bc, dst)| {
                let (g, o) = (&grad[bc * plane..][..plane], &out[bc * plane..][..plane]);
                let pass = |g: f32, o: f32| if !e.relu || o > 0.0 { g } else { 0.0 };
                if f == 1 {
                    for ((d, &g), &o) in dst.iter_mut().zip(g).zip(o) {
                        *d = pass(g, o);
                    }
                } else {
                    for ((i, &g), &o) in e.sources().zip(g).zip(o) {
                        dst[i] = pass(g, o);
                    }
                }
            });
        Ok((
            CpuStorage::F32(input),
            Shape::from((planes, f * f, e.height * e.width)),
        ))
    }
}

/// `[B, C·g, N]` → `[C]`: each channel's sum over the batch, its `g` rows and the pixels.
struct ChannelSum {
    group: usize,
}

impl CustomOp1 for ChannelSum {
    fn name(&self) -> &'static str {
        "channel-sum"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let data = f32_data(storage, layout, "channel sum")?;
        let &[batch, rows, n] = layout.dims() else {
            candle_core::bail!("channel sum: expected [B, C·g, N], got {:?}", layout.dims());
        };
        let channels = rows / self.group;
        let block = self.group * n;
        let sums: Vec<f32> = (0..channels)
            .into_par_iter()
            .map(|c| {
                (0..batch)
                    .map(|b| {
                        let start = (b * channels + c) * block;
                        // f64: a plane holds up to ~10⁵ values of mixed sign.
                        data[start..start + block]
                            .iter()
                            .map(|&v| f64::from(v))
                            .sum::<f64>()
                    })
                    .sum::<f64>() as f32
            })
            .collect();
        Ok((CpuStorage::F32(sums), Shape::from(channels)))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn random(dims: &[usize], seed: u64) -> Tensor {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = dims.iter().product();
        let values: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        Tensor::from_vec(values, dims, &Device::Cpu).unwrap()
    }

    /// The same epilogue from candle's own operations.
    fn reference(product: &Tensor, bias: &Tensor, e: Epilogue) -> Tensor {
        let (b, rows, _) = product.dims3().unwrap();
        let (f, h, w) = (e.factor, e.height, e.width);
        let c = rows / (f * f);
        let y = product
            .reshape((b, c, f, f, h, w))
            .unwrap()
            .permute((0, 1, 4, 2, 5, 3))
            .unwrap()
            .contiguous()
            .unwrap()
            .reshape((b, c, h * f, w * f))
            .unwrap()
            .broadcast_add(&bias.reshape((1, c, 1, 1)).unwrap())
            .unwrap();
        if e.relu { y.relu().unwrap() } else { y }
    }

    #[test]
    fn matches_candles_operations_and_their_gradients() {
        for (factor, relu) in [(1, true), (1, false), (2, true), (2, false)] {
            let e = Epilogue {
                factor,
                height: 5,
                width: 3,
                relu,
            };
            let product = Var::from_tensor(&random(&[2, 4 * factor * factor, 15], 1)).unwrap();
            let bias = Var::from_tensor(&random(&[4], 2)).unwrap();
            let ours = e.apply(&product, &bias).unwrap();
            let theirs = reference(&product, &bias, e);
            assert_eq!(ours.dims(), theirs.dims());
            let diff = (&ours - &theirs).unwrap().abs().unwrap().max_all().unwrap();
            assert!(diff.to_scalar::<f32>().unwrap() < 1e-6, "forward");
            let r = random(ours.dims(), 3);
            let grads = |t: &Tensor| (t * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let (g_ours, g_theirs) = (grads(&ours), grads(&theirs));
            for v in [&product, &bias] {
                let a = g_ours.get(v).unwrap();
                let b = g_theirs.get(v).unwrap();
                let diff = (a - b).unwrap().abs().unwrap().max_all().unwrap();
                assert!(
                    diff.to_scalar::<f32>().unwrap() < 1e-5,
                    "gradient, factor {factor}, relu {relu}"
                );
            }
        }
    }

    #[test]
    fn rejects_shapes_that_do_not_fit_the_grid() {
        let e = Epilogue {
            factor: 2,
            height: 2,
            width: 2,
            relu: true,
        };
        let err = e
            .apply(&random(&[1, 6, 4], 0), &random(&[1], 1))
            .unwrap_err();
        assert!(err.to_string().contains("[B, C·4, 2·2]"), "{err}");
        let err = e
            .apply(&random(&[1, 8, 4], 0), &random(&[3], 1))
            .unwrap_err();
        assert!(err.to_string().contains("3 biases"), "{err}");
    }
}
