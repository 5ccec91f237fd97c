//! The built-in segmenter network: a small U-Net of plain convolutions — three scales,
//! stride-2 convolutions down, 2×2 transposed convolutions up, skip connections by
//! concatenation, ReLU — chosen so that every operation has an exact ONNX counterpart
//! (Conv, ConvTranspose, Relu, Concat) and the exported graph reproduces the trainer's
//! outputs to float rounding.

use candle_core::{DType, Device, Tensor, Var};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::epilogue::Epilogue;
use super::im2col::Im2Col;
use crate::onnx::model_file::{Attribute, GraphBuilder};

/// Shape of the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetworkSpec {
    /// Output channels: classes + background.
    pub outputs: usize,
    /// Channels at full resolution; doubled at each coarser scale, up to ×8.
    pub width: usize,
    /// Resolutions, each half the previous: the input's sides must be multiples of
    /// 2^(scales − 1). More scales see more of the image around each pixel (the
    /// receptive field roughly doubles with each), which an object's identity needs once it
    /// is larger than a few dozen model pixels.
    pub scales: usize,
}

impl NetworkSpec {
    /// The fewest and most scales a network may have.
    pub const SCALES: std::ops::RangeInclusive<usize> = 2..=6;

    /// Channels at scale `s` (0 = full resolution).
    fn channels(&self, s: usize) -> usize {
        self.width << s.min(3)
    }

    /// What the input's sides must be multiples of (2^(scales − 1)).
    ///
    /// # Errors
    /// A number of scales outside [`NetworkSpec::SCALES`], as a message naming it.
    pub fn input_multiple(scales: usize) -> Result<usize, String> {
        if Self::SCALES.contains(&scales) {
            Ok(1 << (scales - 1))
        } else {
            Err(format!(
                "{scales} scales: the segmenter has {} to {}",
                Self::SCALES.start(),
                Self::SCALES.end()
            ))
        }
    }
}

/// One convolution (or transposed convolution) with bias.
struct Layer {
    name: String,
    weight: Var,
    bias: Var,
    kernel: usize,
    stride: usize,
    padding: usize,
    transposed: bool,
}

