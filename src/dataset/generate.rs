//! Synthetic training datasets in the BOP format (`physcell dataset generate`).
//!
//! Three modes, so that the paper's first claim can be tested on our own data:
//! - [`GenerationMode::Physics`] — Alg. 1: a random subset of the objects dropped on the cell's
//!   resting surface (x, y uniform over its extent, orientation uniform on SO(3)) until they
//!   rest, rendered from every viewpoint of the cell under constant lighting;
//! - [`GenerationMode::PhysicsLit`] — the same with lighting and object albedo drawn per render
//!   from the training domain's ranges;
//! - [`GenerationMode::Uniform`] — the usual baseline: the same objects in orientations uniform
//!   on SO(3) at random places in the view and distances in the cell's working range, pasted
//!   over the empty cell's image in random order (not physically plausible, labels exact),
//!   lit like `physics-lit` so that the two differ in the poses only.
//!
//! Scene `i`'s bytes depend on the seed and `i` only, so scenes are generated in parallel
//! (rayon) and a run that was interrupted resumes where it stopped: finished scene folders are
//! kept as they are, partial ones are redone (see [`super::scene_folder`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::bop::{BopError, write_json_atomic};
use super::labels::Listed;
use super::render_scene::{ImageRenderer, ImageSpec, LabeledImage, sample_albedo_gains};
use super::scene_folder::{finished_scenes, remove_partial_scenes};
use super::scene_runner::{GeneratedScene, RunSummary, SceneReport, run_scenes};
use crate::cell::Cell;
use crate::config::Domain;
use crate::geometry::mesh_ops::MeshOps;
use crate::geometry::uniform_rotation;
use crate::objects::{ObjectError, ObjectId, ObjectLibrary};
use crate::physics::CellPhysics;
use crate::physics::ObjectSet;
use crate::physics::{PhysicsWorld, Support};
use crate::render::RenderError;
use crate::sim::drop::{DropSpec, ReleaseError, random_drop, random_subset, sim_scene};
use crate::sim::scene::{PlacedObject, WorldLighting};

/// How object poses and lighting are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GenerationMode {
    /// Alg. 1 with constant lighting.
    Physics,
    /// Alg. 1 with lighting and materials randomised per render.
    PhysicsLit,
    /// Uniform orientations pasted over the empty cell (the baseline).
    Uniform,
}

impl GenerationMode {
    /// The mode's name on the command line and in `dataset_info.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            GenerationMode::Physics => "physics",
            GenerationMode::PhysicsLit => "physics-lit",
            GenerationMode::Uniform => "uniform",
        }
    }
}

impl std::str::FromStr for GenerationMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "physics" => Ok(GenerationMode::Physics),
            "physics-lit" => Ok(GenerationMode::PhysicsLit),
            "uniform" => Ok(GenerationMode::Uniform),
            _ => Err(format!(
                "unknown mode {s:?}; expected physics, physics-lit or uniform"
            )),
        }
    }
}

/// What to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenerationOptions {
    /// Pose and lighting model.
    pub mode: GenerationMode,
    /// Number of scenes (each rendered from every viewpoint of the cell).
    pub scenes: u32,
    /// Seed of everything random.
    pub seed: u64,
    /// Objects per scene, inclusive range (distinct objects of the library).
    pub objects_per_scene: [usize; 2],
    /// Release height above the surface, m.
    pub drop_height: f64,
}

impl GenerationOptions {
    /// `scenes` scenes of 3 to 8 objects released 15 cm above the surface.
    pub fn new(mode: GenerationMode, scenes: u32, seed: u64) -> Self {
        GenerationOptions {
            mode,
            scenes,
            seed,
            objects_per_scene: [3, 8],
            drop_height: 0.15,
        }
    }
}

/// What went wrong generating a dataset.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GenerateError {
    /// A file could not be read or written.
    #[error(transparent)]
    Bop(#[from] BopError),
    /// The object models could not be exported.
    #[error("exporting the object models: {0}")]
    Models(#[from] ObjectError),
    /// A drop was refused.
    #[error("scene {scene}: {source}")]
    Physics {
        /// Scene id.
        scene: u32,
        /// Why.
        source: ReleaseError,
    },
    /// No evaluation scene of the asked category was found.
    #[error("scene {scene}: {source}")]
    Arrange {
        /// Scene id.
        scene: u32,
        /// Why.
        source: crate::sim::arrangement::ArrangeError,
    },
    /// A render was refused.
    #[error("scene {scene}: {source}")]
    Render {
        /// Scene id.
        scene: u32,
        /// Why.
        source: RenderError,
    },
    /// The output folder holds a dataset generated with other parameters.
    #[error(
        "{}: the dataset there was generated with {field} = {existing}, this run asks for {requested}; use the same parameters to resume or another output folder",
        path.display()
    )]
    Mismatch {
        /// `dataset_info.json`.
        path: PathBuf,
        /// Which parameter.
        field: String,
        /// Its value in the file.
        existing: String,
        /// Its value now.
        requested: String,
    },
    /// An option is out of range.
    #[error("{option}: {reason}")]
    InvalidOption {
        /// Which option.
        option: &'static str,
        /// Why.
        reason: String,
    },
}

