//! Starting a training from the weights of a model this trainer exported (fine-tuning):
//! a self-learning session retrains from the detector it runs rather than from random
//! weights, and a user adapts the shipped model to their own images the same way.
//!
//! The model must be one the new run could have written itself: the segmenter contract,
//! the training set's classes in the same order, the same normalisation, and a tensor of the
//! same shape for every parameter of the network. Anything else is refused with the reason,
//! not loaded in part.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};

use super::network::Segmenter;
use super::{TrainError, TrainOptions};
use crate::detect::contract::{Classes, Contract};
use crate::onnx::model_file::{FloatTensor, read_float_initializers, read_model};

/// Sets every parameter of `network` from the ONNX model at `path`.
///
/// # Errors
/// [`TrainError::Init`] naming the file and what does not match: unreadable or not a
/// segmenter, other classes or normalisation, a missing tensor or one of another shape.
pub fn load_initial_weights(
    network: &Segmenter,
    path: &Path,
    classes: &Classes,
    options: &TrainOptions,
) -> Result<(), TrainError> {
    let fail = |message: String| TrainError::Init {
        path: path.to_owned(),
        message,
    };
    let (bytes, summary) = read_model(path).map_err(|e| fail(e.to_string()))?;
    let contract = Contract::from_summary(&summary).map_err(fail)?;
    let Contract::Segmenter {
        classes: model_classes,
        normalization,
        ..
    } = contract
    else {
        return Err(fail(format!(
            "a {} model; only a segmenter exported by `physcell train` can start a training",
            contract.name()
        )));
    };
    if &model_classes != classes {
        return Err(fail(format!(
            "its classes {} are not the training set's {} (same objects in the same order)",
            model_classes.to_json(),
            classes.to_json()
        )));
    }
    if normalization != options.normalization {
        return Err(fail(format!(
            "its input normalisation {normalization:?} is not this run's {:?}",
            options.normalization
        )));
    }
    let tensors = parameter_tensors(&bytes).map_err(fail)?;
    // Every tensor is checked before any is set.
    let mut checked = Vec::new();
    for (name, var) in network.parameters() {
        let (dims, values) = tensors.get(&name).ok_or_else(|| {
            fail(format!(
                "no tensor {name:?}: the model is not a network of width {}, {} scales and \
                 depth {}",
                network.spec.width, network.spec.scales, network.spec.depth
            ))
        })?;
        if dims.as_slice() != var.dims() {
            return Err(fail(format!(
                "{name:?} is {dims:?}, this run's network has {:?} (other --width, --scales or \
                 --depth?)",
                var.dims()
            )));
        }
        checked.push((
            var,
            Tensor::from_slice(values, dims.as_slice(), &Device::Cpu)?,
        ));
    }
    for (var, tensor) in checked {
        var.set(&tensor)?;
    }
    Ok(())
}

/// A parameter's dims and values.
type ParameterValues = (Vec<usize>, Vec<f32>);

/// The model's float initializers by parameter name: the exporter names each
/// `<parameter>_<n>` (`e1.weight_1`), so the suffix after the last `_` is dropped.
fn parameter_tensors(bytes: &[u8]) -> Result<HashMap<String, ParameterValues>, String> {
    let mut by_parameter = HashMap::new();
    for FloatTensor { name, dims, values } in read_float_initializers(bytes)? {
        let parameter = name.rsplit_once('_').map_or(name.as_str(), |(p, _)| p);
        let dims = dims
            .iter()
            .map(|&d| usize::try_from(d).map_err(|_| format!("{name:?}: dims {dims:?}")))
            .collect::<Result<Vec<_>, _>>()?;
        if by_parameter
            .insert(parameter.to_owned(), (dims, values))
            .is_some()
        {
            return Err(format!("two tensors for {parameter:?}"));
        }
    }
    Ok(by_parameter)
}
