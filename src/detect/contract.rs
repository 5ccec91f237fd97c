//! A model's output contract: what its input and output tensors mean, read from the ONNX
//! metadata and checked against the graph's shapes when the model is loaded — a model that
//! does not match is refused then, not misread later.
//!
//! Metadata keys (all strings):
//! - `physcell.contract`: [`SEGMENTER_CONTRACT`] or [`YOLO_CONTRACT`];
//! - `physcell.classes`: JSON `[[object_id, "name"], …]`, class 1 (segmenter) or class 0
//!   (YOLO) first;
//! - `physcell.input_size`: `"WxH"` of the input tensor;
//! - `physcell.normalization` (segmenter): JSON [`Normalization`];
//! - `physcell.confidence` (optional): JSON [`Confidence`], the score above which the model's
//!   detections were measured precise enough to act on (`physcell detect calibrate`).
//!
//! Models exported by Ultralytics carry `names` (`{0: 'a', 1: 'b'}`) and `imgsz` instead;
//! they are read as [`YOLO_CONTRACT`] with class `i` = object id `i + 1` (BOP ids start at
//! 1) unless `physcell.classes` says otherwise.

use serde::{Deserialize, Serialize};

use crate::objects::ObjectId;
use crate::onnx::model_file::ModelSummary;

/// The built-in segmenter: input RGB-D `[1, 4, H, W]`, output per-pixel class logits
/// `[1, C + 1, H, W]` (channel 0 = background).
pub const SEGMENTER_CONTRACT: &str = "physcell-segmenter-v1";
/// YOLO-style box detectors: input RGB `[1, 3, H, W]` in [0, 1] (letterboxed), output
/// `[1, 4 + C, N]`: box centre x, y, width, height in input pixels, then C class scores.
pub const YOLO_CONTRACT: &str = "yolo-boxes-v1";

/// Metadata key of the contract name.
pub const KEY_CONTRACT: &str = "physcell.contract";
/// Metadata key of the class list.
pub const KEY_CLASSES: &str = "physcell.classes";
/// Metadata key of the input size.
pub const KEY_INPUT_SIZE: &str = "physcell.input_size";
/// Metadata key of the segmenter's input normalisation.
pub const KEY_NORMALIZATION: &str = "physcell.normalization";

/// Metadata key of the calibrated confidence threshold.
pub const KEY_CONFIDENCE: &str = "physcell.confidence";

/// What a detection's score means, measured: on `dataset`'s `images`, the detections scored
/// at least `threshold` were `precision` precise (true at IoU ≥ 0.5) and found `recall` of
/// the instances at least 10 % visible. `threshold` is the lowest score that reached
/// `target_precision`: the daemon publishes only detections above it as confident.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Confidence {
    /// Lowest score a confident detection has.
    pub threshold: f64,
    /// Precision asked for.
    pub target_precision: f64,
    /// Precision of the detections at or above `threshold`.
    pub precision: f64,
    /// Fraction of the instances they found.
    pub recall: f64,
    /// The validation set, as given to `detect calibrate`.
    pub dataset: String,
    /// Images it holds.
    pub images: usize,
}

impl Confidence {
    /// The model's calibration, when it has one.
    ///
    /// # Errors
    /// A `physcell.confidence` entry that does not parse or whose threshold is not in [0, 1].
    pub fn from_summary(model: &ModelSummary) -> Result<Option<Self>, String> {
        let Some(text) = model.metadata.get(KEY_CONFIDENCE) else {
            return Ok(None);
        };
        let confidence: Confidence =
            serde_json::from_str(text).map_err(|e| format!("{KEY_CONFIDENCE}: {e}"))?;
        if !(0.0..=1.0).contains(&confidence.threshold) {
            return Err(format!(
                "{KEY_CONFIDENCE}: threshold {} is not in [0, 1]",
                confidence.threshold
            ));
        }
        Ok(Some(confidence))
    }
}

/// How the segmenter's input channels are scaled: `(rgb / 255 - mean) / std` per colour,
/// `(depth_m - depth_mean_m) / depth_std_m` for depth, and 0 where depth is missing. With
/// `per_image_rgb`, each colour channel is instead standardised by its own mean and
/// standard deviation over the image, which takes exposure and white balance — the largest
/// differences between rendered training images and a camera — out of the input.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Standardise each colour channel over the image (ignores `rgb_mean`, `rgb_std`).
    #[serde(default)]
    pub per_image_rgb: bool,
    /// Per-channel colour mean, in [0, 1] units.
    pub rgb_mean: [f32; 3],
    /// Per-channel colour standard deviation.
    pub rgb_std: [f32; 3],
    /// Depth mean, metres.
    pub depth_mean_m: f32,
    /// Depth standard deviation, metres.
    pub depth_std_m: f32,
}

