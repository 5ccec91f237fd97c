//! The whole estimate for one RGB-D image (the paper's pipeline after detection): the
//! resting surface from the depth, a segment per detection, pose hypotheses per segment
//! (Alg. 2; a box detection is matched a second time on the points the other detections'
//! best hypotheses leave unexplained), then the scene search (Alg. 3–5) — or the
//! single-object baseline, which keeps each segment's best-LCP candidate refined by ICP.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use rayon::prelude::*;
use thiserror::Error;

use super::plausibility::{PlausibilityLimits, implausibility};
use super::stage_times::StageTimes;
use crate::camera::RgbdFrame;
use crate::detect::DetectedInstance;
use crate::detect::Detection;
use crate::geometry::Mesh;
use crate::objects::{ObjectId, ObjectLibrary};
use crate::physics::{ConvexCache, PhysicsBody};
use crate::physics::{ObjectSet, ObjectSetError};
use crate::pose::cloud::PointCloud;
use crate::pose::cluster::ClusterOptions;
use crate::pose::hypotheses::{
    HypothesesError, PoseModel, object_hypotheses_with, single_object_pose_with,
};
use crate::pose::icp::{IcpOptions, IcpWorkspace};
use crate::pose::segment::{SegmentOptions, extract_segment};
use crate::pose::super4pcs::{StopReason, Super4pcsOptions};
use crate::pose::surface::{FrameSurface, SurfaceMode, find_surface};
use crate::search::problem::{Observation, SearchObject, observed_pixels};
use crate::search::{SearchError, SearchMethod, SearchOptions, search_scene};

/// Which method estimates the poses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// One object at a time: best-LCP candidate + ICP (the paper's detector + Super4PCS + ICP).
    Single,
    /// Depth-first scene search in LCP order (PHYSIM-Heuristic).
    Heuristic,
    /// Monte Carlo tree search (PHYSIM-MCTS).
    Mcts,
}

/// Everything the pipeline needs per object, built once per object library.
pub struct ObjectAssets {
    /// Render mesh.
    pub mesh: std::sync::Arc<Mesh>,
    /// Matching model.
    pub model: PoseModel,
    /// Physical body.
    pub body: PhysicsBody,
}

/// The assets of every object of a library.
pub struct Assets {
    objects: BTreeMap<ObjectId, ObjectAssets>,
}

