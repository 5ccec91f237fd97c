//! One labeled image of a simulated scene: the colour render (with per-object albedo jitter),
//! the sensor domain's noise model, and exact labels from the same rasteriser.

use nalgebra::Isometry3;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::labels::{ImageLabels, LabelInstance, Listed, label_image, projected_roi};
use crate::camera::RgbdFrame;
use crate::config::CameraIntrinsics;
use crate::config::Domain;
use crate::render::SUPPORT_INSTANCE;
use crate::render::{Instance, RenderError, Renderer};
use crate::sim::scene::{PlacedObject, SimScene, WorldLighting};
use crate::sim::{CleanImages, apply_sensor_model, object_of_instance};

/// A rendered, labeled image.
#[derive(Debug, Clone, PartialEq)]
pub struct LabeledImage {
    /// `T_world_camera` (optical frame).
    pub camera_pose: Isometry3<f64>,
    /// RGB8 as the domain's camera delivers it.
    pub rgb: Vec<u8>,
    /// Raw depth (depth_mm = value × depth_scale, 0 = no return) as the camera delivers it.
    pub depth: Vec<u16>,
    /// Masks, boxes and visibility per instance, and the class image.
    pub labels: ImageLabels,
}

impl LabeledImage {
    /// The image as the camera delivers it: a frame with `camera`'s intrinsics.
    pub fn to_frame(&self, camera: &CameraIntrinsics, frame_id: u64) -> RgbdFrame {
        RgbdFrame {
            frame_id,
            timestamp_ns: 0,
            intrinsics: *camera,
            camera_pose: self.camera_pose,
            rgb: self.rgb.clone(),
            depth: self.depth.clone(),
        }
    }
}

/// How one image is made.
#[derive(Debug, Clone, Copy)]
pub struct ImageSpec<'a> {
    /// Intrinsics (OpenCV convention) and depth encoding.
    pub camera: &'a CameraIntrinsics,
    /// The sensor model and its ranges.
    pub domain: &'a Domain,
    /// Lights in the world frame.
    pub lighting: &'a WorldLighting,
    /// Per-channel albedo gain of instance `k` at index `k − 1`; instances past the end keep
    /// their colours.
    pub albedo_gains: &'a [[f32; 3]],
    /// Seed of this image's sensor noise.
    pub sensor_seed: u64,
    /// Which instances the labels list.
    pub listed: Listed,
}

/// Per-channel albedo gains `1 ± jitter` for `count` instances.
pub fn sample_albedo_gains(jitter: f64, count: usize, rng: &mut ChaCha8Rng) -> Vec<[f32; 3]> {
    (0..count)
        .map(|_| {
            [0, 1, 2].map(|_| {
                if jitter > 0.0 {
                    rng.random_range(1.0 - jitter..1.0 + jitter) as f32
                } else {
                    1.0
                }
            })
        })
        .collect()
}

/// Renderers and image buffers of one worker thread, reused from image to image.
#[derive(Debug, Default)]
pub struct ImageRenderer {
    scene: Renderer,
    labels: Renderer,
    rgb: Vec<u8>,
    depth: Vec<f32>,
    ids: Vec<u16>,
}

impl ImageRenderer {
    /// A worker with empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders `scene` from `camera_pose` the physical way: one depth-tested render of the
    /// objects and supports.
    ///
    /// # Errors
    /// A [`RenderError`] for a pose or mesh the renderer refuses.
    pub fn render(
        &mut self,
        scene: &SimScene,
        camera_pose: &Isometry3<f64>,
        spec: &ImageSpec<'_>,
    ) -> Result<LabeledImage, RenderError> {
        let k = *spec.camera;
        let to_cam = camera_pose.inverse();
        let mut instances: Vec<Instance<'_>> = scene
            .objects
            .iter()
            .map(|o| Instance::new(&o.mesh, to_cam * o.pose, o.instance))
            .collect();
        instances.extend(
            scene
                .supports
                .iter()
                .map(|(mesh, pose)| Instance::new(mesh, to_cam * pose, SUPPORT_INSTANCE)),
        );
        let lighting = spec.lighting.in_camera(camera_pose);
        self.scene.render_rgb(&k, &instances, &lighting, None)?;
        self.keep_scene_render();
        self.finish(&scene.objects, camera_pose, spec)
    }

