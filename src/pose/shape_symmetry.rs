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
use crate::geometry::mesh_ops::{MeshOps, SurfacePoint};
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
    /// Only the identity: what a shape without candidates to test (no surface) has.
    fn identity_only() -> Self {
        ShapeSymmetries {
            motions: vec![Isometry3::identity()],
            sphere_centre: None,
            revolution: None,
        }
    }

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
    SurfaceTest::new(mesh).map_or_else(ShapeSymmetries::identity_only, |test| {
        test.candidates_passing(tolerance)
    })
}

/// [`shape_symmetries`] made a group, as an object file must list them (`object.toml`'s
/// symmetries with the identity are closed under composition): the turns found are tested one
/// at a time, so sampling can pass a turn and fail a product of two that passed (a square
/// prism passes its quarter turns about z and the half turns about x and y, but the half
/// turns about its diagonals are their products). Where the shape has no axis of revolution,
/// the motions become the group the found turns generate, each added product checked at twice
/// the tolerance (two turns within `tolerance` compose to one within twice that); when a
/// product fails, or the group grows past [`LARGEST_TURN_GROUP`], the largest group made of
/// found turns alone. A shape of revolution keeps its motions as found (the turns about the
/// axis are samples of the continuous symmetry, not a group of their own).
pub fn shape_symmetry_group(mesh: &Mesh, tolerance: f64) -> ShapeSymmetries {
    let Some(test) = SurfaceTest::new(mesh) else {
        return ShapeSymmetries::identity_only();
    };
    let mut found = test.candidates_passing(tolerance);
    if found.revolution.is_none() {
        let turns = &found.motions[1..];
        found.motions = group_generated(turns)
            .filter(|group| {
                group[1..]
                    .iter()
                    .filter(|g| !contains(turns, g))
                    .all(|g| test.maps_onto_itself(g, 2.0 * tolerance))
            })
            .unwrap_or_else(|| largest_group_within(turns));
    }
    found
}

/// The most elements a group of proper turns of a bounded shape about one centre has with
/// finitely many: the rotations of a cube (24), doubled for slack.
const LARGEST_TURN_GROUP: usize = 48;

/// Two motions within this of each other (rad, and m) are the same: the candidates are exact
/// turns, so their products differ from each other only by rounding.
const SAME_MOTION: f64 = 1e-6;

fn same_motion(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
    a.rotation.angle_to(&b.rotation) < SAME_MOTION
        && (a.translation.vector - b.translation.vector).norm() < SAME_MOTION
}

fn contains(motions: &[Isometry3<f64>], m: &Isometry3<f64>) -> bool {
    motions.iter().any(|n| same_motion(n, m))
}

/// The group `generators` generate (the identity first), or `None` past
/// [`LARGEST_TURN_GROUP`] elements.
fn group_generated(generators: &[Isometry3<f64>]) -> Option<Vec<Isometry3<f64>>> {
    let mut group = vec![Isometry3::identity()];
    let mut frontier = vec![Isometry3::identity()];
    while let Some(g) = frontier.pop() {
        for s in generators {
            let product = g * s;
            if !contains(&group, &product) {
                if group.len() == LARGEST_TURN_GROUP {
                    return None;
                }
                group.push(product);
                frontier.push(product);
            }
        }
    }
    Some(group)
}

/// The largest group (the identity first) whose other elements are all among `turns`: over
/// every subset of them as generators, the first largest in subset order (deterministic).
fn largest_group_within(turns: &[Isometry3<f64>]) -> Vec<Isometry3<f64>> {
    let mut best = vec![Isometry3::identity()];
    // The candidates are three turns about each of three axes: at most 2⁹ subsets.
    let subsets = 1u32 << turns.len();
    for mask in 1..subsets {
        let generators: Vec<_> = (0..turns.len())
            .filter(|i| mask & (1 << i) != 0)
            .map(|i| turns[i])
            .collect();
        if let Some(group) = group_generated(&generators)
            && group.len() > best.len()
            && group[1..].iter().all(|g| contains(turns, g))
        {
            best = group;
        }
    }
    best
}

/// Whether a motion maps a mesh's surface onto itself, judged on samples: every tested
/// surface point must land within the tolerance of the tangent plane of a nearby reference
/// sample.
struct SurfaceTest {
    reference: Vec<SurfacePoint>,
    tested: Vec<SurfacePoint>,
    tree: PointTree,
    /// Mean distance between reference samples, m.
    spacing: f64,
    /// The bounding box's centre, which the candidate turns are about.
    centre: Point3<f64>,
}

