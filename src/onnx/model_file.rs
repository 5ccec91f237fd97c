//! Reading and writing ONNX files as protobuf (the `onnx.proto` types that tract-onnx
//! generates), independently of the engine that runs them: the detector checks a model's
//! contract before any session exists, and the trainer writes its graphs directly.

use std::collections::BTreeMap;
use std::path::Path;

use prost::Message;
use tract_onnx::pb;

/// ONNX IR version written (ONNX 1.13+ reads it; ONNX Runtime ≥ 1.14).
const IR_VERSION: i64 = 8;
/// Default-domain opset written.
pub const OPSET: i64 = 17;

/// What the detector needs to know about a model file before running it.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSummary {
    /// `metadata_props`, key → value.
    pub metadata: BTreeMap<String, String>,
    /// Graph inputs that are not initializers: name and dims (`None` = symbolic).
    pub inputs: Vec<(String, Vec<Option<i64>>)>,
    /// Graph outputs: name and dims.
    pub outputs: Vec<(String, Vec<Option<i64>>)>,
}

/// Why a model file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ModelFileError {
    /// Not readable.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not an ONNX protobuf.
    #[error("{path}: not an ONNX model ({message})")]
    Decode {
        /// The file.
        path: String,
        /// What the decoder said.
        message: String,
    },
}

/// Reads `path` and summarises it; the bytes are returned too, for the session.
///
/// # Errors
/// An unreadable file or one that is not an ONNX model (a truncated file fails here).
pub fn read_model(path: &Path) -> Result<(Vec<u8>, ModelSummary), ModelFileError> {
    let bytes = std::fs::read(path).map_err(|source| ModelFileError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let summary = summarize(&bytes).map_err(|message| ModelFileError::Decode {
        path: path.display().to_string(),
        message,
    })?;
    Ok((bytes, summary))
}

/// The summary of an ONNX model held in memory.
///
/// # Errors
/// Bytes that do not decode, or a model without a graph.
pub fn summarize(bytes: &[u8]) -> Result<ModelSummary, String> {
    let model = pb::ModelProto::decode(bytes).map_err(|e| e.to_string())?;
    let graph = model.graph.ok_or("no graph")?;
    let initialized: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
    let dims = |v: &pb::ValueInfoProto| -> Vec<Option<i64>> {
        let Some(pb::type_proto::Value::TensorType(t)) =
            v.r#type.as_ref().and_then(|t| t.value.clone())
        else {
            return Vec::new();
        };
        t.shape
            .map(|s| {
                s.dim
                    .iter()
                    .map(|d| match d.value {
                        Some(pb::tensor_shape_proto::dimension::Value::DimValue(n)) => Some(n),
                        _ => None,
                    })
                    .collect()
            })
            .unwrap_or_default()
    };
    Ok(ModelSummary {
        metadata: model
            .metadata_props
            .into_iter()
            .map(|e| (e.key, e.value))
            .collect(),
        inputs: graph
            .input
            .iter()
            .filter(|v| !initialized.contains(&v.name.as_str()))
            .map(|v| (v.name.clone(), dims(v)))
            .collect(),
        outputs: graph
            .output
            .iter()
            .map(|v| (v.name.clone(), dims(v)))
            .collect(),
    })
}

/// An f32 initializer of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct FloatTensor {
    /// Its name in the graph.
    pub name: String,
    /// Its dims.
    pub dims: Vec<i64>,
    /// Its values, row-major.
    pub values: Vec<f32>,
}

/// Every f32 initializer of a model held in memory (values from `raw_data`, little-endian,
/// or `float_data`, whichever the writer used).
///
/// # Errors
/// Bytes that do not decode, a model without a graph, or a tensor whose data does not
/// hold its dims.
pub fn read_float_initializers(bytes: &[u8]) -> Result<Vec<FloatTensor>, String> {
    let model = pb::ModelProto::decode(bytes).map_err(|e| e.to_string())?;
    let graph = model.graph.ok_or("no graph")?;
    graph
        .initializer
        .into_iter()
        .filter(|t| t.data_type == pb::tensor_proto::DataType::Float as i32)
        .map(|t| {
            let values: Vec<f32> = if t.raw_data.is_empty() {
                t.float_data
            } else {
                t.raw_data
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect()
            };
            let count: i64 = t.dims.iter().product();
            if usize::try_from(count).ok() != Some(values.len()) {
                return Err(format!(
                    "initializer {:?}: dims {:?} but {} values",
                    t.name,
                    t.dims,
                    values.len()
                ));
            }
            Ok(FloatTensor {
                name: t.name,
                dims: t.dims,
                values,
            })
        })
        .collect()
}

