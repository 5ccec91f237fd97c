//! Congruent sets of one base: first-set and second-set model pairs meeting at the base's
//! invariant point, filtered by the rigid invariants across the base's two segments (cross
//! distances, [`CrossNormals`]) before each is fitted to a pose and queued for verification.

use nalgebra::{Isometry3, Point3, Vector3};

use super::bases::Base;
use super::pairs::angle;
use super::verification::{BaseOutcome, RunContext, Scratch};
use crate::pose::rigid::fit_rigid;

/// Fits queued per base, as a multiple of `max_verified_per_base`, before enumeration of its
/// congruent sets stops: on a continuum (a cylinder's side) the enumeration alone otherwise
/// costs ~28 ms a base (measured), and 8 fits per verified pose leave the dedup plenty to
/// choose from.
const FIT_QUEUE_FACTOR: usize = 8;

/// Slack of [`CrossNormals`]' cosine ranges against rounding.
const COSINE_SLACK: f64 = 1e-9;

/// The four point pairs across a base's two segments, `(0, 2), (0, 3), (1, 2), (1, 3)`.
const CROSS_PAIRS: [(usize, usize); 4] = [(0, 2), (0, 3), (1, 2), (1, 3)];

/// The cosine ranges the angles between a congruent set's model normals across the base's two
/// segments must fall in, before its fit is computed.
///
/// A rotation keeps angles between normals, so if the fitted pose turns each model normal to
/// within `tol` of its observed normal (the test [`RunContext::fit_set`] makes), the angle
/// between two model normals is within `2 tol` of the angle between the two observed ones
/// (the triangle inequality on the sphere). The pair tables already hold the normals within
/// each segment to this; across segments nothing did: 84 % of the sets whose distances all
/// agree failed the normal test only after their fit, and this test drops 46 % of them before
/// it (measured on `pybullet_val`'s first scene). It drops no set the fit would keep.
struct CrossNormals {
    /// Per [`CROSS_PAIRS`] entry, the admitted range `(lo, hi)` of the normals' dot product.
    cos: [(f64, f64); 4],
}

impl CrossNormals {
    /// The ranges for a base with unit normals `observed` and the normal tolerance `tol`.
    fn new(observed: [Vector3<f64>; 4], tol: f64) -> Self {
        CrossNormals {
            cos: CROSS_PAIRS.map(|(i, j)| {
                let between = angle(&observed[i], &observed[j]);
                let (lo, hi) = (between - 2.0 * tol, between + 2.0 * tol);
                // The slack keeps rounding from refusing a set (two equal unit normals can
                // have a dot product of 1 + 2⁻⁵²).
                (
                    hi.min(std::f64::consts::PI).cos() - COSINE_SLACK,
                    lo.max(0.0).cos() + COSINE_SLACK,
                )
            }),
        }
    }

    /// Whether the model normals of `set` can pass the fitted-normal test.
    fn admit(&self, normals: &[Vector3<f64>], set: [usize; 4]) -> bool {
        CROSS_PAIRS
            .iter()
            .zip(&self.cos)
            .all(|(&(i, j), &(lo, hi))| (lo..=hi).contains(&normals[set[i]].dot(&normals[set[j]])))
    }
}

