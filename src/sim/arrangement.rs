//! Evaluation scenes with a prescribed physical structure, like the paper's Extended Rutgers
//! set: three objects that are independent, with one dependency, or stacked three high, and
//! an industrial bin of several instances of one object.
//!
//! Scenes are proposed constructively (objects apart, or dropped onto the settled rest pose
//! of the previous one) and then *verified* with the measured dependency graph, because a
//! dropped object can slide off, bounce away or knock its support over; a proposal that fails
//! is redrawn. Every choice comes from the caller's seeded generator, so a seed gives one
//! scene.

use std::str::FromStr;

use std::f64::consts::TAU;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::dependency::{DependencyGraph, DependencyOptions};
use super::drop::{DropSpec, Placement, Release, ReleaseError, random_subset, release_objects};
use super::packing::{PackOptions, pack_bin};
use crate::geometry::to_glam_pose;
use crate::objects::ObjectId;
use crate::physics::ObjectSet;
use crate::physics::{PhysicsBody, PhysicsError, PhysicsWorld, separation};

/// The structure of an evaluation scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SceneCategory {
    /// Three objects, none touching another.
    Independent,
    /// Three objects: one rests on or leans against a second; the third lies apart.
    TwoDependency,
    /// Three objects in a stack or chain: the second on the first, the third on the second.
    ThreeDependency,
    /// Several instances of one object dropped into a bin (industrial bin picking).
    Bin,
    /// 10–20 instances of one to three box or cylinder objects packed side by side in
    /// layers in a bin, as a warehouse tote holds products (see [`super::packing`]).
    DenselyPacked,
}

impl SceneCategory {
    /// The three table-top categories of the Extended Rutgers set.
    pub const TABLE_TOP: [SceneCategory; 3] = [
        SceneCategory::Independent,
        SceneCategory::TwoDependency,
        SceneCategory::ThreeDependency,
    ];

    /// Every category.
    pub const ALL: [SceneCategory; 5] = [
        SceneCategory::Independent,
        SceneCategory::TwoDependency,
        SceneCategory::ThreeDependency,
        SceneCategory::Bin,
        SceneCategory::DenselyPacked,
    ];

    /// Whether scenes of the category are made in a bin.
    pub fn in_bin(self) -> bool {
        matches!(self, SceneCategory::Bin | SceneCategory::DenselyPacked)
    }

    /// The name used in files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            SceneCategory::Independent => "independent",
            SceneCategory::TwoDependency => "two_dependency",
            SceneCategory::ThreeDependency => "three_dependency",
            SceneCategory::Bin => "bin",
            SceneCategory::DenselyPacked => "densely_packed",
        }
    }
}

impl std::fmt::Display for SceneCategory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A category name that is none of [`SceneCategory::as_str`]'s.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown scene category {0:?} (expected independent, two_dependency, three_dependency, bin \
     or densely_packed)"
)]
pub struct UnknownCategory(pub String);

impl FromStr for SceneCategory {
    type Err = UnknownCategory;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SceneCategory::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| UnknownCategory(s.to_string()))
    }
}

/// Tunables of [`arrange`].
#[derive(Debug, Clone, PartialEq)]
pub struct ArrangeOptions {
    /// Proposals tried before giving up. Default 40: the hardest category, a three-stack,
    /// passes about one proposal in three with the built-in objects (3.2 attempts per scene
    /// over 20 seeds), so 40 failures in a row are a one-in-a-million event.
    pub max_attempts: usize,
    /// How dependencies are measured.
    pub dependency: DependencyOptions,
    /// Release x, y of table-top scenes are kept this far inside the extent's edges, m.
    /// Default 0.05, so that an object tipping over on landing stays on the surface. (Bin
    /// instances are kept one bounding radius from the walls instead.)
    pub edge_margin: f64,
    /// Height an object dropped onto a pile falls before it touches the pile's highest point,
    /// m. Default 0.02: low enough that it lands where it is aimed.
    pub stack_clearance: f64,
    /// An object dropped onto a pile is aimed at its support's x, y plus a uniform offset of
    /// up to this much along each axis, m. Default 0.02: variety without missing the support.
    pub stack_jitter: f64,
    /// Two objects closer than this, m, touch. Default 0.002 (rapier's contacts rest within
    /// about a millimetre).
    pub contact_distance: f64,
    /// Instances in a bin scene. Default 8.
    pub bin_instances: usize,
    /// The bin's object; `None` draws one per scene.
    pub bin_object: Option<ObjectId>,
    /// How densely packed bins are filled.
    pub pack: PackOptions,
}

