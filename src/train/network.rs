//! The built-in segmenter network: a small U-Net of plain convolutions — two to six scales,
//! one or more convolutions per block, stride-2 convolutions down, 2×2 transposed
//! convolutions up, skip connections by concatenation, ReLU — chosen so that every operation has an exact ONNX counterpart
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
    /// 3×3 convolutions of each encoder and decoder block below full resolution (1 in
    /// networks made before it was a setting). Deeper blocks add capacity where it is cheap:
    /// a scale holds a quarter of the pixels of the one above it.
    #[serde(default = "first_depth")]
    pub depth: usize,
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

/// One convolution (or transposed convolution) with bias.
struct Layer {
    name: String,
    role: Role,
    weight: Var,
    bias: Var,
    kernel: usize,
    stride: usize,
    padding: usize,
}

impl Layer {
    /// The layer on `x`, then a ReLU when `relu`: one matrix product over the unfolded input
    /// ([`Im2Col`]) and one [`Epilogue`], rather than candle's convolution kernels, whose CPU
    /// backward runs a direct transposed-convolution loop, and its elementwise operations
    /// (BENCHMARKS.md). Same arithmetic as ONNX Conv / ConvTranspose and Relu (tested).
    fn forward(&self, x: &Tensor, relu: bool) -> candle_core::Result<Tensor> {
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
            relu,
        };
        epilogue.apply(&weight.matmul(&unfold.columns(x)?)?, &self.bias)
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
                Ok(Layer {
                    name,
                    role,
                    weight: Var::from_tensor(&Tensor::from_vec(values, dims, &Device::Cpu)?)?,
                    bias: Var::zeros(cout, DType::F32, &Device::Cpu)?,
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
            |layer, v, relu| layer.forward(v, relu),
            |a, b| Tensor::cat(&[a, b], 1),
        )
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
    use super::*;

    fn spec(scales: usize) -> NetworkSpec {
        NetworkSpec {
            outputs: 13,
            width: 12,
            scales,
            depth: 1,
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
