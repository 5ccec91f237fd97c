//! Means of the per-instance errors, per dependency category and overall, as JSON (serde) and
//! as a markdown table laid out like the paper's Table 4 (one row per method; per category a
//! rotation and a translation column).
//!
//! Units here are the ones people read: degrees, centimetres; the metrics themselves work in
//! radians and metres.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::Serialize;

use super::metrics::PoseErrors;

/// One estimate matched to a ground-truth instance, with its errors.
#[derive(Debug, Clone, PartialEq)]
pub struct InstanceScore {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Index of the instance in the image's `scene_gt.json` list.
    pub gt_index: usize,
    /// The estimate's score.
    pub score: f64,
    /// Pose errors (radians, metres).
    pub errors: PoseErrors,
    /// VSD error in [0, 1].
    pub vsd: f64,
    /// The instance's visible fraction (`scene_gt_info.json`), when the dataset gives it.
    pub visib_fract: Option<f64>,
    /// The scene's dependency category, when its `scene_meta.json` names one.
    pub category: Option<String>,
}

/// What one category (or the whole set) scored. Means are over matched instances and `None`
/// when there are none.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Ground-truth instances evaluated (matched + missed).
    pub instances: usize,
    /// Instances an estimate was matched to.
    pub matched: usize,
    /// Instances without an estimate.
    pub missed: usize,
    /// Estimates without an instance.
    pub false_positives: usize,
    /// Mean geodesic rotation error, degrees.
    pub rotation_deg: Option<f64>,
    /// Mean of the paper's roll/pitch/yaw rotation error, degrees.
    pub rotation_rpy_deg: Option<f64>,
    /// Median of the roll/pitch/yaw rotation error, degrees: with a minority of large errors
    /// (flips, wrong hypotheses) the mean says little about the typical estimate.
    pub rotation_rpy_median_deg: Option<f64>,
    /// Mean translation error of the object's centre, cm.
    pub translation_cm: Option<f64>,
    /// Mean ADD-S, cm.
    pub add_s_cm: Option<f64>,
    /// Mean VSD error.
    pub vsd_error: Option<f64>,
    /// Fraction of matched instances with a VSD error below the threshold. Missed instances
    /// are not in it (they are counted in `missed`).
    pub vsd_recall: Option<f64>,
    /// Median geodesic rotation error, degrees.
    pub rotation_median_deg: Option<f64>,
    /// Fraction of all instances (missed ones count as failures) estimated within
    /// [`SUCCESS_ROTATION_DEG`] (geodesic) and [`SUCCESS_TRANSLATION_CM`].
    pub success_rate: Option<f64>,
    /// Mean geodesic rotation error over all instances, a missed one counted as
    /// [`MISSED_ROTATION_DEG`].
    pub rotation_deg_counting_missed: Option<f64>,
    /// The roll/pitch/yaw mean the same way.
    pub rotation_rpy_deg_counting_missed: Option<f64>,
    /// Mean translation error over all instances, a missed one counted as
    /// [`MISSED_TRANSLATION_CM`].
    pub translation_cm_counting_missed: Option<f64>,
}

/// An estimate within this geodesic rotation error (degrees) and [`SUCCESS_TRANSLATION_CM`] is
/// a success (the paper's and the pose-hypothesis tables' threshold).
pub const SUCCESS_ROTATION_DEG: f64 = 10.0;
/// See [`SUCCESS_ROTATION_DEG`], cm.
pub const SUCCESS_TRANSLATION_CM: f64 = 2.0;
/// The rotation error a missed instance counts as in the means "counting missed", degrees:
/// the mean error of a rotation drawn at random is larger still, so a miss is never cheaper
/// than a guess.
pub const MISSED_ROTATION_DEG: f64 = 90.0;
/// The translation error a missed instance counts as, cm.
pub const MISSED_TRANSLATION_CM: f64 = 10.0;

/// A whole evaluation's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// The method's name, for the table row.
    pub method: String,
    /// Images evaluated.
    pub images: usize,
    /// Ground-truth instances evaluated (matched + missed).
    pub instances: usize,
    /// Instances an estimate was matched to.
    pub matched: usize,
    /// Instances without an estimate.
    pub missed: usize,
    /// Estimates without an instance.
    pub false_positives: usize,
    /// VSD threshold θ the recall counts against.
    pub vsd_threshold: f64,
    /// Per category named by the scenes' `scene_meta.json`; empty when no scene names one.
    pub categories: BTreeMap<String, Summary>,
    /// Every instance.
    pub overall: Summary,
    /// Missed instances by why their detection got no estimate (from the estimate's JSON,
    /// see [`Unmatched::missed_reasons`]); empty when it was not given.
    pub missed_by_reason: BTreeMap<String, usize>,
}

