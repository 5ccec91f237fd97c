use nalgebra::{Isometry3, Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Builds `T = Trans(xyz) · Rz(yaw) · Ry(pitch) · Rx(roll)`, the URDF `<origin>` convention.
pub fn isometry_from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// Builds a pose from a translation and a quaternion given as `[w, x, y, z]`.
///
/// The quaternion is normalised; returns `None` if it is zero or not finite, so that a bad
/// value in a file or on a command line is reported rather than silently becoming identity.
pub fn isometry_from_xyz_quat(xyz: [f64; 3], wxyz: [f64; 4]) -> Option<Isometry3<f64>> {
    if !xyz.iter().chain(wxyz.iter()).all(|v| v.is_finite()) {
        return None;
    }
    let q = Quaternion::new(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
    if q.norm() < 1e-9 {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// The quaternion of a pose as `[w, x, y, z]` with `w >= 0` (a unique representative).
pub fn quat_wxyz(pose: &Isometry3<f64>) -> [f64; 4] {
    let q = pose.rotation.quaternion();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.w, s * q.i, s * q.j, s * q.k]
}

/// The homogeneous 4×4 matrix of a pose, row-major (16 numbers).
pub fn matrix_row_major(pose: &Isometry3<f64>) -> [f64; 16] {
    let m = pose.to_homogeneous();
    let mut out = [0.0; 16];
    for r in 0..4 {
        for c in 0..4 {
            out[r * 4 + c] = m[(r, c)];
        }
    }
    out
}

/// Inverse of [`matrix_row_major`]; the rotation block is re-orthonormalised.
pub fn isometry_from_matrix_row_major(m: &[f64; 16]) -> Isometry3<f64> {
    let rot = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    Isometry3::from_parts(Translation3::new(m[3], m[7], m[11]), nearest_rotation(&rot))
}

/// The rotation nearest (Frobenius) to a 3×3 matrix, e.g. a rotation read from a file with
/// rounded entries: `U·Vᵀ` from the SVD, with the sign fixed so that det = +1.
///
/// (nalgebra 0.35's `Rotation3::from_matrix` iterates from the identity and returns wrong
/// results for exact half turns such as diag(−1, 1, −1); this closed form has no such case.)
pub fn nearest_rotation(m: &Matrix3<f64>) -> UnitQuaternion<f64> {
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u.expect("requested U"), svd.v_t.expect("requested Vᵀ"));
    let mut r = u * v_t;
    if r.determinant() < 0.0 {
        let mut u = u;
        u.column_mut(2).neg_mut();
        r = u * v_t;
    }
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

/// Position error (m) and rotation error (rad, geodesic angle) between two poses.
pub fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let dp = (a.translation.vector - b.translation.vector).norm();
    let dr = a.rotation.angle_to(&b.rotation);
    (dp, dr)
}

/// A camera pose `T_world_camera` (optical frame: x right, y down, z forward) at `eye`, looking
/// at `target`, with the image's "up" (−y) as close to `up` as the view direction allows.
///
/// Returns `None` when `eye == target`. When `up` is parallel to the view direction, world +x
/// is used instead (the case of a camera looking straight down with the default `up` of +z).
pub fn look_at(
    eye: Vector3<f64>,
    target: Vector3<f64>,
    up: Vector3<f64>,
) -> Option<Isometry3<f64>> {
    let z = (target - eye).try_normalize(1e-9)?;
    let pick_up = |u: Vector3<f64>| {
        let x = z.cross(&u);
        x.try_normalize(1e-6)
    };
    let x = pick_up(up).or_else(|| pick_up(Vector3::x()))?;
    let y = z.cross(&x);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Some(Isometry3::from_parts(
        Translation3::from(eye),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_points_optical_axis_at_target_with_image_up_towards_up() {
        let eye = Vector3::new(0.5, 0.2, 0.6);
        let target = Vector3::new(0.5, 0.0, 0.0);
        let pose = look_at(eye, target, Vector3::z()).unwrap();
        let z_axis = pose.rotation * Vector3::z();
        assert!((z_axis - (target - eye).normalize()).norm() < 1e-12);
        // Image up (−y) has a positive component along world up.
        let up_in_world = pose.rotation * -Vector3::y();
        assert!(up_in_world.z > 0.0);
        // Straight down: falls back to world x as up.
        let down = look_at(eye, eye - Vector3::z(), Vector3::z()).unwrap();
        assert!(((down.rotation * -Vector3::y()) - Vector3::x()).norm() < 1e-12);
    }

    #[test]
    fn matrix_round_trip() {
        let p = isometry_from_xyz_rpy([0.1, -0.2, 0.3], [0.4, -0.5, 2.6]);
        let back = isometry_from_matrix_row_major(&matrix_row_major(&p));
        let (dp, dr) = pose_error(&p, &back);
        assert!(dp < 1e-12 && dr < 1e-9);
    }

    #[test]
    fn half_turns_and_rounded_matrices_become_the_right_rotation() {
        for diag in [[-1.0, 1.0, -1.0], [-1.0, -1.0, 1.0], [1.0, -1.0, -1.0]] {
            let m = Matrix3::from_diagonal(&Vector3::from(diag));
            let r = nearest_rotation(&m);
            assert!(
                (r.to_rotation_matrix().into_inner() - m).abs().max() < 1e-12,
                "{diag:?}"
            );
        }
        let exact = UnitQuaternion::from_euler_angles(0.3, -1.1, 2.0)
            .to_rotation_matrix()
            .into_inner();
        let rounded = exact.map(|v: f64| (v * 1e4).round() / 1e4);
        let r = nearest_rotation(&rounded);
        assert!(r.angle_to(&UnitQuaternion::from_matrix(&exact)) < 1e-4);
    }

    #[test]
    fn bad_quaternions_are_rejected() {
        assert!(isometry_from_xyz_quat([0.0; 3], [0.0; 4]).is_none());
        assert!(isometry_from_xyz_quat([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]).is_none());
    }
}