impl Default for ArrangeOptions {
    fn default() -> Self {
        ArrangeOptions {
            max_attempts: 40,
            dependency: DependencyOptions::default(),
            edge_margin: 0.05,
            stack_clearance: 0.02,
            stack_jitter: 0.02,
            contact_distance: 0.002,
            bin_instances: 8,
            bin_object: None,
            pack: PackOptions::default(),
        }
    }
}

impl ArrangeOptions {
    /// Sets [`ArrangeOptions::max_attempts`].
    pub fn with_max_attempts(mut self, attempts: usize) -> Self {
        self.max_attempts = attempts;
        self
    }

    /// Sets [`ArrangeOptions::bin_instances`].
    pub fn with_bin_instances(mut self, instances: usize) -> Self {
        self.bin_instances = instances;
        self
    }

    /// Sets [`ArrangeOptions::bin_object`].
    pub fn with_bin_object(mut self, object: ObjectId) -> Self {
        self.bin_object = Some(object);
        self
    }
}

/// A verified evaluation scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrangement {
    /// Its category.
    pub category: SceneCategory,
    /// The objects where they rest, in release order; all resting inside the extent.
    pub placements: Vec<Placement>,
    /// [`DependencyGraph::layers`] over `placements`' indices: supports before what they carry.
    pub dependency_order: Vec<Vec<usize>>,
    /// Proposals drawn, the accepted one included.
    pub attempts: usize,
}

