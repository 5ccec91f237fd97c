//! Conversions between our f64 nalgebra poses and the f32 glam poses of parry and rapier.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use parry3d::math::{Pose, Rotation, Vector};

/// nalgebra → parry/rapier pose.
pub fn to_glam_pose(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

/// parry/rapier pose → nalgebra (the quaternion is re-normalised in f64).
pub fn from_glam_pose(p: &Pose) -> Isometry3<f64> {
    let t = p.translation;
    let q = p.rotation;
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::from_quaternion(Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}
