//! `physcell pose evaluate`: pose hypotheses (Alg. 2) or the single-object baseline on a BOP
//! dataset's images, one object at a time from its ground-truth visible mask, scored against
//! the ground truth (the paper's Table 1 and success rates), with BOP results written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Subcommand, ValueEnum};
use serde_json::json;

use physcell::dataset::reader::BopDataset;
use physcell::dataset::results::{ResultRow, write_results};
use physcell::detect::Detection;
use physcell::objects::{ObjectId, ObjectLibrary};
use physcell::pose::cluster::ClusterOptions;
use physcell::pose::hypotheses::{PoseModel, object_hypotheses, single_object_pose};
use physcell::pose::icp::{IcpOptions, IcpWorkspace};
use physcell::pose::report::{HypothesisReport, hypothesis_report};
use physcell::pose::segment::{SegmentOptions, extract_segment};
use physcell::pose::shape_symmetry::{ShapeSymmetries, error_up_to, shape_symmetries};

/// Which pose method runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Super4PCS' best-LCP candidate refined by trimmed ICP (the paper's baseline row).
    Single,
    /// Every candidate, clustered into ~25 hypotheses (what the scene search takes).
    Clustered,
}

#[derive(Debug, Subcommand)]
pub enum PoseCommand {
    /// Run a pose method per object instance of a BOP dataset (segments from the visible
    /// masks) and score it: success within 10° / 2 cm (errors up to the shape's symmetries,
    /// which depth cannot tell apart) and, for `clustered`, the Table 1 means.
    Evaluate {
        /// Dataset root (from `dataset generate` or `scenes generate`).
        dataset: PathBuf,
        /// Split folder.
        #[arg(long, default_value = "test")]
        split: String,
        /// Object library the dataset's obj_ids refer to.
        #[arg(long, default_value = "sim/objects")]
        library: PathBuf,
        /// Pose method.
        #[arg(long, value_enum, default_value = "clustered")]
        method: Method,
        /// At most this many scenes (in id order).
        #[arg(long)]
        scenes: Option<usize>,
        /// Instances less visible than this are skipped.
        #[arg(long, default_value_t = 0.5)]
        min_visible: f64,
        /// Write the poses as a BOP results CSV (best hypothesis for `clustered`).
        #[arg(long)]
        results: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Per-instance outcome.
struct Outcome {
    success: bool,
    report: Option<HypothesisReport>,
}

pub fn run(command: PoseCommand) -> anyhow::Result<i32> {
    let PoseCommand::Evaluate {
        dataset,
        split,
        library,
        method,
        scenes,
        min_visible,
        results,
        json: json_out,
    } = command;
    let data = BopDataset::open(&dataset)?;
    let library = ObjectLibrary::load(&library)?;
    let scene_ids: Vec<u32> = data
        .scenes(&split)
        .iter()
        .copied()
        .take(scenes.unwrap_or(usize::MAX))
        .collect();
    if scene_ids.is_empty() {
        bail!("{}: no scenes in split {split:?}", dataset.display());
    }
    let mut models: BTreeMap<ObjectId, (PoseModel, ShapeSymmetries)> = BTreeMap::new();
    let mut outcomes = Vec::new();
    let mut rows = Vec::new();
    let mut workspace = IcpWorkspace::new();
    let started = Instant::now();
    for scene in scene_ids {
        let reader = data.open_scene(&split, scene)?;
        let annotations = reader.annotations().clone();
        for (&im, gts) in &annotations.gt {
            let frame = reader.load_frame(im)?;
            let infos = annotations.gt_info.get(&im);
            for (k, gt) in gts.iter().enumerate() {
                if infos
                    .and_then(|i| i.get(k))
                    .is_some_and(|i| i.visib_fract < min_visible)
                {
                    continue;
                }
                let Some(visib) = reader.load_masks(im, k)?.visib else {
                    bail!("{}: no mask_visib folder", reader.dir().display());
                };
                let id = ObjectId(gt.obj_id);
                let object = library.get(id).with_context(|| {
                    format!("scene {scene} image {im}: obj_id {id} is not in the library")
                })?;
                if let std::collections::btree_map::Entry::Vacant(e) = models.entry(id) {
                    let model = PoseModel::from_object(object, None)?;
                    e.insert((model, shape_symmetries(&object.mesh, 0.002)));
                }
                let (model, shape) = &models[&id];
                let t0 = Instant::now();
                let Ok(segment) = extract_segment(
                    &frame,
                    &Detection::Mask(visib.pixels),
                    &SegmentOptions::default(),
                ) else {
                    outcomes.push(Outcome {
                        success: false,
                        report: None,
                    });
                    continue;
                };
                let truth = gt.pose();
                let within = |p: &nalgebra::Isometry3<f64>| {
                    let (r, t) = error_up_to(p, &truth, shape);
                    r < 10f64.to_radians() && t < 0.02
                };
                let (pose, score, outcome) = match method {
                    Method::Single => {
                        match single_object_pose(
                            model,
                            &segment.cloud,
                            &IcpOptions::default(),
                            &mut workspace,
                        )? {
                            Some(s) => (
                                Some(s.pose),
                                s.lcp,
                                Outcome {
                                    success: within(&s.pose),
                                    report: None,
                                },
                            ),
                            None => (
                                None,
                                0.0,
                                Outcome {
                                    success: false,
                                    report: None,
                                },
                            ),
                        }
                    }
                    Method::Clustered => {
                        let h =
                            object_hypotheses(model, &segment.cloud, &ClusterOptions::default())?;
                        let report =
                            hypothesis_report(&h.candidates, &h.hypotheses, &truth, |a, b| {
                                model.rotation_distance(a, b)
                            })
                            .ok();
                        let success = h.hypotheses.iter().any(|x| within(&x.pose));
                        let first = h.hypotheses.first();
                        (
                            first.map(|x| x.pose),
                            first.map_or(0.0, |x| x.best_lcp),
                            Outcome { success, report },
                        )
                    }
                };
                if let Some(pose) = pose {
                    rows.push(ResultRow {
                        scene_id: scene,
                        im_id: im,
                        obj_id: id.0,
                        score,
                        pose,
                        time: t0.elapsed().as_secs_f64(),
                    });
                }
                outcomes.push(outcome);
            }
        }
    }
    if let Some(path) = &results {
        write_results(path, &rows)?;
    }
    summarise(
        &outcomes,
        method,
        started.elapsed().as_secs_f64(),
        results.as_deref(),
        json_out,
    );
    Ok(0)
}

fn summarise(
    outcomes: &[Outcome],
    method: Method,
    seconds: f64,
    results: Option<&Path>,
    json_out: bool,
) {
    let n = outcomes.len();
    let ok = outcomes.iter().filter(|o| o.success).count();
    let reports: Vec<&HypothesisReport> =
        outcomes.iter().filter_map(|o| o.report.as_ref()).collect();
    let mean = |f: &dyn Fn(&HypothesisReport) -> (f64, f64)| {
        let m = reports.len().max(1) as f64;
        let (r, t) = reports.iter().fold((0.0, 0.0), |(a, b), x| {
            let (r, t) = f(x);
            (a + r, b + t)
        });
        [(r / m).to_degrees(), t / m * 100.0]
    };
    let table = json!({
        "all_max_lcp": mean(&|r| (r.all_max_lcp.rotation, r.all_max_lcp.translation)),
        "all_min_rotation": mean(&|r| (r.all_min_rotation.rotation, r.all_min_rotation.translation)),
        "all_min_translation": mean(&|r| (r.all_min_translation.rotation, r.all_min_translation.translation)),
        "clustered_min_rotation": mean(&|r| (r.clustered_min_rotation.rotation, r.clustered_min_rotation.translation)),
        "clustered_min_translation": mean(&|r| (r.clustered_min_translation.rotation, r.clustered_min_translation.translation)),
    });
    if json_out {
        println!(
            "{}",
            json!({"method": format!("{method:?}").to_lowercase(), "instances": n, "successes": ok,
                   "seconds": seconds, "table1_deg_cm": if reports.is_empty() { serde_json::Value::Null } else { table }})
        );
        return;
    }
    println!(
        "{method:?}: {ok}/{n} instances within 10° / 2 cm (up to shape symmetries) in {seconds:.1} s"
    );
    if !reports.is_empty() {
        println!("Table 1 (mean rotation °, translation cm; library symmetries):");
        for (k, v) in table.as_object().into_iter().flatten() {
            let (r, t) = (
                v[0].as_f64().unwrap_or(f64::NAN),
                v[1].as_f64().unwrap_or(f64::NAN),
            );
            println!("  {k:<26} {r:6.1}° {t:6.2} cm");
        }
    }
    if let Some(p) = results {
        println!("results: {}", p.display());
    }
}