/// Why the pipeline could not run.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PipelineError {
    /// A detection names an object the library does not have.
    #[error("detection {index}: object {object} is not among the models")]
    UnknownObject {
        /// Detection index.
        index: usize,
        /// Its object id.
        object: ObjectId,
    },
    /// Preparing an object's matching model failed.
    #[error(transparent)]
    Model(#[from] HypothesesError),
    /// An object's convex decomposition failed.
    #[error(transparent)]
    Body(#[from] ObjectSetError),
    /// The search failed.
    #[error(transparent)]
    Search(#[from] SearchError),
}

impl Assets {
    /// Matching models (with `matcher`, δ rescaled per object) and physical bodies (through
    /// `cache`) of every object of `library`; models are built in parallel.
    ///
    /// # Errors
    /// An object that cannot be sampled or decomposed.
    pub fn new(
        library: &ObjectLibrary,
        cache: &ConvexCache,
        matcher: &Super4pcsOptions,
    ) -> Result<Self, PipelineError> {
        let set = ObjectSet::new(library, cache)?;
        let models: Vec<PoseModel> = library
            .objects()
            .par_iter()
            .map(|o| {
                let options = Super4pcsOptions {
                    delta: Super4pcsOptions::for_object_diameter(o.diameter).delta,
                    ..matcher.clone()
                };
                PoseModel::from_object(o, Some(options))
            })
            .collect::<Result<_, _>>()?;
        let objects = models
            .into_iter()
            .map(|model| {
                let id = model.object_id;
                let assets = ObjectAssets {
                    mesh: set.meshes[&id].clone(),
                    model,
                    body: set.bodies[&id].clone(),
                };
                (id, assets)
            })
            .collect();
        Ok(Assets { objects })
    }

    /// One object's assets.
    pub fn get(&self, id: ObjectId) -> Option<&ObjectAssets> {
        self.objects.get(&id)
    }
}

/// Options of [`estimate_image`].
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateOptions {
    /// The method.
    pub method: Method,
    /// Where the resting surface comes from. Default [`SurfaceMode::Auto`].
    pub surface: SurfaceMode,
    /// Segment extraction (its `surface` is filled per frame; its `fit` finds the surface).
    pub segment: SegmentOptions,
    /// Hypothesis clustering (about 25 per object by default).
    pub cluster: ClusterOptions,
    /// The scene search (`heuristic` and `mcts`).
    pub search: SearchOptions,
    /// ICP of the single-object baseline.
    pub single_icp: IcpOptions,
    /// Segment points the search keeps per object (evenly strided), for ICP, "points
    /// explained" and the dependency graph. Default 500: every expansion runs ICP on them,
    /// and with a box segment's 2–4 k points ICP was 43 % of a whole search (measured; the
    /// search became 4× faster); the render score, not the point count, judges the scene.
    pub search_points: usize,
    /// Box detections get second hypotheses from their points that the other detections'
    /// best hypotheses leave unexplained (`peel_boxes`). Default on.
    pub peel_boxes: bool,
    /// The anytime mode: the estimate returns the best scene it has found within this
    /// wall-clock time from its start; `None` (default) for the deterministic mode, a fixed
    /// amount of work, which replay and evaluations need. [`MATCHING_SHARE`] of it goes to the
    /// hypotheses, the rest to the search (see [`SearchOptions::time_budget`]).
    pub budget: Option<Duration>,
    /// Estimates beyond these limits are dropped as [`DropReason::Implausible`]; `None` keeps
    /// every estimate. Default: [`PlausibilityLimits::default`].
    pub plausibility: Option<PlausibilityLimits>,
}

/// Share of an anytime estimate's budget for the hypotheses of every detection. Each
/// detection's matching gets an equal part of it, as many at a time as there are threads,
/// and stops with the candidates it has or once its best LCP has converged
/// ([`crate::pose::super4pcs::EarlyStop`]), whichever comes first, leaving the rest to the
/// search. Chosen on a development set
/// (EXPERIMENTS.md, "Anytime mode"): 0.35 with the early stop kept the deterministic
/// mode's accuracy there, 0.5 and 0.35 without it lost 3–4 mm.
pub const MATCHING_SHARE: f64 = 0.35;

impl Default for EstimateOptions {
    fn default() -> Self {
        EstimateOptions {
            method: Method::Mcts,
            surface: SurfaceMode::Auto,
            segment: SegmentOptions::default(),
            cluster: ClusterOptions::default(),
            search: SearchOptions::default(),
            single_icp: IcpOptions::default(),
            search_points: 500,
            peel_boxes: true,
            budget: None,
            plausibility: Some(PlausibilityLimits::default()),
        }
    }
}

/// One estimated instance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstanceEstimate {
    /// Index of the detection it answers.
    pub detection: usize,
    /// Which object.
    pub object_id: ObjectId,
    /// `T_camera_model`.
    pub pose: Isometry3<f64>,
    /// Confidence in [0, 1]: the render agreement over the object's pixels (search) or the
    /// best candidate's LCP (single).
    pub score: f64,
}

/// The instance number of each of `estimates` among the estimates of its object (0, 1, … in
/// estimate order): how the daemon's records and replay number several instances of one object.
pub fn instance_numbers(estimates: &[InstanceEstimate]) -> Vec<u32> {
    let mut next: BTreeMap<ObjectId, u32> = BTreeMap::new();
    estimates
        .iter()
        .map(|e| {
            let k = next.entry(e.object_id).or_insert(0);
            *k += 1;
            *k - 1
        })
        .collect()
}

/// The estimate of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageEstimate {
    /// One per detection that could be estimated, in detection order.
    pub estimates: Vec<InstanceEstimate>,
    /// Detections without an estimate and why: every detection is in `estimates` or here.
    pub dropped: Vec<Dropped>,
    /// The resting surface the estimate used.
    pub surface: FrameSurface,
    /// The hypotheses each detection entered the search with, score = their LCP (empty for
    /// `single`): with [`crate::eval::MatchingRule::Closest`] they say whether a good pose was
    /// among them.
    pub candidates: Vec<InstanceEstimate>,
    /// Search expansions (0 for `single`).
    pub expansions: usize,
    /// Seconds per stage (`detect` is 0: the pipeline starts from detections).
    pub times: StageTimes,
    /// What the anytime mode's budget cut short (nothing in the deterministic mode).
    pub budget_cuts: BudgetCuts,
}