/// `dataset_info.json`: the parameters a dataset folder was generated with; a run resumes a
/// folder only with the same ones (the scene count may grow).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// physcell version that wrote it.
    pub generator: String,
    /// Mode.
    pub mode: GenerationMode,
    /// Seed.
    pub seed: u64,
    /// Scenes asked for by the last run.
    pub scenes: u32,
    /// Objects per scene, inclusive.
    pub objects_per_scene: [usize; 2],
    /// Release height, m.
    pub drop_height: f64,
    /// Cell name.
    pub cell: String,
    /// Sensor domain name.
    pub domain: String,
    /// Viewpoint names, in image-id order.
    pub views: Vec<String>,
    /// Image width and height, px.
    pub image_size: [u32; 2],
    /// Object ids of the library.
    pub obj_ids: Vec<u32>,
    /// Split folder holding the scenes.
    pub split: String,
}

/// Everything a dataset is generated from.
#[derive(Clone, Copy)]
pub struct DatasetSource<'a> {
    /// The cell: resting surface, supports, viewpoints, camera.
    pub cell: &'a Cell,
    /// The objects (for the exported models).
    pub library: &'a ObjectLibrary,
    /// Their meshes and physics bodies.
    pub set: &'a ObjectSet,
    /// Sensor domain of the images (the cell's training domain, usually).
    pub domain: &'a Domain,
}

/// A prepared generation: the output folder checked, models exported, finished scenes found.
pub struct GenerationJob<'a> {
    source: DatasetSource<'a>,
    options: GenerationOptions,
    split_dir: PathBuf,
    supports: Vec<Support>,
    drop_spec: DropSpec,
    /// Camera distances the uniform mode places object centres at, m.
    uniform_depth: [f64; 2],
    /// Bounding-box centre of each object, model frame.
    centres: BTreeMap<ObjectId, Point3<f64>>,
    pending: Vec<u32>,
    kept: usize,
}

/// The split folder training scenes are written to.
pub const TRAIN_SPLIT: &str = "train";

