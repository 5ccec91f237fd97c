//! Evaluation scene sets with ground truth (`physcell scenes generate`): scenes like the
//! paper's Extended Rutgers set — three objects per scene, `independent`, `two_dependency` or
//! `three_dependency` — and densely packed bins of one object, rendered from every viewpoint
//! of the cell with the camera domain's sensor model (`real` for the built-in cell).
//!
//! Each scene folder carries `scene_meta.json`: `{"category", "dependency_order": [[gt
//! indices], ...], "seed", ...}`, where a gt index is the object's index in every image's
//! `scene_gt.json` list (evaluation images list every object, seen or not). The layers of
//! `dependency_order` come from the physics: an object depends on another when removing the
//! other makes it move (see [`crate::sim::dependency`]).
//!
//! Like training datasets, scenes are generated in parallel, deterministically per scene and
//! resumably (see [`super::scene_folder`]).

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::bop::BopError;
use super::generate::{DatasetSource, GenerateError, OutputFolder, prepare_output, scene_seed};
use super::labels::Listed;
use super::render_scene::{ImageRenderer, ImageSpec, sample_albedo_gains};
use super::scene_runner::{GeneratedScene, RunSummary, SceneReport, run_scenes};
use crate::physics::CellPhysics;
use crate::physics::{PhysicsWorld, Support};
use crate::sim::arrangement::{ArrangeError, ArrangeOptions, SceneCategory, arrange};
use crate::sim::drop::{DropSpec, sim_scene};
use crate::sim::scene::WorldLighting;

/// The split folder evaluation scenes are written to.
pub const TEST_SPLIT: &str = "test";

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// Categories, in scene-id order.
    pub categories: Vec<SceneCategory>,
    /// Scenes per category.
    pub per_category: u32,
    /// Seed of everything random.
    pub seed: u64,
    /// How scenes are arranged and verified.
    pub arrange: ArrangeOptions,
    /// Release height above the surface, m.
    pub drop_height: f64,
    /// Whether `scene_camera.json` carries the camera's world pose; without it the poses are
    /// identity (as real images without a calibrated arm).
    pub world_pose: bool,
}

/// `dataset_info.json` of an evaluation set; a run resumes a folder only with equal values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalInfo {
    /// physcell version that wrote it (not compared).
    pub generator: String,
    /// `"evaluation"`.
    pub kind: String,
    /// Seed.
    pub seed: u64,
    /// Category names, in scene-id order.
    pub categories: Vec<String>,
    /// Scenes per category.
    pub per_category: u32,
    /// Instances per bin scene.
    pub bin_instances: usize,
    /// Instances per densely packed bin, inclusive range.
    #[serde(default = "default_packed_instances")]
    pub packed_instances: [usize; 2],
    /// Whether camera poses are written (see [`EvalOptions::world_pose`]).
    #[serde(default = "default_world_pose")]
    pub world_pose: bool,
    /// Cell name.
    pub cell: String,
    /// Sensor domain name.
    pub domain: String,
    /// Viewpoint names, in image-id order.
    pub views: Vec<String>,
    /// Object ids of the library.
    pub obj_ids: Vec<u32>,
    /// Split folder holding the scenes.
    pub split: String,
}

fn default_packed_instances() -> [usize; 2] {
    crate::sim::packing::PackOptions::default().instances
}

fn default_world_pose() -> bool {
    true
}

/// `scene_meta.json` of an evaluation scene: what the scene was made to show, for scoring
/// per category and order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneMeta {
    /// The [`SceneCategory`] name (`independent`, `two_dependency`, ...).
    pub category: String,
    /// Support layers, lowest first, as gt indices (see the module documentation).
    pub dependency_order: Vec<Vec<usize>>,
    /// The scene's seed.
    pub seed: u64,
    /// The placed objects, in gt-index order.
    pub objects: Vec<SceneMetaObject>,
    /// Arrangement proposals tried before one had the category's structure.
    pub attempts: usize,
}

/// One placed object of [`SceneMeta`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneMetaObject {
    /// BOP object id.
    pub obj_id: u32,
    /// Its name in the library (`?` when unknown).
    pub name: String,
}