impl Layer {
    /// The layer on `x`, then a ReLU when `relu`: one matrix product over the unfolded input
    /// ([`Im2Col`]) and one [`Epilogue`], rather than candle's convolution kernels, whose CPU
    /// backward runs a direct transposed-convolution loop, and its elementwise operations
    /// (BENCHMARKS.md). Same arithmetic as ONNX Conv / ConvTranspose and Relu (tested).
    fn forward(&self, x: &Tensor, relu: bool) -> candle_core::Result<Tensor> {
        let (batch, cin, h, w) = x.dims4()?;
        let cout = self.bias.dims()[0];
        let k = self.kernel;
        if self.transposed {
            // k = stride = 2, no padding: every input pixel writes its own k×k block, which
            // the epilogue's pixel shuffle puts in place.
            let wm = self
                .weight
                .permute((1, 2, 3, 0))?
                .reshape((cout * k * k, cin))?;
            let product = wm.broadcast_matmul(&x.reshape((batch, cin, h * w))?)?;
            let epilogue = Epilogue {
                factor: k,
                height: h,
                width: w,
                relu,
            };
            return epilogue.apply(&product, &self.bias);
        }
        let (stride, pad) = (self.stride, self.padding);
        let (oh, ow) = (
            (h + 2 * pad - k) / stride + 1,
            (w + 2 * pad - k) / stride + 1,
        );
        let unfold = Im2Col {
            kernel: k,
            stride,
            padding: pad,
        };
        let columns = if k == 1 && stride == 1 && pad == 0 {
            x.reshape((batch, cin, h * w))?
        } else {
            unfold.columns(x)?
        };
        let wm = self
            .weight
            .permute((0, 2, 3, 1))?
            .reshape((cout, k * k * cin))?;
        let epilogue = Epilogue {
            factor: 1,
            height: oh,
            width: ow,
            relu,
        };
        epilogue.apply(&wm.broadcast_matmul(&columns)?, &self.bias)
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

/// Its layers, in [`Segmenter::layers`] order, for `scales` = S:
/// - `e1`…`eS`: one 3×3 convolution per scale, stride 2 from the second on, and `eSb`, a
///   second one at the coarsest scale;
/// - `u{S-1}`…`u1`, each a 2×2 transposed convolution from scale s to s − 1, then
///   `d{S-1}`…`d1`, a 3×3 convolution of it concatenated with the encoder's output there;
/// - `head`, a 1×1 convolution to the logits.
///
/// With S = 3 this is the first shipped network's layout, layer for layer.
fn layer_plan(spec: &NetworkSpec) -> Vec<(String, usize, usize, usize, usize, usize, bool)> {
    let s_max = spec.scales - 1;
    let c = |s| spec.channels(s);
    // (name, in, out, kernel, stride, padding, transposed)
    let mut plan = vec![("e1".to_owned(), 4, c(0), 3, 1, 1, false)];
    for s in 1..=s_max {
        plan.push((format!("e{}", s + 1), c(s - 1), c(s), 3, 2, 1, false));
    }
    plan.push((
        format!("e{}b", s_max + 1),
        c(s_max),
        c(s_max),
        3,
        1,
        1,
        false,
    ));
    for s in (1..=s_max).rev() {
        plan.push((format!("u{s}"), c(s), c(s - 1), 2, 2, 0, true));
        plan.push((format!("d{s}"), 2 * c(s - 1), c(s - 1), 3, 1, 1, false));
    }
    plan.push(("head".to_owned(), c(0), spec.outputs, 1, 1, 0, false));
    plan
}

impl Segmenter {
    /// A network with He-initialised weights drawn from `seed` (zero biases).
    ///
    /// # Errors
    /// A number of scales outside [`NetworkSpec::SCALES`]; tensor allocation failures.
    pub fn new(spec: NetworkSpec, seed: u64) -> candle_core::Result<Self> {
        NetworkSpec::input_multiple(spec.scales).map_err(candle_core::Error::msg)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layers = layer_plan(&spec)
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
    /// Input dims that are not `[B, 4, H, W]` with H, W multiples of
    /// [`NetworkSpec::input_multiple`] of its scales.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let s_max = self.spec.scales - 1;
        let l = &self.layers;
        // Encoder: e1…eS, then eSb.
        let mut skips = Vec::with_capacity(s_max);
        let mut v = l[0].forward(x, true)?;
        for layer in &l[1..=s_max] {
            skips.push(v.clone());
            v = layer.forward(&v, true)?;
        }
        v = l[s_max + 1].forward(&v, true)?;
        // Decoder: (u, d) per scale, coarse to fine.
        for (pair, skip) in l[s_max + 2..l.len() - 1].chunks(2).zip(skips.iter().rev()) {
            let up = pair[0].forward(&v, true)?;
            v = pair[1].forward(&Tensor::cat(&[&up, skip], 1)?, true)?;
        }
        l[l.len() - 1].forward(&v, false)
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
        let s_max = self.spec.scales - 1;
        let conv_relu = |g: &mut GraphBuilder, layer: &Layer, x: &str| {
            let v = layer.export(g, x)?;
            candle_core::Result::Ok(relu(g, v))
        };
        let mut skips = Vec::with_capacity(s_max);
        let mut v = conv_relu(&mut g, &l[0], &x)?;
        for layer in &l[1..=s_max] {
            let next = conv_relu(&mut g, layer, &v)?;
            skips.push(std::mem::replace(&mut v, next));
        }
        v = conv_relu(&mut g, &l[s_max + 1], &v)?;
        for (pair, skip) in l[s_max + 2..l.len() - 1].chunks(2).zip(skips.iter().rev()) {
            let up = conv_relu(&mut g, &pair[0], &v)?;
            let joined = concat(&mut g, &up, skip);
            v = conv_relu(&mut g, &pair[1], &joined)?;
        }
        let logits = l[l.len() - 1].export(&mut g, &v)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(scales: usize) -> NetworkSpec {
        NetworkSpec {
            outputs: 13,
            width: 12,
            scales,
        }
    }

    #[test]
    fn three_scales_are_the_first_shipped_layout() {
        let plan = layer_plan(&spec(3));
        let layout: Vec<(&str, usize, usize, usize, usize)> = plan
            .iter()
            .map(|(n, cin, cout, k, s, _, _)| (n.as_str(), *cin, *cout, *k, *s))
            .collect();
        assert_eq!(
            layout,
            [
                ("e1", 4, 12, 3, 1),
                ("e2", 12, 24, 3, 2),
                ("e3", 24, 48, 3, 2),
                ("e3b", 48, 48, 3, 1),
                ("u2", 48, 24, 2, 2),
                ("d2", 48, 24, 3, 1),
                ("u1", 24, 12, 2, 2),
                ("d1", 24, 12, 3, 1),
                ("head", 12, 13, 1, 1),
            ]
        );
    }

    #[test]
    fn every_scale_halves_the_resolution_and_the_output_keeps_the_input_size() {
        for scales in NetworkSpec::SCALES {
            let net = Segmenter::new(spec(scales), 0).unwrap();
            let m = NetworkSpec::input_multiple(scales).unwrap();
            let x = Tensor::zeros((2, 4, 3 * m, 2 * m), DType::F32, &Device::Cpu).unwrap();
            assert_eq!(net.forward(&x).unwrap().dims(), [2, 13, 3 * m, 2 * m]);
            // Channels double down to the fourth scale and then stay.
            let widest = layer_plan(&net.spec).iter().map(|l| l.2).max().unwrap();
            assert_eq!(widest, 12 << (scales - 1).min(3));
        }
        let err = Segmenter::new(spec(7), 0).err().unwrap();
        assert!(err.to_string().contains("7 scales"), "{err}");
    }
}