/// What an anytime estimate's budget ([`EstimateOptions::budget`]) cut short.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct BudgetCuts {
    /// Detections whose matching stopped on time, with the candidates it had.
    pub matching: usize,
    /// The scene search or its polish stopped on time, with the best scene it had.
    pub search: bool,
}

/// The time an anytime estimate gives each detection's matching.
#[derive(Debug, Clone, Copy)]
struct MatchingBudget {
    /// End of the hypothesis stage.
    until: Instant,
    /// Longest one detection's matching may run.
    per_detection: Duration,
}

impl MatchingBudget {
    /// [`MATCHING_SHARE`] of `budget` from `started`, split over `detections` matched as
    /// many at a time as there are threads.
    fn new(started: Instant, budget: Duration, detections: usize) -> Self {
        let stage = budget.mul_f64(MATCHING_SHARE);
        let rounds = detections
            .div_ceil(rayon::current_num_threads().max(1))
            .max(1);
        MatchingBudget {
            until: started + stage,
            per_detection: stage / rounds as u32,
        }
    }

    /// Whether the hypothesis stage's time is up.
    fn spent(&self) -> bool {
        Instant::now() >= self.until
    }

    /// `matcher` with a time budget of at most the detection's share, ending with the stage,
    /// and the early stop.
    fn limit(&self, matcher: &Super4pcsOptions) -> Super4pcsOptions {
        let left = self.until.saturating_duration_since(Instant::now());
        let budget = self.per_detection.min(left);
        Super4pcsOptions {
            time_budget: Some(matcher.time_budget.map_or(budget, |t| t.min(budget))),
            early_stop: Some(matcher.early_stop.unwrap_or_default()),
            ..matcher.clone()
        }
    }
}

/// Why a detection was left without an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum DropReason {
    /// Too few points were left of it (no depth, all of it on the surface, outliers).
    NoSegment,
    /// The matcher found no candidate pose that explains enough of its points.
    NoCandidate,
    /// Its box or mask does not fit the frame.
    OutsideFrame,
    /// The search completed no scene of its dependency tree.
    RejectedBySearch,
    /// Its estimate is physically impossible (see [`super::plausibility`]): not published.
    Implausible,
}

impl DropReason {
    /// Every reason, in the order outputs list them.
    pub const ALL: [DropReason; 5] = [
        DropReason::NoSegment,
        DropReason::NoCandidate,
        DropReason::OutsideFrame,
        DropReason::RejectedBySearch,
        DropReason::Implausible,
    ];

    /// The reason's name in outputs (`estimate --json`, `eval`, the daemon's estimates).
    pub fn as_str(self) -> &'static str {
        match self {
            DropReason::NoSegment => "no segment",
            DropReason::NoCandidate => "no candidate",
            DropReason::OutsideFrame => "outside the frame",
            DropReason::RejectedBySearch => "rejected by search",
            DropReason::Implausible => "implausible",
        }
    }
}

/// A detection left without an estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Dropped {
    /// Its index among the detections.
    pub detection: usize,
    /// Why.
    pub reason: DropReason,
    /// What the stage said.
    pub detail: String,
}

impl Dropped {
    fn new(detection: usize, (reason, detail): (DropReason, String)) -> Self {
        Dropped {
            detection,
            reason,
            detail,
        }
    }
}

/// Hypotheses of one object: poses with their best LCP, best first.
type Hypotheses = Vec<(Isometry3<f64>, f64)>;

/// One detection's segment and hypotheses, before the search.
struct Prepared {
    segment: PointCloud,
    hypotheses: Hypotheses,
    single: Option<(Isometry3<f64>, f64)>,
    /// The anytime budget stopped its matching.
    cut: bool,
}

