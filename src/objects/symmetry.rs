//! Object symmetries in the BOP form, and pose distances that respect them.
//!
//! A symmetry is a transform `S` of the model frame that leaves the object's *appearance*
//! (shape and texture) unchanged, so the poses `T` and `T · S` cannot be told apart in an
//! image. BOP lists them as discrete 4×4 transforms (the identity implied) and continuous
//! rotations about an axis through an offset point; the group is every `C(θ) · D` for `D` in
//! {identity} ∪ discrete and `C(θ)` a rotation of the continuous symmetry (BOP's
//! `get_symmetry_transformations` composes them in that order).

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

/// A continuous rotational symmetry: any rotation about `axis` through the point `offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousSymmetry {
    /// Direction of the axis (model frame).
    pub axis: Unit<Vector3<f64>>,
    /// A point on the axis, metres (model frame).
    pub offset: Vector3<f64>,
}

impl ContinuousSymmetry {
    /// The model-frame transform rotating by `angle` about the axis: `x ↦ R (x − o) + o`.
    pub fn at(&self, angle: f64) -> Isometry3<f64> {
        let rotation = UnitQuaternion::from_axis_angle(&self.axis, angle);
        Isometry3::from_parts(
            Translation3::from(self.offset - rotation * self.offset),
            rotation,
        )
    }
}

/// The symmetries of an object's appearance.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Symmetries {
    /// Discrete symmetries other than the identity (which is always implied).
    pub discrete: Vec<Isometry3<f64>>,
    /// Continuous symmetries; at most one (as in BOP; library loading enforces it).
    pub continuous: Vec<ContinuousSymmetry>,
}

/// The symmetric equivalent of a pose closest to another, from
/// [`Symmetries::closest_equivalent`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SymmetricMatch {
    /// The symmetry `S` chosen.
    pub symmetry: Isometry3<f64>,
    /// `a · S`: the pose indistinguishable from `a` that is closest to `b`.
    pub pose: Isometry3<f64>,
    /// Geodesic angle between `pose` and `b`, radians.
    pub rotation: f64,
    /// Distance between the translations of `pose` and `b`, metres.
    pub translation: f64,
}

/// Geodesic angle of a rotation, radians in [0, π]: `2·atan2(|v|, |w|)`, accurate also near
/// zero (where `acos` of the trace loses half the digits).
pub fn geodesic_angle(q: &UnitQuaternion<f64>) -> f64 {
    2.0 * q.imag().norm().atan2(q.scalar().abs())
}

impl Symmetries {
    /// No symmetry at all.
    pub fn none() -> Self {
        Self::default()
    }

    /// Whether there are no symmetries.
    pub fn is_empty(&self) -> bool {
        self.discrete.is_empty() && self.continuous.is_empty()
    }

