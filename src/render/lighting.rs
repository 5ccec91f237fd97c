//! Scene lights and the Lambertian irradiance they give a surface point.
//!
//! Point lights do not fall off with distance: the cell's lamps are far from the objects
//! compared with the objects' size, so an inverse-square law would mostly rescale every pixel
//! alike, and it would make `intensity` depend on where the lamp is. Surfaces facing away from
//! a light get nothing from it; there are no shadows.

use super::RenderError;

/// A point light.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointLight {
    /// Position in the camera's optical frame, m.
    pub position_camera: [f64; 3],
    /// Linear RGB colour, nominally in `[0, 1]`.
    pub color: [f32; 3],
    /// Scale on `color`.
    pub intensity: f32,
}

/// The lights of one render: a uniform ambient term plus point lights.
#[derive(Debug, Clone, PartialEq)]
pub struct Lighting {
    /// Irradiance every surface gets regardless of orientation (1 = show albedo unchanged).
    pub ambient: [f32; 3],
    /// Point lights, each adding `color · intensity · max(0, n·l)`.
    pub lights: Vec<PointLight>,
}

impl Lighting {
    /// Checks every value is finite.
    ///
    /// # Errors
    /// [`RenderError::NonFiniteLighting`].
    pub fn validate(&self) -> Result<(), RenderError> {
        let finite = self.ambient.iter().all(|c| c.is_finite())
            && self.lights.iter().all(|l| {
                l.position_camera.iter().all(|c| c.is_finite())
                    && l.color.iter().all(|c| c.is_finite())
                    && l.intensity.is_finite()
            });
        if finite {
            Ok(())
        } else {
            Err(RenderError::NonFiniteLighting)
        }
    }
}

/// A light in the renderer's working precision, colour and intensity folded together.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Light {
    position: [f32; 3],
    radiance: [f32; 3],
}

impl Light {
    pub fn new(l: &PointLight) -> Self {
        Self {
            position: l.position_camera.map(|c| c as f32),
            radiance: l.color.map(|c| c * l.intensity),
        }
    }
}

/// Irradiance at camera-frame point `p` with unit normal `n`.
#[inline]
pub(crate) fn irradiance(
    ambient: [f32; 3],
    lights: &[Light],
    p: [f32; 3],
    n: [f32; 3],
) -> [f32; 3] {
    let mut e = ambient;
    for light in lights {
        let l = [
            light.position[0] - p[0],
            light.position[1] - p[1],
            light.position[2] - p[2],
        ];
        let n_dot_l = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
        if n_dot_l > 0.0 {
            let cos = n_dot_l / (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
            for (e, r) in e.iter_mut().zip(light.radiance) {
                *e += r * cos;
            }
        }
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambert_follows_the_cosine_and_ignores_distance() {
        let light = Light::new(&PointLight {
            position_camera: [0.0, 0.0, 0.0],
            color: [1.0, 0.5, 0.0],
            intensity: 2.0,
        });
        let facing = irradiance([0.1; 3], &[light], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]);
        assert_eq!(facing, [2.1, 1.1, 0.1]);
        let far = irradiance([0.1; 3], &[light], [0.0, 0.0, 5.0], [0.0, 0.0, -1.0]);
        assert_eq!(far, facing);
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let tilted = irradiance([0.0; 3], &[light], [0.0, 0.0, 1.0], [s, 0.0, -s]);
        assert!((tilted[0] - 2.0 * s).abs() < 1e-6);
        let away = irradiance([0.1; 3], &[light], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]);
        assert_eq!(away, [0.1; 3]);
    }

    #[test]
    fn non_finite_lighting_is_refused() {
        let mut l = Lighting {
            ambient: [0.2; 3],
            lights: vec![],
        };
        assert!(l.validate().is_ok());
        l.lights.push(PointLight {
            position_camera: [f64::NAN, 0.0, 0.0],
            color: [1.0; 3],
            intensity: 1.0,
        });
        assert_eq!(l.validate(), Err(RenderError::NonFiniteLighting));
    }
}
