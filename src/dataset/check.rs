//! Checking a BOP dataset before training or evaluating on it: every problem found, each with
//! the file it is in, instead of a crash deep inside a training run.
//!
//! Checks, per scene:
//! - structure: the annotation files, a colour and a depth image for every image in
//!   `scene_camera.json`, a mask per instance where the mask folders exist, object ids known to
//!   `models_info.json` where it exists, and all images of one frame of one size;
//! - masks against `scene_gt_info.json`: boxes equal the masks' extents, `mask_visib ⊆ mask`,
//!   pixel counts equal the masks' and `visib_fract = px_count_visib / px_count_all`;
//! - class images (ours) against the visible masks;
//! - ground-truth poses against depth: each instance rendered alone at its pose must agree with
//!   the measured depth over its visible pixels (median error below
//!   [`CheckOptions::depth_tolerance_m`]) and its silhouette must overlap its mask.
//!
//! Datasets we generate (they have `dataset_info.json`) follow our definitions exactly: boxes
//! `[x, y, w, h]` with `w = x_max − x_min + 1`, the mask clipped to the image, and
//! `px_count_all` its pixel count. Other tools' datasets (the BOP toolkit's `calc_gt_info.py`)
//! compute `bbox_obj` and `px_count_all` from a render on a canvas three times the image size,
//! so they may reach beyond the image, write `w = x_max − x_min`, and give `bbox_obj` as −1s
//! when nothing is visible; those are accepted where the part inside the image agrees with the
//! mask.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::bop::{BopError, GtEntry, GtInfoEntry, read_depth_png, read_rgb};
use super::labels::UNLABELED_CLASS;
use super::reader::{
    BopDataset, InstanceMasks, Mask, SceneReader, read_dataset_info_if_present,
    read_models_info_if_present,
};
use crate::geometry::Mesh;
use crate::geometry::mesh_io::{LoadOptions, load_mesh_with};
use crate::objects::ObjectId;
use crate::render::{Instance, Renderer, Roi};

/// What the check tolerates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckOptions {
    /// Largest median |rendered − measured| depth over an instance's visible pixels, m.
    /// Default 0.01: a depth sensor's noise at a metre is a few mm, a wrong pose is centimetres
    /// off.
    pub depth_tolerance_m: f64,
    /// Smallest IoU between the silhouette rendered at the pose and the instance's `mask`.
    /// Default 0.5: renderers disagree by a pixel on silhouette borders, which costs a small
    /// object a tenth of its IoU; a pose shifted by half the object's width costs two thirds.
    pub min_mask_iou: f64,
    /// Instances with fewer visible pixels of valid depth are not checked against depth (a
    /// median over a handful of pixels says nothing), only counted. Default 50.
    pub min_pixels: usize,
    /// Whether to render the models to check poses (the slow part). Default true.
    pub check_poses: bool,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions {
            depth_tolerance_m: 0.01,
            min_mask_iou: 0.5,
            min_pixels: 50,
            check_poses: true,
        }
    }
}

impl CheckOptions {
    /// Sets [`CheckOptions::depth_tolerance_m`].
    #[must_use]
    pub fn with_depth_tolerance_m(mut self, metres: f64) -> Self {
        self.depth_tolerance_m = metres;
        self
    }

    /// Sets [`CheckOptions::min_mask_iou`].
    #[must_use]
    pub fn with_min_mask_iou(mut self, iou: f64) -> Self {
        self.min_mask_iou = iou;
        self
    }

    /// Sets [`CheckOptions::min_pixels`].
    #[must_use]
    pub fn with_min_pixels(mut self, pixels: usize) -> Self {
        self.min_pixels = pixels;
        self
    }

    /// Sets [`CheckOptions::check_poses`].
    #[must_use]
    pub fn with_check_poses(mut self, check: bool) -> Self {
        self.check_poses = check;
        self
    }
}