    /// The identity and the discrete symmetries.
    fn discrete_with_identity(&self) -> impl Iterator<Item = Isometry3<f64>> + '_ {
        std::iter::once(Isometry3::identity()).chain(self.discrete.iter().copied())
    }

    /// For each discrete element `D`, the symmetry `S = C(θ*) · D` whose rotation brings
    /// `r_a · S` closest to `r_b` (just `D` without a continuous symmetry).
    ///
    /// θ* in closed form: with `N = r_aᵀ r_b R_Dᵀ` and `K` the cross-product matrix of the
    /// axis, `trace(R_C(θ)ᵀ N) = a + c + b sin θ − c cos θ` where `a = tr N`, `b = −tr(K N)`,
    /// `c = tr(K² N)`; the geodesic angle is smallest where this trace is largest, at
    /// `θ* = atan2(b, −c)`.
    fn candidates<'a>(
        &'a self,
        r_a: &'a UnitQuaternion<f64>,
        r_b: &'a UnitQuaternion<f64>,
    ) -> impl Iterator<Item = Isometry3<f64>> + 'a {
        let m: Matrix3<f64> =
            r_a.to_rotation_matrix().matrix().transpose() * r_b.to_rotation_matrix().matrix();
        self.discrete_with_identity()
            .map(move |d| match self.continuous.first() {
                None => d,
                Some(c) => {
                    let n = m * d.rotation.to_rotation_matrix().matrix().transpose();
                    let k = c.axis.cross_matrix();
                    let b = -(k * n).trace();
                    let cc = (k * k * n).trace();
                    let theta = b.atan2(-cc);
                    c.at(theta) * d
                }
            })
    }

    /// Smallest geodesic angle (radians) between `r_a · S` and `r_b` over the symmetry group:
    /// the rotation error of a pose estimate that ignores what cannot be seen. Exact, with the
    /// continuous rotation angle found in closed form (no search).
    pub fn rotation_distance(&self, r_a: &UnitQuaternion<f64>, r_b: &UnitQuaternion<f64>) -> f64 {
        self.candidates(r_a, r_b)
            .map(|s| geodesic_angle(&((r_a * s.rotation).inverse() * r_b)))
            .fold(f64::INFINITY, f64::min)
    }

    /// The pose `a · S` (over the group) whose rotation is closest to `b`'s, with its
    /// rotation and translation errors; ties in rotation (within 1e-12 rad) go to the smaller
    /// translation error.
    ///
    /// The translation is that of `a · S`, so the symmetries' offsets count: for a symmetry
    /// axis that does not pass through the model origin, turning the model about it moves the
    /// origin, and the translation error is measured after that move, as BOP's symmetric
    /// metrics do.
    pub fn closest_equivalent(&self, a: &Isometry3<f64>, b: &Isometry3<f64>) -> SymmetricMatch {
        let mut best: Option<SymmetricMatch> = None;
        for symmetry in self.candidates(&a.rotation, &b.rotation) {
            let pose = a * symmetry;
            let candidate = SymmetricMatch {
                symmetry,
                pose,
                rotation: geodesic_angle(&(pose.rotation.inverse() * b.rotation)),
                translation: (pose.translation.vector - b.translation.vector).norm(),
            };
            let better = match &best {
                None => true,
                Some(current) => {
                    candidate.rotation < current.rotation - 1e-12
                        || (candidate.rotation <= current.rotation + 1e-12
                            && candidate.translation < current.translation)
                }
            };
            if better {
                best = Some(candidate);
            }
        }
        best.unwrap_or(SymmetricMatch {
            symmetry: Isometry3::identity(),
            pose: *a,
            rotation: geodesic_angle(&(a.rotation.inverse() * b.rotation)),
            translation: (a.translation.vector - b.translation.vector).norm(),
        })
    }

    /// The symmetry group as a finite list, as BOP's `get_symmetry_transformations(info,
    /// max_sym_disc_step)` builds it: `n = ceil(π / max_sym_disc_step)` rotations per
    /// continuous symmetry, `2π / n` apart, each composed with {identity} ∪ discrete. One
    /// difference: the rotation by 0 is included, so the identity and the discrete
    /// symmetries themselves are in the list (BOP's `range(1, n)` leaves them out).
    pub fn discretized(&self, max_sym_disc_step: f64) -> Vec<Isometry3<f64>> {
        let Some(c) = self.continuous.first() else {
            return self.discrete_with_identity().collect();
        };
        let n = if max_sym_disc_step > 0.0 && max_sym_disc_step.is_finite() {
            (std::f64::consts::PI / max_sym_disc_step).ceil().max(1.0) as usize
        } else {
            1
        };
        let step = 2.0 * std::f64::consts::PI / n as f64;
        let mut out = Vec::with_capacity(n * (1 + self.discrete.len()));
        for d in self.discrete_with_identity() {
            for i in 0..n {
                out.push(c.at(i as f64 * step) * d);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn random_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
        let axis = Unit::new_normalize(Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ));
        UnitQuaternion::from_axis_angle(&axis, rng.random_range(-PI..PI))
    }

    fn flip_x() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
        )
    }

    #[test]
    fn discrete_twin_is_at_distance_zero_and_others_are_not() {
        // A box with a 180° turn about z, whose axis is off the model origin (x = 0.01):
        // S maps x to R x + (0.02, 0, 0).
        let s = Isometry3::from_parts(
            Translation3::new(0.02, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI),
        );
        let sym = Symmetries {
            discrete: vec![s],
            continuous: vec![],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let pose =
                Isometry3::from_parts(Translation3::new(0.3, -0.1, 0.5), random_rotation(&mut rng));
            let twin = pose * s;
            assert!(sym.rotation_distance(&pose.rotation, &twin.rotation) < 1e-9);
            let m = sym.closest_equivalent(&pose, &twin);
            assert!(m.rotation < 1e-9 && m.translation < 1e-12, "{m:?}");
            // The plain distance is 180°, and the twin's origin is 2 cm away.
            assert!((geodesic_angle(&(pose.rotation.inverse() * twin.rotation)) - PI).abs() < 1e-9);
            assert!(
                ((pose.translation.vector - twin.translation.vector).norm() - 0.02).abs() < 1e-12
            );
            // A 90° turn is 90° from both members of the group.
            let quarter = pose * Isometry3::rotation(Vector3::z() * FRAC_PI_2);
            assert!(
                (sym.rotation_distance(&pose.rotation, &quarter.rotation) - FRAC_PI_2).abs() < 1e-9
            );
        }
    }

    #[test]
    fn cylinder_ignores_turns_about_its_axis_but_not_tilts() {
        let sym = Symmetries {
            discrete: vec![],
            continuous: vec![ContinuousSymmetry {
                axis: Vector3::z_axis(),
                offset: Vector3::zeros(),
            }],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..50 {
            let r = random_rotation(&mut rng);
            let spin =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.random_range(-PI..PI));
            assert!(sym.rotation_distance(&r, &(r * spin)) < 1e-9);
            let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2);
            assert!((sym.rotation_distance(&r, &(r * tilt)) - FRAC_PI_2).abs() < 1e-9);
            // Spin and tilt together: still the tilt.
            assert!((sym.rotation_distance(&r, &(r * spin * tilt)) - FRAC_PI_2).abs() < 1e-9);
        }
    }

    #[test]
    fn no_symmetry_is_the_plain_geodesic_angle() {
        let sym = Symmetries::none();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..100 {
            let (a, b) = (random_rotation(&mut rng), random_rotation(&mut rng));
            assert!((sym.rotation_distance(&a, &b) - a.angle_to(&b)).abs() < 1e-9);
        }
        assert_eq!(geodesic_angle(&UnitQuaternion::identity()), 0.0);
        // Accurate near zero, where acos(trace) is not.
        let tiny = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1e-10);
        assert!((geodesic_angle(&tiny) - 1e-10).abs() < 1e-20);
    }

    #[test]
    fn closed_form_matches_a_fine_search() {
        // Continuous symmetry about a tilted axis plus a flip that maps the axis to its
        // negative: a tape-roll-like group. Minimise by brute force over θ (1e5 steps, then
        // golden-section refinement) and compare.
        let axis = Unit::new_normalize(Vector3::new(0.2, -0.3, 1.0));
        let perpendicular = Unit::new_normalize(axis.cross(&Vector3::x()));
        let flip = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&perpendicular, PI),
        );
        let sym = Symmetries {
            discrete: vec![flip],
            continuous: vec![ContinuousSymmetry {
                axis,
                offset: Vector3::zeros(),
            }],
        };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..20 {
            let (a, b) = (random_rotation(&mut rng), random_rotation(&mut rng));
            let angle_at = |theta: f64, d: &Isometry3<f64>| {
                let s = sym.continuous[0].at(theta) * d;
                geodesic_angle(&((a * s.rotation).inverse() * b))
            };
            let mut best = f64::INFINITY;
            for d in [Isometry3::identity(), flip] {
                let steps = 100_000;
                let (mut lo, mut hi, mut best_here) = (0.0, 0.0, f64::INFINITY);
                for i in 0..steps {
                    let t = 2.0 * PI * i as f64 / steps as f64;
                    let v = angle_at(t, &d);
                    if v < best_here {
                        best_here = v;
                        lo = t - 2.0 * PI / steps as f64;
                        hi = t + 2.0 * PI / steps as f64;
                    }
                }
                let g = (5f64.sqrt() - 1.0) / 2.0;
                for _ in 0..100 {
                    let (x1, x2) = (hi - g * (hi - lo), lo + g * (hi - lo));
                    if angle_at(x1, &d) < angle_at(x2, &d) {
                        hi = x2
                    } else {
                        lo = x1
                    }
                }
                best = best.min(angle_at((lo + hi) / 2.0, &d)).min(best_here);
            }
            let closed = sym.rotation_distance(&a, &b);
            assert!(
                (closed - best).abs() < 1e-7,
                "closed {closed} vs search {best}"
            );
        }
    }

    #[test]
    fn offset_axis_moves_the_origin_and_translation_error_accounts_for_it() {
        // A cylinder whose axis is parallel to z through (0.05, 0, 0).
        let c = ContinuousSymmetry {
            axis: Vector3::z_axis(),
            offset: Vector3::new(0.05, 0.0, 0.0),
        };
        let sym = Symmetries {
            discrete: vec![],
            continuous: vec![c],
        };
        let a = Isometry3::translation(0.1, 0.2, 0.3);
        let b = a * c.at(1.0);
        // b's origin is elsewhere, but a · S(1.0) is b exactly.
        assert!((a.translation.vector - b.translation.vector).norm() > 0.04);
        let m = sym.closest_equivalent(&a, &b);
        assert!(m.rotation < 1e-9 && m.translation < 1e-12, "{m:?}");
        // Every element of the group keeps the axis point fixed.
        for s in sym.discretized(0.1) {
            assert!(
                (s * nalgebra::Point3::from(c.offset) - nalgebra::Point3::from(c.offset)).norm()
                    < 1e-12
            );
        }
    }

    #[test]
    fn discretized_follows_bop_counts_and_composition() {
        let sym = Symmetries {
            discrete: vec![flip_x()],
            continuous: vec![ContinuousSymmetry {
                axis: Vector3::z_axis(),
                offset: Vector3::zeros(),
            }],
        };
        // ceil(π / 0.01) = 315 rotations, for each of identity and the flip.
        let all = sym.discretized(0.01);
        assert_eq!(all.len(), 2 * 315);
        assert_eq!(all[0], Isometry3::identity());
        assert!((all[315].rotation.angle_to(&flip_x().rotation)) < 1e-12);
        // C(θ) · D: the flip then a turn about z.
        let expected = sym.continuous[0].at(2.0 * PI / 315.0) * flip_x();
        assert!(all[316].rotation.angle_to(&expected.rotation) < 1e-12);
        assert_eq!(
            Symmetries {
                discrete: vec![flip_x()],
                continuous: vec![]
            }
            .discretized(0.01)
            .len(),
            2
        );
    }
}