/// Why no scene came out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ArrangeError {
    /// The set has fewer distinct objects than the category needs.
    #[error("{category}: needs {needed} distinct objects, the set has {available}")]
    TooFewObjects {
        /// The category asked for.
        category: SceneCategory,
        /// Objects it needs.
        needed: usize,
        /// Objects in the set.
        available: usize,
    },
    /// `bin_object` is not in the set.
    #[error("bin_object: id {0} is not in the object set")]
    UnknownObject(ObjectId),
    /// An option is out of its range.
    #[error("arrange option {field} = {value}: {reason}")]
    InvalidOption {
        /// Which option.
        field: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        reason: &'static str,
    },
    /// No proposal passed verification.
    #[error("{category}: no proposal had the category's structure in {attempts} attempts")]
    Unsatisfied {
        /// The category asked for.
        category: SceneCategory,
        /// Proposals tried.
        attempts: usize,
    },
    /// A release was refused.
    #[error(transparent)]
    Release(#[from] ReleaseError),
    /// A simulation or distance query was refused.
    #[error(transparent)]
    Physics(#[from] PhysicsError),
}

/// Objects per table-top scene.
const TABLE_TOP_OBJECTS: usize = 3;
/// Draws of a release position before a proposal is given up as too crowded.
const POSITION_TRIES: usize = 100;

/// A scene of `category` on the surface of `spec` (a bin's floor for [`SceneCategory::Bin`];
/// `physics` holds the matching supports), with every object resting inside the extent.
///
/// Proposals, redrawn until one verifies or `options.max_attempts` are used:
/// - independent: three distinct objects released at once, far enough apart that their
///   bounding spheres cannot meet; accepted when no object depends on another and none
///   touches another;
/// - two dependency: A and C released apart, then B dropped onto A's rest pose; accepted for
///   layers `[[A, C], [B]]`: B depends on one object only and C touches neither;
/// - three dependency: A, then B onto A, then C onto B; accepted for three layers of one
///   object each;
/// - bin: `bin_instances` copies of one object released over the floor at once; accepted
///   when all rest inside the bin (no part over a rim), whatever their dependencies.
///
/// Objects of a pile are ordered bottom to top by the area of their largest bounding-box
/// face, and an object dropped onto a pile is lowered in one of its own rest orientations
/// (see `drop_onto`): both make stacks that stand likelier, and change only how often a
/// proposal passes, never what passes.
///
/// `placements` are in release order: independent `[A, B, C]`, two dependency `[A, C, B]`
/// (B on A), three dependency `[A, B, C]` bottom up, bin the instances.
pub fn arrange(
    category: SceneCategory,
    set: &ObjectSet,
    physics: &mut PhysicsWorld,
    spec: &DropSpec,
    options: &ArrangeOptions,
    rng: &mut ChaCha8Rng,
) -> Result<Arrangement, ArrangeError> {
    check_options(options)?;
    let needed = match category {
        SceneCategory::Bin | SceneCategory::DenselyPacked => 1,
        _ => TABLE_TOP_OBJECTS,
    };
    if set.ids.len() < needed {
        return Err(ArrangeError::TooFewObjects {
            category,
            needed,
            available: set.ids.len(),
        });
    }
    if let Some(id) = options.bin_object
        && category == SceneCategory::Bin
        && !set.bodies.contains_key(&id)
    {
        return Err(ArrangeError::UnknownObject(id));
    }
    let proposer = Proposer { set, spec, options };
    for attempt in 1..=options.max_attempts {
        let proposal = match category {
            SceneCategory::Independent => proposer.independent(physics, rng)?,
            SceneCategory::TwoDependency => proposer.two_dependency(physics, rng)?,
            SceneCategory::ThreeDependency => proposer.three_dependency(physics, rng)?,
            SceneCategory::Bin => Some(proposer.bin(physics, rng)?),
            SceneCategory::DenselyPacked => pack_bin(set, physics, spec, &options.pack, rng)?,
        };
        let Some(placements) = proposal else {
            continue;
        };
        if !placements.iter().all(|p| p.resting) {
            continue;
        }
        let bodies: Vec<(&PhysicsBody, Isometry3<f64>)> = placements
            .iter()
            .map(|p| (&set.bodies[&p.object_id], p.pose))
            .collect();
        let graph = DependencyGraph::measure(physics, &bodies, &options.dependency)?;
        if proposer.verify(category, &graph, &bodies)? {
            return Ok(Arrangement {
                category,
                placements,
                dependency_order: graph.layers(),
                attempts: attempt,
            });
        }
    }
    Err(ArrangeError::Unsatisfied {
        category,
        attempts: options.max_attempts,
    })
}

fn check_options(o: &ArrangeOptions) -> Result<(), ArrangeError> {
    let invalid = |field, value: String, reason| {
        Err(ArrangeError::InvalidOption {
            field,
            value,
            reason,
        })
    };
    if o.max_attempts == 0 {
        return invalid("max_attempts", "0".into(), "must be at least 1");
    }
    if o.bin_instances == 0 {
        return invalid("bin_instances", "0".into(), "must be at least 1");
    }
    for (field, value) in [
        ("edge_margin", o.edge_margin),
        ("stack_clearance", o.stack_clearance),
        ("stack_jitter", o.stack_jitter),
        ("contact_distance", o.contact_distance),
        ("dependency.max_translation", o.dependency.max_translation),
        ("dependency.max_rotation", o.dependency.max_rotation),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return invalid(field, value.to_string(), "must be finite and >= 0");
        }
    }
    let d = o.dependency.duration;
    if !(d.is_finite() && d > 0.0) {
        return invalid(
            "dependency.duration",
            d.to_string(),
            "must be finite and > 0",
        );
    }
    Ok(())
}

/// Draws and simulates proposals; `None` is a proposal abandoned part-way (no room to draw
/// positions, or an intermediate pile that did not rest).
struct Proposer<'a> {
    set: &'a ObjectSet,
    spec: &'a DropSpec,
    options: &'a ArrangeOptions,
}