impl<'a> GenerationJob<'a> {
    /// Prepares generating into `out`: checks the options, writes (or checks, when resuming)
    /// `dataset_info.json`, exports the object models to `models/`, clears partial scenes of
    /// an interrupted run and lists the scenes still to do.
    ///
    /// # Errors
    /// [`GenerateError::InvalidOption`], [`GenerateError::Mismatch`] when `out` holds a
    /// dataset made with other parameters, and I/O errors naming the file.
    pub fn prepare(
        out: &Path,
        source: DatasetSource<'a>,
        options: GenerationOptions,
    ) -> Result<Self, GenerateError> {
        let [lo, hi] = options.objects_per_scene;
        let available = source.set.ids.len();
        if lo == 0 || lo > hi || hi > available {
            return Err(GenerateError::InvalidOption {
                option: "objects per scene",
                reason: format!(
                    "range {lo}..={hi} must be non-empty, start at 1 or more and end at most at the library's {available} objects"
                ),
            });
        }
        if !(options.drop_height.is_finite() && options.drop_height > 0.0) {
            return Err(GenerateError::InvalidOption {
                option: "drop height",
                reason: format!(
                    "{} must be a positive number of metres",
                    options.drop_height
                ),
            });
        }
        let cell = source.cell;
        let info = DatasetInfo {
            generator: format!("physcell {}", env!("CARGO_PKG_VERSION")),
            mode: options.mode,
            seed: options.seed,
            scenes: options.scenes,
            objects_per_scene: options.objects_per_scene,
            drop_height: options.drop_height,
            cell: cell.config.name.clone(),
            domain: source.domain.name.clone(),
            views: cell.views.iter().map(|v| v.name.clone()).collect(),
            image_size: [cell.config.camera.width, cell.config.camera.height],
            obj_ids: source.set.ids.iter().map(|id| id.0).collect(),
            split: TRAIN_SPLIT.into(),
        };
        let OutputFolder {
            split_dir,
            pending,
            kept,
        } = prepare_output(
            out,
            &info,
            &["generator", "scenes"],
            source.library,
            TRAIN_SPLIT,
            options.scenes,
        )?;
        let surface = cell.config.surface_pose;
        let distances: Vec<f64> = cell
            .views
            .iter()
            .map(|v| (v.camera_pose.translation.vector - surface.translation.vector).norm())
            .collect();
        let near = distances.iter().copied().fold(f64::INFINITY, f64::min);
        let far = distances.iter().copied().fold(0.0, f64::max);
        let centres = source
            .set
            .ids
            .iter()
            .map(|id| {
                let c = source.set.meshes[id]
                    .bounds()
                    .map_or(Point3::origin(), |b| nalgebra::center(&b.min, &b.max));
                (*id, c)
            })
            .collect();
        Ok(GenerationJob {
            source,
            options,
            split_dir,
            supports: cell.supports(),
            drop_spec: DropSpec {
                surface_pose: surface,
                extent: cell.config.surface.extent,
                drop_height: options.drop_height,
            },
            uniform_depth: [(near - 0.1).max(0.15), far + 0.1],
            centres,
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

    /// Images per scene (one per viewpoint).
    pub fn images_per_scene(&self) -> usize {
        self.source.cell.views.len()
    }

    /// Generates and writes the pending scenes in parallel, calling `on_scene` after each.
    /// Workers start no new scene once `stop` is set; scenes already started are finished.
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
            || self.worker(),
            |worker, scene| {
                Ok(GeneratedScene {
                    images: self.generate_scene(worker, scene)?,
                    meta: None,
                })
            },
            on_scene,
            stop,
        )
    }

    /// A worker's physics world and renderers (one per thread, reused from scene to scene).
    pub fn worker(&self) -> SceneWorker {
        SceneWorker {
            images: ImageRenderer::new(),
            physics: PhysicsWorld::new(&self.supports, self.source.cell.physics_options()),
        }
    }

    /// Renders scene `scene` in memory (one labeled image per viewpoint).
    ///
    /// # Errors
    /// [`GenerateError::Physics`] or [`GenerateError::Render`] naming the scene.
    pub fn generate_scene(
        &self,
        worker: &mut SceneWorker,
        scene: u32,
    ) -> Result<Vec<LabeledImage>, GenerateError> {
        let mut rng = ChaCha8Rng::seed_from_u64(scene_seed(self.options.seed, scene));
        let [lo, hi] = self.options.objects_per_scene;
        let count = rng.random_range(lo..=hi);
        let set = self.source.set;
        let surface = self.drop_spec.surface_pose;
        let render_error = |source| GenerateError::Render { scene, source };
        match self.options.mode {
            GenerationMode::Physics | GenerationMode::PhysicsLit => {
                let placements =
                    random_drop(set, &mut worker.physics, &self.drop_spec, count, &mut rng)
                        .map_err(|source| GenerateError::Physics { scene, source })?;
                let world = sim_scene(
                    set,
                    &placements,
                    &self.supports,
                    WorldLighting::constant(&surface),
                );
                let lit = self.options.mode == GenerationMode::PhysicsLit;
                self.source
                    .cell
                    .views
                    .iter()
                    .map(|view| {
                        let look = self.look(lit, placements.len(), &mut rng);
                        worker
                            .images
                            .render(&world, &view.camera_pose, &look.spec(self))
                            .map_err(render_error)
                    })
                    .collect()
            }
            GenerationMode::Uniform => {
                let background =
                    sim_scene(set, &[], &self.supports, WorldLighting::constant(&surface));
                let subset = random_subset(&set.ids, count, &mut rng);
                self.source
                    .cell
                    .views
                    .iter()
                    .map(|view| {
                        let look = self.look(true, subset.len(), &mut rng);
                        let pasted: Vec<PlacedObject> = subset
                            .iter()
                            .enumerate()
                            .map(|(k, id)| PlacedObject {
                                object_id: id.0,
                                instance: k as u16 + 1,
                                mesh: set.meshes[id].clone(),
                                pose: view.camera_pose * self.uniform_pose(*id, &mut rng),
                            })
                            .collect();
                        worker
                            .images
                            .render_pasted(
                                &background,
                                &pasted,
                                &view.camera_pose,
                                &look.spec(self),
                            )
                            .map_err(render_error)
                    })
                    .collect()
            }
        }
    }

    /// Lighting, albedo gains and sensor seed of one render.
    fn look(&self, randomised: bool, instances: usize, rng: &mut ChaCha8Rng) -> Look {
        let surface = &self.drop_spec.surface_pose;
        let domain = self.source.domain;
        let (lighting, albedo_gains) = if randomised {
            let lighting = WorldLighting::sample(&domain.lighting, surface, rng);
            let gains = sample_albedo_gains(domain.material.albedo_jitter, instances, rng);
            (lighting, gains)
        } else {
            (WorldLighting::constant(surface), Vec::new())
        };
        Look {
            lighting,
            albedo_gains,
            sensor_seed: rng.random(),
        }
    }

    /// `T_camera_object` of the uniform baseline: orientation uniform on SO(3), the object's
    /// box centre at a uniformly random pixel and a distance uniform in the cell's range.
    fn uniform_pose(&self, id: ObjectId, rng: &mut ChaCha8Rng) -> Isometry3<f64> {
        let k = &self.source.cell.config.camera;
        let u = rng.random_range(0.0..k.width as f64);
        let v = rng.random_range(0.0..k.height as f64);
        let z = rng.random_range(self.uniform_depth[0]..self.uniform_depth[1]);
        let (x, y) = k.pixel_ray(u, v);
        let centre = Vector3::new(x * z, y * z, z);
        let c = self.centres[&id].coords;
        Isometry3::from_parts(Translation3::from(centre), uniform_rotation(rng))
            * Translation3::from(-c)
    }
}

/// What one thread generates scenes with.
pub struct SceneWorker {
    images: ImageRenderer,
    physics: PhysicsWorld,
}

/// Lighting, albedo and noise seed of one render.
struct Look {
    lighting: WorldLighting,
    albedo_gains: Vec<[f32; 3]>,
    sensor_seed: u64,
}

impl Look {
    fn spec<'s>(&'s self, job: &'s GenerationJob<'_>) -> ImageSpec<'s> {
        ImageSpec {
            camera: &job.source.cell.config.camera,
            domain: job.source.domain,
            lighting: &self.lighting,
            albedo_gains: &self.albedo_gains,
            sensor_seed: self.sensor_seed,
            listed: Listed::Seen,
        }
    }
}

