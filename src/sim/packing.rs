//! Densely packed bins: 10–20 instances of one to three box or cylinder objects standing
//! side by side in layers on a tote's floor, as a warehouse bin holds products — the scene a
//! random drop never makes (dropped objects scatter and tumble; packed ones touch on every
//! side, and their top faces form one plane).
//!
//! Each layer is a grid of one object in one orientation (a box on its largest face, a
//! cylinder upright), a few millimetres between neighbours, jittered by a millimetre and a
//! few degrees; the last layer is filled only partly, so that heights vary and the layer
//! below shows through. The layers are released together just above their rest heights and
//! settled by the physics.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::drop::{DropSpec, Placement, ReleaseError, random_subset, release_at_poses};

use crate::geometry::to_glam_pose;
use crate::objects::ObjectId;
use crate::physics::ObjectSet;
use crate::physics::{PhysicsBody, PhysicsWorld};

/// Tunables of [`pack_bin`].
#[derive(Debug, Clone, PartialEq)]
pub struct PackOptions {
    /// Instances per bin, drawn uniformly in this inclusive range. Default 10–20.
    pub instances: [usize; 2],
    /// Distinct objects per bin, drawn uniformly in this inclusive range (at most as many
    /// as are packable). Default 1–3.
    pub kinds: [usize; 2],
    /// Gap between neighbours of a layer, m, drawn per layer in this range. Default 2–6 mm.
    pub gap: [f64; 2],
    /// Each instance is shifted by up to this much along each axis, m. Default 1.5 mm.
    pub jitter: f64,
    /// ... and turned about the vertical by up to this much, radians. Default 4°.
    pub yaw_jitter: f64,
    /// The stack may rise this far above the walls, m. Default 3 cm (a full tote).
    pub overfill: f64,
    /// The objects to pack; `None` takes every packable one of the set ([`packable`]).
    pub objects: Option<Vec<ObjectId>>,
    /// The bin's inner wall height, m (from the cell; default 0.15).
    pub wall_height: f64,
}

impl Default for PackOptions {
    fn default() -> Self {
        PackOptions {
            instances: [10, 20],
            kinds: [1, 3],
            gap: [0.002, 0.006],
            jitter: 0.0015,
            yaw_jitter: 4f64.to_radians(),
            overfill: 0.03,
            objects: None,
            wall_height: 0.15,
        }
    }
}

/// How much of its bounding box a body's volume fills for it to pack: a box fills ~1, a
/// cylinder π/4 ≈ 0.79; a ball (0.52), a roll of tape or a bottle with a neck do not stack.
pub const MIN_PACKING_FILL: f64 = 0.7;
/// A body filling at least this much is packed as a box (lying on its largest face); below
/// it as a cylinder (standing on an end).
const BOX_FILL: f64 = 0.9;

/// The objects of `set` that pack ([`MIN_PACKING_FILL`]), in id order.
pub fn packable(set: &ObjectSet) -> Vec<ObjectId> {
    set.ids
        .iter()
        .copied()
        .filter(|id| {
            set.bodies
                .get(id)
                .is_some_and(|b| fill(b) >= MIN_PACKING_FILL)
        })
        .collect()
}

/// The body's volume over its bounding box's.
fn fill(body: &PhysicsBody) -> f64 {
    let e = body.shape.compute_local_aabb().extents();
    let boxed = e.x as f64 * e.y as f64 * e.z as f64;
    if boxed <= 0.0 {
        return 0.0;
    }
    body.shape.mass_properties(1.0).mass() as f64 / boxed
}

