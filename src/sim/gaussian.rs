//! Fast standard-normal samples for the sensor model, which draws about a million per frame.
//!
//! Sixteen random bits index a table of the normal quantiles at `(i + 0.5) / 65536`: one table
//! read per sample instead of Box–Muller's logarithm, square root and sine/cosine. The
//! distribution is the normal one quantised to 65 536 equally likely values and cut at ±4.17σ,
//! where a fraction 3·10⁻⁵ of true samples would lie; the variance it loses (6·10⁻⁴ relative)
//! is far below what any sensor model here is calibrated to.

use std::sync::OnceLock;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

const TABLE_BITS: u32 = 16;
const TABLE_SIZE: usize = 1 << TABLE_BITS;

fn table() -> &'static [f32] {
    static TABLE: OnceLock<Vec<f32>> = OnceLock::new();
    TABLE.get_or_init(|| {
        (0..TABLE_SIZE)
            .map(|i| normal_quantile((i as f64 + 0.5) / TABLE_SIZE as f64) as f32)
            .collect()
    })
}

/// Standard normal samples, four per 64 random bits.
#[derive(Debug, Default)]
pub(crate) struct Gaussian {
    bits: u64,
    left: u32,
}

impl Gaussian {
    /// The next sample.
    #[inline]
    pub fn sample(&mut self, rng: &mut ChaCha8Rng) -> f32 {
        if self.left == 0 {
            self.bits = rng.random();
            self.left = 64 / TABLE_BITS;
        }
        let i = (self.bits as usize) & (TABLE_SIZE - 1);
        self.bits >>= TABLE_BITS;
        self.left -= 1;
        table()[i]
    }
}

/// Φ⁻¹(p) for p in (0, 1): Acklam's rational approximation (relative error < 1.2·10⁻⁹).
fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    const P_LOW: f64 = 0.024_25;
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - P_LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn quantiles_match_known_values() {
        for (p, z) in [
            (0.5, 0.0),
            (0.841_344_746_068_543, 1.0),
            (0.977_249_868_051_821, 2.0),
            (0.001_349_898_031_630_1, -3.0),
            (0.999_968_328_758_166_9, 4.0),
        ] {
            assert!((normal_quantile(p) - z).abs() < 1e-7, "p = {p}");
        }
    }

    #[test]
    fn samples_have_unit_variance_and_normal_tails() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut g = Gaussian::default();
        let n = 400_000;
        let xs: Vec<f64> = (0..n).map(|_| f64::from(g.sample(&mut rng))).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.005, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "variance {var}");
        // P(|x| > 2) = 0.0455 for a normal distribution.
        let beyond = xs.iter().filter(|x| x.abs() > 2.0).count() as f64 / n as f64;
        assert!((beyond - 0.0455).abs() < 0.002, "tail mass {beyond}");
    }
}