/// Counts that are not per-instance scores: one entry per missed instance or false positive,
/// each with its scene's category.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Unmatched {
    /// Category of each missed instance.
    pub missed: Vec<Option<String>>,
    /// Category of each false positive.
    pub false_positives: Vec<Option<String>>,
    /// Why each missed instance was missed, when the estimate said which detections it
    /// dropped: the dropped detection's reason, `estimated, matched to another instance`, or
    /// `not detected`.
    pub missed_reasons: BTreeMap<String, usize>,
}

impl EvalReport {
    /// Summarises matched `scores` and `unmatched` counts over `images` images.
    pub fn new(
        method: &str,
        images: usize,
        scores: &[InstanceScore],
        unmatched: &Unmatched,
        vsd_threshold: f64,
    ) -> Self {
        let mut names: Vec<&str> = scores
            .iter()
            .filter_map(|s| s.category.as_deref())
            .chain(unmatched.missed.iter().flatten().map(String::as_str))
            .chain(
                unmatched
                    .false_positives
                    .iter()
                    .flatten()
                    .map(String::as_str),
            )
            .collect();
        names.sort_unstable();
        names.dedup();
        let summary = |keep: &dyn Fn(Option<&str>) -> bool| {
            let picked: Vec<&InstanceScore> = scores
                .iter()
                .filter(|s| keep(s.category.as_deref()))
                .collect();
            let count = |v: &[Option<String>]| v.iter().filter(|c| keep(c.as_deref())).count();
            summarise(
                &picked,
                count(&unmatched.missed),
                count(&unmatched.false_positives),
                vsd_threshold,
            )
        };
        let categories = names
            .iter()
            .map(|&n| (n.to_string(), summary(&|c| c == Some(n))))
            .collect();
        let overall = summary(&|_| true);
        EvalReport {
            method: method.to_string(),
            images,
            instances: overall.instances,
            matched: overall.matched,
            missed: overall.missed,
            false_positives: overall.false_positives,
            vsd_threshold,
            categories,
            overall,
            missed_by_reason: unmatched.missed_reasons.clone(),
        }
    }
}

fn summarise(
    scores: &[&InstanceScore],
    missed: usize,
    false_positives: usize,
    vsd_threshold: f64,
) -> Summary {
    let mean = |f: &dyn Fn(&InstanceScore) -> f64| {
        (!scores.is_empty()).then(|| scores.iter().map(|s| f(s)).sum::<f64>() / scores.len() as f64)
    };
    let instances = scores.len() + missed;
    // Over every instance, a missed one counted as `missed_value`.
    let mean_counting_missed = |f: &dyn Fn(&InstanceScore) -> f64, missed_value: f64| {
        (instances > 0).then(|| {
            (scores.iter().map(|s| f(s)).sum::<f64>() + missed as f64 * missed_value)
                / instances as f64
        })
    };
    let succeeded = |s: &InstanceScore| {
        s.errors.rotation.to_degrees() <= SUCCESS_ROTATION_DEG
            && s.errors.translation * 100.0 <= SUCCESS_TRANSLATION_CM
    };
    Summary {
        instances: scores.len() + missed,
        matched: scores.len(),
        missed,
        false_positives,
        rotation_deg: mean(&|s| s.errors.rotation.to_degrees()),
        rotation_rpy_deg: mean(&|s| s.errors.rotation_rpy.to_degrees()),
        rotation_rpy_median_deg: median(scores.iter().map(|s| s.errors.rotation_rpy.to_degrees())),
        translation_cm: mean(&|s| s.errors.translation * 100.0),
        add_s_cm: mean(&|s| s.errors.add_s * 100.0),
        vsd_error: mean(&|s| s.vsd),
        vsd_recall: mean(&|s| f64::from(u8::from(s.vsd < vsd_threshold))),
        rotation_median_deg: median(scores.iter().map(|s| s.errors.rotation.to_degrees())),
        success_rate: mean_counting_missed(&|s| f64::from(u8::from(succeeded(s))), 0.0),
        rotation_deg_counting_missed: mean_counting_missed(
            &|s| s.errors.rotation.to_degrees(),
            MISSED_ROTATION_DEG,
        ),
        rotation_rpy_deg_counting_missed: mean_counting_missed(
            &|s| s.errors.rotation_rpy.to_degrees(),
            MISSED_ROTATION_DEG,
        ),
        translation_cm_counting_missed: mean_counting_missed(
            &|s| s.errors.translation * 100.0,
            MISSED_TRANSLATION_CM,
        ),
    }
}

