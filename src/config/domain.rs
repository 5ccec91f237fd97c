//! Sensor domains (`sim/domains/*.toml`): how a simulated camera's images differ from clean
//! renders, and the lighting ranges scenes are drawn from.

use std::path::Path;

use serde::Deserialize;

use crate::config::ConfigError;
use crate::config::error::{Checker, read_toml};

/// Depth sensor model.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthModel {
    /// Constant part of the noise standard deviation, m: σ(z) = a + b·z².
    pub noise_a: f64,
    /// Quadratic part, 1/m.
    pub noise_b: f64,
    /// Neighbouring depths differing by more than this (m) form a discontinuity ...
    pub discontinuity_threshold: f64,
    /// ... where the farther pixel is lost with this probability.
    pub discontinuity_dropout: f64,
    /// Surfaces seen at a larger angle between normal and viewing ray return nothing, degrees.
    pub grazing_angle_deg: f64,
    /// Fraction of pixels lost at random.
    pub random_dropout: f64,
    /// Closer than this returns nothing, m.
    pub min_range: f64,
    /// Farther than this returns nothing, m.
    pub max_range: f64,
}

/// Colour sensor model.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RgbModel {
    /// Additive Gaussian noise, grey levels.
    pub noise_sigma: f64,
    /// Range of the per-frame multiplicative exposure gain.
    pub exposure: [f64; 2],
    /// Range of the per-frame, per-channel white-balance gain.
    pub white_balance: [f64; 2],
    /// Amplitude of a per-object colour shift (printed colours that differ from the model).
    pub texture_shift: f64,
}

/// Ranges scene lighting is sampled from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightingRanges {
    /// Ambient grey level range.
    pub ambient: [f64; 2],
    /// Number of point lights, inclusive range.
    pub lights: [u32; 2],
    /// Light intensity range.
    pub intensity: [f64; 2],
    /// Per-channel deviation of light colour from white.
    pub color_jitter: f64,
    /// Light height above the resting surface, m.
    pub height: [f64; 2],
    /// Horizontal distance of lights from the surface centre, m.
    pub radius: [f64; 2],
}

/// Ranges surface appearance is jittered within, per object and render.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialRanges {
    /// Largest per-channel deviation of an object's albedo gain from 1 (0.1 = ±10 %): printed
    /// colours, ageing and lighting spectra make real objects differ from their textures.
    pub albedo_jitter: f64,
}

/// A sensor domain.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Domain {
    /// Name (`synthetic`, `real`).
    pub name: String,
    /// Depth model.
    pub depth: DepthModel,
    /// Colour model.
    pub rgb: RgbModel,
    /// Lighting ranges.
    pub lighting: LightingRanges,
    /// Material ranges.
    pub material: MaterialRanges,
}

impl Domain {
    /// Loads and validates a domain file.
    pub fn load(path: &Path) -> Result<Domain, ConfigError> {
        let d: Domain = read_toml(path)?;
        d.validate(path)?;
        Ok(d)
    }

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let c = Checker { path };
        let dm = &self.depth;
        for (f, v) in [
            ("depth.noise_a", dm.noise_a),
            ("depth.noise_b", dm.noise_b),
            ("rgb.noise_sigma", self.rgb.noise_sigma),
            ("rgb.texture_shift", self.rgb.texture_shift),
            ("lighting.color_jitter", self.lighting.color_jitter),
            ("material.albedo_jitter", self.material.albedo_jitter),
        ] {
            if c.finite(f, v)? < 0.0 {
                return Err(ConfigError::invalid(path, f, v, "must be >= 0"));
            }
        }
        for (f, v) in [
            ("depth.discontinuity_dropout", dm.discontinuity_dropout),
            ("depth.random_dropout", dm.random_dropout),
        ] {
            if !(0.0..=1.0).contains(&c.finite(f, v)?) {
                return Err(ConfigError::invalid(
                    path,
                    f,
                    v,
                    "must be a probability in [0, 1]",
                ));
            }
        }
        c.positive("depth.discontinuity_threshold", dm.discontinuity_threshold)?;
        let g = c.positive("depth.grazing_angle_deg", dm.grazing_angle_deg)?;
        if g > 90.0 {
            return Err(ConfigError::invalid(
                path,
                "depth.grazing_angle_deg",
                g,
                "must be <= 90",
            ));
        }
        c.positive("depth.min_range", dm.min_range)?;
        if c.positive("depth.max_range", dm.max_range)? <= dm.min_range {
            return Err(ConfigError::invalid(
                path,
                "depth.max_range",
                dm.max_range,
                "must exceed min_range",
            ));
        }
        let l = &self.lighting;
        for (f, r) in [
            ("rgb.exposure", self.rgb.exposure),
            ("rgb.white_balance", self.rgb.white_balance),
            ("lighting.ambient", l.ambient),
            ("lighting.intensity", l.intensity),
            ("lighting.height", l.height),
            ("lighting.radius", l.radius),
        ] {
            c.finite_all(f, &r)?;
            if r[0] > r[1] || r[0] < 0.0 {
                return Err(ConfigError::invalid(
                    path,
                    f,
                    format!("{r:?}"),
                    "must be a range [low, high] with 0 <= low <= high",
                ));
            }
        }
        if l.lights[0] > l.lights[1] || l.lights[1] > 8 {
            return Err(ConfigError::invalid(
                path,
                "lighting.lights",
                format!("{:?}", l.lights),
                "must be a range within 0..=8",
            ));
        }
        Ok(())
    }
}
