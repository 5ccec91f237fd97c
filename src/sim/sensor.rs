//! The sensor model: turns a clean render (metric depth, instance ids, RGB) into what the
//! domain's camera would deliver (noisy, quantised depth with holes; exposed, white-balanced,
//! noisy colour).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::gaussian::Gaussian;
use crate::config::CameraIntrinsics;
use crate::config::Domain;

/// A clean render of a scene, the sensor model's input.
#[derive(Debug, Clone, Copy)]
pub struct CleanImages<'a> {
    /// Metric depth along the optical axis, m; 0 = nothing.
    pub depth: &'a [f32],
    /// Instance id per pixel; 0 = background.
    pub instance: &'a [u16],
    /// RGB8, row-major.
    pub rgb: &'a [u8],
    /// The library object id of each instance id (`object_of_instance[instance]`; see
    /// [`object_of_instance`]). The colour shift follows the object, not the slot its
    /// instance happens to have in a scene: a real camera sees the same printed colours
    /// wherever the object lies. Instances beyond it (the supports) share one shift.
    pub object_of_instance: &'a [u32],
}

/// The lookup [`CleanImages::object_of_instance`] wants, from `(instance, object id)` pairs;
/// 0 where no instance is listed.
pub fn object_of_instance(instances: impl IntoIterator<Item = (u16, u32)>) -> Vec<u32> {
    let mut lookup = Vec::new();
    for (instance, object) in instances {
        let i = usize::from(instance);
        if lookup.len() <= i {
            lookup.resize(i + 1, 0);
        }
        lookup[i] = object;
    }
    lookup
}

/// Applies `domain`'s sensor model to `clean`, writing raw depth (depth_mm = value ×
/// `camera.depth_scale`, 0 = no return) and RGB into the output buffers. `seed` makes the
/// noise of one frame; the per-object colour shift depends on the object's library id only
/// (through `clean.object_of_instance`), so that an object looks the same in every frame and
/// every scene.
pub fn apply_sensor_model(
    domain: &Domain,
    camera: &CameraIntrinsics,
    clean: CleanImages<'_>,
    seed: u64,
    depth_out: &mut [u16],
    rgb_out: &mut [u8],
) {
    let geometry = SensorGeometry::new(domain, camera, clean.depth);
    apply_sensor_model_with(domain, camera, clean, &geometry, seed, depth_out, rgb_out);
}

/// What the sensor model reads of a clean depth image's geometry, per pixel: in range, on the
/// far side of a depth edge, seen at a grazing angle. It depends on the clean depth alone, so
/// a camera that sees the same clean image frame after frame (a still arm over a still world)
/// computes it once and draws only the noise per frame ([`apply_sensor_model_with`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SensorGeometry {
    flags: Vec<u8>,
}

const IN_RANGE: u8 = 1;
const FAR_SIDE_OF_EDGE: u8 = 2;
const GRAZING: u8 = 4;

impl SensorGeometry {
    /// The geometry of `depth` (the clean render's, m) under `domain`'s depth model.
    pub fn new(domain: &Domain, camera: &CameraIntrinsics, depth: &[f32]) -> Self {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let d = &domain.depth;
        let cos_grazing = d.grazing_angle_deg.to_radians().cos();
        let mut flags = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let z = depth[i] as f64;
                if z <= 0.0 || z < d.min_range || z > d.max_range {
                    continue;
                }
                let mut f = IN_RANGE;
                let threshold = d.discontinuity_threshold as f32;
                if on_far_side_of_edge(depth, w, h, x, y, z as f32, threshold) {
                    f |= FAR_SIDE_OF_EDGE;
                }
                if view_cosine(depth, camera, x, y, d.discontinuity_threshold)
                    .is_some_and(|cos| cos < cos_grazing)
                {
                    f |= GRAZING;
                }
                flags[i] = f;
            }
        }
        SensorGeometry { flags }
    }
}