impl Proposer<'_> {
    fn independent(
        &self,
        physics: &mut PhysicsWorld,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Vec<Placement>>, ArrangeError> {
        let ids = random_subset(&self.set.ids, TABLE_TOP_OBJECTS, rng);
        let radii: Vec<f64> = ids.iter().map(|id| self.reach(*id)).collect();
        let Some(xy) = self.apart(&radii, rng) else {
            return Ok(None);
        };
        let releases: Vec<Release> = ids
            .iter()
            .zip(xy)
            .map(|(&id, p)| Release::at(id, p))
            .collect();
        Ok(Some(release_objects(
            self.set,
            physics,
            self.spec,
            &[],
            &releases,
            rng,
        )?))
    }

    fn two_dependency(
        &self,
        physics: &mut PhysicsWorld,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Vec<Placement>>, ArrangeError> {
        let ids = random_subset(&self.set.ids, TABLE_TOP_OBJECTS, rng);
        // A carries B; C lies apart.
        let (a, b) = self.bottom_first(ids[0], ids[1]);
        let c = ids[2];
        // C clear of A with B on it: B can overhang A by its own reach.
        let radii = [self.reach(a) + self.reach(b), self.reach(c)];
        let Some(xy) = self.apart(&radii, rng) else {
            return Ok(None);
        };
        let first = [Release::at(a, xy[0]), Release::at(c, xy[1])];
        let settled = release_objects(self.set, physics, self.spec, &[], &first, rng)?;
        if !settled.iter().all(|p| p.resting) {
            return Ok(None);
        }
        self.drop_onto(physics, &settled, 0, b, rng)
    }

    fn three_dependency(
        &self,
        physics: &mut PhysicsWorld,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Vec<Placement>>, ArrangeError> {
        let mut ids = random_subset(&self.set.ids, TABLE_TOP_OBJECTS, rng);
        ids.sort_by(|x, y| self.footprint(*y).total_cmp(&self.footprint(*x)));
        let Some(xy) = self.apart(&[self.reach(ids[0])], rng) else {
            return Ok(None);
        };
        let mut settled = release_objects(
            self.set,
            physics,
            self.spec,
            &[],
            &[Release::at(ids[0], xy[0])],
            rng,
        )?;
        for (level, &id) in ids.iter().enumerate().skip(1) {
            if !settled.iter().all(|p| p.resting) {
                return Ok(None);
            }
            let Some(next) = self.drop_onto(physics, &settled, level - 1, id, rng)? else {
                return Ok(None);
            };
            settled = next;
        }
        Ok(Some(settled))
    }

    fn bin(
        &self,
        physics: &mut PhysicsWorld,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Placement>, ArrangeError> {
        let id = match self.options.bin_object {
            Some(id) => id,
            None => self.set.ids[rng.random_range(0..self.set.ids.len())],
        };
        // Released clear of the walls: a sphere of the object's reach fits inside.
        let r = self.reach(id);
        let half = self.spec.extent.map(|e| (e / 2.0 - r).max(0.0));
        let releases: Vec<Release> = (0..self.options.bin_instances)
            .map(|_| {
                let xy = half.map(|h| centred(rng, h));
                Release::at(id, xy)
            })
            .collect();
        Ok(release_objects(
            self.set,
            physics,
            self.spec,
            &[],
            &releases,
            rng,
        )?)
    }

    /// Lowers `id` onto `settled[onto]`, aimed at its x, y (jittered), in one of `id`'s own
    /// rest orientations (found by dropping it alone on the empty surface, then turned by a
    /// random yaw), released `stack_clearance` above the pile. Landing flat from just above
    /// is what keeps a stack standing; a tumbling drop from height mostly knocks it over.
    /// `None` when the lone drop found no rest.
    fn drop_onto(
        &self,
        physics: &mut PhysicsWorld,
        settled: &[Placement],
        onto: usize,
        id: ObjectId,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Vec<Placement>>, ArrangeError> {
        let to_surface = self.spec.surface_pose.inverse();
        let alone = release_objects(
            self.set,
            physics,
            self.spec,
            &[],
            &[Release::at(id, [0.0, 0.0])],
            rng,
        )?;
        let Some(rest) = alone.first().filter(|p| p.resting) else {
            return Ok(None);
        };
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(0.0..TAU));
        let rotation = yaw * (to_surface * rest.pose).rotation;
        let target = to_surface * Point3::from(settled[onto].pose.translation.vector);
        let j = self.options.stack_jitter;
        let xy = [target.x + centred(rng, j), target.y + centred(rng, j)];
        let spec = DropSpec {
            drop_height: self.options.stack_clearance,
            ..self.spec.clone()
        };
        let release = Release::at(id, xy).with_rotation(rotation);
        Ok(Some(release_objects(
            self.set,
            physics,
            &spec,
            settled,
            &[release],
            rng,
        )?))
    }

    /// Positions for objects of bounding radii `radii`, inside the extent less the edge
    /// margin, no two closer than the sum of their radii; `None` when the draws keep failing.
    fn apart(&self, radii: &[f64], rng: &mut ChaCha8Rng) -> Option<Vec<[f64; 2]>> {
        let m = self.options.edge_margin;
        let half = self.spec.extent.map(|e| (e / 2.0 - m).max(0.0));
        let draw = |rng: &mut ChaCha8Rng| half.map(|h| centred(rng, h));
        let mut out: Vec<[f64; 2]> = Vec::with_capacity(radii.len());
        for r in radii {
            let clear = |p: &[f64; 2]| {
                out.iter()
                    .zip(radii)
                    .all(|(q, rq)| (p[0] - q[0]).hypot(p[1] - q[1]) >= r + rq)
            };
            let found = (0..POSITION_TRIES).map(|_| draw(rng)).find(|p| clear(p))?;
            out.push(found);
        }
        Some(out)
    }

    /// Whether the measured structure is the category's.
    fn verify(
        &self,
        category: SceneCategory,
        graph: &DependencyGraph,
        bodies: &[(&PhysicsBody, Isometry3<f64>)],
    ) -> Result<bool, ArrangeError> {
        let touch = |a: usize, b: usize| -> Result<bool, ArrangeError> {
            let (ba, pa) = &bodies[a];
            let (bb, pb) = &bodies[b];
            let d = separation(ba, pa, bb, pb).ok_or(PhysicsError::UnsupportedShapes { a, b })?;
            Ok(d < self.options.contact_distance)
        };
        let layers = graph.layers();
        let shape: Vec<usize> = layers.iter().map(Vec::len).collect();
        Ok(match category {
            SceneCategory::Independent => {
                if !graph.has_no_dependencies() {
                    return Ok(false);
                }
                for a in 0..bodies.len() {
                    for b in a + 1..bodies.len() {
                        if touch(a, b)? {
                            return Ok(false);
                        }
                    }
                }
                true
            }
            SceneCategory::TwoDependency => {
                if shape != [2, 1] || graph.depends_on(layers[1][0]).len() != 1 {
                    return Ok(false);
                }
                let b = layers[1][0];
                let a = graph.depends_on(b)[0];
                let c = layers[0].iter().copied().find(|&k| k != a).unwrap_or(a);
                c != a && !(touch(c, a)? || touch(c, b)?)
            }
            SceneCategory::ThreeDependency => shape == [1, 1, 1],
            SceneCategory::Bin | SceneCategory::DenselyPacked => {
                // Inside the walls, not just centred over the floor: nothing overhangs a rim.
                let to_bin = self.spec.surface_pose.inverse();
                let [hx, hy] = self
                    .spec
                    .extent
                    .map(|e| e / 2.0 + self.options.contact_distance);
                bodies.iter().all(|(body, pose)| {
                    let aabb = body.shape.compute_aabb(&to_glam_pose(&(to_bin * pose)));
                    let (lo, hi) = (aabb.mins, aabb.maxs);
                    -hx <= lo.x as f64
                        && hi.x as f64 <= hx
                        && -hy <= lo.y as f64
                        && hi.y as f64 <= hy
                })
            }
        })
    }

    fn body(&self, id: ObjectId) -> Option<&PhysicsBody> {
        self.set.bodies.get(&id)
    }

    /// The largest distance of the body from its model origin, m (bounding-sphere bound):
    /// two objects whose origins are farther apart than the sum of their reaches cannot
    /// touch. 0 for an id the set lacks (the release reports it).
    fn reach(&self, id: ObjectId) -> f64 {
        self.body(id).map_or(0.0, |b| {
            let sphere = b.shape.compute_local_bounding_sphere();
            sphere.center.length() as f64 + sphere.radius as f64
        })
    }

    /// Area of the largest face of the body's bounding box, m²: how much it can carry.
    fn footprint(&self, id: ObjectId) -> f64 {
        self.body(id).map_or(0.0, |b| {
            let e = b.shape.compute_local_aabb().extents();
            let mut e = [e.x as f64, e.y as f64, e.z as f64];
            e.sort_by(f64::total_cmp);
            e[1] * e[2]
        })
    }

    /// The pair ordered support first.
    fn bottom_first(&self, x: ObjectId, y: ObjectId) -> (ObjectId, ObjectId) {
        if self.footprint(y) > self.footprint(x) {
            (y, x)
        } else {
            (x, y)
        }
    }
}

/// Uniform in `[-half, half)`; 0 when `half` is 0 (no room, or no jitter asked for).
fn centred(rng: &mut ChaCha8Rng, half: f64) -> f64 {
    if half > 0.0 {
        rng.random_range(-half..half)
    } else {
        0.0
    }
}