/// One thing wrong, in one file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Problem {
    /// The file (or folder) it is in.
    pub path: PathBuf,
    /// What is wrong, naming the entry (`image "3", instance 1: ...`).
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

/// What the check saw and found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CheckReport {
    /// Scene folders found.
    pub scenes: usize,
    /// Images listed in the scenes' `scene_camera.json`.
    pub images: usize,
    /// Ground-truth instances.
    pub instances: usize,
    /// Instances whose pose was checked against depth.
    pub poses_checked: usize,
    /// Instances not checked against depth: too few visible pixels with valid depth, no
    /// `mask_visib`, or no usable model.
    pub poses_skipped: usize,
    /// Everything wrong, in the order found (scenes in order, images in order).
    pub problems: Vec<Problem>,
}

impl CheckReport {
    /// No problem found.
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} scenes, {} images, {} instances; poses checked against depth: {} ({} skipped)",
            self.scenes, self.images, self.instances, self.poses_checked, self.poses_skipped
        )?;
        if self.problems.is_empty() {
            return writeln!(f, "no problems found");
        }
        writeln!(f, "{} problems:", self.problems.len())?;
        for p in &self.problems {
            writeln!(f, "  {p}")?;
        }
        Ok(())
    }
}

/// Checks the dataset at `root`; see the module documentation for what is checked.
///
/// # Errors
/// Only when `root` itself cannot be listed; everything else is a [`Problem`] in the report.
pub fn check_dataset(root: &Path, options: &CheckOptions) -> Result<CheckReport, BopError> {
    let scan = BopDataset::scan(root)?;
    let mut checker = Checker {
        options: *options,
        report: CheckReport::default(),
        ours: false,
        models_info: None,
        meshes: BTreeMap::new(),
        renderer: Renderer::new(),
    };
    for e in scan.unreadable {
        checker.error(e);
    }
    let dataset = scan.dataset;
    match read_dataset_info_if_present(&dataset.dataset_info_path()) {
        Ok(info) => checker.ours = info.is_some(),
        Err(e) => {
            checker.ours = true;
            checker.error(e);
        }
    }
    match read_models_info_if_present(&dataset.models_info_path()) {
        Ok(info) => checker.models_info = info,
        Err(e) => checker.error(e),
    }
    if dataset.splits().next().is_none() {
        let hint = if root.join("scene_camera.json").exists() {
            " (this is a scene folder: give the dataset's root)"
        } else {
            ""
        };
        checker.problem(
            root,
            format!("no split folder with scene folders (NNNNNN) found{hint}"),
        );
    }
    let splits: Vec<String> = dataset.splits().map(str::to_owned).collect();
    for split in &splits {
        for &scene_id in dataset.scenes(split) {
            checker.scene(&dataset, &dataset.scene_dir(split, scene_id));
        }
    }
    Ok(checker.report)
}

/// State of one check run: the report so far and the models loaded once each.
struct Checker {
    options: CheckOptions,
    report: CheckReport,
    /// Our generator's output (has `dataset_info.json`): our exact box and count definitions.
    ours: bool,
    models_info: Option<BTreeMap<ObjectId, crate::objects::ModelInfo>>,
    /// Per object id, its mesh in metres; `None` once loading it failed (reported once).
    meshes: BTreeMap<u32, Option<Mesh>>,
    renderer: Renderer,
}

/// One image's decoded files, shared by its instances' checks.
struct ImageData {
    /// The size every image of the frame must have (the colour image's, else the depth's).
    size: Option<(u32, u32)>,
    /// Raw depth and the factor to metres.
    depth: Option<(Vec<u16>, f64)>,
}

impl Checker {
    fn box_rule(&self, foreign_slack: i64) -> BoxRule {
        if self.ours {
            BoxRule::Exact
        } else {
            BoxRule::Foreign {
                slack: foreign_slack,
            }
        }
    }

