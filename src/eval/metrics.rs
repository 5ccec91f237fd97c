//! Pose errors of one estimate against its ground truth, all respecting the object's
//! symmetries (an estimate that differs from the truth only by a symmetry is exact: no image
//! can tell them apart).
//!
//! - rotation: the geodesic angle to the closest symmetric equivalent of the truth, and the
//!   paper's measure, the mean of |roll|, |pitch|, |yaw| of the same relative rotation;
//! - translation: how far the object's centre (its bounding-box centre, so that the error does
//!   not depend on where a mesh file put its origin) is from where that equivalent puts it;
//! - ADD-S (Hinterstoisser et al.): the mean distance from each model point under the estimate
//!   to the nearest model point under the truth.

use nalgebra::{Isometry3, Point3, UnitQuaternion};

use crate::geometry::mesh_ops::{MeshOps, SurfacePoint};
use crate::objects::{ObjectModel, Symmetries};
use crate::pose::kdtree::PointTree;

/// Surface samples for ADD-S: about the BOP toolkit's model density for table-top objects, and
/// a mean over 1000 distances is stable to well under a millimetre.
pub const ADD_S_SAMPLES: usize = 1000;
/// Seed of the ADD-S samples, fixed so that scores are the same on every run.
const SAMPLE_SEED: u64 = 0x5eed_add5;

/// Errors of one estimate; angles in radians, distances in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseErrors {
    /// Geodesic angle between the estimate and the closest symmetric equivalent of the truth.
    pub rotation: f64,
    /// Mean of |roll|, |pitch|, |yaw| of the rotation from that equivalent to the estimate
    /// (the paper's rotation error).
    pub rotation_rpy: f64,
    /// Distance between the object's centre under the estimate and under that equivalent.
    pub translation: f64,
    /// ADD-S.
    pub add_s: f64,
}

/// What the metrics need of one object model, prepared once per object: its symmetries, its
/// centre and a k-d tree over surface samples.
#[derive(Debug)]
pub struct ScoringModel {
    symmetries: Symmetries,
    /// Every rotation about `centre` is a symmetry (a ball): [`Symmetries`] holds at most one
    /// continuous axis, so this case is its own.
    any_rotation: bool,
    centre: Point3<f64>,
    samples: Vec<Point3<f64>>,
    tree: PointTree,
}

/// Whether the continuous symmetries generate every rotation: two non-parallel axes do (a
/// ball, which BOP files can only declare as continuous symmetries about two or three axes
/// through its centre, as `pybullet_val`'s `models_info.json` does).
fn spans_every_rotation(symmetries: &Symmetries) -> bool {
    let axes = &symmetries.continuous;
    axes.iter().enumerate().any(|(i, a)| {
        axes[i + 1..]
            .iter()
            .any(|b| a.axis.cross(&b.axis).norm() > 1e-6)
    })
}

/// Why a model cannot be scored against.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ScoringModelError {
    /// The mesh has no surface to sample (no triangles or no area).
    #[error("object {obj_id}: cannot sample its surface: {reason}")]
    NoSurface {
        /// The object.
        obj_id: u32,
        /// Why.
        reason: String,
    },
}

impl ScoringModel {
    /// Prepares `object` with [`ADD_S_SAMPLES`] surface samples.
    ///
    /// # Errors
    /// The mesh has no surface.
    pub fn new(object: &ObjectModel) -> Result<Self, ScoringModelError> {
        Self::with_samples(object, ADD_S_SAMPLES)
    }

    /// Prepares `object` with `count` surface samples (at least one).
    ///
    /// # Errors
    /// The mesh has no surface.
    pub fn with_samples(object: &ObjectModel, count: usize) -> Result<Self, ScoringModelError> {
        let no_surface = |reason: String| ScoringModelError::NoSurface {
            obj_id: object.id.0,
            reason,
        };
        let samples: Vec<Point3<f64>> = object
            .mesh
            .sample_surface(count.max(1), SAMPLE_SEED)
            .map_err(|p| no_surface(p.to_string()))?
            .iter()
            .map(|s: &SurfacePoint| s.position)
            .collect();
        let tree = PointTree::new(&samples).map_err(|e| no_surface(e.to_string()))?;
        let centre = object
            .mesh
            .bounds()
            .map_or_else(Point3::origin, |b| b.center());
        Ok(ScoringModel {
            symmetries: object.symmetries.clone(),
            any_rotation: spans_every_rotation(&object.symmetries),
            centre,
            samples,
            tree,
        })
    }

    /// The same model with every rotation about its centre a symmetry (a ball without
    /// markings, or a ball judged on its shape): rotation errors are zero and the translation
    /// error is the distance between the centres.
    pub fn with_any_rotation(mut self) -> Self {
        self.any_rotation = true;
        self
    }