/// What scoring needs of a `scene_meta.json`, whoever wrote it: other tools' files (such as
/// `pybullet_val`'s) carry other fields, lack physcell's own (`attempts`, `objects`) or have
/// `"seed": null`, and none of that is an error.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct SceneCategoryMeta {
    /// The category name.
    pub category: String,
    /// Support layers, lowest first, as gt indices (empty when the file has none).
    #[serde(default)]
    pub dependency_order: Vec<Vec<usize>>,
}

/// Reads `<scene_dir>/scene_meta.json` as a [`SceneCategoryMeta`]; `None` when the scene has
/// none (datasets other tools made).
///
/// # Errors
/// The file exists but cannot be read, is not JSON or has no string `category` (line and
/// column named).
pub fn read_scene_meta(scene_dir: &Path) -> Result<Option<SceneCategoryMeta>, BopError> {
    let path = scene_dir.join("scene_meta.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(BopError::Io { path, source }),
    };
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| BopError::Invalid {
            message: format!("line {} column {}: {e}", e.line(), e.column()),
            path,
        })
}

/// A prepared evaluation-set generation.
pub struct EvaluationJob<'a> {
    source: DatasetSource<'a>,
    options: EvalOptions,
    split_dir: PathBuf,
    supports: Vec<Support>,
    drop_spec: DropSpec,
    pending: Vec<u32>,
    kept: usize,
}

impl<'a> EvaluationJob<'a> {
    /// Prepares generating into `out`: writes (or, resuming, checks) `dataset_info.json`,
    /// exports the models, clears partial scenes and lists the scenes still to do. Scene ids
    /// run category by category: `categories[id / per_category]`.
    ///
    /// # Errors
    /// [`GenerateError::InvalidOption`] for no categories, [`GenerateError::Mismatch`] when
    /// `out` holds a set made with other parameters, I/O errors naming the file.
    pub fn prepare(
        out: &Path,
        source: DatasetSource<'a>,
        options: EvalOptions,
    ) -> Result<Self, GenerateError> {
        if options.categories.is_empty() {
            return Err(GenerateError::InvalidOption {
                option: "categories",
                reason: "at least one category is needed".into(),
            });
        }
        let cell = source.cell;
        let info = EvalInfo {
            generator: format!("physcell {}", env!("CARGO_PKG_VERSION")),
            kind: "evaluation".into(),
            seed: options.seed,
            categories: options
                .categories
                .iter()
                .map(|c| c.as_str().into())
                .collect(),
            per_category: options.per_category,
            bin_instances: options.arrange.bin_instances,
            packed_instances: options.arrange.pack.instances,
            world_pose: options.world_pose,
            cell: cell.config.name.clone(),
            domain: source.domain.name.clone(),
            views: cell.views.iter().map(|v| v.name.clone()).collect(),
            obj_ids: source.set.ids.iter().map(|id| id.0).collect(),
            split: TEST_SPLIT.into(),
        };
        let total = options.per_category * options.categories.len() as u32;
        let OutputFolder {
            split_dir,
            pending,
            kept,
        } = prepare_output(
            out,
            &info,
            &["generator"],
            source.library,
            TEST_SPLIT,
            total,
        )?;
        Ok(EvaluationJob {
            source,
            split_dir,
            supports: cell.supports(),
            drop_spec: DropSpec {
                surface_pose: cell.config.surface_pose,
                extent: cell.config.surface.extent,
                drop_height: options.drop_height,
            },
            options,
            pending,
            kept,
        })
    }

    /// Scene ids still to generate, ascending.
    pub fn pending(&self) -> &[u32] {
        &self.pending
    }

    /// Scenes found finished (kept as they are).
    pub fn kept(&self) -> usize {
        self.kept
    }

    /// The category of scene `scene`.
    pub fn category(&self, scene: u32) -> SceneCategory {
        self.options.categories[(scene / self.options.per_category.max(1)) as usize]
    }

    /// Generates and writes the pending scenes in parallel (see `run_scenes`).
    ///
    /// # Errors
    /// The first scene that failed; scenes finished before it stay written.
    pub fn run(
        &self,
        on_scene: &(dyn Fn(&SceneReport) + Sync),
        stop: &AtomicBool,
    ) -> Result<RunSummary, GenerateError> {
        run_scenes(
            &self.split_dir,
            &self.source.cell.config.camera,
            &self.pending,
            self.kept,
            || {
                (
                    ImageRenderer::new(),
                    PhysicsWorld::new(&self.supports, self.source.cell.physics_options()),
                )
            },
            |(images, physics), scene| self.generate_scene(images, physics, scene),
            on_scene,
            stop,
        )
    }