/// The median of `values`, `None` when there are none (the mean of the middle two for an even
/// count).
fn median(values: impl Iterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

/// Header of [`instances_csv`].
pub const INSTANCES_CSV_HEADER: &str = "scene_id,im_id,obj_id,gt_index,category,visib_fract,\
score,rotation_deg,rotation_rpy_deg,translation_cm,add_s_cm,vsd";

/// Every matched instance as one CSV row (degrees, centimetres), for looking at the errors
/// behind the means: which objects, which visibilities, which scenes.
pub fn instances_csv(scores: &[InstanceScore]) -> String {
    let mut out = String::from(INSTANCES_CSV_HEADER);
    out.push('\n');
    for s in scores {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{:.6},{:.4},{:.4},{:.4},{:.4},{:.4}",
            s.scene_id,
            s.im_id,
            s.obj_id,
            s.gt_index,
            s.category.as_deref().unwrap_or(""),
            s.visib_fract.map_or(String::new(), |v| format!("{v:.4}")),
            s.score,
            s.errors.rotation.to_degrees(),
            s.errors.rotation_rpy.to_degrees(),
            s.errors.translation * 100.0,
            s.errors.add_s * 100.0,
            s.vsd,
        );
    }
    out
}

/// The paper's column titles for our category names; other categories keep their name.
const TABLE_COLUMNS: [(&str, &str); 3] = [
    ("independent", "No Dependencies"),
    ("two_dependency", "2-objects Dependencies"),
    ("three_dependency", "3-objects Dependencies"),
];