    /// All errors of `estimate` against `truth` (both `T_camera_model`).
    pub fn errors(&self, estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> PoseErrors {
        if self.any_rotation {
            return PoseErrors {
                rotation: 0.0,
                rotation_rpy: 0.0,
                translation: (estimate * self.centre - truth * self.centre).norm(),
                add_s: self.add_s(estimate, truth),
            };
        }
        let closest = self.symmetries.closest_equivalent(truth, estimate);
        let relative = closest.pose.rotation.inverse() * estimate.rotation;
        PoseErrors {
            rotation: closest.rotation,
            rotation_rpy: roll_pitch_yaw_error(&relative),
            translation: (estimate * self.centre - closest.pose * self.centre).norm(),
            add_s: self.add_s(estimate, truth),
        }
    }

    /// ADD-S of `estimate` against `truth`. Computed in the model frame: each sample moved by
    /// `truth⁻¹ · estimate` is looked up in the tree built once over the unmoved samples
    /// (distances are the same in any frame, so no cloud is rebuilt per estimate).
    pub fn add_s(&self, estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> f64 {
        let relative = truth.inverse() * estimate;
        let sum: f64 = self
            .samples
            .iter()
            .map(|p| self.tree.nearest(&(relative * p)).distance_squared.sqrt())
            .sum();
        sum / self.samples.len() as f64
    }
}

/// Mean of |roll|, |pitch|, |yaw| (radians) of a rotation, with nalgebra's convention
/// `R = R_z(yaw) · R_y(pitch) · R_x(roll)`: the paper's rotation error. Unlike the geodesic
/// angle it depends on the axes, and it is not symmetric under inversion; kept to compare
/// with the paper's figures.
pub fn roll_pitch_yaw_error(rotation: &UnitQuaternion<f64>) -> f64 {
    let (roll, pitch, yaw) = rotation.euler_angles();
    (roll.abs() + pitch.abs() + yaw.abs()) / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mesh::Mesh;
    use crate::geometry::mesh_ops::compute_vertex_normals;
    use crate::objects::{ContinuousSymmetry, ObjectId};
    use nalgebra::{Translation3, Vector3};
    use std::f64::consts::{FRAC_PI_2, PI};

    /// An axis-aligned box of half sizes `h`, centred at `c`, wound outwards.
    fn cuboid(h: [f32; 3], c: [f32; 3]) -> Mesh {
        let corner =
            |i: usize| [0, 1, 2].map(|k| c[k] + if (i >> k) & 1 == 1 { h[k] } else { -h[k] });
        let positions: Vec<[f32; 3]> = (0..8).map(corner).collect();
        let triangles = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        Mesh {
            normals: compute_vertex_normals(&positions, &triangles),
            positions,
            uvs: None,
            colors: None,
            triangles,
            texture: None,
            base_color: [128, 128, 128],
        }
    }

    fn object(mesh: Mesh, symmetries: Symmetries) -> ObjectModel {
        ObjectModel {
            id: ObjectId(1),
            name: "box".into(),
            diameter: mesh.diameter(),
            mesh,
            mass: 0.1,
            friction: 0.5,
            restitution: 0.0,
            symmetries,
            source: Default::default(),
        }
    }

    fn rotation(axis: Vector3<f64>, angle: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_scaled_axis(axis.normalize() * angle)
    }

    #[test]
    fn roll_pitch_yaw_of_single_axis_turns_is_a_third_of_the_angle() {
        let a = 0.3;
        for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
            let e = roll_pitch_yaw_error(&rotation(axis, a));
            assert!((e - a / 3.0).abs() < 1e-12, "{axis}: {e}");
            let e = roll_pitch_yaw_error(&rotation(axis, -a));
            assert!((e - a / 3.0).abs() < 1e-12, "{axis}: {e}");
        }
        assert_eq!(roll_pitch_yaw_error(&UnitQuaternion::identity()), 0.0);
        // Composed in z·y·x order, each angle comes back as itself.
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.4);
        assert!((roll_pitch_yaw_error(&q) - 0.7 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn add_s_is_zero_at_the_truth_and_ignores_a_box_symmetry_but_not_a_shift() {
        let model = ScoringModel::new(&object(
            cuboid([0.05, 0.03, 0.02], [0.0; 3]),
            Symmetries::none(),
        ))
        .unwrap();
        let truth = Isometry3::from_parts(
            Translation3::new(0.1, -0.05, 0.6),
            rotation(Vector3::new(1.0, 2.0, -0.5), 0.8),
        );
        assert!(model.add_s(&truth, &truth) < 1e-12);
        // Half a turn about z maps the box onto itself: every moved sample lies on the
        // surface, near (not on) another sample.
        let turned = truth * Isometry3::rotation(Vector3::z() * PI);
        let spacing = model.add_s(&turned, &truth);
        assert!(spacing < 0.005, "{spacing}");
        // ADD (no nearest neighbour) of the same turn is centimetres.
        let add: f64 = model
            .samples
            .iter()
            .map(|p| (turned * p - truth * p).norm())
            .sum::<f64>()
            / model.samples.len() as f64;
        assert!(add > 0.02, "{add}");
        // A shift far beyond the object's size: every point is nearly that far from the
        // other cloud, less at most the object's diameter (0.12 m).
        let far = Isometry3::translation(0.0, 0.0, 1.0) * truth;
        let d = model.add_s(&far, &truth);
        assert!(d > 1.0 - 0.125 && d <= 1.0 + 1e-9, "{d}");
    }

    #[test]
    fn errors_respect_symmetries_and_measure_the_centre() {
        // A box off its origin: centre (0.1, 0, 0), so a turn about the model z moves it.
        let mesh = cuboid([0.05, 0.03, 0.02], [0.1, 0.0, 0.0]);
        let plain = ScoringModel::new(&object(mesh.clone(), Symmetries::none())).unwrap();
        let truth = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.7),
            rotation(Vector3::new(0.3, -1.0, 0.2), 1.1),
        );
        let estimate = truth * Isometry3::rotation(Vector3::z() * FRAC_PI_2 / 3.0);
        let e = plain.errors(&estimate, &truth);
        assert!((e.rotation - FRAC_PI_2 / 3.0).abs() < 1e-9, "{e:?}");
        assert!((e.rotation_rpy - FRAC_PI_2 / 9.0).abs() < 1e-9, "{e:?}");
        // The centre swings on a 0.1 m radius by 30°: chord 2 · 0.1 · sin 15°.
        let chord = 0.2 * (FRAC_PI_2 / 6.0).sin();
        assert!((e.translation - chord).abs() < 1e-7, "{e:?}");

        // The same box with a continuous symmetry about the z axis through its centre: the
        // turn about that axis is no error at all.
        let axis = ContinuousSymmetry {
            axis: Vector3::z_axis(),
            offset: Vector3::new(0.1, 0.0, 0.0),
        };
        let symmetric = ScoringModel::new(&object(
            mesh,
            Symmetries {
                discrete: vec![],
                continuous: vec![axis],
            },
        ))
        .unwrap();
        let estimate = truth * axis.at(1.0);
        let e = symmetric.errors(&estimate, &truth);
        assert!(e.rotation < 1e-9 && e.rotation_rpy < 1e-9, "{e:?}");
        assert!(e.translation < 1e-9, "{e:?}");
        // The geodesic error equals the symmetries' rotation distance.
        let tilted = truth * Isometry3::rotation(Vector3::x() * 0.2);
        let e = symmetric.errors(&tilted, &truth);
        let d = Symmetries {
            discrete: vec![],
            continuous: vec![axis],
        }
        .rotation_distance(&tilted.rotation, &truth.rotation);
        assert!((e.rotation - d).abs() < 1e-9 && (d - 0.2).abs() < 1e-9);
    }

    #[test]
    fn a_model_with_any_rotation_scores_the_centre_only() {
        // A cube off its origin: centre (0.1, 0, 0).
        let mesh = cuboid([0.03, 0.03, 0.03], [0.1, 0.0, 0.0]);
        let ball = ScoringModel::new(&object(mesh, Symmetries::none()))
            .unwrap()
            .with_any_rotation();
        let truth = Isometry3::translation(0.0, 0.0, 0.7);
        // Turned about its centre and moved 1 cm: no rotation error, 1 cm translation.
        let about_centre = Translation3::new(0.1, 0.0, 0.0)
            * rotation(Vector3::new(1.0, 1.0, 0.0), 0.9)
            * Translation3::new(-0.1, 0.0, 0.0);
        let estimate = Isometry3::translation(0.01, 0.0, 0.0) * truth * about_centre;
        let e = ball.errors(&estimate, &truth);
        assert_eq!((e.rotation, e.rotation_rpy), (0.0, 0.0));
        assert!((e.translation - 0.01).abs() < 1e-9, "{e:?}");
        // Declared as continuous symmetries about x, y and z through the centre (as BOP
        // files must declare a ball): the same.
        let about = |axis: Vector3<f64>| ContinuousSymmetry {
            axis: nalgebra::Unit::new_normalize(axis),
            offset: Vector3::new(0.1, 0.0, 0.0),
        };
        let declared = Symmetries {
            discrete: vec![],
            continuous: vec![
                about(Vector3::x()),
                about(Vector3::y()),
                about(Vector3::z()),
            ],
        };
        let mesh = cuboid([0.03, 0.03, 0.03], [0.1, 0.0, 0.0]);
        let ball = ScoringModel::new(&object(mesh, declared)).unwrap();
        assert_eq!(ball.errors(&estimate, &truth), e);
        // One axis alone is a can, not a ball.
        let can = Symmetries {
            discrete: vec![],
            continuous: vec![about(Vector3::z())],
        };
        let mesh = cuboid([0.03, 0.03, 0.03], [0.1, 0.0, 0.0]);
        let can = ScoringModel::new(&object(mesh, can)).unwrap();
        assert!(can.errors(&estimate, &truth).rotation > 0.1);
    }
}
