//! The built-in segmenter network: a small U-Net of plain convolutions — three scales,
//! stride-2 convolutions down, 2×2 transposed convolutions up, skip connections by
//! concatenation, ReLU — chosen so that every operation has an exact ONNX counterpart
//! (Conv, ConvTranspose, Relu, Concat) and the exported graph reproduces the trainer's
//! outputs to float rounding.

use candle_core::{DType, Device, Tensor, Var};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::onnx::model_file::{Attribute, GraphBuilder};

/// Shape of the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetworkSpec {
    /// Output channels: classes + background.
    pub outputs: usize,
    /// Channels at full resolution; ×2 and ×4 at the coarser scales.
    pub width: usize,
}

/// One convolution (or transposed convolution) with bias.
struct Layer {
    name: &'static str,
    weight: Var,
    bias: Var,
    kernel: usize,
    stride: usize,
    padding: usize,
    transposed: bool,
}

impl Layer {
    /// The layer on `x`, as matrix products over shifted views of the input (im2col by
    /// slicing) rather than candle's convolution kernels, whose CPU backward runs a direct
    /// transposed-convolution loop: with `physcell train`'s allocator settings a training
    /// run is 1.2–1.5× faster this way (BENCHMARKS.md). Same arithmetic as ONNX Conv /
    /// ConvTranspose (tested).
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (batch, cin, h, w) = x.dims4()?;
        let cout = self.bias.dims()[0];
        let bias = self.bias.reshape((1, cout, 1, 1))?;
        if self.transposed {
            // k = stride = 2, no padding: every input pixel writes its own 2×2 block.
            let (k, weight) = (self.kernel, self.weight.as_tensor());
            let wm = weight.permute((1, 2, 3, 0))?.reshape((cout * k * k, cin))?;
            let y = wm.broadcast_matmul(&x.reshape((batch, cin, h * w))?)?;
            let y = y
                .reshape((batch, cout, k, k, h, w))?
                .permute((0, 1, 4, 2, 5, 3))?
                .contiguous()?
                .reshape((batch, cout, h * k, w * k))?;
            return y.broadcast_add(&bias);
        }
        let (k, stride, pad) = (self.kernel, self.stride, self.padding);
        let padded = if pad > 0 {
            x.pad_with_zeros(2, pad, pad)?.pad_with_zeros(3, pad, pad)?
        } else {
            x.clone()
        };
        let (oh, ow) = (
            (h + 2 * pad - k) / stride + 1,
            (w + 2 * pad - k) / stride + 1,
        );
        let mut columns = Vec::with_capacity(k * k);
        for ky in 0..k {
            for kx in 0..k {
                let view = padded
                    .narrow(2, ky, oh * stride)?
                    .narrow(3, kx, ow * stride)?;
                let view = if stride == 1 {
                    view
                } else {
                    view.contiguous()?
                        .reshape((batch, cin, oh, stride, ow, stride))?
                        .narrow(3, 0, 1)?
                        .narrow(5, 0, 1)?
                        .reshape((batch, cin, oh, ow))?
                };
                columns.push(view);
            }
        }
        let columns = Tensor::cat(&columns, 1)?.reshape((batch, k * k * cin, oh * ow))?;
        let wm = self
            .weight
            .permute((0, 2, 3, 1))?
            .reshape((cout, k * k * cin))?;
        wm.broadcast_matmul(&columns)?
            .reshape((batch, cout, oh, ow))?
            .broadcast_add(&bias)
    }

    fn export(&self, g: &mut GraphBuilder, x: &str) -> candle_core::Result<String> {
        let w = g.constant(
            &format!("{}.weight", self.name),
            &self
                .weight
                .dims()
                .iter()
                .map(|&d| d as i64)
                .collect::<Vec<_>>(),
            &self.weight.flatten_all()?.to_vec1::<f32>()?,
        );
        let b = g.constant(
            &format!("{}.bias", self.name),
            &[self.bias.dims()[0] as i64],
            &self.bias.to_vec1::<f32>()?,
        );
        let k = self.kernel as i64;
        let p = self.padding as i64;
        let s = self.stride as i64;
        let op = if self.transposed {
            "ConvTranspose"
        } else {
            "Conv"
        };
        Ok(g.node(
            op,
            &[x, &w, &b],
            vec![
                ("kernel_shape", Attribute::Ints(vec![k, k])),
                ("pads", Attribute::Ints(vec![p, p, p, p])),
                ("strides", Attribute::Ints(vec![s, s])),
            ],
            None,
        ))
    }
}

/// The segmenter: `[B, 4, H, W]` → `[B, outputs, H, W]` logits; H and W multiples of 4.
pub struct Segmenter {
    /// Its shape.
    pub spec: NetworkSpec,
    layers: Vec<Layer>,
}

/// Layer indices, in [`Segmenter::layers`] order.
const E1: usize = 0;
const E2: usize = 1;
const E3: usize = 2;
const E3B: usize = 3;
const U2: usize = 4;
const D2: usize = 5;
const U1: usize = 6;
const D1: usize = 7;
const HEAD: usize = 8;

