//! Random sampling of poses.

use nalgebra::{Quaternion, UnitQuaternion};
use rand::RngExt;

/// A rotation drawn uniformly from SO(3) (Shoemake's method: a uniformly random unit
/// quaternion). Uniform Euler angles would not be: they crowd rotations near the poles.
pub fn uniform_rotation<R: rand::Rng + ?Sized>(rng: &mut R) -> UnitQuaternion<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let (t2, t3) = (std::f64::consts::TAU * u2, std::f64::consts::TAU * u3);
    UnitQuaternion::from_quaternion(Quaternion::new(
        b * t3.cos(),
        a * t2.sin(),
        a * t2.cos(),
        b * t3.sin(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use rand::SeedableRng;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// Kolmogorov–Smirnov statistic of samples against a CDF.
    fn ks(mut samples: Vec<f64>, cdf: impl Fn(f64) -> f64) -> f64 {
        samples.sort_by(f64::total_cmp);
        let n = samples.len() as f64;
        samples
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let f = cdf(x);
                (f - i as f64 / n).abs().max(((i + 1) as f64 / n - f).abs())
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn rotations_are_uniform_on_so3() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 20_000;
        let rs: Vec<UnitQuaternion<f64>> = (0..n).map(|_| uniform_rotation(&mut rng)).collect();
        // Critical value of the KS test at α = 0.001: 1.95 / √n.
        let critical = 1.95 / (n as f64).sqrt();
        // The rotated z axis is uniform on the sphere: its z component is uniform on [−1, 1].
        let z: Vec<f64> = rs.iter().map(|r| (r * Vector3::z()).z).collect();
        assert!(ks(z, |x| (x + 1.0) / 2.0) < critical);
        // The rotation angle θ has density (1 − cos θ)/π on [0, π]: CDF (θ − sin θ)/π.
        let angle: Vec<f64> = rs.iter().map(|r| r.angle()).collect();
        assert!(ks(angle, |t| (t - t.sin()) / std::f64::consts::PI) < critical);
        // Uniform Euler angles fail the same test (the test can tell).
        let euler: Vec<f64> = (0..n)
            .map(|_| {
                let r = UnitQuaternion::from_euler_angles(
                    rng.random_range(-PI..PI),
                    rng.random_range(-FRAC_PI_2..FRAC_PI_2),
                    rng.random_range(-PI..PI),
                );
                (r * Vector3::z()).z
            })
            .collect();
        assert!(ks(euler, |x| (x + 1.0) / 2.0) > critical);
    }
}