impl Default for Normalization {
    /// Values for tabletop cells seen from 0.3–1 m.
    fn default() -> Self {
        Self {
            per_image_rgb: true,
            rgb_mean: [0.5; 3],
            rgb_std: [0.25; 3],
            depth_mean_m: 0.6,
            depth_std_m: 0.2,
        }
    }
}

/// The classes of a model, in output order.
#[derive(Debug, Clone, PartialEq)]
pub struct Classes {
    /// Object of each class.
    pub ids: Vec<ObjectId>,
    /// Name of each class.
    pub names: Vec<String>,
}

impl Classes {
    /// The `physcell.classes` JSON of these classes.
    pub fn to_json(&self) -> String {
        let pairs: Vec<(u32, &str)> = self
            .ids
            .iter()
            .zip(&self.names)
            .map(|(id, n)| (id.0, n.as_str()))
            .collect();
        serde_json::to_string(&pairs).expect("pairs serialise")
    }

    fn from_json(text: &str) -> Result<Self, String> {
        let pairs: Vec<(u32, String)> =
            serde_json::from_str(text).map_err(|e| format!("{KEY_CLASSES}: {e}"))?;
        if pairs.is_empty() {
            return Err(format!("{KEY_CLASSES}: no classes"));
        }
        Ok(Self {
            ids: pairs.iter().map(|(id, _)| ObjectId(*id)).collect(),
            names: pairs.into_iter().map(|(_, n)| n).collect(),
        })
    }

    /// How many.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
}

/// A model's contract, validated against its graph.
#[derive(Debug, Clone, PartialEq)]
pub enum Contract {
    /// [`SEGMENTER_CONTRACT`].
    Segmenter {
        /// Classes 1..=C.
        classes: Classes,
        /// Input width.
        width: usize,
        /// Input height.
        height: usize,
        /// Input scaling.
        normalization: Normalization,
    },
    /// [`YOLO_CONTRACT`].
    Yolo {
        /// Classes 0..C.
        classes: Classes,
        /// Input width.
        width: usize,
        /// Input height.
        height: usize,
        /// Candidate boxes per inference.
        candidates: usize,
    },
}