/// An image ready for the scene search: its observation and one search object per detection
/// that has hypotheses.
pub struct PreparedImage<'a> {
    /// The observed depth and its gravity frame.
    pub observation: Observation,
    /// The objects to place.
    pub objects: Vec<SearchObject<'a>>,
    /// The detection index of each object.
    pub detection_of: Vec<usize>,
    /// Detections left out and why.
    pub dropped: Vec<Dropped>,
    /// The resting surface (physics needs its plane).
    pub surface: FrameSurface,
    /// Seconds of the surface, segment and hypothesis stages.
    pub times: StageTimes,
    /// Detections whose matching the anytime budget stopped.
    pub matching_cut: usize,
}

/// Segments and hypotheses of every detection of `frame` (in parallel), and the observation
/// the search compares renderings with.
///
/// # Errors
/// An unknown object, or no usable depth for the surface estimate.
pub fn prepare_image<'a>(
    frame: &RgbdFrame,
    detections: &[DetectedInstance],
    assets: &'a Assets,
    options: &EstimateOptions,
) -> Result<PreparedImage<'a>, PipelineError> {
    let PreparedDetections {
        objects,
        surface,
        mut prepared,
        mut times,
        matching_budget,
    } = prepare_detections(frame, detections, assets, Method::Mcts, options)?;
    if options.peel_boxes && !matching_budget.is_some_and(|b| b.spent()) {
        let started = Instant::now();
        peel_boxes(
            detections,
            &objects,
            &mut prepared,
            options,
            matching_budget.as_ref(),
        );
        times.hypotheses += started.elapsed().as_secs_f64();
    }
    let cut = matching_cut(&prepared);
    let mut image = PreparedImage {
        observation: Observation::from_surface(frame, &surface),
        objects: Vec::new(),
        detection_of: Vec::new(),
        dropped: Vec::new(),
        surface,
        times,
        matching_cut: cut,
    };
    for (i, p) in prepared.into_iter().enumerate() {
        let p = match p {
            Ok(p) if !p.hypotheses.is_empty() => p,
            Ok(p) => {
                image.dropped.push(Dropped::new(i, no_candidate(p.cut)));
                continue;
            }
            Err(why) => {
                image.dropped.push(Dropped::new(i, why));
                continue;
            }
        };
        let Some((pixels, roi)) = observed_pixels(
            frame,
            &detections[i].detection,
            image.surface.plane.as_ref(),
            options.segment.surface_distance,
        ) else {
            image.dropped.push(Dropped::new(
                i,
                (
                    DropReason::OutsideFrame,
                    "no pixel of it in the frame".into(),
                ),
            ));
            continue;
        };
        let o = objects[i];
        image.objects.push(SearchObject {
            object_id: detections[i].object_id,
            mesh: &o.mesh,
            model: &o.model,
            body: &o.body,
            segment: strided(p.segment.points, options.search_points),
            pixels,
            roi,
            hypotheses: p.hypotheses,
        });
        image.detection_of.push(i);
    }
    Ok(image)
}

/// At most `n` of `points`, evenly strided (the first always kept).
fn strided(points: Vec<nalgebra::Point3<f64>>, n: usize) -> Vec<nalgebra::Point3<f64>> {
    if points.len() <= n || n == 0 {
        return points;
    }
    let step = points.len() as f64 / n as f64;
    (0..n).map(|i| points[(i as f64 * step) as usize]).collect()
}

/// The per-detection work shared by the search and the baseline: each detection's assets,
/// the frame's resting surface (found once, off every detection), every detection's segment
/// and then its hypotheses for `method` (each stage over the detections in parallel).
fn prepare_detections<'a>(
    frame: &RgbdFrame,
    detections: &[DetectedInstance],
    assets: &'a Assets,
    method: Method,
    options: &EstimateOptions,
) -> Result<PreparedDetections<'a>, PipelineError> {
    let objects = assets_of(detections, assets)?;
    let of_detections: Vec<&Detection> = detections.iter().map(|d| &d.detection).collect();
    let mut times = StageTimes::default();
    let mut started = Instant::now();
    let pipeline_started = started;
    let surface = find_surface(
        frame,
        &of_detections,
        &options.surface,
        &options.segment.fit,
    );
    times.surface = lap(&mut started);
    let segment_options = SegmentOptions {
        surface: surface.plane,
        ..options.segment.clone()
    };
    let segments: Vec<_> = detections
        .par_iter()
        .map(|d| {
            extract_segment(frame, &d.detection, &segment_options)
                .map_err(|e| (DropReason::NoSegment, e.to_string()))
        })
        .collect();
    times.segments = lap(&mut started);
    let matching_budget = options
        .budget
        .map(|b| MatchingBudget::new(pipeline_started, b, detections.len()));
    let prepared = segments
        .into_par_iter()
        .zip(&objects)
        .map(|(segment, o)| prepare(segment?.cloud, o, method, options, matching_budget.as_ref()))
        .collect();
    times.hypotheses = lap(&mut started);
    Ok(PreparedDetections {
        objects,
        surface,
        prepared,
        times,
        matching_budget,
    })
}

