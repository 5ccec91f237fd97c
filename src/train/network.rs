//! The built-in segmenter network: a small U-Net of plain convolutions — two to six scales,
//! one or more convolutions per block, stride-2 convolutions down, 2×2 transposed
//! convolutions up, skip connections by concatenation, ReLU — chosen so that every operation has an exact ONNX counterpart
//! (Conv, ConvTranspose, Relu, Concat) and the exported graph reproduces the trainer's
//! outputs to float rounding. Batch normalisation, when trained with it, is folded into the
//! convolutions before export ([`Segmenter::folded`]), so the graph stays the same.

use candle_core::{DType, Device, Tensor, Var};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::batchnorm::{BatchNorm, ChannelMoments, EPSILON};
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
    /// 3×3 convolutions of each encoder and decoder block below full resolution (1 in
    /// networks made before it was a setting). Deeper blocks add capacity where it is cheap:
    /// a scale holds a quarter of the pixels of the one above it.
    #[serde(default = "first_depth")]
    pub depth: usize,
    /// Whether every convolution but the head is followed by batch normalisation in
    /// training (`super::batchnorm`); false in networks made before it was a setting and
    /// in folded networks, which carry it in their weights.
    #[serde(default)]
    pub batch_norm: bool,
}

/// The depth of networks made before it was a setting.
pub(super) fn first_depth() -> usize {
    1
}

impl NetworkSpec {
    /// The fewest and most scales a network may have.
    pub const SCALES: std::ops::RangeInclusive<usize> = 2..=6;

    /// Channels at scale `s` (0 = full resolution).
    fn channels(&self, s: usize) -> usize {
        self.width << s.min(3)
    }

    /// The most convolutions per block.
    pub const DEPTHS: std::ops::RangeInclusive<usize> = 1..=4;

    /// Whether blocks of `depth` convolutions can be built.
    ///
    /// # Errors
    /// A depth outside [`NetworkSpec::DEPTHS`], as a message naming it.
    pub fn check_depth(depth: usize) -> Result<(), String> {
        if Self::DEPTHS.contains(&depth) {
            Ok(())
        } else {
            Err(format!(
                "depth {depth}: blocks have {} to {} convolutions",
                Self::DEPTHS.start(),
                Self::DEPTHS.end()
            ))
        }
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

/// Where a layer sits in the U-Net, which says what the forward pass does around it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// A convolution of the previous output.
    Conv,
    /// A stride-2 convolution to the next coarser scale; the previous output is kept as
    /// that scale's skip connection.
    Down,
    /// A transposed convolution to the next finer scale.
    Up,
    /// A convolution of the previous output concatenated with the latest skip connection.
    Join,
    /// The last convolution, to the logits, without a ReLU.
    Head,
}

/// A planned layer: `(name, role, in, out, kernel, stride, padding)`.
type Planned = (String, Role, usize, usize, usize, usize, usize);

/// One convolution (or transposed convolution) with bias, batch-normalised when `norm` is
/// set.
struct Layer {
    name: String,
    role: Role,
    weight: Var,
    /// Not trained under normalisation, which subtracts it again: it stays zero there.
    bias: Var,
    norm: Option<Norm>,
    kernel: usize,
    stride: usize,
    padding: usize,
}

/// A normalised layer's per-channel scale (`gamma`) and shift (`beta`).
struct Norm {
    gamma: Var,
    beta: Var,
}

impl Layer {
    /// The layer on `x`, then a ReLU when `relu`: one matrix product over the unfolded input
    /// ([`Im2Col`]) and one [`Epilogue`], rather than candle's convolution kernels, whose CPU
    /// backward runs a direct transposed-convolution loop, and its elementwise operations
    /// (BENCHMARKS.md). Same arithmetic as ONNX Conv / ConvTranspose and Relu (tested).
    /// A normalised layer adds its output before normalisation to `moments` when given.
    fn forward(
        &self,
        x: &Tensor,
        relu: bool,
        moments: Option<&mut ChannelMoments>,
    ) -> candle_core::Result<Tensor> {
        let (_, cin, h, w) = x.dims4()?;
        let cout = self.bias.dims()[0];
        let k = self.kernel;
        // The columns of a transposed convolution (k = stride = 2, no padding) are its input
        // pixels: each writes its own k×k block, which the epilogue's pixel shuffle places.
        let (unfold, weight, factor, grid) = if self.role == Role::Up {
            let wm = self
                .weight
                .permute((1, 2, 3, 0))?
                .reshape((cout * k * k, cin))?;
            (Im2Col::pixels(), wm, k, (h, w))
        } else {
            let (stride, pad) = (self.stride, self.padding);
            let wm = self
                .weight
                .permute((0, 2, 3, 1))?
                .reshape((cout, k * k * cin))?;
            let unfold = Im2Col {
                kernel: k,
                stride,
                padding: pad,
            };
            let grid = (
                (h + 2 * pad - k) / stride + 1,
                (w + 2 * pad - k) / stride + 1,
            );
            (unfold, wm, 1, grid)
        };
        let epilogue = Epilogue {
            factor,
            height: grid.0,
            width: grid.1,
            relu: relu && self.norm.is_none(),
        };
        let y = epilogue.apply(&weight.matmul(&unfold.columns(x)?)?, &self.bias)?;
        let Some(norm) = &self.norm else {
            return Ok(y);
        };
        if let Some(moments) = moments {
            moments.add(&y)?;
        }
        BatchNorm { relu }.apply(&y, &norm.gamma, &norm.beta)
    }