/// A markdown table laid out like the paper's Table 4: a row per report (method), a pair of
/// columns (Rot. Err. in degrees, Trans. Err. in cm) per category any report has, in the
/// paper's order with other categories after them, then All. Rotation is the paper's
/// roll/pitch/yaw measure so that the figures compare with its table; the geodesic one is in
/// the JSON.
pub fn markdown_table(reports: &[&EvalReport]) -> String {
    let mut present: Vec<&str> = reports
        .iter()
        .flat_map(|r| r.categories.keys().map(String::as_str))
        .collect();
    present.sort_unstable();
    present.dedup();
    let mut columns: Vec<(Option<&str>, String)> = TABLE_COLUMNS
        .iter()
        .filter(|(name, _)| present.contains(name))
        .map(|&(name, title)| (Some(name), title.to_string()))
        .collect();
    for name in present {
        if !TABLE_COLUMNS.iter().any(|(n, _)| *n == name) {
            columns.push((Some(name), name.to_string()));
        }
    }
    columns.push((None, "All".into()));

    let mut out = String::from("| Method |");
    for (_, title) in &columns {
        let _ = write!(out, " {title} | |");
    }
    out.push_str("\n|---|");
    out.push_str(&"---:|---:|".repeat(columns.len()));
    out.push_str("\n| |");
    out.push_str(&" Rot. Err. | Trans. Err. |".repeat(columns.len()));
    out.push('\n');
    let cell =
        |v: Option<f64>, unit: &str| v.map_or("–".to_string(), |v| format!("{v:.2}{unit}"));
    for r in reports {
        let _ = write!(out, "| {} |", r.method);
        for (name, _) in &columns {
            let s = match name {
                Some(n) => r.categories.get(*n),
                None => Some(&r.overall),
            };
            let _ = write!(
                out,
                " {} | {} |",
                cell(s.and_then(|s| s.rotation_rpy_deg), "°"),
                cell(s.and_then(|s| s.translation_cm), " cm")
            );
        }
        out.push('\n');
    }
    out.push_str(
        "\nRot. Err.: mean of |roll|, |pitch|, |yaw| of the rotation from the closest \
         symmetric equivalent of the truth to the estimate (the paper's measure); Trans. Err.: \
         distance between the object centres. Means over matched instances.\n",
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(category: &str, rotation_deg: f64, translation_cm: f64, vsd: f64) -> InstanceScore {
        InstanceScore {
            scene_id: 0,
            im_id: 0,
            obj_id: 1,
            gt_index: 0,
            score: 1.0,
            errors: PoseErrors {
                rotation: rotation_deg.to_radians(),
                rotation_rpy: (rotation_deg / 2.0).to_radians(),
                translation: translation_cm / 100.0,
                add_s: translation_cm / 200.0,
            },
            vsd,
            visib_fract: Some(0.5),
            category: Some(category.into()),
        }
    }

    #[test]
    fn instances_csv_has_a_row_per_instance_in_readable_units() {
        let csv = instances_csv(&[score("independent", 4.0, 3.0, 0.25)]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], INSTANCES_CSV_HEADER);
        assert_eq!(
            lines[1],
            "0,0,1,0,independent,0.5000,1.000000,4.0000,2.0000,3.0000,1.5000,0.2500"
        );
        assert_eq!(lines.len(), 2);
        assert_eq!(
            lines[0].split(',').count(),
            lines[1].split(',').count(),
            "one value per column"
        );
    }

    #[test]
    fn a_missed_instance_counts_as_a_failure_and_as_the_missed_errors() {
        // 2° / 1 cm succeeds, 12° / 1 cm fails on rotation, 2° / 3 cm on translation; one
        // instance is missed.
        let scores = [
            score("packed", 2.0, 1.0, 0.1),
            score("packed", 12.0, 1.0, 0.1),
            score("packed", 2.0, 3.0, 0.1),
        ];
        let unmatched = Unmatched {
            missed: vec![Some("packed".into())],
            ..Unmatched::default()
        };
        let r = EvalReport::new("mcts", 1, &scores, &unmatched, 0.3);
        let o = &r.overall;
        assert!((o.success_rate.unwrap() - 0.25).abs() < 1e-12);
        let rotation = (2.0 + 12.0 + 2.0 + MISSED_ROTATION_DEG) / 4.0;
        assert!((o.rotation_deg_counting_missed.unwrap() - rotation).abs() < 1e-9);
        let rpy = (1.0 + 6.0 + 1.0 + MISSED_ROTATION_DEG) / 4.0;
        assert!((o.rotation_rpy_deg_counting_missed.unwrap() - rpy).abs() < 1e-9);
        let translation = (1.0 + 1.0 + 3.0 + MISSED_TRANSLATION_CM) / 4.0;
        assert!((o.translation_cm_counting_missed.unwrap() - translation).abs() < 1e-9);
        assert!((o.rotation_median_deg.unwrap() - 2.0).abs() < 1e-9);
    }

    #[test]
    fn means_per_category_and_overall() {
        let scores = [
            score("independent", 2.0, 1.0, 0.1),
            score("independent", 4.0, 3.0, 0.5),
            score("three_dependency", 6.0, 2.0, 0.2),
        ];
        let unmatched = Unmatched {
            missed: vec![Some("three_dependency".into())],
            false_positives: vec![Some("independent".into()), None],
            ..Unmatched::default()
        };
        let r = EvalReport::new("mcts", 2, &scores, &unmatched, 0.3);
        assert_eq!(
            (r.instances, r.matched, r.missed, r.false_positives),
            (4, 3, 1, 2)
        );
        let ind = &r.categories["independent"];
        assert_eq!((ind.matched, ind.missed, ind.false_positives), (2, 0, 1));
        assert!((ind.rotation_deg.unwrap() - 3.0).abs() < 1e-9);
        assert!((ind.rotation_rpy_deg.unwrap() - 1.5).abs() < 1e-9);
        assert!((ind.translation_cm.unwrap() - 2.0).abs() < 1e-9);
        assert!((ind.add_s_cm.unwrap() - 1.0).abs() < 1e-9);
        assert!((ind.vsd_recall.unwrap() - 0.5).abs() < 1e-9);
        assert!((r.overall.rotation_deg.unwrap() - 4.0).abs() < 1e-9);
        // roll/pitch/yaw is half the geodesic in `score`: 1, 2, 3 -> median 2; 1, 2 -> 1.5.
        assert!((r.overall.rotation_rpy_median_deg.unwrap() - 2.0).abs() < 1e-9);
        assert!((ind.rotation_rpy_median_deg.unwrap() - 1.5).abs() < 1e-9);
        let three = &r.categories["three_dependency"];
        assert_eq!((three.instances, three.missed), (2, 1));
        assert_eq!(r.categories.len(), 2);

        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["matched"], 3);
        assert_eq!(json["categories"]["independent"]["matched"], 2);

        let table = markdown_table(&[&r]);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(
            lines[0],
            "| Method | No Dependencies | | 3-objects Dependencies | | All | |"
        );
        assert_eq!(
            lines[2],
            "| | Rot. Err. | Trans. Err. | Rot. Err. | Trans. Err. | Rot. Err. | Trans. Err. |"
        );
        assert_eq!(
            lines[3],
            "| mcts | 1.50° | 2.00 cm | 3.00° | 2.00 cm | 2.00° | 2.00 cm |"
        );
    }

    #[test]
    fn without_categories_only_all_and_no_scores_read_as_dashes() {
        let unmatched = Unmatched {
            missed: vec![None, None],
            ..Unmatched::default()
        };
        let r = EvalReport::new("single", 1, &[], &unmatched, 0.3);
        assert!(r.categories.is_empty());
        assert_eq!((r.instances, r.missed), (2, 2));
        assert_eq!(r.overall.rotation_deg, None);
        let table = markdown_table(&[&r]);
        assert!(table.starts_with("| Method | All | |\n"), "{table}");
        assert!(table.contains("| single | – | – |"), "{table}");
    }
}