impl RunContext<'_> {
    /// Finds the congruent sets of `base` and queues the fits that pass their tests.
    pub(super) fn match_sets(
        &self,
        base: &Base,
        first: &[(u32, u32)],
        second: &[(u32, u32)],
        scratch: &mut Scratch,
        outcome: &mut BaseOutcome,
    ) {
        let q = &self.table.samples;
        let bp = base.idx.map(|k| self.sample.points[k]);
        let base_angle = angle(&(bp[1] - bp[0]).normalize(), &(bp[3] - bp[2]).normalize());
        let d_min = (bp[1] - bp[0]).norm().min((bp[3] - bp[2]).norm());
        // A direction whose ends move by up to ε turns by up to about 2ε/d.
        let angle_tol = (2.0 * self.eps / d_min).min(std::f64::consts::PI);
        // The angle test as a dot-product range (no acos in the inner loop).
        let cos_lo = (base_angle + angle_tol).min(std::f64::consts::PI).cos();
        let cos_hi = (base_angle - angle_tol).max(0.0).cos();
        let mut cross = [0.0; 16];
        for (i, j) in CROSS_PAIRS {
            cross[i * 4 + j] = (bp[i] - bp[j]).norm();
        }
        let cross_normals = self.cross_normal_ranges(&base.idx);

        let Scratch {
            grid,
            e1,
            dir1,
            hits,
            fits,
            ..
        } = scratch;
        e1.clear();
        dir1.clear();
        for &(a, b) in first {
            let (qa, qb) = (q[a as usize], q[b as usize]);
            e1.push(qa + (qb - qa) * base.r1);
            dir1.push((qb - qa).normalize());
        }
        grid.fill(e1, dir1);
        fits.clear();
        let queue_limit = FIT_QUEUE_FACTOR * self.options.max_verified_per_base;
        for (n, &(c, d)) in second.iter().enumerate() {
            if fits.len() >= queue_limit {
                break;
            }
            if n % 32 == 31 && self.timed_out() {
                outcome.timed_out = true;
                break;
            }
            let (qc, qd) = (q[c as usize], q[d as usize]);
            let e2 = qc + (qd - qc) * base.r2;
            let dir2 = (qd - qc).normalize();
            hits.clear();
            grid.for_each_within(&e2, self.eps, |k, dir1| {
                let (a, b) = first[k];
                if a != c
                    && a != d
                    && b != c
                    && b != d
                    && (cos_lo..=cos_hi).contains(&dir1.dot(&dir2))
                {
                    hits.push(k);
                }
            });
            for &k in hits.iter() {
                let (a, b) = first[k];
                outcome.sets += 1;
                let set = [a as usize, b as usize, c as usize, d as usize];
                // The 4 cross distances are rigid invariants that the pair and invariant-point
                // tests leave loose; holding them to the same ε as the pair lengths is ~20×
                // cheaper than the fit it saves.
                let cross_ok = CROSS_PAIRS.iter().all(|&(i, j)| {
                    ((q[set[i]] - q[set[j]]).norm() - cross[i * 4 + j]).abs() <= self.eps
                });
                let normals_ok = cross_ok
                    && cross_normals
                        .as_ref()
                        .is_none_or(|r| r.admit(&self.table.normals, set));
                if normals_ok && let Some(fit) = self.fit_set(set, &bp, &base.idx) {
                    fits.push(fit);
                }
            }
        }
    }

    /// The cross-pair normal angles a congruent set of the base `idx` must have, `None`
    /// without normal tests (see [`CrossNormals`]).
    fn cross_normal_ranges(&self, idx: &[usize; 4]) -> Option<CrossNormals> {
        let tol = self.options.max_normal_difference?;
        let n = self.sample.normals.as_ref()?;
        Some(CrossNormals::new(idx.map(|k| n[k]), tol))
    }

    /// The pose of one congruent set, if its fit and normals agree: `(rms, pose)`.
    fn fit_set(
        &self,
        model_idx: [usize; 4],
        base_pts: &[Point3<f64>; 4],
        base_idx: &[usize; 4],
    ) -> Option<(f64, Isometry3<f64>)> {
        let q = &self.table.samples;
        let from = model_idx.map(|k| q[k]);
        let fit = fit_rigid(&from, base_pts)?;
        if fit.rms > self.eps {
            return None;
        }
        if let (Some(tol), Some(sn)) = (self.options.max_normal_difference, &self.sample.normals) {
            let cos_tol = tol.cos();
            let ok = (0..4).all(|k| {
                let nm = fit.transform.rotation * self.table.normals[model_idx[k]];
                nm.dot(&sn[base_idx[k]]) >= cos_tol
            });
            if !ok {
                return None;
            }
        }
        Some((fit.rms, fit.transform))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            if let Some(u) = v.try_normalize(1e-3) {
                return u;
            }
        }
    }

    /// Model normals that a rotation turns to within the tolerance of the observed ones are
    /// always admitted (the test only drops sets the fitted-normal test would drop), equal
    /// normals included; normals far from any rotation of the observed ones are not.
    #[test]
    fn cross_normals_admit_every_set_a_rotation_explains() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let tol = 20f64.to_radians();
        let (mut admitted, mut refused) = (0, 0);
        for trial in 0..20_000 {
            let model = [0; 4].map(|_| unit(&mut rng));
            let rotation = UnitQuaternion::from_scaled_axis(unit(&mut rng) * 2.0);
            // Observed: each rotated model normal tilted by up to `tol`.
            let observed = model.map(|n| {
                let r = rotation * n;
                // A turn about an axis perpendicular to `r` moves it by the full angle.
                let axis = r.cross(&unit(&mut rng)).normalize();
                UnitQuaternion::from_scaled_axis(axis * rng.random_range(0.0..tol * 0.999)) * r
            });
            let ranges = CrossNormals::new(observed, tol);
            assert!(ranges.admit(&model, [0, 1, 2, 3]), "trial {trial}");
            // Identical normals throughout: the rounding case.
            let same = [model[0]; 4];
            assert!(CrossNormals::new(same, tol).admit(&same, [0, 1, 2, 3]));
            // Unrelated model normals are refused often.
            let other = [0; 4].map(|_| unit(&mut rng));
            if ranges.admit(&other, [0, 1, 2, 3]) {
                admitted += 1;
            } else {
                refused += 1;
            }
        }
        assert!(refused > admitted, "{refused} refused, {admitted} admitted");
    }
}
