//! Detections from the simulator's truth: the visible mask of every object the simulated
//! world shows from the frame's camera pose (`sim-mask`). It lets the daemon run the pose
//! stages alone on a simulated cell, as `gt-mask` does for a dataset.

use std::sync::{Arc, Mutex, RwLock};

use crate::detect::Detection;
use crate::detect::{DetectError, DetectedInstance, Detector, DetectorInput};
use crate::objects::ObjectId;
use crate::render::SUPPORT_INSTANCE;
use crate::render::{Instance, Renderer};
use crate::sim::scene::SimScene;

/// Visible pixels below which the simulator's masks report nothing.
pub const SIM_MASK_MIN_PIXELS: u64 = 500;

/// The name cell files and requests give this detector.
pub const SIM_MASK: &str = "sim-mask";

/// The simulator's visible masks.
pub struct SimMaskDetector {
    scene: Arc<RwLock<SimScene>>,
    renderer: Mutex<Renderer>,
    min_visible_pixels: u64,
}

impl SimMaskDetector {
    /// Masks of the objects of `scene` with at least `min_visible_pixels` visible pixels.
    pub fn new(scene: Arc<RwLock<SimScene>>, min_visible_pixels: u64) -> Self {
        SimMaskDetector {
            scene,
            renderer: Mutex::new(Renderer::new()),
            min_visible_pixels,
        }
    }
}

impl Detector for SimMaskDetector {
    fn describe(&self) -> String {
        "sim-mask".into()
    }

    fn detect(&self, input: &DetectorInput<'_>) -> Result<Vec<DetectedInstance>, DetectError> {
        let frame = input.frame;
        let scene = self
            .scene
            .read()
            .map_err(|_| DetectError::Model("simulated scene lock poisoned".into()))?;
        let to_cam = frame.camera_pose.inverse();
        let instances: Vec<Instance<'_>> = scene
            .objects
            .iter()
            .map(|o| Instance::new(&o.mesh, to_cam * o.pose, o.instance))
            .chain(
                scene
                    .supports
                    .iter()
                    .map(|(mesh, pose)| Instance::new(mesh, to_cam * pose, SUPPORT_INSTANCE)),
            )
            .collect();
        let mut renderer = self
            .renderer
            .lock()
            .map_err(|_| DetectError::Model("sim-mask renderer lock poisoned".into()))?;
        renderer
            .render_depth(&frame.intrinsics, &instances, None)
            .map_err(|e| DetectError::Model(format!("sim-mask render: {e}")))?;
        let ids = renderer.ids();
        let width = frame.intrinsics.width;
        let mut out = Vec::new();
        for object in &scene.objects {
            let mut count = 0u64;
            let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
            let mask: Vec<bool> = ids
                .iter()
                .enumerate()
                .map(|(i, &id)| {
                    let hit = id == object.instance;
                    if hit {
                        let (x, y) = (i as u32 % width, i as u32 / width);
                        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                        count += 1;
                    }
                    hit
                })
                .collect();
            if count < self.min_visible_pixels.max(1) {
                continue;
            }
            out.push(DetectedInstance {
                object_id: ObjectId(object.object_id),
                score: 1.0,
                bbox: [x0, y0, x1 - x0 + 1, y1 - y0 + 1],
                detection: Detection::Mask(mask),
            });
        }
        Ok(out)
    }
}