    /// Arranges, verifies and renders scene `scene` in memory.
    ///
    /// # Errors
    /// [`GenerateError::Arrange`] when no arrangement of the category was found,
    /// [`GenerateError::Render`] for a refused render.
    pub fn generate_scene(
        &self,
        images: &mut ImageRenderer,
        physics: &mut PhysicsWorld,
        scene: u32,
    ) -> Result<GeneratedScene, GenerateError> {
        let seed = scene_seed(self.options.seed, scene);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let category = self.category(scene);
        let set = self.source.set;
        let arrangement = arrange(
            category,
            set,
            physics,
            &self.drop_spec,
            &self.options.arrange,
            &mut rng,
        )
        .map_err(|source: ArrangeError| GenerateError::Arrange { scene, source })?;
        let surface = &self.drop_spec.surface_pose;
        let domain = self.source.domain;
        // One scene, one room: the lights stay while the camera moves between viewpoints.
        let lighting = WorldLighting::sample(&domain.lighting, surface, &mut rng);
        let world = sim_scene(
            set,
            &arrangement.placements,
            &self.supports,
            lighting.clone(),
        );
        let gains = sample_albedo_gains(
            domain.material.albedo_jitter,
            arrangement.placements.len(),
            &mut rng,
        );
        let mut rendered = self
            .source
            .cell
            .views
            .iter()
            .map(|view| {
                let spec = ImageSpec {
                    camera: &self.source.cell.config.camera,
                    domain,
                    lighting: &lighting,
                    albedo_gains: &gains,
                    sensor_seed: rng.random(),
                    listed: Listed::All,
                };
                images
                    .render(&world, &view.camera_pose, &spec)
                    .map_err(|source| GenerateError::Render { scene, source })
            })
            .collect::<Result<Vec<_>, _>>()?;
        if !self.options.world_pose {
            for image in &mut rendered {
                image.camera_pose = nalgebra::Isometry3::identity();
            }
        }
        let library = self.source.library;
        let meta = SceneMeta {
            category: category.as_str().into(),
            dependency_order: arrangement.dependency_order,
            seed,
            objects: arrangement
                .placements
                .iter()
                .map(|p| SceneMetaObject {
                    obj_id: p.object_id.0,
                    name: library
                        .get(p.object_id)
                        .map_or_else(|| "?".into(), |o| o.name.clone()),
                })
                .collect(),
            attempts: arrangement.attempts,
        };
        Ok(GeneratedScene {
            images: rendered,
            meta: Some(serde_json::to_value(&meta).expect("plain data serialises")),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta_in(
        text: &str,
    ) -> (
        tempfile::TempDir,
        Result<Option<SceneCategoryMeta>, BopError>,
    ) {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("scene_meta.json"), text).unwrap();
        let meta = read_scene_meta(dir.path());
        (dir, meta)
    }

    #[test]
    fn other_tools_scene_meta_files_are_read_for_what_scoring_needs() {
        // pybullet_val's fields: no `attempts` or `objects` of ours, other fields, seed null.
        let (_dir, meta) = meta_in(
            r#"{"category": "two_dependency", "dependency_order": [[0, 2], [1]],
                "generator": "pybullet", "seed": null, "depends_on": {"1": [0]}}"#,
        );
        let meta = meta.unwrap().unwrap();
        assert_eq!(meta.category, "two_dependency");
        assert_eq!(meta.dependency_order, vec![vec![0, 2], vec![1]]);
        // No dependency order: empty, not an error.
        let (_dir, meta) = meta_in(r#"{"category": "densely_packed"}"#);
        assert!(meta.unwrap().unwrap().dependency_order.is_empty());
        // No scene_meta.json: no category.
        let empty = tempfile::tempdir().unwrap();
        assert_eq!(read_scene_meta(empty.path()).unwrap(), None);
        // A file without a category is refused, naming the file.
        let (_dir, meta) = meta_in(r#"{"seed": 3}"#);
        let e = meta.unwrap_err().to_string();
        assert!(
            e.contains("scene_meta.json") && e.contains("category"),
            "{e}"
        );
    }
}