/// The seed of scene `scene` (SplitMix64 of the pair): scenes are independent of each other
/// and of the order they are generated in.
pub fn scene_seed(seed: u64, scene: u32) -> u64 {
    let mut z = seed ^ (u64::from(scene) + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// An output folder ready for a run.
pub(crate) struct OutputFolder {
    /// The split folder the scenes go to.
    pub split_dir: PathBuf,
    /// Scene ids still to generate, ascending.
    pub pending: Vec<u32>,
    /// Scenes found finished (kept as they are).
    pub kept: usize,
}

/// Prepares `out` for generating scenes `0..scenes` into `out/split`: writes (or, resuming,
/// checks with [`check_resumable`], `free` fields exempt) `dataset_info.json`, exports the
/// library's models (a resumed folder keeps those it has: the same library gives the same
/// files), clears the partial scenes of an interrupted run and lists what is left to do.
pub(crate) fn prepare_output<T: Serialize>(
    out: &Path,
    info: &T,
    free: &[&str],
    library: &ObjectLibrary,
    split: &str,
    scenes: u32,
) -> Result<OutputFolder, GenerateError> {
    let info_path = out.join("dataset_info.json");
    let resuming = info_path.exists();
    if resuming {
        check_resumable(&info_path, info, free)?;
    }
    write_json_atomic(&info_path, info)?;
    if !(resuming && out.join("models/models_info.json").exists()) {
        library.export_bop(out)?;
    }
    let split_dir = out.join(split);
    let removed = remove_partial_scenes(&split_dir)?;
    if removed > 0 {
        tracing::info!("removed {removed} partial scene folders of an interrupted run");
    }
    let done = finished_scenes(&split_dir)?;
    let pending: Vec<u32> = (0..scenes).filter(|s| !done.contains(s)).collect();
    let kept = scenes as usize - pending.len();
    Ok(OutputFolder {
        split_dir,
        pending,
        kept,
    })
}

/// Refuses to resume a folder generated with other parameters: every field of the
/// `dataset_info.json` at `path` but those in `free` must equal `wanted`'s.
fn check_resumable<T: Serialize>(
    path: &Path,
    wanted: &T,
    free: &[&str],
) -> Result<(), GenerateError> {
    let text = std::fs::read_to_string(path).map_err(|source| BopError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let existing: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| BopError::Invalid {
            path: path.to_path_buf(),
            message: format!("line {} column {}: {e}", e.line(), e.column()),
        })?;
    let wanted = serde_json::to_value(wanted).map_err(|e| BopError::Invalid {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let Some(fields) = wanted.as_object() else {
        return Ok(());
    };
    for (field, value) in fields {
        let found = existing.get(field);
        if !free.contains(&field.as_str()) && found != Some(value) {
            return Err(GenerateError::Mismatch {
                path: path.to_path_buf(),
                field: field.clone(),
                existing: found.map_or("nothing".into(), ToString::to_string),
                requested: value.to_string(),
            });
        }
    }
    Ok(())
}