/// The model in `bytes` with its metadata entry `key` set to `value` (replacing an entry of
/// that key, keeping every other entry, the graph and its weights as they are).
///
/// # Errors
/// Bytes that do not decode as an ONNX model.
pub fn with_metadata(bytes: &[u8], key: &str, value: &str) -> Result<Vec<u8>, String> {
    let mut model = pb::ModelProto::decode(bytes).map_err(|e| e.to_string())?;
    model.metadata_props.retain(|e| e.key != key);
    model.metadata_props.push(pb::StringStringEntryProto {
        key: key.to_owned(),
        value: value.to_owned(),
    });
    Ok(model.encode_to_vec())
}

/// Builds an ONNX graph of f32 tensors node by node, in topological order.
pub struct GraphBuilder {
    graph: pb::GraphProto,
    metadata: Vec<(String, String)>,
    next: usize,
}

/// An attribute value of a node.
pub enum Attribute {
    /// A list of integers (`kernel_shape`, `pads`, `strides`, …).
    Ints(Vec<i64>),
    /// One integer (`axis`, `group`).
    Int(i64),
}

impl GraphBuilder {
    /// An empty graph named `name`.
    pub fn new(name: &str) -> Self {
        Self {
            graph: pb::GraphProto {
                name: name.to_owned(),
                ..Default::default()
            },
            metadata: Vec::new(),
            next: 0,
        }
    }

    /// Declares a graph input of `dims`.
    pub fn input(&mut self, name: &str, dims: &[i64]) -> String {
        self.graph.input.push(value_info(name, dims));
        name.to_owned()
    }

    /// Declares `value` (a node output) as the graph output `name` of `dims`, through an
    /// Identity so the output carries the contract's name.
    pub fn output(&mut self, value: &str, name: &str, dims: &[i64]) {
        self.node("Identity", &[value], Vec::new(), Some(name));
        self.graph.output.push(value_info(name, dims));
    }

    /// Adds a constant f32 tensor; returns its name.
    pub fn constant(&mut self, prefix: &str, dims: &[i64], values: &[f32]) -> String {
        let name = self.fresh(prefix);
        assert_eq!(
            dims.iter().product::<i64>() as usize,
            values.len(),
            "constant {name}: dims {dims:?} do not hold {} values",
            values.len()
        );
        self.graph.initializer.push(pb::TensorProto {
            name: name.clone(),
            dims: dims.to_vec(),
            data_type: pb::tensor_proto::DataType::Float as i32,
            raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ..Default::default()
        });
        name
    }

    /// Adds a constant i64 tensor (shapes for Reshape); returns its name.
    pub fn constant_i64(&mut self, prefix: &str, values: &[i64]) -> String {
        let name = self.fresh(prefix);
        self.graph.initializer.push(pb::TensorProto {
            name: name.clone(),
            dims: vec![values.len() as i64],
            data_type: pb::tensor_proto::DataType::Int64 as i32,
            raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
            ..Default::default()
        });
        name
    }

    /// Adds a node of `op` on `inputs`; returns its (single) output's name, `output` when
    /// given, a fresh one otherwise.
    pub fn node(
        &mut self,
        op: &str,
        inputs: &[&str],
        attributes: Vec<(&str, Attribute)>,
        output: Option<&str>,
    ) -> String {
        let out = output.map_or_else(|| self.fresh(&op.to_lowercase()), str::to_owned);
        let attribute = attributes
            .into_iter()
            .map(|(name, value)| {
                let mut a = pb::AttributeProto {
                    name: name.to_owned(),
                    ..Default::default()
                };
                match value {
                    Attribute::Ints(v) => {
                        a.r#type = pb::attribute_proto::AttributeType::Ints as i32;
                        a.ints = v;
                    }
                    Attribute::Int(v) => {
                        a.r#type = pb::attribute_proto::AttributeType::Int as i32;
                        a.i = v;
                    }
                }
                a
            })
            .collect();
        self.graph.node.push(pb::NodeProto {
            input: inputs.iter().map(|s| (*s).to_owned()).collect(),
            output: vec![out.clone()],
            name: format!("{op}_{}", self.graph.node.len()),
            op_type: op.to_owned(),
            attribute,
            ..Default::default()
        });
        out
    }

