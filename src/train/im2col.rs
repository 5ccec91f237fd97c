//! Unfolding of a convolution's input into columns (im2col) as one candle operation with its
//! own gradient (col2im), so that a convolution is one matrix product.
//!
//! Built from candle's `narrow`, `pad` and `cat`, the same unfolding costs, in the backward
//! pass, a zero-filled input-sized tensor and an addition for each of the k² kernel taps:
//! those and the page faults of their allocations were about half of a training step
//! (BENCHMARKS.md). Here the forward pass writes every column once and the backward pass
//! accumulates every column once.

use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

/// `[B, C, H, W]` → `[k·k·C, B·OH·OW]`: row `(ky·k + kx)·C + c` holds input channel `c` at
/// the kernel tap `(ky, kx)` of every output pixel of image 0, then of image 1, …, zero
/// where the tap falls in the padding. With the whole batch in one matrix a convolution is
/// one plain matrix product, whose weight gradient needs no sum over the batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Im2Col {
    /// Kernel side.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on each side.
    pub padding: usize,
}

/// Input and output sizes of one unfolding.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    batch: usize,
    channels: usize,
    height: usize,
    width: usize,
    out_height: usize,
    out_width: usize,
}

impl Im2Col {
    /// The 1×1 unfolding: the batch's pixels as the columns of a `[C, B·H·W]` matrix.
    pub fn pixels() -> Self {
        Im2Col {
            kernel: 1,
            stride: 1,
            padding: 0,
        }
    }

    /// The columns of `x` (`[B, C, H, W]`, any layout).
    ///
    /// # Errors
    /// An input that is not four-dimensional f32 or smaller than the kernel.
    pub fn columns(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.contiguous()?.apply_op1(*self)
    }

    fn geometry(&self, dims: &[usize]) -> candle_core::Result<Geometry> {
        let &[batch, channels, height, width] = dims else {
            candle_core::bail!("im2col: expected [B, C, H, W], got {dims:?}");
        };
        let (k, s, p) = (self.kernel, self.stride, self.padding);
        if height + 2 * p < k || width + 2 * p < k || s == 0 {
            candle_core::bail!("im2col: {height}×{width} input, kernel {k}, padding {p}");
        }
        Ok(Geometry {
            batch,
            channels,
            height,
            width,
            out_height: (height + 2 * p - k) / s + 1,
            out_width: (width + 2 * p - k) / s + 1,
        })
    }

    /// The input position that output position `out` reads at tap `tap` along an axis of
    /// `size`, or `None` in the padding.
    fn source(&self, out: usize, tap: usize, size: usize) -> Option<usize> {
        (out * self.stride + tap)
            .checked_sub(self.padding)
            .filter(|&i| i < size)
    }

    /// The output positions `[first, end)` along an axis of `outputs` whose tap `tap` falls
    /// inside the input (of `size`), and the input position of `first`: the span a row
    /// copies without per-pixel checks.
    fn valid_span(&self, tap: usize, outputs: usize, size: usize) -> (usize, usize, usize) {
        let first = (0..outputs).find(|&o| self.source(o, tap, size).is_some());
        let Some(first) = first else {
            return (0, 0, 0);
        };
        let end = (first..outputs)
            .rfind(|&o| self.source(o, tap, size).is_some())
            .map_or(first, |last| last + 1);
        let start = first * self.stride + tap - self.padding;
        (first, end, start)
    }
}

/// Contiguous f32 data of a storage, or an error naming `op` (shared by the trainer's
/// custom operations).
pub(super) fn f32_data<'a>(
    storage: &'a CpuStorage,
    layout: &Layout,
    op: &str,
) -> candle_core::Result<&'a [f32]> {
    let (CpuStorage::F32(data), Some((start, end))) = (storage, layout.contiguous_offsets()) else {
        candle_core::bail!("{op}: expected contiguous f32");
    };
    Ok(&data[start..end])
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let input = f32_data(storage, layout, "im2col")?;
        let g = self.geometry(layout.dims())?;
        let k = self.kernel;
        let (plane, out_plane) = (g.height * g.width, g.out_height * g.out_width);
        let mut out = vec![0.0f32; g.batch * k * k * g.channels * out_plane];
        // One output row (tap, channel) of one image per task.
        out.par_chunks_mut(out_plane)
            .enumerate()
            .for_each(|(segment, dst)| {
                let (r, b) = (segment / g.batch, segment % g.batch);
                let (tap, c) = (r / g.channels, r % g.channels);
                let (ky, kx) = (tap / k, tap % k);
                let src = &input[(b * g.channels + c) * plane..][..plane];
                let (x0, x1, ix0) = self.valid_span(kx, g.out_width, g.width);
                for oy in 0..g.out_height {
                    let Some(iy) = self.source(oy, ky, g.height) else {
                        continue;
                    };
                    let dst_row = &mut dst[oy * g.out_width + x0..][..x1 - x0];
                    let src_row = &src[iy * g.width + ix0..];
                    if self.stride == 1 {
                        dst_row.copy_from_slice(&src_row[..x1 - x0]);
                    } else {
                        for (d, s) in dst_row.iter_mut().zip(src_row.iter().step_by(self.stride)) {
                            *d = *s;
                        }
                    }
                }
            });
        let shape = Shape::from((k * k * g.channels, g.batch * out_plane));
        Ok((CpuStorage::F32(out), shape))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let col2im = Col2Im {
            unfold: *self,
            input_dims: arg.dims4()?,
        };
        Ok(Some(grad_res.contiguous()?.apply_op1_no_bwd(&col2im)?))
    }
}