/// Seconds since `started`, which restarts now.
fn lap(started: &mut Instant) -> f64 {
    let now = Instant::now();
    let seconds = (now - *started).as_secs_f64();
    *started = now;
    seconds
}

/// What [`prepare_detections`] returns.
struct PreparedDetections<'a> {
    objects: Vec<&'a ObjectAssets>,
    surface: FrameSurface,
    prepared: Vec<Result<Prepared, (DropReason, String)>>,
    times: StageTimes,
    matching_budget: Option<MatchingBudget>,
}

fn assets_of<'a>(
    detections: &[DetectedInstance],
    assets: &'a Assets,
) -> Result<Vec<&'a ObjectAssets>, PipelineError> {
    detections
        .iter()
        .enumerate()
        .map(|(index, d)| {
            assets.get(d.object_id).ok_or(PipelineError::UnknownObject {
                index,
                object: d.object_id,
            })
        })
        .collect()
}

/// The single-object baseline on every detection.
fn estimate_single(
    frame: &RgbdFrame,
    detections: &[DetectedInstance],
    assets: &Assets,
    options: &EstimateOptions,
) -> Result<ImageEstimate, PipelineError> {
    let PreparedDetections {
        objects,
        prepared,
        surface,
        times,
        ..
    } = prepare_detections(frame, detections, assets, Method::Single, options)?;
    let (mut estimates, mut dropped) = (Vec::new(), Vec::new());
    let budget_cuts = BudgetCuts {
        matching: matching_cut(&prepared),
        search: false,
    };
    for (i, p) in prepared.into_iter().enumerate() {
        match p {
            Ok(Prepared {
                single: Some((pose, lcp)),
                segment,
                ..
            }) => {
                let o = objects[i];
                let refused = options.plausibility.as_ref().and_then(|limits| {
                    implausibility(
                        &pose,
                        &o.mesh,
                        &o.model.index,
                        &segment.points,
                        surface.plane.as_ref(),
                        limits,
                    )
                });
                match refused {
                    Some(detail) => dropped.push(Dropped {
                        detection: i,
                        reason: DropReason::Implausible,
                        detail,
                    }),
                    None => estimates.push(InstanceEstimate {
                        detection: i,
                        object_id: detections[i].object_id,
                        pose,
                        score: lcp,
                    }),
                }
            }
            Ok(p) => dropped.push(Dropped::new(i, no_candidate(p.cut))),
            Err(why) => dropped.push(Dropped::new(i, why)),
        }
    }
    Ok(ImageEstimate {
        estimates,
        dropped,
        surface,
        candidates: Vec::new(),
        expansions: 0,
        times,
        budget_cuts,
    })
}

/// Detections whose matching the anytime budget stopped.
fn matching_cut(prepared: &[Result<Prepared, (DropReason, String)>]) -> usize {
    prepared
        .iter()
        .filter(|p| p.as_ref().is_ok_and(|p| p.cut))
        .count()
}

fn no_candidate(cut: bool) -> (DropReason, String) {
    let detail = if cut {
        "the time budget ran out before a candidate explained enough of its points"
    } else {
        "no candidate explains enough of its points"
    };
    (DropReason::NoCandidate, detail.into())
}

