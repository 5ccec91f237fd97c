//! Refusing estimates that no real object could have: one sunk through the resting surface, or
//! one placed away from the very points it was estimated from. A cell acts on what it
//! publishes — a box published 5 cm under the table, or 40 cm from its own detection's
//! points, is a failed grasp — so the pipeline drops such an estimate with the reason instead
//! (`implausible`, see [`super::pipeline::DropReason`]).
//!
//! Both checks are loose on purpose: a physically settled estimate rests on the surface
//! within millimetres and explains most of its segment, while the estimates refused are off
//! by centimetres; an object partly hidden or a segment holding a neighbour's points keeps a
//! good estimate well above the explained fraction below (measured in EXPERIMENTS.md,
//! "Detector: fewer missed and false objects").

use nalgebra::{Isometry3, Point3};

use crate::geometry::Mesh;
use crate::pose::model::ModelIndex;
use crate::pose::plane::Plane;

/// How far an estimate may be from physically possible.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlausibilityLimits {
    /// Deepest a model vertex may lie under the resting surface, m. Default 0.02: the
    /// surface fit and the settle agree to a few millimetres and a good estimate is off by
    /// about a centimetre at most, while an estimate through the table is off by several (on
    /// a validation set, EXPERIMENTS.md: 1.5 cm refused one good estimate of 90, 1.25 cm off
    /// and tilted; the refused ones were 1.6–16 cm under).
    pub max_below_surface: f64,
    /// A segment point is explained when the model's surface is this close, as a fraction of
    /// the model's diameter (at least [`MIN_EXPLAIN_DISTANCE`]). Default 0.1.
    pub explain_fraction_of_diameter: f64,
    /// Fewest of its segment's points an estimate must explain. Default 0.2.
    pub min_explained: f64,
}

/// The smallest distance at which a segment point counts as explained, m: the sensor's noise
/// at a metre.
pub const MIN_EXPLAIN_DISTANCE: f64 = 0.01;

impl Default for PlausibilityLimits {
    fn default() -> Self {
        PlausibilityLimits {
            max_below_surface: 0.02,
            explain_fraction_of_diameter: 0.1,
            min_explained: 0.2,
        }
    }
}

/// Why `pose` (`T_camera_model`) is physically impossible, or `None` when it is not:
/// `mesh` sunk more than the limit under `surface` (camera frame, normal towards the
/// camera), or fewer than the limit of `segment`'s points (camera frame) within reach of the
/// model's surface (`model`). An empty segment or no surface skips that check.
pub fn implausibility(
    pose: &Isometry3<f64>,
    mesh: &Mesh,
    model: &ModelIndex,
    segment: &[Point3<f64>],
    surface: Option<&Plane>,
    limits: &PlausibilityLimits,
) -> Option<String> {
    if let Some(plane) = surface {
        let lowest = mesh
            .positions
            .iter()
            .map(|v| plane.signed_distance(&(pose * Point3::from(v.map(f64::from)))))
            .fold(f64::INFINITY, f64::min);
        if -lowest > limits.max_below_surface {
            return Some(format!(
                "{:.1} cm through the resting surface",
                -lowest * 100.0
            ));
        }
    }
    if segment.is_empty() {
        return None;
    }
    let reach = (limits.explain_fraction_of_diameter * model.diameter()).max(MIN_EXPLAIN_DISTANCE);
    let inverse = pose.inverse();
    let explained = segment
        .iter()
        .filter(|p| model.any_within(&(inverse * *p), reach))
        .count() as f64
        / segment.len() as f64;
    (explained < limits.min_explained).then(|| {
        format!(
            "explains {:.0} % of its own points within {:.1} cm (at least {:.0} % expected)",
            explained * 100.0,
            reach * 100.0,
            limits.min_explained * 100.0
        )
    })
}

#[cfg(test)]
mod tests {
    use nalgebra::{Translation3, Unit, UnitQuaternion, Vector3};

    use super::*;
    use crate::geometry::mesh_ops::MeshOps;
    use crate::geometry::primitives::box_mesh;
    use crate::pose::cloud::PointCloud;

    /// A 10 cm cube resting on the plane z = 0 of a camera looking down from z = 1 (camera
    /// frame = world frame turned over: the plane's normal points at the camera).
    fn setup() -> (Mesh, ModelIndex, Plane, Vec<Point3<f64>>) {
        let mesh = box_mesh([0.1, 0.1, 0.1], [200, 200, 200]);
        let samples = mesh.sample_surface(2000, 7).unwrap();
        let cloud = PointCloud::with_normals(
            samples.iter().map(|s| s.position).collect(),
            samples.iter().map(|s| s.normal).collect(),
        )
        .unwrap();
        let model = ModelIndex::new(&cloud).unwrap();
        let plane = Plane {
            normal: Unit::new_normalize(Vector3::z()),
            offset: 0.0,
        };
        // The cube's top face, as the camera sees it, resting at z ∈ [0, 0.1].
        let top: Vec<Point3<f64>> = (0..100)
            .map(|i| {
                Point3::new(
                    -0.045 + 0.01 * (i % 10) as f64,
                    -0.045 + 0.01 * (i / 10) as f64,
                    0.1,
                )
            })
            .collect();
        (mesh, model, plane, top)
    }

    fn at(z: f64, x: f64) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::new(x, 0.0, z), UnitQuaternion::identity())
    }

    #[test]
    fn a_resting_pose_that_explains_its_points_is_kept() {
        let (mesh, model, plane, top) = setup();
        let limits = PlausibilityLimits::default();
        let why = implausibility(&at(0.05, 0.0), &mesh, &model, &top, Some(&plane), &limits);
        assert_eq!(why, None);
        // 1.5 cm into the surface is within a good estimate's error.
        let why = implausibility(&at(0.035, 0.0), &mesh, &model, &[], Some(&plane), &limits);
        assert_eq!(why, None);
    }

    #[test]
    fn a_pose_through_the_surface_is_refused() {
        let (mesh, model, plane, _) = setup();
        let why = implausibility(
            &at(0.02, 0.0),
            &mesh,
            &model,
            &[],
            Some(&plane),
            &PlausibilityLimits::default(),
        )
        .unwrap();
        assert!(why.contains("3.0 cm through the resting surface"), "{why}");
    }

    #[test]
    fn a_pose_away_from_its_own_points_is_refused() {
        let (mesh, model, plane, top) = setup();
        let limits = PlausibilityLimits::default();
        let why =
            implausibility(&at(0.05, 0.3), &mesh, &model, &top, Some(&plane), &limits).unwrap();
        assert!(why.contains("explains 0 %"), "{why}");
        // Without a surface only the points are checked.
        assert!(implausibility(&at(-0.5, 0.0), &mesh, &model, &top, None, &limits).is_some());
        assert!(implausibility(&at(-0.5, 0.0), &mesh, &model, &[], None, &limits).is_none());
    }
}