impl Contract {
    /// `physcell-segmenter-v1` or `yolo-boxes-v1`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Segmenter { .. } => SEGMENTER_CONTRACT,
            Self::Yolo { .. } => YOLO_CONTRACT,
        }
    }

    /// The classes.
    pub fn classes(&self) -> &Classes {
        match self {
            Self::Segmenter { classes, .. } | Self::Yolo { classes, .. } => classes,
        }
    }

    /// The input tensor's dims.
    pub fn input_dims(&self) -> [usize; 4] {
        match self {
            Self::Segmenter { width, height, .. } => [1, 4, *height, *width],
            Self::Yolo { width, height, .. } => [1, 3, *height, *width],
        }
    }

    /// Reads and checks the contract of a model.
    ///
    /// # Errors
    /// A message naming the missing key, the malformed value or the shape that does not
    /// match the contract.
    pub fn from_summary(model: &ModelSummary) -> Result<Self, String> {
        let meta = &model.metadata;
        let name = match meta.get(KEY_CONTRACT) {
            Some(name) => name.as_str(),
            None if meta.contains_key("names") => YOLO_CONTRACT,
            None => {
                return Err(format!(
                    "no {KEY_CONTRACT} metadata (and no Ultralytics `names`): not a detector \
                     this tool knows how to read"
                ));
            }
        };
        let [(input_name, input)] = model.inputs.as_slice() else {
            return Err(format!("{} inputs; a detector has one", model.inputs.len()));
        };
        let [(output_name, output)] = model.outputs.as_slice() else {
            return Err(format!(
                "{} outputs; a detector has one",
                model.outputs.len()
            ));
        };
        let fixed = |dims: &[Option<i64>], what: &str| -> Result<Vec<usize>, String> {
            dims.iter()
                .map(|d| d.filter(|&n| n > 0).map(|n| n as usize))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| format!("{what}: dims {dims:?} are not all fixed"))
        };
        let input = fixed(input, &format!("input {input_name:?}"))?;
        let output = fixed(output, &format!("output {output_name:?}"))?;
        match name {
            SEGMENTER_CONTRACT => {
                let classes = Classes::from_json(
                    meta.get(KEY_CLASSES)
                        .ok_or(format!("no {KEY_CLASSES} metadata"))?,
                )?;
                let normalization: Normalization = serde_json::from_str(
                    meta.get(KEY_NORMALIZATION)
                        .ok_or(format!("no {KEY_NORMALIZATION} metadata"))?,
                )
                .map_err(|e| format!("{KEY_NORMALIZATION}: {e}"))?;
                let [1, 4, h, w] = input[..] else {
                    return Err(format!(
                        "input {input_name:?} is {input:?}; {SEGMENTER_CONTRACT} takes [1, 4, H, W]"
                    ));
                };
                let expected = [1, classes.len() + 1, h, w];
                if output != expected {
                    return Err(format!(
                        "output {output_name:?} is {output:?}; {SEGMENTER_CONTRACT} with {} classes \
                         on a {w}×{h} input gives {expected:?}",
                        classes.len()
                    ));
                }
                check_input_size(meta.get(KEY_INPUT_SIZE), w, h)?;
                Ok(Self::Segmenter {
                    classes,
                    width: w,
                    height: h,
                    normalization,
                })
            }
            YOLO_CONTRACT => {
                let [1, 3, h, w] = input[..] else {
                    return Err(format!(
                        "input {input_name:?} is {input:?}; {YOLO_CONTRACT} takes [1, 3, H, W]"
                    ));
                };
                let [1, rows, candidates] = output[..] else {
                    return Err(format!(
                        "output {output_name:?} is {output:?}; {YOLO_CONTRACT} gives [1, 4 + C, N]"
                    ));
                };
                let classes = match meta.get(KEY_CLASSES) {
                    Some(text) => Classes::from_json(text)?,
                    None => ultralytics_names(meta.get("names"), rows.saturating_sub(4))?,
                };
                if rows != 4 + classes.len() {
                    return Err(format!(
                        "output {output_name:?} is {output:?}: {rows} rows, but 4 + {} classes",
                        classes.len()
                    ));
                }
                Ok(Self::Yolo {
                    classes,
                    width: w,
                    height: h,
                    candidates,
                })
            }
            other => Err(format!(
                "{KEY_CONTRACT} = {other:?}; known: {SEGMENTER_CONTRACT}, {YOLO_CONTRACT}"
            )),
        }
    }
}

fn check_input_size(recorded: Option<&String>, w: usize, h: usize) -> Result<(), String> {
    match recorded {
        Some(text) if *text != format!("{w}x{h}") => Err(format!(
            "{KEY_INPUT_SIZE} = {text:?}, but the input tensor is {w}x{h}"
        )),
        _ => Ok(()),
    }
}