    /// Renders the supports of `background` from `camera_pose`, then pastes each of `pasted`
    /// over it in order, each rendered alone: later objects cover earlier ones wherever they
    /// overlap, whatever their depths (the cut-and-paste synthesis of the uniform baseline).
    /// Depth, colour and labels stay mutually exact: every pixel shows the object it is
    /// labeled with, at that object's rendered depth.
    ///
    /// # Errors
    /// A [`RenderError`] for a pose or mesh the renderer refuses.
    pub fn render_pasted(
        &mut self,
        background: &SimScene,
        pasted: &[PlacedObject],
        camera_pose: &Isometry3<f64>,
        spec: &ImageSpec<'_>,
    ) -> Result<LabeledImage, RenderError> {
        let k = *spec.camera;
        let to_cam = camera_pose.inverse();
        let lighting = spec.lighting.in_camera(camera_pose);
        let supports: Vec<Instance<'_>> = background
            .supports
            .iter()
            .map(|(mesh, pose)| Instance::new(mesh, to_cam * pose, SUPPORT_INSTANCE))
            .collect();
        self.scene.render_rgb(&k, &supports, &lighting, None)?;
        self.keep_scene_render();
        for o in pasted {
            let pose = to_cam * o.pose;
            let Some(roi) = projected_roi(&o.mesh, &pose, &k) else {
                continue;
            };
            self.scene.render_rgb(
                &k,
                &[Instance::new(&o.mesh, pose, o.instance)],
                &lighting,
                Some(roi),
            )?;
            let (ids, depth) = (self.scene.ids(), self.scene.depth());
            let rgb = self.scene.rgb().expect("render_rgb produced colour");
            let w = k.width as usize;
            for y in roi.y0 as usize..roi.y1 as usize {
                for x in roi.x0 as usize..roi.x1 as usize {
                    let i = y * w + x;
                    if ids[i] == o.instance {
                        self.ids[i] = o.instance;
                        self.depth[i] = depth[i];
                        self.rgb[i * 3..i * 3 + 3].copy_from_slice(&rgb[i * 3..i * 3 + 3]);
                    }
                }
            }
        }
        self.finish(pasted, camera_pose, spec)
    }

    /// Copies the scene renderer's images into the worker's clean buffers.
    fn keep_scene_render(&mut self) {
        self.rgb.clear();
        self.rgb
            .extend_from_slice(self.scene.rgb().expect("render_rgb produced colour"));
        self.depth.clear();
        self.depth.extend_from_slice(self.scene.depth());
        self.ids.clear();
        self.ids.extend_from_slice(self.scene.ids());
    }

    /// Albedo jitter, sensor model and labels over the clean buffers.
    fn finish(
        &mut self,
        objects: &[PlacedObject],
        camera_pose: &Isometry3<f64>,
        spec: &ImageSpec<'_>,
    ) -> Result<LabeledImage, RenderError> {
        apply_albedo_gains(&mut self.rgb, &self.ids, spec.albedo_gains);
        let n = self.ids.len();
        let (mut depth, mut rgb) = (vec![0u16; n], vec![0u8; n * 3]);
        let object_of_instance =
            object_of_instance(objects.iter().map(|o| (o.instance, o.object_id)));
        apply_sensor_model(
            spec.domain,
            spec.camera,
            CleanImages {
                depth: &self.depth,
                instance: &self.ids,
                rgb: &self.rgb,
                object_of_instance: &object_of_instance,
            },
            spec.sensor_seed,
            &mut depth,
            &mut rgb,
        );
        let to_cam = camera_pose.inverse();
        let instances: Vec<LabelInstance<'_>> = objects
            .iter()
            .map(|o| LabelInstance {
                mesh: &o.mesh,
                pose: to_cam * o.pose,
                instance: o.instance,
                obj_id: o.object_id,
            })
            .collect();
        let labels = label_image(
            &mut self.labels,
            spec.camera,
            &instances,
            &self.ids,
            &depth,
            spec.listed,
        )?;
        Ok(LabeledImage {
            camera_pose: *camera_pose,
            rgb,
            depth,
            labels,
        })
    }
}

/// Scales the colour of instance `k`'s pixels by `gains[k − 1]`: with diffuse shading the
/// rendered colour is albedo × irradiance per channel, so this is an exact albedo change up to
/// saturation.
fn apply_albedo_gains(rgb: &mut [u8], ids: &[u16], gains: &[[f32; 3]]) {
    if gains.is_empty() {
        return;
    }
    for (px, &id) in rgb.chunks_exact_mut(3).zip(ids) {
        let Some(g) = (id as usize).checked_sub(1).and_then(|k| gains.get(k)) else {
            continue;
        };
        for (c, gain) in px.iter_mut().zip(g) {
            *c = (f32::from(*c) * gain).round().min(255.0) as u8;
        }
    }
}
