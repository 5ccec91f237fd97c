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

use super::im2col::f32_data;

/// `[C·f·f, B·H·W]` (a matrix product's output over a batch's columns, [`super::im2col`]:
/// row `(c·f + dy)·f + dx` holds channel `c` at sub-pixel `(dy, dx)` of image 0, then of
/// image 1, …) and a bias `[C]` → `[B, C, H·f, W·f]`:
/// `out[b, c, y·f + dy, x·f + dx] = act(in[(c·f + dy)·f + dx, (b·H + y)·W + x] + bias[c])`,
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
    /// The epilogue on `product` `[C·f·f, B·H·W]` with `bias` `[C]`.
    ///
    /// # Errors
    /// Shapes that do not fit the factor and grid, or data that is not f32.
    pub fn apply(&self, product: &Tensor, bias: &Tensor) -> candle_core::Result<Tensor> {
        product.contiguous()?.apply_op2(&bias.contiguous()?, *self)
    }

    /// `(batch, channels)` of a product of `dims`, checked against the grid.
    fn batch_channels(&self, dims: &[usize]) -> candle_core::Result<(usize, usize)> {
        let (ff, plane) = (self.factor * self.factor, self.height * self.width);
        match *dims {
            [rows, n] if ff > 0 && plane > 0 && rows % ff == 0 && n % plane == 0 => {
                Ok((n / plane, rows / ff))
            }
            _ => candle_core::bail!(
                "epilogue: {dims:?} is not [C·{ff}, B·{}·{}]",
                self.height,
                self.width
            ),
        }
    }

    /// For each output pixel of one image's channel plane, in output order, the offset it
    /// comes from in the product, from that image's part of the channel's first row; rows
    /// are `row_length` apart.
    fn sources(&self, row_length: usize) -> impl Iterator<Item = usize> + '_ {
        let (f, w) = (self.factor, self.width);
        (0..self.height * f).flat_map(move |oy| {
            (0..w * f).map(move |ox| {
                let (y, dy, x, dx) = (oy / f, oy % f, ox / f, ox % f);
                (dy * f + dx) * row_length + y * w + x
            })
        })
    }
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
        let (plane, out_plane) = (self.height * self.width, self.height * self.width * f * f);
        let row_length = batch * plane;
        let mut out = vec![0.0f32; batch * channels * out_plane];
        // One output plane (image, channel) per task.
        out.par_chunks_mut(out_plane)
            .enumerate()
            .for_each(|(bc, dst)| {
                let (b, c) = (bc / channels, bc % channels);
                let bias = bias[c];
                let first = c * f * f * row_length + b * plane;
                let act = |v: f32| if self.relu { v.max(0.0) } else { v };
                // f = 1 maps pixels to themselves: one contiguous run, the common case.
                if f == 1 {
                    for (d, s) in dst.iter_mut().zip(&input[first..first + plane]) {
                        *d = act(s + bias);
                    }
                } else {
                    for (d, i) in dst.iter_mut().zip(self.sources(row_length)) {
                        *d = act(input[first + i] + bias);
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
            .apply_op2_no_bwd(&res.contiguous()?, &EpilogueGrad(*self))?;
        debug_assert_eq!(grad_product.dims(), product.dims());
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
        let &[batch, channels, _, _] = l1.dims() else {
            candle_core::bail!(
                "epilogue gradient: expected [B, C, H, W], got {:?}",
                l1.dims()
            );
        };
        let f = e.factor;
        let (plane, out_plane) = (e.height * e.width, e.height * e.width * f * f);
        if grad.len() != out.len() || grad.len() != batch * channels * out_plane {
            candle_core::bail!("epilogue gradient: {:?} for {:?}", l1.dims(), l2.dims());
        }
        let row_length = batch * plane;
        let mut product = vec![0.0f32; grad.len()];
        // One channel's f·f rows per task: they are contiguous in the product.
        product
            .par_chunks_mut(f * f * row_length)
            .enumerate()
            .for_each(|(c, dst)| {
                let pass = |g: f32, o: f32| if !e.relu || o > 0.0 { g } else { 0.0 };
                for b in 0..batch {
                    let at = (b * channels + c) * out_plane;
                    let (g, o) = (&grad[at..][..out_plane], &out[at..][..out_plane]);
                    if f == 1 {
                        let dst = &mut dst[b * plane..][..plane];
                        for ((d, &g), &o) in dst.iter_mut().zip(g).zip(o) {
                            *d = pass(g, o);
                        }
                    } else {
                        for ((i, &g), &o) in e.sources(row_length).zip(g).zip(o) {
                            dst[b * plane + i] = pass(g, o);
                        }
                    }
                }
            });
        Ok((
            CpuStorage::F32(product),
            Shape::from((channels * f * f, row_length)),
        ))
    }
}

/// `[C·g, N]` → `[C]`: each channel's sum over its `g` rows.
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
        let &[rows, n] = layout.dims() else {
            candle_core::bail!("channel sum: expected [C·g, N], got {:?}", layout.dims());
        };
        let sums: Vec<f32> = data
            .par_chunks(self.group * n)
            .take(rows / self.group)
            // f64: a channel sums up to ~10⁶ values of mixed sign.
            .map(|block| block.iter().map(|&v| f64::from(v)).sum::<f64>() as f32)
            .collect();
        Ok((CpuStorage::F32(sums), Shape::from(rows / self.group)))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::Var;

    use super::super::test_tensors::{max_difference, random};
    use super::*;

    /// The same epilogue from candle's own operations.
    fn reference(product: &Tensor, bias: &Tensor, e: Epilogue) -> Tensor {
        let (rows, n) = product.dims2().unwrap();
        let (f, h, w) = (e.factor, e.height, e.width);
        let (b, c) = (n / (h * w), rows / (f * f));
        let y = product
            .reshape((c, f, f, b, h, w))
            .unwrap()
            .permute((3, 0, 4, 1, 5, 2))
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
            let product =
                Var::from_tensor(&random(&[4 * factor * factor, 2 * 15], 1, -1.0..1.0)).unwrap();
            let bias = Var::from_tensor(&random(&[4], 2, -1.0..1.0)).unwrap();
            let ours = e.apply(&product, &bias).unwrap();
            let theirs = reference(&product, &bias, e);
            assert_eq!(ours.dims(), theirs.dims());
            assert!(max_difference(&ours, &theirs) < 1e-6, "forward");
            let r = random(ours.dims(), 3, -1.0..1.0);
            let grads = |t: &Tensor| (t * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let (g_ours, g_theirs) = (grads(&ours), grads(&theirs));
            for v in [&product, &bias] {
                let a = g_ours.get(v).unwrap();
                let b = g_theirs.get(v).unwrap();
                assert!(
                    max_difference(a, b) < 1e-5,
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
            .apply(&random(&[6, 4], 0, -1.0..1.0), &random(&[1], 1, -1.0..1.0))
            .unwrap_err();
        assert!(err.to_string().contains("[C·4, B·2·2]"), "{err}");
        let err = e
            .apply(&random(&[8, 4], 0, -1.0..1.0), &random(&[3], 1, -1.0..1.0))
            .unwrap_err();
        assert!(err.to_string().contains("3 biases"), "{err}");
    }
}
