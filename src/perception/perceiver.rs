//! The one frame → poses path: a detector, then [`estimate_image`] on what it found, with the
//! object models built once per library. The daemon, replay, `physcell estimate` and the
//! demo all perceive through a [`Perceiver`].

use std::time::Instant;

use thiserror::Error;

use super::pipeline::{Assets, EstimateOptions, ImageEstimate, PipelineError, estimate_image};
use super::settings::Settings;
use crate::camera::RgbdFrame;
use crate::detect::{DetectError, DetectedInstance, Detector, DetectorInput, GroundTruthInstance};
use crate::objects::ObjectLibrary;
use crate::physics::ConvexCache;

/// Why perception failed.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PerceptionError {
    /// The object models could not be built.
    #[error("object models: {0}")]
    Models(PipelineError),
    /// The detector failed.
    #[error("detector: {0}")]
    Detector(#[from] DetectError),
    /// A pipeline stage failed.
    #[error(transparent)]
    Pipeline(PipelineError),
}

/// A detector and the pose pipeline of an object library.
pub struct Perceiver {
    detector: Box<dyn Detector>,
    detector_spec: String,
    assets: Assets,
    options: EstimateOptions,
}

/// A frame perceived.
#[derive(Debug, Clone)]
pub struct Perceived {
    /// What the detector found.
    pub detections: Vec<DetectedInstance>,
    /// The estimate (`times.detect` filled in).
    pub estimate: ImageEstimate,
    /// Seconds from the frame to its estimate, the detector included.
    pub seconds: f64,
}

impl Perceiver {
    /// Perceives with `detector` (named `detector_spec` in logs, replies and recordings),
    /// building the matching models and physical bodies of `library` with `settings`
    /// (convex decompositions through the default cache).
    ///
    /// # Errors
    /// An object that cannot be sampled or decomposed.
    pub fn new(
        detector: Box<dyn Detector>,
        detector_spec: &str,
        library: &ObjectLibrary,
        settings: Settings,
    ) -> Result<Self, PerceptionError> {
        let assets = Assets::new(library, &ConvexCache::default_location(), &settings.matcher)
            .map_err(PerceptionError::Models)?;
        Ok(Perceiver {
            detector,
            detector_spec: detector_spec.to_owned(),
            assets,
            options: settings.estimate,
        })
    }

    /// What runs, for logs.
    pub fn describe(&self) -> String {
        self.detector.describe()
    }

    /// The detector as the cell file or the command line names it (`onnx:PATH`, `sim-mask`).
    pub fn detector_spec(&self) -> &str {
        &self.detector_spec
    }

    /// The lowest detection score the detector's calibration trusts (`None`: uncalibrated,
    /// every detection trusted).
    pub fn confident_detection_score(&self) -> Option<f64> {
        self.detector.confidence().map(|c| c.threshold)
    }

    /// Whether the detector reads the ground truth of annotated images.
    pub fn needs_ground_truth(&self) -> bool {
        self.detector.needs_ground_truth()
    }

    /// The options of every estimate.
    pub fn options(&self) -> &EstimateOptions {
        &self.options
    }

    /// Uses `detector`, named `spec`, from the next frame on (a hot swap).
    pub fn replace_detector(&mut self, spec: &str, detector: Box<dyn Detector>) {
        self.detector = detector;
        self.detector_spec = spec.to_owned();
    }

    /// Detects and estimates the objects of `frame` (`ground_truth`: the image's annotations,
    /// for a detector that reads them). The anytime budget runs from the frame's arrival
    /// here: the detector's time counts.
    ///
    /// # Errors
    /// The detector or a pipeline stage fails.
    pub fn perceive(
        &self,
        frame: &RgbdFrame,
        ground_truth: Option<&[GroundTruthInstance]>,
    ) -> Result<Perceived, PerceptionError> {
        let started = Instant::now();
        let detections = self.detector.detect(&DetectorInput {
            frame,
            ground_truth,
        })?;
        let detect_seconds = started.elapsed().as_secs_f64();
        let options = EstimateOptions {
            budget: self
                .options
                .budget
                .map(|b| b.saturating_sub(started.elapsed())),
            ..self.options.clone()
        };
        let mut estimate = estimate_image(frame, &detections, &self.assets, &options)
            .map_err(PerceptionError::Pipeline)?;
        estimate.times.detect = detect_seconds;
        Ok(Perceived {
            detections,
            estimate,
            seconds: started.elapsed().as_secs_f64(),
        })
    }
}