/// [`apply_sensor_model`] with the clean depth's [`SensorGeometry`] computed beforehand; the
/// same output, bit for bit, for the same seed.
pub fn apply_sensor_model_with(
    domain: &Domain,
    camera: &CameraIntrinsics,
    clean: CleanImages<'_>,
    geometry: &SensorGeometry,
    seed: u64,
    depth_out: &mut [u16],
    rgb_out: &mut [u8],
) {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut gauss = Gaussian::default();
    let d = &domain.depth;
    let to_raw = 1000.0 / camera.depth_scale;
    let pixels = depth_out[..w * h]
        .iter_mut()
        .zip(&clean.depth[..w * h])
        .zip(&geometry.flags);
    for ((out, &z), &f) in pixels {
        let z = f64::from(z);
        *out = 0;
        // The random draws come in the order the checks ask for them: dropout, then the
        // edge's dropout only on an edge.
        if f & IN_RANGE == 0 || rng.random::<f64>() < d.random_dropout {
            continue;
        }
        if f & FAR_SIDE_OF_EDGE != 0 && rng.random::<f64>() < d.discontinuity_dropout {
            continue;
        }
        if f & GRAZING != 0 {
            continue;
        }
        let sigma = d.noise_a + d.noise_b * z * z;
        let noisy = z + sigma * f64::from(gauss.sample(&mut rng));
        let raw = (noisy * to_raw).round();
        *out = if raw >= 1.0 && raw <= u16::MAX as f64 {
            raw as u16
        } else {
            0
        };
    }
    let r = &domain.rgb;
    let exposure = sample_range(&mut rng, r.exposure);
    let balance = [
        sample_range(&mut rng, r.white_balance),
        sample_range(&mut rng, r.white_balance),
        sample_range(&mut rng, r.white_balance),
    ];
    let gain = balance.map(|b| (exposure * b) as f32);
    let sigma = r.noise_sigma as f32;
    // Pixels of one instance come in runs: its colour factors are computed once per run.
    let mut run: Option<(u16, [f32; 3])> = None;
    for i in 0..w * h {
        let id = clean.instance[i];
        let factors = match run {
            Some((run_id, f)) if run_id == id => f,
            _ => {
                let s = colour_shift(shift_key(id, clean.object_of_instance), r.texture_shift);
                let f = [0, 1, 2].map(|c| (1.0 + s[c]) as f32 * gain[c]);
                run = Some((id, f));
                f
            }
        };
        for c in 0..3 {
            let v = f32::from(clean.rgb[i * 3 + c]) * factors[c] + sigma * gauss.sample(&mut rng);
            // Saturating cast after +0.5: rounds to nearest, clamps to 0..=255.
            rgb_out[i * 3 + c] = (v + 0.5) as u8;
        }
    }
}

fn sample_range(rng: &mut ChaCha8Rng, r: [f64; 2]) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

/// Seed of the colour shift of the supports (table, bin, shelf) and of instances the lookup
/// does not name: one colour mismatch for all of them.
const UNNAMED_SHIFT_KEY: u64 = 1 << 32;

/// Which colour shift instance `id` gets: its object's library id, [`UNNAMED_SHIFT_KEY`]
/// where the lookup names none; `None` for the background.
fn shift_key(id: u16, object_of_instance: &[u32]) -> Option<u64> {
    if id == 0 {
        return None;
    }
    Some(match object_of_instance.get(usize::from(id)) {
        Some(&object) if object != 0 => u64::from(object),
        _ => UNNAMED_SHIFT_KEY,
    })
}

/// A fixed colour shift per key in [−amplitude, amplitude]³ (0 for the background).
fn colour_shift(key: Option<u64>, amplitude: f64) -> [f64; 3] {
    let Some(key) = key.filter(|_| amplitude != 0.0) else {
        return [0.0; 3];
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_c010_0000 + key);
    [0, 1, 2].map(|_| rng.random_range(-amplitude..amplitude))
}

/// True when a 4-neighbour is nearer by more than `threshold`: this pixel lies on the far
/// side of a depth edge, where structured-light and stereo sensors lose returns.
fn on_far_side_of_edge(
    depth: &[f32],
    w: usize,
    h: usize,
    x: usize,
    y: usize,
    z: f32,
    threshold: f32,
) -> bool {
    let near = |xx: usize, yy: usize| {
        let n = depth[yy * w + xx];
        n > 0.0 && n < z - threshold
    };
    (x > 0 && near(x - 1, y))
        || (x + 1 < w && near(x + 1, y))
        || (y > 0 && near(x, y - 1))
        || (y + 1 < h && near(x, y + 1))
}

/// |cos| of the angle between the surface normal (from neighbouring depths) and the viewing
/// ray; `None` where a neighbour is missing or across a depth edge (there the slopes on the
/// two sides disagree; on a plane, however steep, they agree).
fn view_cosine(
    depth: &[f32],
    cam: &CameraIntrinsics,
    x: usize,
    y: usize,
    edge: f64,
) -> Option<f64> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    if x == 0 || y == 0 || x + 1 >= w || y + 1 >= h {
        return None;
    }
    let z_at = |xx: usize, yy: usize| depth[yy * w + xx] as f64;
    let zc = z_at(x, y);
    let curvature_x = (z_at(x + 1, y) - zc) - (zc - z_at(x - 1, y));
    let curvature_y = (z_at(x, y + 1) - zc) - (zc - z_at(x, y - 1));
    if curvature_x.abs() > edge || curvature_y.abs() > edge {
        return None;
    }
    let point = |xx: usize, yy: usize| -> Option<[f64; 3]> {
        let z = z_at(xx, yy);
        (z > 0.0).then(|| {
            let (xn, yn) = cam.pixel_ray(xx as f64, yy as f64);
            [xn * z, yn * z, z]
        })
    };
    let (l, r, u, d, c) = (
        point(x - 1, y)?,
        point(x + 1, y)?,
        point(x, y - 1)?,
        point(x, y + 1)?,
        point(x, y)?,
    );
    let a = [r[0] - l[0], r[1] - l[1], r[2] - l[2]];
    let b = [d[0] - u[0], d[1] - u[1], d[2] - u[2]];
    let n = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    let nn = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let cn = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    if nn < 1e-18 {
        return None;
    }
    Some(((n[0] * c[0] + n[1] * c[1] + n[2] * c[2]) / (nn * cn)).abs())
}
