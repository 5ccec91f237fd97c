//! The simulated RGB-D camera: renders the simulated world from wherever the arm holds the
//! camera (FK of the simulated arm · hand-eye) and applies the domain's sensor model.

use std::sync::{Arc, RwLock};

use nalgebra::Isometry3;

use super::sensor::{CleanImages, SensorGeometry, apply_sensor_model_with, object_of_instance};
use crate::camera::frame::{
    Camera, CameraError, CaptureInfo, FrameBuffers, PoseSource, RgbdFrame, check_buffers,
};
use crate::config::CameraIntrinsics;
use crate::config::Domain;
use crate::render::SUPPORT_INSTANCE;
use crate::render::{Instance, Renderer};
use crate::sim::scene::{SimScene, WorldLighting};

/// A camera that renders a [`SimScene`].
pub struct SimCamera {
    intrinsics: CameraIntrinsics,
    renderer: Renderer,
    /// The library object id of each instance id in the last render (see
    /// [`CleanImages::object_of_instance`]).
    object_of_instance: Vec<u32>,
    scene: Arc<RwLock<SimScene>>,
    pose: PoseSource,
    /// The pose frames report, when it is not the one rendered from: FK · the cell's
    /// calibrated hand-eye, as a real cell computes it, while the simulated camera sits where
    /// `[sim]` puts it.
    reported: Option<PoseSource>,
    domain: Domain,
    seed: u64,
    next_frame: u64,
    frame_period_ns: u64,
    /// What the renderer's images show, so that an unchanged view is not rendered again.
    view: Option<ViewKey>,
    /// The sensor geometry of the renderer's depth, once computed.
    geometry: Option<SensorGeometry>,
}

/// Everything a clean render depends on. A still arm over a still world (an estimate waiting
/// on a frame, a recording of a resting bin) sees the same clean images frame after frame:
/// rendering them and their sensor geometry again was 60 % of a capture's 31 ms
/// (`physcell bench daemon`, perf), nearly a core at 30 Hz on a 2-core machine. Meshes are
/// compared by address: the scene shares them.
#[derive(Debug, Clone, PartialEq)]
struct ViewKey {
    camera_pose: Isometry3<f64>,
    objects: Vec<(u16, u32, usize, Isometry3<f64>)>,
    supports: Vec<(usize, Isometry3<f64>)>,
    lighting: WorldLighting,
}

impl ViewKey {
    fn new(scene: &SimScene, camera_pose: &Isometry3<f64>) -> Self {
        let address = |m: &Arc<crate::geometry::Mesh>| Arc::as_ptr(m) as usize;
        ViewKey {
            camera_pose: *camera_pose,
            objects: scene
                .objects
                .iter()
                .map(|o| (o.instance, o.object_id, address(&o.mesh), o.pose))
                .collect(),
            supports: scene
                .supports
                .iter()
                .map(|(m, p)| (address(m), *p))
                .collect(),
            lighting: scene.lighting.clone(),
        }
    }
}

impl SimCamera {
    /// A camera with `intrinsics` and `domain`, seeing `scene` from wherever `pose` says; frame
    /// `k`'s noise is drawn from `seed` and `k` only. Timestamps advance by `1/fps`.
    pub fn new(
        intrinsics: CameraIntrinsics,
        domain: Domain,
        scene: Arc<RwLock<SimScene>>,
        pose: PoseSource,
        seed: u64,
        fps: f64,
    ) -> Self {
        SimCamera {
            intrinsics,
            renderer: Renderer::new(),
            object_of_instance: Vec::new(),
            scene,
            pose,
            reported: None,
            domain,
            seed,
            next_frame: 0,
            frame_period_ns: (1e9 / fps) as u64,
            view: None,
            geometry: None,
        }
    }

    /// Frames report `reported`'s pose instead of the one they are rendered from.
    #[must_use]
    pub fn reporting(mut self, reported: PoseSource) -> Self {
        self.reported = Some(reported);
        self
    }

    /// The clean depth (m) and instance ids of the last capture: the simulator's ground truth.
    pub fn last_clean(&self) -> (&[f32], &[u16]) {
        (self.renderer.depth(), self.renderer.ids())
    }

    /// Renders the scene from `camera_pose` without sensor effects (RGB, depth, ids stay in the
    /// renderer; see [`Self::last_clean`]); nothing when the last render showed the same view.
    pub fn render_clean(&mut self, camera_pose: &Isometry3<f64>) -> Result<(), CameraError> {
        let scene = self
            .scene
            .read()
            .map_err(|_| CameraError::Capture("scene lock poisoned".into()))?;
        let key = ViewKey::new(&scene, camera_pose);
        if self.view.as_ref() == Some(&key) {
            return Ok(());
        }
        self.view = None;
        self.geometry = None;
        let to_cam = camera_pose.inverse();
        let mut instances: Vec<Instance<'_>> =
            Vec::with_capacity(scene.objects.len() + scene.supports.len());
        for o in &scene.objects {
            instances.push(Instance::new(&o.mesh, to_cam * o.pose, o.instance));
        }
        self.object_of_instance =
            object_of_instance(scene.objects.iter().map(|o| (o.instance, o.object_id)));
        for (mesh, pose) in &scene.supports {
            instances.push(Instance::new(mesh, to_cam * pose, SUPPORT_INSTANCE));
        }
        let lighting = scene.lighting.in_camera(camera_pose);
        self.renderer
            .render_rgb(&self.intrinsics, &instances, &lighting, None)
            .map_err(|e| CameraError::Capture(e.to_string()))?;
        self.view = Some(key);
        Ok(())
    }
}

impl Camera for SimCamera {
    fn intrinsics(&self) -> &CameraIntrinsics {
        &self.intrinsics
    }

    /// Renders straight into `out`: no frame is allocated or copied.
    fn capture_into(&mut self, out: FrameBuffers<'_>) -> Result<CaptureInfo, CameraError> {
        check_buffers(&self.intrinsics, &out)?;
        let camera_pose = (self.pose)()?;
        self.render_clean(&camera_pose)?;
        let reported = match &mut self.reported {
            Some(source) => source()?,
            None => camera_pose,
        };
        let info = CaptureInfo {
            frame_id: self.next_frame,
            timestamp_ns: self.next_frame * self.frame_period_ns,
            camera_pose: reported,
        };
        let clean = CleanImages {
            depth: self.renderer.depth(),
            instance: self.renderer.ids(),
            rgb: self.renderer.rgb().expect("render_rgb produced colour"),
            object_of_instance: &self.object_of_instance,
        };
        let geometry = self.geometry.get_or_insert_with(|| {
            SensorGeometry::new(&self.domain, &self.intrinsics, clean.depth)
        });
        let frame_seed = self.seed ^ self.next_frame.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        apply_sensor_model_with(
            &self.domain,
            &self.intrinsics,
            clean,
            geometry,
            frame_seed,
            out.depth,
            out.rgb,
        );
        self.next_frame += 1;
        Ok(info)
    }

    fn capture(&mut self) -> Result<RgbdFrame, CameraError> {
        let n = (self.intrinsics.width * self.intrinsics.height) as usize;
        let (mut rgb, mut depth) = (vec![0; n * 3], vec![0; n]);
        let info = self.capture_into(FrameBuffers {
            rgb: &mut rgb,
            depth: &mut depth,
        })?;
        Ok(RgbdFrame {
            frame_id: info.frame_id,
            timestamp_ns: info.timestamp_ns,
            intrinsics: self.intrinsics,
            camera_pose: info.camera_pose,
            rgb,
            depth,
        })
    }
}