    fn problem(&mut self, path: &Path, message: impl Into<String>) {
        self.report.problems.push(Problem {
            path: path.to_path_buf(),
            message: message.into(),
        });
    }

    fn error(&mut self, e: BopError) {
        let (path, message) = match e {
            BopError::Io { path, source } if source.kind() == std::io::ErrorKind::NotFound => {
                (path, "missing".to_owned())
            }
            BopError::Io { path, source } => (path, source.to_string()),
            BopError::Invalid { path, message } => (path, message),
        };
        self.report.problems.push(Problem { path, message });
    }

    fn scene(&mut self, dataset: &BopDataset, dir: &Path) {
        self.report.scenes += 1;
        if self.ours {
            for name in ["scene_gt_info.json", "mask", "mask_visib"] {
                if !dir.join(name).exists() {
                    self.problem(&dir.join(name), "missing (the generator always writes it)");
                }
            }
        }
        if let Err(e) = read_dataset_info_if_present(&dir.join("scene_meta.json")) {
            self.error(e);
        }
        let scene = match SceneReader::open(dir) {
            Ok(s) => s,
            Err(e) => return self.error(e),
        };
        let a = scene.annotations();
        let info_path = dir.join("scene_gt_info.json");
        let has_info = info_path.exists();
        let gt_path = dir.join("scene_gt.json");
        let images: Vec<u32> = scene.image_ids().collect();
        for im_id in images {
            self.report.images += 1;
            let gt = a.gt.get(&im_id).map_or(&[][..], Vec::as_slice);
            if !a.gt.contains_key(&im_id) {
                self.problem(&gt_path, format!("image \"{im_id}\" has no entry"));
            }
            let info = a.gt_info.get(&im_id).map(Vec::as_slice);
            if has_info && info.is_none() && !gt.is_empty() {
                self.problem(&info_path, format!("image \"{im_id}\" has no entry"));
            }
            self.image(dataset, &scene, im_id, gt, info);
        }
    }

    fn image(
        &mut self,
        dataset: &BopDataset,
        scene: &SceneReader,
        im_id: u32,
        gt: &[GtEntry],
        info: Option<&[GtInfoEntry]>,
    ) {
        let mut data = ImageData {
            size: None,
            depth: None,
        };
        match scene.rgb_path(im_id) {
            Some(p) => match read_rgb(&p) {
                Ok((w, h, _)) => data.size = Some((w, h)),
                Err(e) => self.error(e),
            },
            None => self.problem(
                &scene.expected_rgb_path(im_id),
                "missing (nor .jpg, nor in gray/)",
            ),
        }
        let depth_path = scene.depth_path(im_id);
        match read_depth_png(&depth_path) {
            Ok((w, h, raw)) => {
                if self.same_size(&mut data, &depth_path, w, h) {
                    let scale = scene.annotations().camera[&im_id].depth_scale / 1000.0;
                    data.depth = Some((raw, scale));
                }
            }
            Err(e) => self.error(e),
        }
        let mut visib_masks = Vec::with_capacity(gt.len());
        for (k, entry) in gt.iter().enumerate() {
            self.report.instances += 1;
            if let Some(models) = &self.models_info
                && !models.contains_key(&ObjectId(entry.obj_id))
            {
                let path = dataset.models_info_path();
                self.problem(
                    &scene.dir().join("scene_gt.json"),
                    format!(
                        "image \"{im_id}\", instance {k}: obj_id {} is not in {}",
                        entry.obj_id,
                        path.display()
                    ),
                );
            }
            let masks = self.masks(scene, im_id, k, &mut data);
            if let Some(info) = info.and_then(|i| i.get(k)) {
                self.gt_info(scene, im_id, k, info, &masks, &data);
            }
            self.pose(dataset, scene, im_id, k, entry, &masks, &data);
            visib_masks.push(masks.visib);
        }
        self.class_image(scene, im_id, gt, &visib_masks, &mut data);
    }