    /// This layer with its normalisation by `moments` folded into its weights and bias:
    /// `scale = gamma / sqrt(var + ε)` per output channel multiplies the weights, and the
    /// bias becomes `(bias − mean) · scale + beta`.
    fn folded(&self, moments: &ChannelMoments) -> candle_core::Result<Layer> {
        let Some(norm) = &self.norm else {
            candle_core::bail!("layer {}: not normalised", self.name);
        };
        let stats = moments.mean_variance();
        let gamma = norm.gamma.to_vec1::<f32>()?;
        let beta = norm.beta.to_vec1::<f32>()?;
        let bias = self.bias.to_vec1::<f32>()?;
        if stats.len() != bias.len() {
            candle_core::bail!(
                "layer {}: statistics of {} channels for {}",
                self.name,
                stats.len(),
                bias.len()
            );
        }
        let scale: Vec<f64> = stats
            .iter()
            .zip(&gamma)
            .map(|(&(_, var), &g)| f64::from(g) / (var + EPSILON).sqrt())
            .collect();
        let folded_bias: Vec<f32> = stats
            .iter()
            .zip(&scale)
            .zip(bias.iter().zip(&beta))
            .map(|((&(mean, _), &s), (&b, &beta))| {
                ((f64::from(b) - mean) * s + f64::from(beta)) as f32
            })
            .collect();
        // Output channels are the first axis of a convolution's weight, the second of a
        // transposed convolution's.
        let dims = self.weight.dims().to_vec();
        let (channels, inner) = if self.role == Role::Up {
            (dims[1], dims[2] * dims[3])
        } else {
            (dims[0], dims[1] * dims[2] * dims[3])
        };
        let mut weight = self.weight.flatten_all()?.to_vec1::<f32>()?;
        for (i, w) in weight.iter_mut().enumerate() {
            let c = (i / inner) % channels;
            *w = (f64::from(*w) * scale[c]) as f32;
        }
        Ok(Layer {
            name: self.name.clone(),
            role: self.role,
            weight: Var::from_tensor(&Tensor::from_vec(weight, dims, &Device::Cpu)?)?,
            bias: Var::from_tensor(&Tensor::new(folded_bias, &Device::Cpu)?)?,
            norm: None,
            kernel: self.kernel,
            stride: self.stride,
            padding: self.padding,
        })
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
        let op = if self.role == Role::Up {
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

/// Its layers, in [`Segmenter::layers`] order, for `scales` = S and `depth` = D:
/// - `e1`…`eS`: one 3×3 convolution per scale, stride 2 from the second on, each but `e1`
///   followed by D − 1 more (`e2_2`, `e2_3`, …), and `eSb`, one more at the coarsest scale;
/// - `u{S-1}`…`u1`, each a 2×2 transposed convolution from scale s to s − 1, then
///   `d{S-1}`…`d1`, a 3×3 convolution of it concatenated with the encoder's output there,
///   each but `d1` followed by D − 1 more (`d2_2`, …);
/// - `head`, a 1×1 convolution to the logits.
///
/// With S = 3 and D = 1 this is the first shipped network's layout, layer for layer.
fn layer_plan(spec: &NetworkSpec) -> Vec<Planned> {
    let s_max = spec.scales - 1;
    let c = |s| spec.channels(s);
    let repeats = |plan: &mut Vec<Planned>, name: String, s: usize| {
        let depth = if s == 0 { 1 } else { spec.depth };
        for j in 2..=depth {
            plan.push((format!("{name}_{j}"), Role::Conv, c(s), c(s), 3, 1, 1));
        }
    };
    let mut plan = vec![("e1".to_owned(), Role::Conv, 4, c(0), 3, 1, 1)];
    for s in 1..=s_max {
        let name = format!("e{}", s + 1);
        plan.push((name.clone(), Role::Down, c(s - 1), c(s), 3, 2, 1));
        repeats(&mut plan, name, s);
    }
    let bottom = format!("e{}b", s_max + 1);
    plan.push((bottom, Role::Conv, c(s_max), c(s_max), 3, 1, 1));
    for s in (1..=s_max).rev() {
        plan.push((format!("u{s}"), Role::Up, c(s), c(s - 1), 2, 2, 0));
        let name = format!("d{s}");
        plan.push((name.clone(), Role::Join, 2 * c(s - 1), c(s - 1), 3, 1, 1));
        repeats(&mut plan, name, s - 1);
    }
    plan.push(("head".to_owned(), Role::Head, c(0), spec.outputs, 1, 1, 0));
    plan
}

impl Segmenter {
    /// A network with He-initialised weights drawn from `seed` (zero biases).
    ///
    /// # Errors
    /// A number of scales outside [`NetworkSpec::SCALES`]; tensor allocation failures.
    pub fn new(spec: NetworkSpec, seed: u64) -> candle_core::Result<Self> {
        NetworkSpec::input_multiple(spec.scales).map_err(candle_core::Error::msg)?;
        NetworkSpec::check_depth(spec.depth).map_err(candle_core::Error::msg)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layers = layer_plan(&spec)
            .into_iter()
            .map(|(name, role, cin, cout, k, stride, padding)| {
                let transposed = role == Role::Up;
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
                let norm = if spec.batch_norm && role != Role::Head {
                    Some(Norm {
                        gamma: Var::ones(cout, DType::F32, &Device::Cpu)?,
                        beta: Var::zeros(cout, DType::F32, &Device::Cpu)?,
                    })
                } else {
                    None
                };
                Ok(Layer {
                    name,
                    role,
                    weight: Var::from_tensor(&Tensor::from_vec(values, dims, &Device::Cpu)?)?,
                    bias: Var::zeros(cout, DType::F32, &Device::Cpu)?,
                    norm,
                    kernel: k,
                    stride,
                    padding,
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
        self.walk(
            x.clone(),
            |layer, v, relu| layer.forward(v, relu, None),
            |a, b| Tensor::cat(&[a, b], 1),
        )
    }

    /// Adds the output statistics of every layer on the batch `x` to `moments` (one per
    /// layer, in [`Segmenter::parameters`] order; those of layers without normalisation
    /// stay empty), normalising with the batch's own statistics as in training.
    ///
    /// # Errors
    /// As [`Segmenter::forward`]; `moments` not one per layer.
    pub fn gather_moments(
        &self,
        x: &Tensor,
        moments: &mut [ChannelMoments],
    ) -> candle_core::Result<()> {
        if moments.len() != self.layers.len() {
            candle_core::bail!(
                "{} statistics for {} layers",
                moments.len(),
                self.layers.len()
            );
        }
        let mut next = moments.iter_mut();
        self.walk(
            x.clone(),
            |layer, v, relu| layer.forward(v, relu, next.next()),
            |a, b| Tensor::cat(&[a, b], 1),
        )?;
        Ok(())
    }

    /// Empty statistics, one per layer, for [`Segmenter::gather_moments`].
    pub fn empty_moments(&self) -> Vec<ChannelMoments> {
        vec![ChannelMoments::default(); self.layers.len()]
    }

    /// The plain network that computes what this one does when each layer normalises with
    /// `moments` (from [`Segmenter::gather_moments`]) instead of a batch's statistics: the
    /// network to export. A network without normalisation is copied as it is.
    ///
    /// # Errors
    /// `moments` not one per layer, or of other channels.
    pub fn folded(&self, moments: &[ChannelMoments]) -> candle_core::Result<Segmenter> {
        if moments.len() != self.layers.len() {
            candle_core::bail!(
                "{} statistics for {} layers",
                moments.len(),
                self.layers.len()
            );
        }
        let layers = self
            .layers
            .iter()
            .zip(moments)
            .map(|(layer, m)| match layer.norm {
                Some(_) => layer.folded(m),
                None => Ok(Layer {
                    name: layer.name.clone(),
                    role: layer.role,
                    weight: Var::from_tensor(&layer.weight.as_tensor().copy()?)?,
                    bias: Var::from_tensor(&layer.bias.as_tensor().copy()?)?,
                    norm: None,
                    kernel: layer.kernel,
                    stride: layer.stride,
                    padding: layer.padding,
                }),
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Segmenter {
            spec: NetworkSpec {
                batch_norm: false,
                ..self.spec
            },
            layers,
        })
    }

    /// The network's data flow over values of any kind: `conv(layer, input, relu)` runs
    /// a layer and `concat(a, b)` joins channels, in the order of [`layer_plan`]'s roles.
    /// The forward pass and the ONNX export both walk it, so they cannot disagree.
    fn walk<V: Clone, E>(
        &self,
        input: V,
        mut conv: impl FnMut(&Layer, &V, bool) -> Result<V, E>,
        mut concat: impl FnMut(&V, &V) -> Result<V, E>,
    ) -> Result<V, E> {
        let mut skips = Vec::with_capacity(self.spec.scales);
        let mut v = input;
        for layer in &self.layers {
            v = match layer.role {
                Role::Conv | Role::Up => conv(layer, &v, true)?,
                Role::Down => {
                    skips.push(v.clone());
                    conv(layer, &v, true)?
                }
                Role::Join => {
                    let skip = skips.pop().expect("a skip for every join (layer_plan)");
                    conv(layer, &concat(&v, &skip)?, true)?
                }
                Role::Head => conv(layer, &v, false)?,
            };
        }
        Ok(v)
    }

    /// Every trainable tensor with a stable name (`e1.weight`, `e1.bias`, …; a normalised
    /// layer's `e1.gamma` and `e1.beta` in place of its bias), in layer order.
    pub fn parameters(&self) -> Vec<(String, &Var)> {
        self.layers
            .iter()
            .flat_map(|l| {
                let weight = (format!("{}.weight", l.name), &l.weight);
                match &l.norm {
                    None => vec![weight, (format!("{}.bias", l.name), &l.bias)],
                    Some(norm) => vec![
                        weight,
                        (format!("{}.gamma", l.name), &norm.gamma),
                        (format!("{}.beta", l.name), &norm.beta),
                    ],
                }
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
    /// A network still normalising by batch ([`Segmenter::folded`] comes first); tensor
    /// read-back failures.
    pub fn to_onnx(
        &self,
        width: usize,
        height: usize,
        metadata: &[(&str, String)],
    ) -> candle_core::Result<Vec<u8>> {
        if self.layers.iter().any(|l| l.norm.is_some()) {
            candle_core::bail!("batch normalisation must be folded before export");
        }
        let mut builder = GraphBuilder::new("physcell_segmenter");
        let x = builder.input("rgbd", &[1, 4, height as i64, width as i64]);
        // Both closures of the walk add nodes.
        let g = std::cell::RefCell::new(builder);
        let logits = self.walk(
            x,
            |layer, v, relu| {
                let y = layer.export(&mut g.borrow_mut(), v)?;
                candle_core::Result::Ok(if relu {
                    g.borrow_mut().node("Relu", &[&y], Vec::new(), None)
                } else {
                    y
                })
            },
            |a, b| {
                candle_core::Result::Ok(g.borrow_mut().node(
                    "Concat",
                    &[a, b],
                    vec![("axis", Attribute::Int(1))],
                    None,
                ))
            },
        )?;
        let mut g = g.into_inner();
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
    use super::super::test_tensors::max_difference;
    use super::*;

    fn spec(scales: usize) -> NetworkSpec {
        NetworkSpec {
            outputs: 13,
            width: 12,
            scales,
            depth: 1,
            batch_norm: false,
        }
    }

    #[test]
    fn three_scales_are_the_first_shipped_layout() {
        let plan = layer_plan(&spec(3));
        let layout: Vec<(&str, usize, usize, usize, usize)> = plan
            .iter()
            .map(|(n, _, cin, cout, k, s, _)| (n.as_str(), *cin, *cout, *k, *s))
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
    fn deeper_blocks_repeat_convolutions_below_full_resolution() {
        let deep = NetworkSpec {
            depth: 2,
            ..spec(3)
        };
        let names: Vec<String> = layer_plan(&deep).into_iter().map(|l| l.0).collect();
        assert_eq!(
            names,
            [
                "e1", "e2", "e2_2", "e3", "e3_2", "e3b", "u2", "d2", "d2_2", "u1", "d1", "head"
            ]
        );
        let net = Segmenter::new(deep, 0).unwrap();
        let x = Tensor::zeros((1, 4, 8, 12), DType::F32, &Device::Cpu).unwrap();
        assert_eq!(net.forward(&x).unwrap().dims(), [1, 13, 8, 12]);
        let err = Segmenter::new(NetworkSpec { depth: 0, ..deep }, 0)
            .err()
            .unwrap();
        assert!(err.to_string().contains("depth 0"), "{err}");
    }

    #[test]
    fn the_folded_network_computes_what_normalisation_by_its_statistics_does() {
        let net = Segmenter::new(
            NetworkSpec {
                batch_norm: true,
                depth: 2,
                ..spec(3)
            },
            3,
        )
        .unwrap();
        // Scales and shifts away from their start, so that folding them is exercised.
        for (name, var) in net.parameters() {
            if name.ends_with(".gamma") || name.ends_with(".beta") {
                let n = var.elem_count();
                let values: Vec<f32> = (0..n).map(|i| 0.5 + (i % 5) as f32 * 0.3).collect();
                var.set(&Tensor::new(values, &Device::Cpu).unwrap())
                    .unwrap();
            }
        }
        let names: Vec<String> = net.parameters().into_iter().map(|p| p.0).collect();
        assert!(names.contains(&"e1.gamma".to_owned()) && !names.contains(&"e1.bias".to_owned()));
        assert!(
            names.contains(&"head.bias".to_owned()),
            "the head is not normalised"
        );
        let values: Vec<f32> = (0..2 * 4 * 8 * 12)
            .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
            .collect();
        let x = Tensor::from_vec(values, (2, 4, 8, 12), &Device::Cpu).unwrap();
        let err = net.to_onnx(12, 8, &[]).unwrap_err();
        assert!(err.to_string().contains("folded"), "{err}");
        // Statistics of this one batch are the batch's own: the folded network must give
        // the training forward pass's output.
        let mut moments = net.empty_moments();
        net.gather_moments(&x, &mut moments).unwrap();
        let folded = net.folded(&moments).unwrap();
        assert!(!folded.spec.batch_norm);
        let (trained, plain) = (net.forward(&x).unwrap(), folded.forward(&x).unwrap());
        let diff = max_difference(&trained, &plain);
        assert!(diff < 1e-3, "folded output differs by {diff}");
        folded.to_onnx(12, 8, &[]).unwrap();
    }

    #[test]
    fn every_scale_halves_the_resolution_and_the_output_keeps_the_input_size() {
        for scales in NetworkSpec::SCALES {
            let net = Segmenter::new(spec(scales), 0).unwrap();
            let m = NetworkSpec::input_multiple(scales).unwrap();
            let x = Tensor::zeros((2, 4, 3 * m, 2 * m), DType::F32, &Device::Cpu).unwrap();
            assert_eq!(net.forward(&x).unwrap().dims(), [2, 13, 3 * m, 2 * m]);
            // Channels double down to the fourth scale and then stay.
            let widest = layer_plan(&net.spec).iter().map(|l| l.3).max().unwrap();
            assert_eq!(widest, 12 << (scales - 1).min(3));
        }
        let err = Segmenter::new(spec(7), 0).err().unwrap();
        assert!(err.to_string().contains("7 scales"), "{err}");
    }
}