impl Segmenter {
    /// A network with He-initialised weights drawn from `seed` (zero biases).
    ///
    /// # Errors
    /// Tensor allocation failures.
    pub fn new(spec: NetworkSpec, seed: u64) -> candle_core::Result<Self> {
        let w = spec.width;
        // (name, in, out, kernel, stride, padding, transposed)
        let plan: [(&'static str, usize, usize, usize, usize, usize, bool); 9] = [
            ("e1", 4, w, 3, 1, 1, false),
            ("e2", w, 2 * w, 3, 2, 1, false),
            ("e3", 2 * w, 4 * w, 3, 2, 1, false),
            ("e3b", 4 * w, 4 * w, 3, 1, 1, false),
            ("u2", 4 * w, 2 * w, 2, 2, 0, true),
            ("d2", 4 * w, 2 * w, 3, 1, 1, false),
            ("u1", 2 * w, w, 2, 2, 0, true),
            ("d1", 2 * w, w, 3, 1, 1, false),
            ("head", w, spec.outputs, 1, 1, 0, false),
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layers = plan
            .into_iter()
            .map(|(name, cin, cout, k, stride, padding, transposed)| {
                let fan_in = (cin * k * k) as f64;
                let bound = (6.0 / fan_in).sqrt() as f32;
                let dims = if transposed {
                    (cin, cout, k, k)
                } else {
                    (cout, cin, k, k)
                };
                let values: Vec<f32> = (0..cin * cout * k * k)
                    .map(|_| rng.random_range(-bound..bound))
                    .collect();
                Ok(Layer {
                    name,
                    weight: Var::from_tensor(&Tensor::from_vec(values, dims, &Device::Cpu)?)?,
                    bias: Var::zeros(cout, DType::F32, &Device::Cpu)?,
                    kernel: k,
                    stride,
                    padding,
                    transposed,
                })
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Self { spec, layers })
    }

    /// The logits of a batch.
    ///
    /// # Errors
    /// Input dims that are not `[B, 4, H, W]` with H, W multiples of 4.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let l = &self.layers;
        let e1 = l[E1].forward(x)?.relu()?;
        let e2 = l[E2].forward(&e1)?.relu()?;
        let e3 = l[E3].forward(&e2)?.relu()?;
        let e3 = l[E3B].forward(&e3)?.relu()?;
        let u2 = l[U2].forward(&e3)?.relu()?;
        let d2 = l[D2].forward(&Tensor::cat(&[&u2, &e2], 1)?)?.relu()?;
        let u1 = l[U1].forward(&d2)?.relu()?;
        let d1 = l[D1].forward(&Tensor::cat(&[&u1, &e1], 1)?)?.relu()?;
        l[HEAD].forward(&d1)
    }

    /// Every trainable tensor with a stable name (`e1.weight`, `e1.bias`, …), in layer order.
    pub fn parameters(&self) -> Vec<(String, &Var)> {
        self.layers
            .iter()
            .flat_map(|l| {
                [
                    (format!("{}.weight", l.name), &l.weight),
                    (format!("{}.bias", l.name), &l.bias),
                ]
            })
            .collect()
    }

    /// How many trainable numbers.
    pub fn parameter_count(&self) -> usize {
        self.parameters().iter().map(|(_, v)| v.elem_count()).sum()
    }

    /// The ONNX graph of this network on a `[1, 4, height, width]` input named `rgbd`,
    /// output `logits`; `metadata` is written as `metadata_props`.
    ///
    /// # Errors
    /// Tensor read-back failures.
    pub fn to_onnx(
        &self,
        width: usize,
        height: usize,
        metadata: &[(&str, String)],
    ) -> candle_core::Result<Vec<u8>> {
        let mut g = GraphBuilder::new("physcell_segmenter");
        let x = g.input("rgbd", &[1, 4, height as i64, width as i64]);
        let l = &self.layers;
        let relu = |g: &mut GraphBuilder, v: String| g.node("Relu", &[&v], Vec::new(), None);
        let concat = |g: &mut GraphBuilder, a: &str, b: &str| {
            g.node("Concat", &[a, b], vec![("axis", Attribute::Int(1))], None)
        };
        let v = l[E1].export(&mut g, &x)?;
        let e1 = relu(&mut g, v);
        let v = l[E2].export(&mut g, &e1)?;
        let e2 = relu(&mut g, v);
        let v = l[E3].export(&mut g, &e2)?;
        let e3 = relu(&mut g, v);
        let v = l[E3B].export(&mut g, &e3)?;
        let e3 = relu(&mut g, v);
        let v = l[U2].export(&mut g, &e3)?;
        let u2 = relu(&mut g, v);
        let c2 = concat(&mut g, &u2, &e2);
        let v = l[D2].export(&mut g, &c2)?;
        let d2 = relu(&mut g, v);
        let v = l[U1].export(&mut g, &d2)?;
        let u1 = relu(&mut g, v);
        let c1 = concat(&mut g, &u1, &e1);
        let v = l[D1].export(&mut g, &c1)?;
        let d1 = relu(&mut g, v);
        let logits = l[HEAD].export(&mut g, &d1)?;
        g.output(
            &logits,
            "logits",
            &[1, self.spec.outputs as i64, height as i64, width as i64],
        );
        for (key, value) in metadata {
            g.metadata(key, value);
        }
        Ok(g.finish("physcell train"))
    }
}