    /// Records the frame's size on first sight, else reports `path` when it differs.
    fn same_size(&mut self, data: &mut ImageData, path: &Path, w: u32, h: u32) -> bool {
        match data.size {
            None => {
                data.size = Some((w, h));
                true
            }
            Some((rw, rh)) if (rw, rh) == (w, h) => true,
            Some((rw, rh)) => {
                self.problem(
                    path,
                    format!("{w}×{h} px, but the frame's colour image is {rw}×{rh}"),
                );
                false
            }
        }
    }

    /// Loads an instance's masks, reporting missing or undecodable files, masks of the wrong
    /// size and visible pixels outside the full mask; a mask with a problem is left out.
    fn masks(
        &mut self,
        scene: &SceneReader,
        im_id: u32,
        k: usize,
        data: &mut ImageData,
    ) -> InstanceMasks {
        let mut load = |present: bool, path: PathBuf, this: &mut Self| -> Option<Mask> {
            if !present {
                return None;
            }
            let mask = match super::bop::read_mask_png(&path) {
                Ok((width, height, pixels)) => Mask {
                    width,
                    height,
                    pixels,
                },
                Err(e) => {
                    this.error(e);
                    return None;
                }
            };
            this.same_size(data, &path, mask.width, mask.height)
                .then_some(mask)
        };
        let mask = load(scene.has_masks(), scene.mask_path(im_id, k), self);
        let visib = load(
            scene.has_visib_masks(),
            scene.mask_visib_path(im_id, k),
            self,
        );
        if let (Some(m), Some(v)) = (&mask, &visib) {
            let outside = m
                .pixels
                .iter()
                .zip(&v.pixels)
                .filter(|(m, v)| **v && !**m)
                .count();
            if outside > 0 {
                self.problem(
                    &scene.mask_visib_path(im_id, k),
                    format!(
                        "{outside} visible pixels lie outside {}",
                        scene.mask_path(im_id, k).display()
                    ),
                );
            }
        }
        InstanceMasks { mask, visib }
    }

    /// Compares one `scene_gt_info.json` entry with the masks and depth it summarises.
    fn gt_info(
        &mut self,
        scene: &SceneReader,
        im_id: u32,
        k: usize,
        info: &GtInfoEntry,
        masks: &InstanceMasks,
        data: &ImageData,
    ) {
        let mut wrong = Vec::new();
        let expected_fract = if info.px_count_all > 0 {
            info.px_count_visib as f64 / info.px_count_all as f64
        } else {
            0.0
        };
        if (info.visib_fract - expected_fract).abs() > fraction_tolerance(info.visib_fract) {
            wrong.push(format!(
                "visib_fract {} but px_count_visib / px_count_all = {}/{} = {expected_fract:.6}",
                info.visib_fract, info.px_count_visib, info.px_count_all
            ));
        }
        if let Some(v) = &masks.visib {
            let count = v.count();
            if info.px_count_visib != count {
                wrong.push(format!(
                    "px_count_visib {} but mask_visib has {count} pixels",
                    info.px_count_visib
                ));
            }
            let rule = self.box_rule(0);
            if !box_matches(info.bbox_visib, v.extent(), (v.width, v.height), rule) {
                wrong.push(format!(
                    "bbox_visib {:?} but mask_visib spans {}",
                    info.bbox_visib,
                    describe_extent(v.extent())
                ));
            }
        }
        if let Some(m) = &masks.mask {
            let count = m.count();
            let inside = box_inside(info.bbox_obj, m.width, m.height);
            let visible_none = info.px_count_visib == 0;
            // The BOP toolkit counts on its larger render: the truncated part too, and a few
            // border pixels more or less (see `BoxRule`). It gives no box when nothing is
            // visible.
            let slack = (count / 100).max(2);
            let count_ok = if self.ours {
                info.px_count_all == count
            } else if inside {
                info.px_count_all.abs_diff(count) <= slack
            } else {
                info.px_count_all + slack >= count
            };
            if !count_ok {
                wrong.push(format!(
                    "px_count_all {} but mask has {count} pixels",
                    info.px_count_all
                ));
            }
            let no_box_ok = !self.ours && visible_none && info.bbox_obj == [-1; 4];
            let rule = self.box_rule(1);
            let box_ok =
                no_box_ok || box_matches(info.bbox_obj, m.extent(), (m.width, m.height), rule);
            if !box_ok {
                wrong.push(format!(
                    "bbox_obj {:?} but mask spans {}",
                    info.bbox_obj,
                    describe_extent(m.extent())
                ));
            }
            if let Some((depth, _)) = &data.depth
                && depth.len() == m.pixels.len()
            {
                let valid = m
                    .pixels
                    .iter()
                    .zip(depth)
                    .filter(|(m, d)| **m && **d > 0)
                    .count() as u64;
                if info.px_count_valid != valid {
                    wrong.push(format!(
                        "px_count_valid {} but {valid} mask pixels have depth",
                        info.px_count_valid
                    ));
                }
            }
        }
        let path = scene.dir().join("scene_gt_info.json");
        for w in wrong {
            self.problem(&path, format!("image \"{im_id}\", instance {k}: {w}"));
        }
    }

