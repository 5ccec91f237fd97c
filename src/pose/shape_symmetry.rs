//! The symmetries of an object's *shape*: the rigid motions that map its surface onto itself,
//! whatever its texture. A depth-only matcher cannot tell these poses apart (a box seen from
//! above looks the same turned half a turn), so judging it against the texture-aware BOP
//! symmetries of the library counts such flips as failures the depth could never avoid. The
//! error under the shape's symmetries is what depth-only stages (matching, clustering, ICP)
//! can be held to; the scene search and the detector's colour are what resolve the rest.
//!
//! Candidates are turns about the three axes of the mesh's bounding box through its centre:
//! quarter, half and three-quarter turns, and 10° steps for axes of revolution (a turn passes
//! when every sampled surface point lands within `tolerance` of the surface, plus the
//! reference sampling's spacing).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use super::kdtree::PointTree;
use crate::geometry::Mesh;
use crate::geometry::mesh_ops::MeshOps;

/// Surface points tested per turn.
const TEST_POINTS: usize = 400;
/// Surface points the tested ones must land near.
const REFERENCE_POINTS: usize = 6000;

/// The shape's symmetries found among the candidates (the identity first), each
/// `T_model_model`: `pose · S` shows the same surface as `pose`. Axes of revolution are
/// sampled every 10°, so an error measured under them is within 5° of the exact one.
pub fn shape_symmetries(mesh: &Mesh, tolerance: f64) -> Vec<Isometry3<f64>> {
    let mut found = vec![Isometry3::identity()];
    let (Some(bounds), Ok(reference), Ok(tested)) = (
        mesh.bounds(),
        mesh.sample_surface(REFERENCE_POINTS, 1),
        mesh.sample_surface(TEST_POINTS, 2),
    ) else {
        return found;
    };
    let Ok(tree) = PointTree::new(&reference.iter().map(|s| s.position).collect::<Vec<_>>()) else {
        return found;
    };
    let centre = nalgebra::center(&bounds.min, &bounds.max);
    // A surface point lies within about one sample spacing of the nearest reference sample.
    let reach = tolerance + (mesh.surface_area() / REFERENCE_POINTS as f64).sqrt();
    let about = |axis: Vector3<f64>, angle: f64| {
        Translation3::from(centre.coords)
            * UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle)
            * Translation3::from(-centre.coords)
    };
    let maps_onto_itself = |s: &Isometry3<f64>| {
        tested.iter().all(|p| {
            let q: Point3<f64> = s * p.position;
            tree.nearest_within(&q, reach).is_some()
        })
    };
    for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
        let steps: Vec<f64> = if maps_onto_itself(&about(axis, 10f64.to_radians()))
            && maps_onto_itself(&about(axis, 130f64.to_radians()))
        {
            (1..36).map(|k| (10.0 * k as f64).to_radians()).collect()
        } else {
            [90.0f64, 180.0, 270.0]
                .iter()
                .map(|d| d.to_radians())
                .collect()
        };
        for angle in steps {
            let s = about(axis, angle);
            if maps_onto_itself(&s) {
                found.push(Isometry3::from_parts(s.translation, s.rotation));
            }
        }
    }
    found
}

/// Rotation and translation error of `estimate` against `truth` up to `symmetries` (as
/// returned by [`shape_symmetries`]): the smallest rotation error over `estimate · S`, and
/// that pose's translation error.
pub fn error_up_to(
    estimate: &Isometry3<f64>,
    truth: &Isometry3<f64>,
    symmetries: &[Isometry3<f64>],
) -> (f64, f64) {
    symmetries
        .iter()
        .map(|s| {
            let p = estimate * s;
            (
                p.rotation.angle_to(&truth.rotation),
                (p.translation.vector - truth.translation.vector).norm(),
            )
        })
        .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)))
        .unwrap_or((f64::INFINITY, f64::INFINITY))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::primitives::box_mesh;

    #[test]
    fn a_box_has_its_half_turns_and_a_square_prism_its_quarter_turns() {
        let b = box_mesh([0.12, 0.08, 0.04], [200, 200, 200]);
        // Identity + half turns about x, y, z.
        assert_eq!(shape_symmetries(&b, 0.002).len(), 4);
        let square = box_mesh([0.08, 0.08, 0.04], [200, 200, 200]);
        // Identity + z: 90, 180, 270 + half turns about x and y.
        assert_eq!(shape_symmetries(&square, 0.002).len(), 6);
        let half_turn = Isometry3::rotation(Vector3::z() * std::f64::consts::PI);
        let truth = Isometry3::translation(0.0, 0.0, 0.5);
        let (r, t) = error_up_to(&(truth * half_turn), &truth, &shape_symmetries(&b, 0.002));
        assert!(r < 1e-9 && t < 1e-9, "{r} {t}");
    }
}
