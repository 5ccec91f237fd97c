//! Scoring a BOP results file against a dataset's ground truth: every image of a split, its
//! estimates matched per object to the annotated instances, each match scored with the pose
//! errors and VSD. Works on any BOP dataset: the objects come from its own `models/`.
//!
//! Which instances count (the BOP toolkit's rule): those at least
//! [`EvalOptions::min_visib_fract`] visible (all of them when the scene has no
//! `scene_gt_info.json`). Estimates are matched against every annotated instance, and one
//! matched to an instance too hidden to count is neither scored nor a false positive.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::matching::{match_closest, match_one_to_one};
use super::metrics::{ScoringModel, ScoringModelError};
use super::missed::EstimateDetections;
use super::overlay::{draw_overlay, write_overlay};
use super::report::{EvalReport, InstanceScore, Unmatched};
use super::vsd::{VsdOptions, VsdWorkspace};
use crate::camera::RgbdFrame;
use crate::dataset::bop::BopError;
use crate::dataset::eval_scenes::read_scene_meta;
use crate::dataset::models::{BopModelsError, load_bop_objects};
use crate::dataset::reader::{BopDataset, SceneReader};
use crate::dataset::results::{NumberedRow, ResultRow, read_results_numbered};
use crate::objects::{ObjectId, ObjectLibrary, ObjectModel};
use crate::pose::shape_symmetry::shape_symmetries;
use crate::render::{Instance, RenderError, Renderer};

/// How far a turned shape's surface may lie from itself and still count as a symmetry, m:
/// 2 mm, below the depth noise of the `real` domain.
pub const SHAPE_TOLERANCE: f64 = 0.002;

/// What to evaluate and how.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// The split folder whose scenes the results are for. Default `test`.
    pub split: String,
    /// VSD's tolerances and threshold.
    pub vsd: VsdOptions,
    /// Instances less visible than this fraction are not evaluated. Default 0.1, the BOP
    /// benchmark's: below it there is too little of the object to estimate from.
    pub min_visib_fract: f64,
    /// Where to write overlay images (`{scene_id:06}_{im_id:06}.png` per image with
    /// estimates); none when `None`.
    pub overlays: Option<PathBuf>,
    /// Which poses count as the same. Default [`SymmetrySource::Declared`].
    pub symmetries: SymmetrySource,
    /// Only the first this many images of each scene (in id order), as `estimate
    /// --max-images` ran; `None` for all.
    pub max_images: Option<usize>,
    /// How estimates are matched to instances. Default [`MatchingRule::OneToOne`].
    pub matching: MatchingRule,
    /// The estimate's account of its detections (`estimate --json`), to say why each missed
    /// instance was missed; `None` leaves the reasons out.
    pub detections: Option<EstimateDetections>,
}

/// How estimates are matched to annotated instances of their object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MatchingRule {
    /// The BOP rule (`match_one_to_one`): in order of score, each estimate takes its
    /// nearest free instance. What a method's results are scored with.
    #[default]
    OneToOne,
    /// Each instance takes its nearest estimate whatever the scores (`match_closest`): run
    /// on all of a method's candidates, the best that choosing among them could score.
    Closest,
}

/// Where the symmetries that errors are taken up to come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SymmetrySource {
    /// The dataset's `models_info.json` (the BOP convention: symmetries of the appearance,
    /// texture included).
    #[default]
    Declared,
    /// Those joined with the symmetries of the mesh's shape
    /// ([`crate::pose::shape_symmetry`]): what a depth-only estimate can be held to, since a
    /// textured box turned half a turn gives the same depth.
    Shape,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            split: "test".into(),
            vsd: VsdOptions::default(),
            min_visib_fract: 0.1,
            overlays: None,
            symmetries: SymmetrySource::Declared,
            max_images: None,
            matching: MatchingRule::OneToOne,
            detections: None,
        }
    }
}

impl EvalOptions {
    /// Sets [`EvalOptions::split`].
    pub fn with_split(mut self, split: impl Into<String>) -> Self {
        self.split = split.into();
        self
    }

    /// Sets [`EvalOptions::overlays`].
    pub fn with_overlays(mut self, dir: impl Into<PathBuf>) -> Self {
        self.overlays = Some(dir.into());
        self
    }
}