/// The adjoint of [`Im2Col`]: columns summed back onto the input positions they came from.
struct Col2Im {
    unfold: Im2Col,
    input_dims: (usize, usize, usize, usize),
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im"
    }

    fn cpu_fwd(
        &self,
        storage: &CpuStorage,
        layout: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let columns = f32_data(storage, layout, "col2im")?;
        let (b, c, h, w) = self.input_dims;
        let g = self.unfold.geometry(&[b, c, h, w])?;
        let k = self.unfold.kernel;
        let (plane, out_plane) = (h * w, g.out_height * g.out_width);
        if columns.len() != b * k * k * c * out_plane {
            candle_core::bail!("col2im: {} values for {:?}", columns.len(), layout.dims());
        }
        let mut grad = vec![0.0f32; b * c * plane];
        // One input channel of one image per task: its k² column rows add into it.
        grad.par_chunks_mut(plane)
            .enumerate()
            .for_each(|(bc, dst)| {
                let (bi, ci) = (bc / c, bc % c);
                for tap in 0..k * k {
                    let (ky, kx) = (tap / k, tap % k);
                    let row = tap * c + ci;
                    let src = &columns[(row * b + bi) * out_plane..][..out_plane];
                    let (x0, x1, ix0) = self.unfold.valid_span(kx, g.out_width, w);
                    let stride = self.unfold.stride;
                    for oy in 0..g.out_height {
                        let Some(iy) = self.unfold.source(oy, ky, h) else {
                            continue;
                        };
                        let src_row = &src[oy * g.out_width + x0..][..x1 - x0];
                        let dst_row = dst[iy * w + ix0..].iter_mut().step_by(stride);
                        for (d, s) in dst_row.zip(src_row) {
                            *d += *s;
                        }
                    }
                }
            });
        Ok((CpuStorage::F32(grad), Shape::from((b, c, h, w))))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::Var;

    use super::super::test_tensors::{max_difference, random};
    use super::*;

    /// A convolution as im2col + matmul, with the weight laid out `(cout, ky, kx, cin)`.
    fn conv(x: &Tensor, w: &Tensor, unfold: Im2Col) -> Tensor {
        let (b, _, h, wd) = x.dims4().unwrap();
        let (cout, cin, k, _) = w.dims4().unwrap();
        let (oh, ow) = (
            (h + 2 * unfold.padding - k) / unfold.stride + 1,
            (wd + 2 * unfold.padding - k) / unfold.stride + 1,
        );
        let wm = w
            .permute((0, 2, 3, 1))
            .unwrap()
            .reshape((cout, k * k * cin))
            .unwrap();
        wm.matmul(&unfold.columns(x).unwrap())
            .unwrap()
            .reshape((cout, b, oh, ow))
            .unwrap()
            .permute((1, 0, 2, 3))
            .unwrap()
    }

    #[test]
    fn matches_candles_convolution_and_its_gradients() {
        for (kernel, stride, padding) in [(3, 1, 1), (3, 2, 1), (3, 1, 0), (1, 1, 0)] {
            let unfold = Im2Col {
                kernel,
                stride,
                padding,
            };
            let x = Var::from_tensor(&random(&[2, 3, 9, 7], 1, -1.0..1.0)).unwrap();
            let w = Var::from_tensor(&random(&[4, 3, kernel, kernel], 2, -1.0..1.0)).unwrap();
            let ours = conv(&x, &w, unfold);
            let theirs = x.conv2d(&w, padding, stride, 1, 1).unwrap();
            assert_eq!(ours.dims(), theirs.dims());
            let r = random(ours.dims(), 3, -1.0..1.0);
            assert!(max_difference(&ours, &theirs) < 1e-5, "forward");
            let g_ours = (&ours * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let g_theirs = (&theirs * &r)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for v in [&x, &w] {
                let a = g_ours.get(v).unwrap();
                let b = g_theirs.get(v).unwrap();
                assert!(
                    max_difference(a, b) < 1e-4,
                    "gradient, kernel {kernel}, stride {stride}, padding {padding}"
                );
            }
        }
    }

    #[test]
    fn rejects_inputs_it_cannot_unfold() {
        let unfold = Im2Col {
            kernel: 3,
            stride: 1,
            padding: 0,
        };
        let err = unfold
            .columns(&random(&[1, 1, 2, 5], 0, -1.0..1.0))
            .unwrap_err();
        assert!(err.to_string().contains("2×5"), "{err}");
        let err = unfold.columns(&random(&[3, 5], 0, -1.0..1.0)).unwrap_err();
        assert!(err.to_string().contains("[B, C, H, W]"), "{err}");
    }
}
