//! Training images for the segmenter: every image of the given BOP datasets' split, kept in
//! memory at a reduced *store* resolution (a little larger than the network's input, so
//! that random crops still cover most of the view), with per-pixel class indices from the
//! `class/` images — or from the visible masks where a dataset has none.

use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use rayon::prelude::*;

use crate::dataset::bop::BopError;
use crate::dataset::labels::UNLABELED_CLASS;
use crate::dataset::reader::{BopDataset, SceneReader};
use crate::detect::contract::Classes;
use crate::detect::segmenter::{ReducedImage, labels_at, reduce_image};
use crate::objects::ObjectId;

/// One image at store resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Colour and depth.
    pub image: ReducedImage,
    /// Class index per pixel (0 = background, `k` = `classes.ids[k - 1]`,
    /// [`IGNORED_LABEL`] = left out of the loss).
    pub labels: Vec<u8>,
}

/// The label of a pixel training leaves out: an object the image's labels do not name
/// ([`UNLABELED_CLASS`] in the class image). Hence at most 254 classes.
pub const IGNORED_LABEL: u8 = u8::MAX;

/// Every training image, at `width × height`.
#[derive(Debug, Clone)]
pub struct TrainingSet {
    /// The images.
    pub samples: Vec<Sample>,
    /// Store width.
    pub width: usize,
    /// Store height.
    pub height: usize,
    /// The classes, sorted by object id.
    pub classes: Classes,
    /// `(dataset, images)` per dataset, for the model's provenance.
    pub sources: Vec<(PathBuf, usize)>,
}

/// Why the training set could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TrainingDataError {
    /// A dataset file.
    #[error(transparent)]
    Dataset(#[from] BopError),
    /// Datasets that do not fit together or hold nothing to learn from.
    #[error("{0}")]
    Invalid(String),
}

/// The classes of the datasets: the union of their `models_info.json` ids, named
/// `obj_NNNNNN`; at most 254.
///
/// # Errors
/// A dataset without `models_info.json` or too many objects.
pub fn dataset_classes(datasets: &[BopDataset]) -> Result<Classes, TrainingDataError> {
    let mut ids: Vec<ObjectId> = Vec::new();
    for data in datasets {
        let info = data.models_info().ok_or_else(|| {
            TrainingDataError::Invalid(format!(
                "{}: no models_info.json; the trainer takes its classes from it",
                data.models_info_path().display()
            ))
        })?;
        ids.extend(info.keys().copied());
    }
    ids.sort();
    ids.dedup();
    if ids.is_empty() || ids.len() >= usize::from(IGNORED_LABEL) {
        return Err(TrainingDataError::Invalid(format!(
            "{} object classes; the segmenter takes 1 to 254",
            ids.len()
        )));
    }
    Ok(Classes {
        names: ids.iter().map(|id| format!("obj_{:06}", id.0)).collect(),
        ids,
    })
}

/// Reads split `split` of every dataset in `roots` at `width × height`, in dataset, scene
/// and image order (images in parallel).
///
/// # Errors
/// Unreadable files (named), a split without images, an instance of an object that is not
/// among the classes.
pub fn load_training_set(
    roots: &[PathBuf],
    split: &str,
    width: usize,
    height: usize,
    progress: &ProgressBar,
) -> Result<TrainingSet, TrainingDataError> {
    let datasets = roots
        .iter()
        .map(BopDataset::open)
        .collect::<Result<Vec<_>, _>>()?;
    let classes = dataset_classes(&datasets)?;
    let mut jobs: Vec<(usize, SceneReader, u32)> = Vec::new();
    for (d, data) in datasets.iter().enumerate() {
        for &scene in data.scenes(split) {
            let reader = data.open_scene(split, scene)?;
            let ims: Vec<u32> = reader.image_ids().collect();
            jobs.extend(ims.into_iter().map(|im| (d, reader.clone(), im)));
        }
    }
    let mut sources: Vec<(PathBuf, usize)> = roots.iter().map(|r| (r.clone(), 0)).collect();
    for (d, _, _) in &jobs {
        sources[*d].1 += 1;
    }
    if let Some((root, _)) = sources.iter().find(|(_, n)| *n == 0) {
        return Err(TrainingDataError::Invalid(format!(
            "{}: no images in split {split:?}",
            root.display()
        )));
    }
    progress.set_length(jobs.len() as u64);
    let samples = jobs
        .par_iter()
        .map(|(_, reader, im)| {
            let sample = load_sample(reader, *im, &classes, width, height);
            progress.inc(1);
            sample
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(TrainingSet {
        samples,
        width,
        height,
        classes,
        sources,
    })
}

fn load_sample(
    reader: &SceneReader,
    im: u32,
    classes: &Classes,
    width: usize,
    height: usize,
) -> Result<Sample, TrainingDataError> {
    let frame = reader.load_frame(im)?;
    let (fw, fh) = (
        frame.intrinsics.width as usize,
        frame.intrinsics.height as usize,
    );
    let index_of = |id: u32, what: &Path| -> Result<u8, TrainingDataError> {
        match classes.ids.iter().position(|c| c.0 == id) {
            Some(k) => Ok(k as u8 + 1),
            None => Err(TrainingDataError::Invalid(format!(
                "{}: object {id} is not in models_info.json",
                what.display()
            ))),
        }
    };
    let full_labels: Vec<u8> = match reader.load_class(im)? {
        Some((_, _, ids)) => {
            let path = reader.class_path(im);
            let mut table = std::collections::BTreeMap::new();
            ids.iter()
                .map(|&id| match id {
                    0 => Ok::<u8, TrainingDataError>(0),
                    UNLABELED_CLASS => Ok(IGNORED_LABEL),
                    id => match table.get(&id) {
                        Some(&k) => Ok(k),
                        None => {
                            let k = index_of(u32::from(id), &path)?;
                            table.insert(id, k);
                            Ok(k)
                        }
                    },
                })
                .collect::<Result<_, _>>()?
        }
        None => {
            let mut labels = vec![0u8; fw * fh];
            let gts = reader
                .annotations()
                .gt
                .get(&im)
                .cloned()
                .unwrap_or_default();
            for (k, gt) in gts.iter().enumerate() {
                let class = index_of(gt.obj_id, &reader.mask_visib_path(im, k))?;
                if let Some(mask) = reader.load_masks(im, k)?.visib {
                    for (l, _) in labels.iter_mut().zip(&mask.pixels).filter(|(_, m)| **m) {
                        *l = class;
                    }
                }
            }
            labels
        }
    };
    let reduced = reduce_image(
        &frame.rgb,
        &frame.depth,
        frame.intrinsics.depth_scale,
        (fw, fh),
        (width, height),
    );
    Ok(Sample {
        image: reduced,
        labels: labels_at(&full_labels, fw, fh, width, height),
    })
}