/// Why an evaluation could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// A dataset or results file is missing or malformed (the error names it).
    #[error(transparent)]
    Dataset(#[from] BopError),
    /// The dataset's models could not be loaded.
    #[error(transparent)]
    Models(#[from] BopModelsError),
    /// A model has no surface to score against.
    #[error(transparent)]
    Scoring(#[from] ScoringModelError),
    /// The split has no scene.
    #[error("{}: no scenes in split {split:?}", root.display())]
    NoScenes {
        /// The dataset root.
        root: PathBuf,
        /// The split.
        split: String,
    },
    /// A results row does not fit the dataset.
    #[error("{}: line {line}: {message}", path.display())]
    Row {
        /// The results file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong (naming the scene, image or object).
        message: String,
    },
    /// An image could not be rendered for scoring or overlay.
    #[error("scene {scene_id} image {im_id}: {source}")]
    Render {
        /// Scene id.
        scene_id: u32,
        /// Image id.
        im_id: u32,
        /// Why.
        source: RenderError,
    },
}

/// The scored outcome of an evaluation, before it is summarised.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Evaluation {
    /// Images evaluated.
    pub images: usize,
    /// Every matched instance, in scene, image, object order.
    pub scores: Vec<InstanceScore>,
    /// Missed instances and false positives, by category.
    pub unmatched: Unmatched,
}

impl Evaluation {
    /// The means per category and overall (VSD recall against `vsd_threshold`).
    pub fn report(&self, method: &str, vsd_threshold: f64) -> EvalReport {
        EvalReport::new(
            method,
            self.images,
            &self.scores,
            &self.unmatched,
            vsd_threshold,
        )
    }
}

/// One scene, read once.
struct Scene {
    id: u32,
    reader: SceneReader,
    category: Option<String>,
}

/// A prepared evaluation: models loaded, results read and checked against the dataset.
pub struct EvalJob {
    library: ObjectLibrary,
    models: BTreeMap<ObjectId, ScoringModel>,
    scenes: Vec<Scene>,
    /// Estimates per (scene, image).
    estimates: BTreeMap<(u32, u32), Vec<ResultRow>>,
    options: EvalOptions,
}

/// One image to score, with what a worker needs.
struct ImageTask<'a> {
    scene: &'a Scene,
    im_id: u32,
}

/// What one image contributed.
#[derive(Default)]
struct ImageOutcome {
    scores: Vec<InstanceScore>,
    missed: usize,
    false_positives: usize,
    /// Why each missed instance was missed (with [`EvalOptions::detections`]).
    missed_reasons: Vec<String>,
}

/// A worker's reusable state.
#[derive(Default)]
struct Workspace {
    vsd: VsdWorkspace,
    overlay: Renderer,
}

impl EvalJob {
    /// Opens the split's scenes, loads the dataset's models and reads `results` (BOP CSV).
    ///
    /// # Errors
    /// A missing or malformed file (named), a split without scenes, or a results row for a
    /// scene, image or object the dataset does not have (named with its line).
    pub fn prepare(
        dataset: &BopDataset,
        results: &Path,
        options: EvalOptions,
    ) -> Result<Self, EvalError> {
        let scene_ids = dataset.scenes(&options.split);
        if scene_ids.is_empty() {
            return Err(EvalError::NoScenes {
                root: dataset.root().to_path_buf(),
                split: options.split.clone(),
            });
        }
        let rows = read_results_numbered(results)?;
        let library = load_bop_objects(dataset)?;
        let models = library
            .objects()
            .iter()
            .map(|o| {
                let model = match options.symmetries {
                    SymmetrySource::Declared => ScoringModel::new(o)?,
                    SymmetrySource::Shape => {
                        let shape = shape_symmetries(&o.mesh, SHAPE_TOLERANCE);
                        let model = ScoringModel::new(&ObjectModel {
                            symmetries: shape.joined_with(&o.symmetries),
                            ..o.clone()
                        })?;
                        if shape.sphere_centre.is_some() {
                            model.with_any_rotation()
                        } else {
                            model
                        }
                    }
                };
                Ok((o.id, model))
            })
            .collect::<Result<BTreeMap<_, _>, ScoringModelError>>()?;
        let scenes = scene_ids
            .iter()
            .map(|&id| {
                let reader = dataset.open_scene(&options.split, id)?;
                let category = read_scene_meta(reader.dir())?.map(|m| m.category);
                Ok(Scene {
                    id,
                    reader,
                    category,
                })
            })
            .collect::<Result<Vec<_>, BopError>>()?;
        let mut estimates: BTreeMap<(u32, u32), Vec<ResultRow>> = BTreeMap::new();
        for NumberedRow { line, row } in rows {
            let bad = |message: String| EvalError::Row {
                path: results.to_path_buf(),
                line,
                message,
            };
            let Some(scene) = scenes.iter().find(|s| s.id == row.scene_id) else {
                return Err(bad(format!(
                    "scene {} is not in split {:?} of {}",
                    row.scene_id,
                    options.split,
                    dataset.root().display()
                )));
            };
            if !scene.reader.annotations().camera.contains_key(&row.im_id) {
                return Err(bad(format!(
                    "scene {} has no image {} (not in its scene_camera.json)",
                    row.scene_id, row.im_id
                )));
            }
            if !models.contains_key(&ObjectId(row.obj_id)) {
                return Err(bad(format!(
                    "obj_id {} has no model in {}",
                    row.obj_id,
                    dataset.root().join("models").display()
                )));
            }
            let pose = &row.pose;
            let finite = pose.rotation.coords.iter().all(|v| v.is_finite())
                && pose.translation.vector.iter().all(|v| v.is_finite());
            if !finite {
                return Err(bad("the pose is not finite (R is not a rotation?)".into()));
            }
            estimates
                .entry((row.scene_id, row.im_id))
                .or_default()
                .push(row);
        }
        Ok(EvalJob {
            library,
            models,
            scenes,
            estimates,
            options,
        })
    }

