//! What the simulated world contains: objects at poses, the supports they rest on, and the
//! lights — everything the simulated camera renders.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::config::domain::LightingRanges;
use crate::geometry::Mesh;
use crate::render::{Lighting, PointLight};

/// An object instance in the world.
#[derive(Debug, Clone)]
pub struct PlacedObject {
    /// Object id in the library (BOP `obj_id`).
    pub object_id: u32,
    /// Instance id in rendered id images (1-based, unique in the scene).
    pub instance: u16,
    /// The object's mesh (model frame).
    pub mesh: Arc<Mesh>,
    /// `T_world_object`.
    pub pose: Isometry3<f64>,
}

/// A point light in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldLight {
    /// Position, m.
    pub position: [f64; 3],
    /// Linear RGB colour.
    pub color: [f32; 3],
    /// Scale on the colour.
    pub intensity: f32,
}

/// Scene lighting in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldLighting {
    /// Ambient irradiance.
    pub ambient: [f32; 3],
    /// Point lights.
    pub lights: Vec<WorldLight>,
}

impl WorldLighting {
    /// Constant lighting: soft ambient plus one white lamp 1.5 m above `centre`.
    pub fn constant(centre: &Isometry3<f64>) -> Self {
        let p = centre * Point3::new(0.0, 0.0, 1.5);
        WorldLighting {
            ambient: [0.35; 3],
            lights: vec![WorldLight {
                position: [p.x, p.y, p.z],
                color: [1.0; 3],
                intensity: 0.8,
            }],
        }
    }

    /// Lighting drawn from a domain's ranges around the surface frame `centre`.
    pub fn sample(ranges: &LightingRanges, centre: &Isometry3<f64>, rng: &mut ChaCha8Rng) -> Self {
        let pick = |rng: &mut ChaCha8Rng, r: [f64; 2]| {
            if r[1] > r[0] {
                rng.random_range(r[0]..r[1])
            } else {
                r[0]
            }
        };
        let ambient = pick(rng, ranges.ambient) as f32;
        let count = rng.random_range(ranges.lights[0]..=ranges.lights[1]);
        let lights = (0..count)
            .map(|_| {
                let radius = pick(rng, ranges.radius);
                let angle = rng.random_range(0.0..std::f64::consts::TAU);
                let p = centre
                    * Point3::new(
                        radius * angle.cos(),
                        radius * angle.sin(),
                        pick(rng, ranges.height),
                    );
                let j = ranges.color_jitter;
                let color = [0, 1, 2].map(|_| {
                    (1.0 + if j > 0.0 {
                        rng.random_range(-j..j)
                    } else {
                        0.0
                    })
                    .max(0.0) as f32
                });
                WorldLight {
                    position: [p.x, p.y, p.z],
                    color,
                    intensity: pick(rng, ranges.intensity) as f32,
                }
            })
            .collect();
        WorldLighting {
            ambient: [ambient; 3],
            lights,
        }
    }

    /// The same lights in a camera's optical frame (`T_world_camera` given).
    pub fn in_camera(&self, camera_pose: &Isometry3<f64>) -> Lighting {
        let to_cam = camera_pose.inverse();
        Lighting {
            ambient: self.ambient,
            lights: self
                .lights
                .iter()
                .map(|l| {
                    let p = to_cam * Point3::from(l.position);
                    PointLight {
                        position_camera: [p.x, p.y, p.z],
                        color: l.color,
                        intensity: l.intensity,
                    }
                })
                .collect(),
        }
    }
}

/// The simulated world's contents.
#[derive(Debug, Clone)]
pub struct SimScene {
    /// Object instances.
    pub objects: Vec<PlacedObject>,
    /// Support meshes (rendered with [`crate::render::SUPPORT_INSTANCE`]) at `T_world_support`.
    pub supports: Vec<(Arc<Mesh>, Isometry3<f64>)>,
    /// Lights.
    pub lighting: WorldLighting,
}