/// Classes from Ultralytics' `names` (`{0: 'person', 1: 'bicycle'}`), ids `i + 1`; plain
/// `class_i` names when the key is missing.
fn ultralytics_names(names: Option<&String>, count: usize) -> Result<Classes, String> {
    let list: Vec<String> = match names {
        None => (0..count).map(|i| format!("class_{i}")).collect(),
        Some(text) => {
            let body = text.trim().trim_start_matches('{').trim_end_matches('}');
            let mut list = Vec::new();
            for (k, entry) in body.split(',').filter(|e| !e.trim().is_empty()).enumerate() {
                let (index, name) = entry
                    .split_once(':')
                    .ok_or_else(|| format!("names: entry {entry:?} is not `index: 'name'`"))?;
                if index.trim().parse::<usize>() != Ok(k) {
                    return Err(format!("names: entry {k} has index {:?}", index.trim()));
                }
                list.push(name.trim().trim_matches(['\'', '"']).to_owned());
            }
            if list.len() != count {
                return Err(format!(
                    "names lists {} classes, but the output has {count} class rows",
                    list.len()
                ));
            }
            list
        }
    };
    if list.is_empty() {
        return Err("a YOLO output with no class rows".into());
    }
    Ok(Classes {
        ids: (1..=count as u32).map(ObjectId).collect(),
        names: list,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn summary(meta: &[(&str, &str)], input: &[i64], output: &[i64]) -> ModelSummary {
        ModelSummary {
            metadata: meta
                .iter()
                .map(|(k, v)| ((*k).to_owned(), (*v).to_owned()))
                .collect::<BTreeMap<_, _>>(),
            inputs: vec![("x".into(), input.iter().map(|&d| Some(d)).collect())],
            outputs: vec![("y".into(), output.iter().map(|&d| Some(d)).collect())],
        }
    }

    fn segmenter_meta() -> Vec<(&'static str, &'static str)> {
        vec![
            (KEY_CONTRACT, SEGMENTER_CONTRACT),
            (KEY_CLASSES, r#"[[3,"a"],[5,"b"]]"#),
            (KEY_INPUT_SIZE, "16x8"),
            (
                KEY_NORMALIZATION,
                r#"{"rgb_mean":[0.5,0.5,0.5],"rgb_std":[0.25,0.25,0.25],"depth_mean_m":0.6,"depth_std_m":0.2}"#,
            ),
        ]
    }

    #[test]
    fn a_matching_segmenter_is_read() {
        let c = Contract::from_summary(&summary(&segmenter_meta(), &[1, 4, 8, 16], &[1, 3, 8, 16]))
            .unwrap();
        assert_eq!(c.classes().ids, vec![ObjectId(3), ObjectId(5)]);
        assert_eq!(c.input_dims(), [1, 4, 8, 16]);
    }

    #[test]
    fn wrong_shapes_are_refused_with_the_shape_named() {
        let bad_channels =
            Contract::from_summary(&summary(&segmenter_meta(), &[1, 3, 8, 16], &[1, 3, 8, 16]))
                .unwrap_err();
        assert!(bad_channels.contains("[1, 3, 8, 16]"), "{bad_channels}");
        let bad_classes =
            Contract::from_summary(&summary(&segmenter_meta(), &[1, 4, 8, 16], &[1, 4, 8, 16]))
                .unwrap_err();
        assert!(bad_classes.contains("2 classes"), "{bad_classes}");
        let bad_size = Contract::from_summary(&summary(
            &segmenter_meta(),
            &[1, 4, 16, 16],
            &[1, 3, 16, 16],
        ))
        .unwrap_err();
        assert!(bad_size.contains("16x8"), "{bad_size}");
        let none =
            Contract::from_summary(&summary(&[], &[1, 4, 8, 16], &[1, 3, 8, 16])).unwrap_err();
        assert!(none.contains(KEY_CONTRACT), "{none}");
    }

    #[test]
    fn ultralytics_metadata_reads_as_yolo() {
        let c = Contract::from_summary(&summary(
            &[("names", "{0: 'mug', 1: 'box'}"), ("imgsz", "[64, 64]")],
            &[1, 3, 64, 64],
            &[1, 6, 84],
        ))
        .unwrap();
        assert_eq!(c.name(), YOLO_CONTRACT);
        assert_eq!(c.classes().names, vec!["mug", "box"]);
        assert_eq!(c.classes().ids, vec![ObjectId(1), ObjectId(2)]);
        let wrong = Contract::from_summary(&summary(
            &[("names", "{0: 'mug', 1: 'box'}")],
            &[1, 3, 64, 64],
            &[1, 7, 84],
        ))
        .unwrap_err();
        assert!(wrong.contains("3 class rows"), "{wrong}");
    }

    #[test]
    fn confidence_is_optional_and_checked() {
        let none = summary(&[], &[1, 4, 96, 128], &[1, 3, 96, 128]);
        assert_eq!(Confidence::from_summary(&none).unwrap(), None);
        let text = r#"{"threshold":0.62,"target_precision":0.9,"precision":0.91,"recall":0.7,"dataset":"val","images":150}"#;
        let ok = summary(
            &[(KEY_CONFIDENCE, text)],
            &[1, 4, 96, 128],
            &[1, 3, 96, 128],
        );
        let c = Confidence::from_summary(&ok).unwrap().unwrap();
        assert_eq!(c.threshold, 0.62);
        assert_eq!(c.images, 150);
        let bad = text.replace("0.62", "1.5");
        let out = summary(
            &[(KEY_CONFIDENCE, &bad)],
            &[1, 4, 96, 128],
            &[1, 3, 96, 128],
        );
        let err = Confidence::from_summary(&out).unwrap_err();
        assert!(err.contains("1.5") && err.contains(KEY_CONFIDENCE), "{err}");
        let garbled = summary(&[(KEY_CONFIDENCE, "{")], &[1, 4, 96, 128], &[1, 3, 96, 128]);
        assert!(Confidence::from_summary(&garbled).is_err());
    }
}