/// Estimates the poses of `detections` in `frame`.
///
/// The resting surface and gravity come from `options.surface` (see
/// [`crate::pose::surface`]); without a support the search runs without physics.
///
/// # Errors
/// An unknown object, or a stage refusing its input.
pub fn estimate_image(
    frame: &RgbdFrame,
    detections: &[DetectedInstance],
    assets: &Assets,
    options: &EstimateOptions,
) -> Result<ImageEstimate, PipelineError> {
    if options.method == Method::Single {
        return estimate_single(frame, detections, assets, options);
    }
    let pipeline_started = Instant::now();
    let image = prepare_image(frame, detections, assets, options)?;
    let started = Instant::now();
    let mut search = options.search.clone();
    if !image.surface.supports_physics() {
        search.physics = None;
    }
    if let Some(budget) = options.budget {
        let left = budget.saturating_sub(pipeline_started.elapsed());
        search.time_budget = Some(search.time_budget.map_or(left, |t| t.min(left)));
    }
    let method = match options.method {
        Method::Heuristic => SearchMethod::Heuristic,
        _ => SearchMethod::Mcts,
    };
    let found = search_scene(&image.observation, &image.objects, method, &search)?;
    let mut times = image.times;
    times.polish = found.trees.iter().map(|t| t.polish_seconds).sum();
    times.search = started.elapsed().as_secs_f64() - times.polish;
    let mut dropped = image.dropped.clone();
    let mut estimates = Vec::new();
    for e in &found.estimates {
        let (object, detection) = (&image.objects[e.object], image.detection_of[e.object]);
        let refused = options.plausibility.as_ref().and_then(|limits| {
            implausibility(
                &e.pose,
                object.mesh,
                &object.model.index,
                &object.segment,
                image.surface.plane.as_ref(),
                limits,
            )
        });
        match refused {
            Some(detail) => dropped.push(Dropped {
                detection,
                reason: DropReason::Implausible,
                detail,
            }),
            None => estimates.push(InstanceEstimate {
                detection,
                object_id: object.object_id,
                pose: e.pose,
                score: e.score,
            }),
        }
    }
    estimates.sort_by_key(|e| e.detection);
    let unfinished: Vec<Dropped> = image
        .detection_of
        .iter()
        .filter(|&&d| {
            !estimates.iter().any(|e| e.detection == d) && !dropped.iter().any(|x| x.detection == d)
        })
        .map(|&d| Dropped {
            detection: d,
            reason: DropReason::RejectedBySearch,
            detail: "no scene of its dependency tree was completed".into(),
        })
        .collect();
    dropped.extend(unfinished);
    dropped.sort_by_key(|d| d.detection);
    let candidates = image
        .objects
        .iter()
        .zip(&image.detection_of)
        .flat_map(|(o, &detection)| {
            o.hypotheses
                .iter()
                .map(move |&(pose, lcp)| InstanceEstimate {
                    detection,
                    object_id: o.object_id,
                    pose,
                    score: lcp,
                })
        })
        .collect();
    Ok(ImageEstimate {
        estimates,
        dropped,
        surface: image.surface,
        candidates,
        expansions: found.expansions(),
        times,
        budget_cuts: BudgetCuts {
            matching: image.matching_cut,
            search: found.trees.iter().any(|t| t.out_of_time),
        },
    })
}

/// Base width, as a fraction of the model's diameter, of the second matching attempt on a
/// detection that gave no candidate. A box around an occluded or stacked object holds mostly
/// other objects' points, and bases as wide as 0.7 diameters almost always straddle two
/// objects (measured on generated three-object stacks: half of the boxes gave no congruent
/// set at all); bases half as wide fit on the object's visible part. A mask of a packed
/// product often shows one face only, narrower than 0.7 diameters (a soap bar's top, 9 × 6
/// cm, of a 10 cm diameter): 10 of 302 masks of a packed-bin development set had no
/// candidate with wide bases alone.
pub const LOCAL_BASE_FRACTION: f64 = 0.35;