    /// Renders the instance alone at its ground-truth pose and compares with the measured
    /// depth over its visible pixels, and its silhouette with its mask.
    #[allow(clippy::too_many_arguments)]
    fn pose(
        &mut self,
        dataset: &BopDataset,
        scene: &SceneReader,
        im_id: u32,
        k: usize,
        entry: &GtEntry,
        masks: &InstanceMasks,
        data: &ImageData,
    ) {
        if !self.options.check_poses {
            return;
        }
        let (Some(visib), Some((depth, to_m)), Some((w, h))) =
            (&masks.visib, &data.depth, data.size)
        else {
            self.report.poses_skipped += 1;
            return;
        };
        let usable: Vec<usize> = (0..visib.pixels.len())
            .filter(|&i| visib.pixels[i] && depth[i] > 0)
            .collect();
        if usable.len() < self.options.min_pixels {
            self.report.poses_skipped += 1;
            return;
        }
        let intrinsics = match scene.intrinsics(im_id, w, h) {
            Ok(c) => c,
            Err(e) => return self.error(e),
        };
        let roi = region_around(masks.mask.as_ref().unwrap_or(visib), w, h);
        let Some(mesh) = cached_mesh(
            &mut self.meshes,
            &mut self.report.problems,
            dataset,
            entry.obj_id,
        ) else {
            self.report.poses_skipped += 1;
            return;
        };
        let gt_path = scene.dir().join("scene_gt.json");
        let at = format!("image \"{im_id}\", instance {k} (obj_id {})", entry.obj_id);
        let instance = Instance::new(mesh, entry.pose(), 1);
        if let Err(e) = self.renderer.render_depth(&intrinsics, &[instance], roi) {
            return self.problem(&gt_path, format!("{at}: cannot render the model: {e}"));
        }
        self.report.poses_checked += 1;
        let rendered = self.renderer.depth();
        let mut errors: Vec<f64> = usable
            .iter()
            .map(|&i| {
                let r = f64::from(rendered[i]);
                if r > 0.0 {
                    (r - f64::from(depth[i]) * to_m).abs()
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        let mid = errors.len() / 2;
        let (_, median, _) = errors.select_nth_unstable_by(mid, f64::total_cmp);
        let median = *median;
        let mut found = Vec::new();
        if median > self.options.depth_tolerance_m {
            let how = if median.is_finite() {
                format!("is {:.1} mm", median * 1000.0)
            } else {
                "is unbounded (the model rendered at the pose misses most of them)".to_owned()
            };
            found.push(format!(
                "median |rendered − measured depth| over {} visible pixels {how} (tolerance {:.1} mm): the pose disagrees with {}",
                usable.len(),
                self.options.depth_tolerance_m * 1000.0,
                scene.depth_path(im_id).display()
            ));
        }
        if let Some(m) = &masks.mask
            && m.count() as usize >= self.options.min_pixels
        {
            let (mut both, mut either) = (0usize, 0usize);
            for (&inside, &r) in m.pixels.iter().zip(rendered) {
                let drawn = r > 0.0;
                both += usize::from(inside && drawn);
                either += usize::from(inside || drawn);
            }
            let iou = both as f64 / either.max(1) as f64;
            if iou < self.options.min_mask_iou {
                found.push(format!(
                    "the silhouette rendered at the pose overlaps {} with IoU {iou:.2} (minimum {:.2})",
                    scene.mask_path(im_id, k).display(),
                    self.options.min_mask_iou
                ));
            }
        }
        for f in found {
            self.problem(&gt_path, format!("{at}: {f}"));
        }
    }

    /// Compares the class image with the visible masks: a pixel of class `c > 0` must be
    /// visible in an instance of object `c`, a background pixel in none; an
    /// [`UNLABELED_CLASS`] pixel may be anywhere (it names no object).
    fn class_image(
        &mut self,
        scene: &SceneReader,
        im_id: u32,
        gt: &[GtEntry],
        visib: &[Option<Mask>],
        data: &mut ImageData,
    ) {
        let (w, h, class) = match scene.load_class(im_id) {
            Ok(Some(c)) => c,
            Ok(None) => return,
            Err(e) => return self.error(e),
        };
        let path = scene.class_path(im_id);
        if !self.same_size(data, &path, w, h) {
            return;
        }
        let all_masks = visib.iter().all(Option::is_some);
        let mut bad = 0usize;
        let mut first = None;
        for (i, &c) in class.iter().enumerate() {
            let covering = || {
                gt.iter()
                    .zip(visib)
                    .filter(move |(_, v)| v.as_ref().is_some_and(|v| v.pixels[i]))
                    .map(|(e, _)| e.obj_id)
            };
            let ok = c == UNLABELED_CLASS
                || if all_masks {
                    if c == 0 {
                        covering().next().is_none()
                    } else {
                        covering().any(|o| o == u32::from(c))
                    }
                } else {
                    c == 0 || gt.iter().any(|e| e.obj_id == u32::from(c))
                };
            if !ok {
                bad += 1;
                first.get_or_insert((i as u32 % w, i as u32 / w, c));
            }
        }
        if let Some((x, y, c)) = first {
            let against = if all_masks {
                "the visible masks"
            } else {
                "the image's object ids"
            };
            self.problem(
                &path,
                format!("{bad} pixels disagree with {against} (first at x {x}, y {y}: class {c})"),
            );
        }
    }
}

/// The model of `obj_id` in metres, loaded on first use; `None` (reported once, in
/// `problems`) when it cannot be loaded or has no triangles to render. A free function over
/// the two fields it needs, so that the renderer stays usable while the mesh is borrowed.
fn cached_mesh<'a>(
    meshes: &'a mut BTreeMap<u32, Option<Mesh>>,
    problems: &mut Vec<Problem>,
    dataset: &BopDataset,
    obj_id: u32,
) -> Option<&'a Mesh> {
    meshes
        .entry(obj_id)
        .or_insert_with(|| {
            let path = dataset.model_path(obj_id);
            let failed = |message: String| Problem {
                path: path.clone(),
                message: format!("{message}; poses of this object are not checked"),
            };
            match load_mesh_with(&path, &LoadOptions::millimetres()) {
                Ok(l) if l.mesh.triangles.is_empty() => {
                    problems.push(failed("no triangles".into()));
                    None
                }
                Ok(l) => Some(l.mesh),
                Err(e) => {
                    problems.push(failed(e.to_string()));
                    None
                }
            }
        })
        .as_ref()
}

/// How far a written `visib_fract` may be from `px_count_visib / px_count_all`: 1e-6, or half
/// a unit of its last decimal when the writer rounded to fewer digits (at least 3 decimals
/// expected, so a rounded value is never off by more than 5e-4).
fn fraction_tolerance(written: f64) -> f64 {
    let text = written.to_string();
    let decimals = text.split_once('.').map_or(0, |(_, d)| d.len()).max(3);
    (0.5 * 10f64.powi(-(decimals as i32))).max(1e-6) + 1e-12
}

/// How a box is compared with a mask's extent.
#[derive(Clone, Copy)]
enum BoxRule {
    /// Ours: exactly the extent, `w = x_max − x_min + 1`.
    Exact,
    /// Other tools': BOP toolkit widths (`x_max − x_min`) accepted too, the box may reach past
    /// the image border (the truncated part of the object), and the part inside the image may
    /// differ from the extent by `slack` px per edge.
    Foreign {
        /// 0 for `bbox_visib` (computed from the very mask checked against it); 1 for
        /// `bbox_obj`, which the toolkit takes from a second render on a larger canvas, whose
        /// edges land a row or column away from the mask's where a silhouette edge passes
        /// close to a pixel centre.
        slack: i64,
    },
}

/// Whether `b` (`[x, y, w, h]`) describes the inclusive pixel extent `e` of a mask in a
/// `w × h` image under `rule`; −1s describe no pixel.
fn box_matches(
    b: [i64; 4],
    e: Option<(u32, u32, u32, u32)>,
    size: (u32, u32),
    rule: BoxRule,
) -> bool {
    if b == [-1; 4] {
        return e.is_none();
    }
    let Some((x0, y0, x1, y1)) = e else {
        return false;
    };
    let e = [x0, y0, x1, y1].map(i64::from);
    let slack = match rule {
        BoxRule::Exact => return b == [e[0], e[1], e[2] - e[0] + 1, e[3] - e[1] + 1],
        BoxRule::Foreign { slack } => slack,
    };
    let (w, h) = (i64::from(size.0), i64::from(size.1));
    // `last` = 1: the last pixel is x + w − 1 (ours); 0: it is x + w (the toolkit's).
    [1, 0].iter().any(|last| {
        let clipped = [
            b[0].max(0),
            b[1].max(0),
            (b[0] + b[2] - last).min(w - 1),
            (b[1] + b[3] - last).min(h - 1),
        ];
        clipped.iter().zip(&e).all(|(c, e)| (c - e).abs() <= slack)
    })
}

/// Whether a box (either width convention) lies within a `w × h` image.
fn box_inside(b: [i64; 4], w: u32, h: u32) -> bool {
    b[0] >= 0 && b[1] >= 0 && b[0] + b[2] <= i64::from(w) && b[1] + b[3] <= i64::from(h)
}

fn describe_extent(e: Option<(u32, u32, u32, u32)>) -> String {
    match e {
        None => "no pixel".to_owned(),
        Some((x0, y0, x1, y1)) => format!(
            "[{x0}, {y0}, {}, {}] (x {x0}..={x1}, y {y0}..={y1})",
            x1 - x0 + 1,
            y1 - y0 + 1
        ),
    }
}

/// The pixels to render for an instance: its mask's extent plus a margin of a quarter of its
/// size (at least 8 px), so that a silhouette shifted by a wrong pose still shows in the IoU.
fn region_around(mask: &Mask, w: u32, h: u32) -> Option<Roi> {
    let (x0, y0, x1, y1) = mask.extent()?;
    let mx = ((x1 - x0 + 1) / 4).max(8);
    let my = ((y1 - y0 + 1) / 4).max(8);
    Roi {
        x0: x0.saturating_sub(mx),
        y0: y0.saturating_sub(my),
        x1: x1 + 1 + mx,
        y1: y1 + 1 + my,
    }
    .clamped(w, h)
}
