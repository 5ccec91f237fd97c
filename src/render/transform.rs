//! Moving mesh vertices into the camera frame, once per vertex rather than once per triangle
//! corner (a closed mesh shares each vertex between ~6 triangles).

use nalgebra::Isometry3;

use super::RenderError;
use super::camera::Projector;
use super::frustum::{CLIP, Frustum};
use super::raster::ScreenVertex;

/// A vertex in the camera frame, with its outcode and, when it needs no clipping, its
/// projection already snapped for the rasteriser.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CamVertex {
    pub p: [f32; 3],
    pub code: u32,
    /// Meaningful only when `code & CLIP == 0`.
    pub screen: ScreenVertex,
}

/// `T_camera_object` in the renderer's working precision: a row-major rotation and a
/// translation.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rigid {
    r: [[f32; 3]; 3],
    t: [f32; 3],
}

impl Rigid {
    pub fn new(pose: &Isometry3<f64>) -> Self {
        let m = pose.rotation.to_rotation_matrix();
        let m = m.matrix();
        let t = &pose.translation.vector;
        Self {
            r: std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)] as f32)),
            t: std::array::from_fn(|i| t[i] as f32),
        }
    }

    #[inline]
    pub fn rotate(&self, v: &[f32; 3]) -> [f32; 3] {
        self.r
            .map(|row| row[0] * v[0] + row[1] * v[1] + row[2] * v[2])
    }

    #[inline]
    pub fn apply(&self, p: &[f32; 3]) -> [f32; 3] {
        let r = self.rotate(p);
        [r[0] + self.t[0], r[1] + self.t[1], r[2] + self.t[2]]
    }
}

/// Appends the camera-frame form of every position to `out`.
///
/// # Errors
/// [`RenderError::NonFiniteVertex`] if a position is not finite before or after the move
/// (an overflow to infinity would otherwise reach the rasteriser).
pub(crate) fn transform_positions(
    positions: &[[f32; 3]],
    pose: &Rigid,
    frustum: &Frustum,
    projector: &Projector,
    instance: usize,
    out: &mut Vec<CamVertex>,
) -> Result<(), RenderError> {
    out.reserve(positions.len());
    for (vertex, p) in positions.iter().enumerate() {
        let p = pose.apply(p);
        if !p.iter().all(|c| c.is_finite()) {
            return Err(RenderError::NonFiniteVertex { instance, vertex });
        }
        let code = frustum.outcode(&p);
        let screen = if code & CLIP == 0 {
            ScreenVertex::new(projector.project(p))
        } else {
            ScreenVertex::default()
        };
        out.push(CamVertex { p, code, screen });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

    use super::super::roi::Rect;
    use super::*;
    use crate::config::CameraIntrinsics;

    /// The renderer's projection of a model point equals a hand-written K·(R·p + t), half a
    /// pixel over (the rasteriser's pixel-edge coordinates).
    #[test]
    fn vertex_projection_is_k_r_t() {
        let k = CameraIntrinsics::pinhole(640, 480, [615.3, 612.9], [318.7, 243.1]);
        let rot = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.4)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.3);
        let pose = Isometry3::from_parts(Translation3::new(0.02, -0.03, 0.55), rot);
        let projector = Projector::new(&k);
        let frustum = Frustum::new(
            &projector,
            640,
            480,
            Rect::from(super::super::Roi::full(640, 480)),
            0.01,
        );
        let model = [
            [0.05_f32, -0.02, 0.03],
            [-0.04, 0.06, -0.01],
            [0.0, 0.0, 0.0],
        ];
        let mut out = Vec::new();
        transform_positions(
            &model,
            &Rigid::new(&pose),
            &frustum,
            &projector,
            0,
            &mut out,
        )
        .unwrap();
        let r = rot.to_rotation_matrix();
        for (m, v) in model.iter().zip(&out) {
            let p = Point3::new(m[0] as f64, m[1] as f64, m[2] as f64);
            let pc = r * p + Vector3::new(0.02, -0.03, 0.55);
            let kp =
                nalgebra::Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0) * pc.coords;
            let (u, v_) = (kp.x / kp.z + 0.5, kp.y / kp.z + 0.5);
            assert!(
                (v.screen.u as f64 - u).abs() < 1e-3,
                "{} vs {u}",
                v.screen.u
            );
            assert!((v.screen.v as f64 - v_).abs() < 1e-3);
            assert!((v.screen.inv_z as f64 - 1.0 / pc.z).abs() < 1e-6);
            // The snapped position is within half a 1/256 px step of the exact one.
            assert!((v.screen.x as f64 / 256.0 - u).abs() <= 0.5 / 256.0 + 1e-3);
            assert!((v.screen.y as f64 / 256.0 - v_).abs() <= 0.5 / 256.0 + 1e-3);
        }
    }

    #[test]
    fn non_finite_vertices_are_refused() {
        let projector = Projector::new(&CameraIntrinsics::pinhole(4, 4, [1.0, 1.0], [0.0, 0.0]));
        let frustum = Frustum::new(
            &projector,
            4,
            4,
            Rect::from(super::super::Roi::full(4, 4)),
            0.01,
        );
        let mut out = Vec::new();
        let err = transform_positions(
            &[[0.0, 0.0, 1.0], [f32::NAN, 0.0, 1.0]],
            &Rigid::new(&Isometry3::identity()),
            &frustum,
            &projector,
            3,
            &mut out,
        );
        assert_eq!(
            err,
            Err(RenderError::NonFiniteVertex {
                instance: 3,
                vertex: 1
            })
        );
    }
}