/// Hypotheses (or the single-object answer) of one detection's segment; `Err` with the
/// reason when it yields none. A detection without candidates is matched a second time with
/// local bases ([`LOCAL_BASE_FRACTION`]).
fn prepare(
    segment: PointCloud,
    object: &ObjectAssets,
    method: Method,
    options: &EstimateOptions,
    budget: Option<&MatchingBudget>,
) -> Result<Prepared, (DropReason, String)> {
    let unmatched = |e: HypothesesError| (DropReason::NoCandidate, e.to_string());
    let model = &object.model;
    let local = Super4pcsOptions {
        base_diameter_fraction: LOCAL_BASE_FRACTION,
        seed: model.matcher.seed.wrapping_add(1),
        ..model.matcher.clone()
    };
    let attempts = [&model.matcher, &local];
    let mut prepared = Prepared {
        segment: PointCloud::new(Vec::new()),
        hypotheses: Vec::new(),
        single: None,
        cut: false,
    };
    for matcher in attempts {
        let limited = budget.map(|b| b.limit(matcher));
        let matcher = limited.as_ref().unwrap_or(matcher);
        if method == Method::Single {
            let mut workspace = IcpWorkspace::new();
            let (single, stats) = single_object_pose_with(
                model,
                matcher,
                &segment,
                &options.single_icp,
                &mut workspace,
            )
            .map_err(unmatched)?;
            prepared.single = single.map(|s| (s.pose, s.lcp));
            prepared.cut |= stats.stop == StopReason::TimeBudget;
            if prepared.single.is_some() {
                break;
            }
        } else {
            let h = object_hypotheses_with(model, matcher, &segment, &options.cluster)
                .map_err(unmatched)?;
            prepared.hypotheses = h.hypotheses.iter().map(|x| (x.pose, x.best_lcp)).collect();
            prepared.cut |= h.stats.stop == StopReason::TimeBudget;
            if !prepared.hypotheses.is_empty() {
                break;
            }
        }
    }
    prepared.segment = segment;
    Ok(prepared)
}

/// Segment points farther than this from every other object's best hypothesis are what
/// [`peel_boxes`] matches again, m: twice the matcher's δ for a 15 cm object, since
/// hypotheses are not yet refined.
const PEEL_DISTANCE: f64 = 0.01;
/// Other objects' hypotheses explaining less than this fraction of their own segment are too
/// unsure to peel with.
const PEEL_MIN_LCP: f64 = 0.4;
/// A box is matched again only when peeling removed at least this fraction of its points
/// (else the second match would repeat the first).
const PEEL_MIN_REMOVED: f64 = 0.15;

/// Second hypotheses for box detections: each box's points that the other detections' best
/// hypotheses do not explain are matched again, and those hypotheses join the first ones.
///
/// A box around a stacked or occluded object holds mostly other objects' points, and its
/// first match sees them all; once the objects in front are roughly placed, what is left is
/// mostly the occluded object's visible part.
fn peel_boxes(
    detections: &[DetectedInstance],
    objects: &[&ObjectAssets],
    prepared: &mut [Result<Prepared, (DropReason, String)>],
    options: &EstimateOptions,
    budget: Option<&MatchingBudget>,
) {
    // (detection, model_from_camera) of every confident best hypothesis.
    let others: Vec<(usize, Isometry3<f64>)> = prepared
        .iter()
        .enumerate()
        .filter_map(|(j, p)| {
            let &(pose, lcp) = p.as_ref().ok()?.hypotheses.first()?;
            (lcp >= PEEL_MIN_LCP).then_some((j, pose.inverse()))
        })
        .collect();
    let explained_by_another = |i: usize, point: &nalgebra::Point3<f64>| {
        others.iter().any(|(j, model_from_camera)| {
            *j != i
                && objects[*j]
                    .model
                    .index
                    .nearest_within(&(model_from_camera * point), PEEL_DISTANCE)
                    .is_some()
        })
    };
    let peeled: Vec<Option<Hypotheses>> = prepared
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let p = p.as_ref().ok()?;
            if !matches!(detections[i].detection, Detection::Box(_)) || p.hypotheses.is_empty() {
                return None;
            }
            let keep: Vec<usize> = (0..p.segment.len())
                .filter(|&k| !explained_by_another(i, &p.segment.points[k]))
                .collect();
            let removed = 1.0 - keep.len() as f64 / p.segment.len().max(1) as f64;
            if removed < PEEL_MIN_REMOVED {
                return None;
            }
            let model = &objects[i].model;
            let rest = p.segment.select(&keep);
            let limited = budget.map(|b| b.limit(&model.matcher));
            let matcher = limited.as_ref().unwrap_or(&model.matcher);
            let h = object_hypotheses_with(model, matcher, &rest, &options.cluster).ok()?;
            Some(h.hypotheses.iter().map(|x| (x.pose, x.best_lcp)).collect())
        })
        .collect();
    for (p, extra) in prepared.iter_mut().zip(peeled) {
        if let (Ok(p), Some(extra)) = (p, extra) {
            p.hypotheses.extend(extra);
        }
    }
}