/// The orientation a body is packed in (`R_surface_object`, before a yaw): a box's smallest
/// extent vertical, a cylinder's axis (the extent unlike the other two) vertical.
fn packing_rotation(body: &PhysicsBody) -> UnitQuaternion<f64> {
    let e = body.shape.compute_local_aabb().extents();
    let e = [e.x as f64, e.y as f64, e.z as f64];
    let up = if fill(body) >= BOX_FILL {
        (0..3).min_by(|&a, &b| e[a].total_cmp(&e[b])).unwrap_or(2)
    } else {
        // The axis whose extent differs most from the mean of the other two.
        (0..3)
            .max_by(|&a, &b| {
                let odd = |k: usize| {
                    let others = (e[(k + 1) % 3] + e[(k + 2) % 3]) / 2.0;
                    (e[k] - others).abs()
                };
                odd(a).total_cmp(&odd(b))
            })
            .unwrap_or(2)
    };
    let axis = [Vector3::x(), Vector3::y(), Vector3::z()][up];
    UnitQuaternion::rotation_between(&axis, &Vector3::z()).unwrap_or_else(|| {
        // Only −z has no unique rotation onto +z: half a turn about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// The world poses of a packed bin's instances, bottom layer first, or `None` when the
/// objects drawn cannot make `options.instances[0]` instances inside the bin.
///
/// `spec.extent` is the floor inside the walls.
pub fn packed_poses(
    set: &ObjectSet,
    spec: &DropSpec,
    options: &PackOptions,
    rng: &mut ChaCha8Rng,
) -> Option<Vec<(ObjectId, Isometry3<f64>)>> {
    let candidates = options.objects.clone().unwrap_or_else(|| packable(set));
    if candidates.is_empty() {
        return None;
    }
    let [lo, hi] = options.kinds;
    let kinds = rng
        .random_range(lo.max(1)..=hi.max(lo.max(1)))
        .min(candidates.len());
    let kinds = random_subset(&candidates, kinds, rng);
    let [lo, hi] = options.instances;
    let target = rng.random_range(lo..=hi.max(lo));
    let mut poses = Vec::with_capacity(target);
    let mut base = 0.0;
    for layer in 0.. {
        if poses.len() >= target {
            break;
        }
        let id = kinds[layer % kinds.len()];
        let body = set.bodies.get(&id)?;
        let yaw = if rng.random_bool(0.5) {
            std::f64::consts::FRAC_PI_2
        } else {
            0.0
        };
        let rotation =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * packing_rotation(body);
        let aabb = body
            .shape
            .compute_aabb(&to_glam_pose(&Isometry3::from_parts(
                Translation3::identity(),
                rotation,
            )));
        let (mins, maxs) = (aabb.mins, aabb.maxs);
        let size = [
            (maxs.x - mins.x) as f64,
            (maxs.y - mins.y) as f64,
            (maxs.z - mins.z) as f64,
        ];
        if base + size[2] > options.wall_height + options.overfill {
            break;
        }
        let gap = rng.random_range(options.gap[0]..=options.gap[1].max(options.gap[0]));
        let count = |extent: f64, side: f64| ((extent - gap) / (side + gap)).floor().max(0.0);
        let (cols, rows) = (
            count(spec.extent[0], size[0]) as usize,
            count(spec.extent[1], size[1]) as usize,
        );
        let mut cells: Vec<(usize, usize)> = (0..cols)
            .flat_map(|c| (0..rows).map(move |r| (c, r)))
            .collect();
        if cells.is_empty() {
            break;
        }
        let wanted = target - poses.len();
        if wanted < cells.len() {
            // The top layer: a random part of the grid.
            cells = random_cells(cells, wanted, rng);
        }
        // The origin offset that centres the rotated body's box on a cell.
        let centre = Vector3::new(
            (mins.x + maxs.x) as f64 / 2.0,
            (mins.y + maxs.y) as f64 / 2.0,
            mins.z as f64,
        );
        for (c, r) in cells {
            let x = (c as f64 - (cols as f64 - 1.0) / 2.0) * (size[0] + gap);
            let y = (r as f64 - (rows as f64 - 1.0) / 2.0) * (size[1] + gap);
            let j = options.jitter;
            let (dx, dy) = (rng.random_range(-j..=j), rng.random_range(-j..=j));
            let yj = options.yaw_jitter;
            let turn =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(-yj..=yj));
            // Just above its rest height: a millimetre per layer for the layers to meet.
            let z = base + 0.001 * (layer as f64 + 1.0);
            let local = Isometry3::from_parts(
                Translation3::new(x + dx, y + dy, z) * Translation3::from(-(turn * centre)),
                turn * rotation,
            );
            poses.push((id, spec.surface_pose * local));
        }
        base += size[2] + 0.001;
    }
    (poses.len() >= lo).then_some(poses)
}

/// `count` of `cells`, drawn uniformly, in grid order.
fn random_cells(
    cells: Vec<(usize, usize)>,
    count: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<(usize, usize)> {
    let mut order: Vec<usize> = (0..cells.len()).collect();
    for i in 0..count.min(order.len()) {
        let j = rng.random_range(i..order.len());
        order.swap(i, j);
    }
    let mut picked: Vec<usize> = order.into_iter().take(count).collect();
    picked.sort_unstable();
    picked.into_iter().map(|i| cells[i]).collect()
}

/// A packed bin settled by the physics (see the module documentation); `None` when the
/// objects drawn cannot fill one.
///
/// # Errors
/// A pose the physics refuses.
pub fn pack_bin(
    set: &ObjectSet,
    physics: &mut PhysicsWorld,
    spec: &DropSpec,
    options: &PackOptions,
    rng: &mut ChaCha8Rng,
) -> Result<Option<Vec<Placement>>, ReleaseError> {
    let Some(poses) = packed_poses(set, spec, options, rng) else {
        return Ok(None);
    };
    release_at_poses(set, physics, spec, &poses).map(Some)
}
