//! Generating scenes in parallel: each pending scene is made by one worker thread and written
//! as a complete folder (see [`super::scene_folder`]); a stop flag ends the run between scenes.
//! Shared by training datasets and evaluation scene sets.

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use rayon::prelude::*;

use super::bop::BopError;
use super::render_scene::LabeledImage;
use super::scene_folder::write_scene;
use crate::config::CameraIntrinsics;

/// One scene written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SceneReport {
    /// Scene id.
    pub scene: u32,
    /// Images written.
    pub images: usize,
    /// Labeled instances over all its images.
    pub instances: usize,
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSummary {
    /// Scenes written by this run.
    pub scenes_written: usize,
    /// Scenes found finished and kept.
    pub scenes_kept: usize,
    /// Images written by this run.
    pub images: usize,
    /// Labeled instances written by this run.
    pub instances: usize,
    /// Wall-clock time of the run, s.
    pub seconds: f64,
    /// The run stopped early because it was asked to.
    pub stopped: bool,
}

/// A generated scene: its images and, for evaluation scenes, `scene_meta.json`.
pub struct GeneratedScene {
    /// One image per viewpoint.
    pub images: Vec<LabeledImage>,
    /// Written as `scene_meta.json` when present.
    pub meta: Option<serde_json::Value>,
}

/// Makes and writes every scene of `pending` into `split_dir` on rayon's threads. Each thread
/// builds its worker state with `init` once; `make` generates one scene. `on_scene` is called
/// after each scene is written; once `stop` is set no new scene is started.
///
/// # Errors
/// The first scene that failed; scenes finished before it stay written.
#[allow(clippy::too_many_arguments)]
pub fn run_scenes<W, E>(
    split_dir: &Path,
    camera: &CameraIntrinsics,
    pending: &[u32],
    kept: usize,
    init: impl Fn() -> W + Sync + Send,
    make: impl Fn(&mut W, u32) -> Result<GeneratedScene, E> + Sync + Send,
    on_scene: &(dyn Fn(&SceneReport) + Sync),
    stop: &AtomicBool,
) -> Result<RunSummary, E>
where
    E: From<BopError> + Send,
{
    let start = Instant::now();
    let (scenes, images, instances) = (
        AtomicUsize::new(0),
        AtomicUsize::new(0),
        AtomicUsize::new(0),
    );
    pending
        .par_iter()
        .try_for_each_init(init, |worker, &scene| {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            let made = make(worker, scene)?;
            write_scene(split_dir, scene, camera, &made.images, made.meta.as_ref())?;
            let report = SceneReport {
                scene,
                images: made.images.len(),
                instances: made.images.iter().map(|i| i.labels.instances.len()).sum(),
            };
            scenes.fetch_add(1, Ordering::Relaxed);
            images.fetch_add(report.images, Ordering::Relaxed);
            instances.fetch_add(report.instances, Ordering::Relaxed);
            on_scene(&report);
            Ok::<(), E>(())
        })?;
    let written = scenes.into_inner();
    Ok(RunSummary {
        scenes_written: written,
        scenes_kept: kept,
        images: images.into_inner(),
        instances: instances.into_inner(),
        seconds: start.elapsed().as_secs_f64(),
        stopped: written < pending.len(),
    })
}
