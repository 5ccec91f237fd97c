//! The symmetries of an object's *shape*: the rigid motions that map its surface onto itself,
//! whatever its texture. A depth-only matcher cannot tell these poses apart (a box seen from
//! above looks the same turned half a turn), so judging it against the texture-aware BOP
//! symmetries of the library counts such flips as failures the depth could never avoid. The
//! error under the shape's symmetries is what depth-only stages (matching, clustering, ICP)
//! can be held to; the scene search and the detector's colour are what resolve the rest.
//!
//! Candidates are turns about the three axes of the mesh's bounding box through its centre:
//! quarter, half and three-quarter turns, and 10° steps for axes of revolution (a turn passes
//! when every sampled surface point lands within `tolerance` of the tangent plane of the
//! nearest of a denser set of surface samples).

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::kdtree::PointTree;
use crate::geometry::Mesh;
use crate::geometry::mesh_ops::MeshOps;
use crate::objects::{ContinuousSymmetry, Symmetries};

/// Surface points tested per turn.
const TEST_POINTS: usize = 400;
/// Surface points the tested ones must land near.
const REFERENCE_POINTS: usize = 6000;

/// The symmetries of a shape.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeSymmetries {
    /// Motions `S` (`T_model_model`, the identity first) with which `pose · S` shows the same
    /// surface as `pose`. Axes of revolution are sampled every 10°, so an error measured
    /// under them is within 5° of the exact one.
    pub motions: Vec<Isometry3<f64>>,
    /// The centre of a shape that is a surface of revolution about two axes (a sphere):
    /// every rotation about it is a symmetry.
    pub sphere_centre: Option<Point3<f64>>,
    /// The first axis of revolution found (model frame) and a point on it, if any.
    pub revolution: Option<(Unit<Vector3<f64>>, Point3<f64>)>,
}

impl ShapeSymmetries {
    /// The shape's symmetries joined with an object's declared ones, as [`Symmetries`] (what
    /// the evaluation and the clustering take): the declared continuous symmetry, else the
    /// shape's axis of revolution, as the continuous one; every declared and found turn as a
    /// discrete one. For a sphere only one axis can be continuous; turns about the others
    /// stay sampled every 10°.
    pub fn joined_with(&self, declared: &Symmetries) -> Symmetries {
        let continuous = if declared.continuous.is_empty() {
            self.revolution
                .iter()
                .map(|(axis, point)| ContinuousSymmetry {
                    axis: *axis,
                    offset: point.coords,
                })
                .collect()
        } else {
            declared.continuous.clone()
        };
        let mut discrete = declared.discrete.clone();
        discrete.extend(self.motions.iter().skip(1).copied());
        Symmetries {
            discrete,
            continuous,
        }
    }
}

/// The shape's symmetries found among the candidates.
pub fn shape_symmetries(mesh: &Mesh, tolerance: f64) -> ShapeSymmetries {
    let mut found = ShapeSymmetries {
        motions: vec![Isometry3::identity()],
        sphere_centre: None,
        revolution: None,
    };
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
    // Random samples leave gaps of a few spacings, so a moved point passes when it lies within
    // `tolerance` of the tangent plane of any reference sample within a few spacings (its own
    // face's samples are among them, also near an edge): measured on the coffee can (6000
    // samples over 630 cm², ~3.2 mm apart), a test against the nearest sample's position
    // within tolerance + one spacing failed a true 10° turn about the can's axis.
    let spacing = (mesh.surface_area() / REFERENCE_POINTS as f64).sqrt();
    let reach = tolerance + 3.0 * spacing;
    let about = |axis: Vector3<f64>, angle: f64| {
        Translation3::from(centre.coords)
            * UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle)
            * Translation3::from(-centre.coords)
    };
    let maps_onto_itself = |s: &Isometry3<f64>| {
        tested.iter().all(|p| {
            let q: Point3<f64> = s * p.position;
            let mut near_plane = false;
            tree.for_each_within(&q, reach, |n| {
                let r = &reference[n.index];
                near_plane |= (q - r.position).dot(&r.normal).abs() <= tolerance;
            });
            near_plane
        })
    };
    let mut revolution_axes = 0;
    for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
        let revolution = maps_onto_itself(&about(axis, 10f64.to_radians()))
            && maps_onto_itself(&about(axis, 130f64.to_radians()));
        revolution_axes += usize::from(revolution);
        if revolution && found.revolution.is_none() {
            found.revolution = Some((nalgebra::Unit::new_normalize(axis), centre));
        }
        let steps: Vec<f64> = if revolution {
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
                found.motions.push(s);
            }
        }
    }
    if revolution_axes >= 2 {
        found.sphere_centre = Some(centre);
    }
    found
}

/// Rotation and translation error of `estimate` against `truth` up to `symmetries`: the
/// smallest rotation error over `estimate · S`, and that pose's translation error (for a
/// sphere: no rotation error, and the distance between the centres).
pub fn error_up_to(
    estimate: &Isometry3<f64>,
    truth: &Isometry3<f64>,
    symmetries: &ShapeSymmetries,
) -> (f64, f64) {
    if let Some(c) = symmetries.sphere_centre {
        return (0.0, ((estimate * c) - (truth * c)).norm());
    }
    symmetries
        .motions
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
        assert_eq!(shape_symmetries(&b, 0.002).motions.len(), 4);
        let square = box_mesh([0.08, 0.08, 0.04], [200, 200, 200]);
        // Identity + z: 90, 180, 270 + half turns about x and y.
        let s = shape_symmetries(&square, 0.002);
        assert_eq!(s.motions.len(), 6);
        assert_eq!(s.sphere_centre, None);
        let half_turn = Isometry3::rotation(Vector3::z() * std::f64::consts::PI);
        let truth = Isometry3::translation(0.0, 0.0, 0.5);
        let (r, t) = error_up_to(&(truth * half_turn), &truth, &shape_symmetries(&b, 0.002));
        assert!(r < 1e-9 && t < 1e-9, "{r} {t}");
    }

    #[test]
    fn the_built_in_round_objects_are_surfaces_of_revolution_and_the_others_not() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sim/objects");
        let library = crate::objects::ObjectLibrary::load(&dir).unwrap();
        let round = [
            "folgers_classic_roast_coffee",
            "dasani_water_bottle",
            "scotch_duct_tape",
            "rawlings_baseball",
        ];
        for object in library.objects() {
            let s = shape_symmetries(&object.mesh, 0.002);
            let name = object.name.as_str();
            assert_eq!(
                s.revolution.is_some(),
                round.contains(&name),
                "{name}: {} motions",
                s.motions.len()
            );
            assert_eq!(
                s.sphere_centre.is_some(),
                name == "rawlings_baseball",
                "{name}"
            );
            if let Some((axis, _)) = s.revolution
                && name != "rawlings_baseball"
            {
                // Round shapes are built about their model z.
                assert!(axis.z.abs() > 0.999, "{name}: axis {axis:?}");
            }
        }
    }
}