impl SurfaceTest {
    fn new(mesh: &Mesh) -> Option<Self> {
        let (Some(bounds), Ok(reference), Ok(tested)) = (
            mesh.bounds(),
            mesh.sample_surface(REFERENCE_POINTS, 1),
            mesh.sample_surface(TEST_POINTS, 2),
        ) else {
            return None;
        };
        let tree =
            PointTree::new(&reference.iter().map(|s| s.position).collect::<Vec<_>>()).ok()?;
        Some(SurfaceTest {
            reference,
            tested,
            tree,
            spacing: (mesh.surface_area() / REFERENCE_POINTS as f64).sqrt(),
            centre: nalgebra::center(&bounds.min, &bounds.max),
        })
    }

    fn maps_onto_itself(&self, s: &Isometry3<f64>, tolerance: f64) -> bool {
        // Random samples leave gaps of a few spacings, so a moved point passes when it lies
        // within `tolerance` of the tangent plane of any reference sample within a few
        // spacings (its own face's samples are among them, also near an edge): measured on the
        // coffee can (6000 samples over 630 cm², ~3.2 mm apart), a test against the nearest
        // sample's position within tolerance + one spacing failed a true 10° turn about the
        // can's axis.
        let reach = tolerance + 3.0 * self.spacing;
        self.tested.iter().all(|p| {
            let q: Point3<f64> = s * p.position;
            let mut near_plane = false;
            self.tree.for_each_within(&q, reach, |n| {
                let r = &self.reference[n.index];
                near_plane |= (q - r.position).dot(&r.normal).abs() <= tolerance;
            });
            near_plane
        })
    }

    /// The candidate turns that pass, about the bounding box's axes through its centre.
    fn candidates_passing(&self, tolerance: f64) -> ShapeSymmetries {
        let mut found = ShapeSymmetries::identity_only();
        let centre = self.centre;
        let about = |axis: Vector3<f64>, angle: f64| {
            Translation3::from(centre.coords)
                * UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle)
                * Translation3::from(-centre.coords)
        };
        let mut revolution_axes = 0;
        for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
            let revolution = self.maps_onto_itself(&about(axis, 10f64.to_radians()), tolerance)
                && self.maps_onto_itself(&about(axis, 130f64.to_radians()), tolerance);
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
                if self.maps_onto_itself(&s, tolerance) {
                    found.motions.push(s);
                }
            }
        }
        if revolution_axes >= 2 {
            found.sphere_centre = Some(centre);
        }
        found
    }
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
    fn the_group_adds_the_products_of_found_turns_and_only_those_the_shape_has() {
        // A square prism: its quarter turns about z and half turns about x and y are found
        // one by one; the half turns about the two diagonals are their products (D4, 8).
        let square = box_mesh([0.08, 0.08, 0.04], [200, 200, 200]);
        let group = shape_symmetry_group(&square, 0.002).motions;
        assert_eq!(group.len(), 8);
        let diagonal =
            Isometry3::rotation(Vector3::new(1.0, 1.0, 0.0).normalize() * std::f64::consts::PI);
        assert!(contains(&group, &diagonal));
        // A cube: the 24 rotations of the octahedral group, from 9 found turns.
        let cube = box_mesh([0.06, 0.06, 0.06], [200, 200, 200]);
        assert_eq!(shape_symmetries(&cube, 0.002).motions.len(), 10);
        assert_eq!(shape_symmetry_group(&cube, 0.002).motions.len(), 24);
        // A plain box: its half turns are a group already.
        let b = box_mesh([0.12, 0.08, 0.04], [200, 200, 200]);
        assert_eq!(shape_symmetry_group(&b, 0.002).motions.len(), 4);
        for group in [&group, &shape_symmetry_group(&cube, 0.002).motions] {
            for a in group.iter() {
                for b in group.iter() {
                    assert!(contains(group, &(a * b)));
                }
            }
        }
    }

    #[test]
    fn found_turns_that_are_no_group_shrink_to_the_largest_group_among_them() {
        let turn =
            |axis: Vector3<f64>, degrees: f64| Isometry3::rotation(axis * degrees.to_radians());
        // A quarter turn found without its inverse, and two half turns without their product.
        let found = [
            turn(Vector3::z(), 90.0),
            turn(Vector3::z(), 180.0),
            turn(Vector3::x(), 180.0),
        ];
        let group = largest_group_within(&found);
        assert_eq!(group.len(), 2, "{group:?}");
        assert!(same_motion(&group[1], &found[1]) || same_motion(&group[1], &found[2]));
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