    /// Images to evaluate: every image (or the first `max_images`) of every scene of the split.
    pub fn images(&self) -> usize {
        self.scenes.iter().map(|s| self.image_ids(s).count()).sum()
    }

    fn image_ids<'s>(&self, scene: &'s Scene) -> impl Iterator<Item = u32> + 's {
        scene
            .reader
            .image_ids()
            .take(self.options.max_images.unwrap_or(usize::MAX))
    }

    /// Scores every image, in parallel; `on_image` is called after each.
    ///
    /// # Errors
    /// An image that cannot be read or rendered, or an overlay that cannot be written.
    pub fn run(&self, on_image: &(dyn Fn() + Sync)) -> Result<Evaluation, EvalError> {
        let tasks: Vec<ImageTask<'_>> = self
            .scenes
            .iter()
            .flat_map(|scene| {
                self.image_ids(scene)
                    .map(move |im_id| ImageTask { scene, im_id })
            })
            .collect();
        let outcomes = tasks
            .par_iter()
            .map_init(Workspace::default, |ws, task| {
                let outcome = self.score_image(ws, task);
                on_image();
                outcome
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut evaluation = Evaluation {
            images: tasks.len(),
            ..Evaluation::default()
        };
        for (task, outcome) in tasks.iter().zip(outcomes) {
            let category = &task.scene.category;
            evaluation.scores.extend(outcome.scores);
            let u = &mut evaluation.unmatched;
            u.missed
                .extend(std::iter::repeat_n(category.clone(), outcome.missed));
            u.false_positives.extend(std::iter::repeat_n(
                category.clone(),
                outcome.false_positives,
            ));
            for reason in outcome.missed_reasons {
                *u.missed_reasons.entry(reason).or_default() += 1;
            }
        }
        Ok(evaluation)
    }

    fn score_image(
        &self,
        ws: &mut Workspace,
        task: &ImageTask<'_>,
    ) -> Result<ImageOutcome, EvalError> {
        let (scene, im_id) = (task.scene, task.im_id);
        let annotations = scene.reader.annotations();
        let gts = annotations.gt.get(&im_id).map_or(&[][..], Vec::as_slice);
        let infos = annotations.gt_info.get(&im_id);
        let counts = |k: usize| {
            infos
                .and_then(|i| i.get(k))
                .is_none_or(|i| i.visib_fract >= self.options.min_visib_fract)
        };
        let estimates = self
            .estimates
            .get(&(scene.id, im_id))
            .map_or(&[][..], Vec::as_slice);
        let mut outcome = ImageOutcome::default();
        let detections = self
            .options
            .detections
            .as_ref()
            .map(|d| d.get(&(scene.id, im_id)).cloned().unwrap_or_default());
        let miss = |outcome: &mut ImageOutcome, k: usize| {
            outcome.missed += 1;
            if let Some(d) = &detections {
                let bbox = infos
                    .and_then(|i| i.get(k))
                    .map_or([0; 4], |i| i.bbox_visib);
                outcome
                    .missed_reasons
                    .push(d.reason_missed(gts[k].obj_id, bbox).to_owned());
            }
        };
        if estimates.is_empty() {
            for k in (0..gts.len()).filter(|&k| counts(k)) {
                miss(&mut outcome, k);
            }
            return Ok(outcome);
        }
        let frame = scene.reader.load_frame(im_id)?;
        let render_error = |source| EvalError::Render {
            scene_id: scene.id,
            im_id,
            source,
        };
        let mut obj_ids: Vec<u32> = gts
            .iter()
            .map(|g| g.obj_id)
            .chain(estimates.iter().map(|e| e.obj_id))
            .collect();
        obj_ids.sort_unstable();
        obj_ids.dedup();
        for obj_id in obj_ids {
            let instances: Vec<usize> = (0..gts.len())
                .filter(|&k| gts[k].obj_id == obj_id)
                .collect();
            let mine: Vec<&ResultRow> = estimates.iter().filter(|e| e.obj_id == obj_id).collect();
            // Every estimate's object has a model (checked by `prepare`); an annotated object
            // without one can only be missed.
            let Some((object, model)) = self.object(obj_id) else {
                for &k in instances.iter().filter(|&&k| counts(k)) {
                    miss(&mut outcome, k);
                }
                continue;
            };
            let cost = |e: usize, g: usize| model.add_s(&mine[e].pose, &gts[instances[g]].pose());
            let matching = match self.options.matching {
                MatchingRule::OneToOne => {
                    let scores: Vec<f64> = mine.iter().map(|e| e.score).collect();
                    match_one_to_one(&scores, instances.len(), cost)
                }
                MatchingRule::Closest => match_closest(mine.len(), instances.len(), cost),
            };
            outcome.false_positives += matching.false_positives.len();
            for &g in matching.missed.iter().filter(|&&g| counts(instances[g])) {
                miss(&mut outcome, instances[g]);
            }
            for &(e, g) in &matching.pairs {
                let k = instances[g];
                if !counts(k) {
                    continue;
                }
                let estimate = mine[e];
                let truth = gts[k].pose();
                let vsd = ws
                    .vsd
                    .error(
                        &frame,
                        &object.mesh,
                        &estimate.pose,
                        &truth,
                        &self.options.vsd,
                    )
                    .map_err(render_error)?;
                outcome.scores.push(InstanceScore {
                    scene_id: scene.id,
                    im_id,
                    obj_id,
                    gt_index: k,
                    score: estimate.score,
                    errors: model.errors(&estimate.pose, &truth),
                    vsd,
                    visib_fract: infos.and_then(|i| i.get(k)).map(|i| i.visib_fract),
                    category: scene.category.clone(),
                });
            }
        }
        if let Some(dir) = &self.options.overlays {
            self.write_overlay(ws, dir, scene.id, im_id, &frame, estimates)?;
        }
        Ok(outcome)
    }

    /// An object's model and its scoring data.
    fn object(&self, obj_id: u32) -> Option<(&ObjectModel, &ScoringModel)> {
        let id = ObjectId(obj_id);
        Some((self.library.get(id)?, self.models.get(&id)?))
    }

    fn write_overlay(
        &self,
        ws: &mut Workspace,
        dir: &Path,
        scene_id: u32,
        im_id: u32,
        frame: &RgbdFrame,
        estimates: &[ResultRow],
    ) -> Result<(), EvalError> {
        let instances: Vec<Instance<'_>> = estimates
            .iter()
            .filter_map(|e| {
                let (object, _) = self.object(e.obj_id)?;
                Some(Instance::new(&object.mesh, e.pose, 1))
            })
            .collect();
        let rgb = draw_overlay(&mut ws.overlay, frame, &instances).map_err(|source| {
            EvalError::Render {
                scene_id,
                im_id,
                source,
            }
        })?;
        write_overlay(
            &dir.join(format!("{scene_id:06}_{im_id:06}.png")),
            frame,
            &rgb,
        )?;
        Ok(())
    }
}