    /// Adds a `metadata_props` entry.
    pub fn metadata(&mut self, key: &str, value: &str) {
        self.metadata.push((key.to_owned(), value.to_owned()));
    }

    /// The serialised model.
    pub fn finish(self, producer: &str) -> Vec<u8> {
        pb::ModelProto {
            ir_version: IR_VERSION,
            opset_import: vec![pb::OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            producer_name: producer.to_owned(),
            producer_version: env!("CARGO_PKG_VERSION").to_owned(),
            graph: Some(self.graph),
            metadata_props: self
                .metadata
                .into_iter()
                .map(|(key, value)| pb::StringStringEntryProto { key, value })
                .collect(),
            ..Default::default()
        }
        .encode_to_vec()
    }

    fn fresh(&mut self, prefix: &str) -> String {
        self.next += 1;
        format!("{prefix}_{}", self.next)
    }
}

fn value_info(name: &str, dims: &[i64]) -> pb::ValueInfoProto {
    pb::ValueInfoProto {
        name: name.to_owned(),
        r#type: Some(pb::TypeProto {
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: pb::tensor_proto::DataType::Float as i32,
                shape: Some(pb::TensorShapeProto {
                    dim: dims
                        .iter()
                        .map(|&d| pb::tensor_shape_proto::Dimension {
                            value: Some(pb::tensor_shape_proto::dimension::Value::DimValue(d)),
                            ..Default::default()
                        })
                        .collect(),
                }),
            })),
            ..Default::default()
        }),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_built_graph_summarises_back() {
        let mut g = GraphBuilder::new("t");
        let x = g.input("x", &[1, 2, 3, 3]);
        let w = g.constant("w", &[1, 2, 1, 1], &[1.0, -1.0]);
        let y = g.node(
            "Conv",
            &[&x, &w],
            vec![("kernel_shape", Attribute::Ints(vec![1, 1]))],
            None,
        );
        g.output(&y, "y", &[1, 1, 3, 3]);
        g.metadata("k", "v");
        let summary = summarize(&g.finish("test")).unwrap();
        assert_eq!(summary.metadata["k"], "v");
        assert_eq!(
            summary.inputs,
            vec![("x".to_owned(), vec![Some(1), Some(2), Some(3), Some(3)])]
        );
        assert_eq!(summary.outputs[0].0, "y");
    }

    #[test]
    fn metadata_is_set_and_replaced_without_touching_the_graph() {
        let mut g = GraphBuilder::new("t");
        let x = g.input("x", &[1, 2]);
        let w = g.constant("w", &[1, 2], &[0.5, -2.0]);
        let y = g.node("Mul", &[&x, &w], Vec::new(), None);
        g.output(&y, "y", &[1, 2]);
        g.metadata("keep", "1");
        g.metadata("k", "old");
        let bytes = g.finish("test");
        let once = with_metadata(&bytes, "k", "new").unwrap();
        let twice = with_metadata(&once, "k", "newer").unwrap();
        let summary = summarize(&twice).unwrap();
        assert_eq!(summary.metadata.len(), 2);
        assert_eq!(summary.metadata["k"], "newer");
        assert_eq!(summary.metadata["keep"], "1");
        assert_eq!(
            read_float_initializers(&twice).unwrap(),
            read_float_initializers(&bytes).unwrap()
        );
        assert!(with_metadata(&bytes[..bytes.len() / 2], "k", "v").is_err());
    }

    #[test]
    fn truncated_bytes_are_refused() {
        let mut g = GraphBuilder::new("t");
        let x = g.input("x", &[1, 1]);
        g.output(&x, "y", &[1, 1]);
        let bytes = g.finish("test");
        assert!(summarize(&bytes[..bytes.len() / 2]).is_err());
    }
}
