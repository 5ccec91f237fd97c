//! What a calibration run reports — as JSON, as lines people read, and as the provenance its
//! result file keeps. One form for both routes: `physcell calib` on the simulated cell builds
//! it from the run, a running daemon's `calib` request answers with it and `physcell client
//! calib` reads it back and prints the same lines.

use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

use super::check::CheckRun;
use super::procedure::HandEyeRun;
use super::result_file::{WriteError, write_pose_file};
use super::surface::SurfaceRun;
use crate::geometry::quat_wxyz;

/// A pose as the reports write it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseReport {
    /// Translation, m.
    pub translation: [f64; 3],
    /// Rotation as a unit quaternion, w first.
    pub rotation_wxyz: [f64; 4],
}

impl From<&Isometry3<f64>> for PoseReport {
    fn from(p: &Isometry3<f64>) -> Self {
        let t = p.translation.vector;
        PoseReport {
            translation: [t.x, t.y, t.z],
            rotation_wxyz: quat_wxyz(p),
        }
    }
}

/// A distance between two poses (or a spread): millimetres and degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Distance {
    /// Translation, mm.
    pub mm: f64,
    /// Rotation, degrees.
    pub deg: f64,
}

impl Distance {
    /// From metres and radians.
    pub fn from_si(m: f64, rad: f64) -> Self {
        Distance {
            mm: m * 1000.0,
            deg: rad.to_degrees(),
        }
    }

    /// How far `estimate` is from `truth`: the translation and the rotation angle of
    /// `truth⁻¹ · estimate`.
    pub fn between(estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> Self {
        let d = truth.inverse() * estimate;
        Distance::from_si(d.translation.vector.norm(), d.rotation.angle())
    }

    /// How far a surface pose is from the truth where it matters: the height of the
    /// estimate's plane at the true centre, along its normal, and the tilt between the
    /// normals (a shift within the plane or a turn about its normal changes nothing a
    /// resting object feels).
    pub fn between_surfaces(estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> Self {
        let n = estimate.rotation * Vector3::z();
        let t = truth.rotation * Vector3::z();
        let gap = n.dot(&(truth.translation.vector - estimate.translation.vector));
        Distance::from_si(gap.abs(), n.angle(&t))
    }
}

/// A result against the simulator's truth: how far the cell's file was from it before the
/// run, and how far the result is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AgainstTruth {
    /// The cell's file.
    pub before: Distance,
    /// The run's result.
    pub after: Distance,
}

impl fmt::Display for AgainstTruth {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "against the simulator's truth: the cell's file was {:.2} mm, {:.3}° off; the result \
             is {:.3} mm, {:.4}° off",
            self.before.mm, self.before.deg, self.after.mm, self.after.deg
        )
    }
}

/// One view a hand-eye run tried.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandEyeView {
    /// The view went into the solution.
    pub accepted: bool,
    /// Tags seen (accepted views).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tags: Option<usize>,
    /// Reprojection RMS of the view's own PnP pose, px.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pnp_rms_px: Option<f64>,
    /// Reprojection RMS through the refined hand-eye and board pose, px.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refined_rms_px: Option<f64>,
    /// Angle between the optical axis and the board's normal, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub obliquity_deg: Option<f64>,
    /// Median width of the tags' edges, px (blur).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edge_width_px: Option<f64>,
    /// Why a view was refused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// A closed-form solution against the refined one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClosedFormReport {
    /// `park-martin` or `daniilidis`.
    pub method: String,
    /// Its distance to the refined result.
    pub to_refined: Distance,
}

/// What a hand-eye run found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandEyeReport {
    /// The result: `T_flange_camera`.
    pub flange_camera: PoseReport,
    /// Reprojection RMS over every accepted view, px.
    pub rms_px: f64,
    /// Iterations of the joint refinement.
    pub iterations: usize,
    /// 1σ spread of the result (Gauss–Newton covariance).
    pub spread: Distance,
    /// Both closed forms.
    pub closed_forms: Vec<ClosedFormReport>,
    /// Every view tried, in order.
    pub views: Vec<HandEyeView>,
    /// How many went into the solution.
    pub accepted_views: usize,
}

impl HandEyeReport {
    /// The report of `run`.
    pub fn of(run: &HandEyeRun) -> Self {
        let refined = &run.refined;
        let accepted = run.accepted();
        let views = run
            .captures
            .iter()
            .enumerate()
            .map(|(i, c)| match &c.view {
                Ok(v) => HandEyeView {
                    accepted: true,
                    tags: Some(v.tags.len()),
                    pnp_rms_px: Some(v.rms_px),
                    refined_rms_px: accepted
                        .iter()
                        .position(|&a| a == i)
                        .map(|k| refined.view_rms_px[k]),
                    obliquity_deg: Some(v.obliquity_deg),
                    edge_width_px: Some(v.edge_width_px),
                    reason: None,
                },
                Err(e) => HandEyeView {
                    accepted: false,
                    tags: None,
                    pnp_rms_px: None,
                    refined_rms_px: None,
                    obliquity_deg: None,
                    edge_width_px: None,
                    reason: Some(e.to_string()),
                },
            })
            .collect();
        HandEyeReport {
            flange_camera: PoseReport::from(&refined.flange_camera),
            rms_px: refined.rms_px,
            iterations: refined.iterations,
            spread: Distance::from_si(refined.spread.translation_m, refined.spread.rotation_rad),
            closed_forms: run
                .closed_forms
                .iter()
                .map(|c| ClosedFormReport {
                    method: c.method.name().to_owned(),
                    to_refined: Distance::from_si(c.to_refined.0, c.to_refined.1),
                })
                .collect(),
            views,
            accepted_views: accepted.len(),
        }
    }

    /// Writes `pose` (the run's result) to `out`, when given, with this report as its
    /// provenance; `command` and `cell` say what made it.
    ///
    /// # Errors
    /// See [`write_pose_file`].
    pub fn write(
        &self,
        out: Option<&Path>,
        pose: &Isometry3<f64>,
        command: &str,
        cell: &Path,
    ) -> Result<Written, WriteError> {
        let mut provenance = origin(command, cell);
        let mut put = |k: &str, v: toml::Value| {
            provenance.insert(k.into(), v);
        };
        put(
            "method",
            "joint reprojection refinement from park-martin".into(),
        );
        put("views", (self.accepted_views as i64).into());
        put("rms_px", self.rms_px.into());
        put(
            "view_rms_px",
            numbers(self.views.iter().filter_map(|v| v.refined_rms_px)),
        );
        put("spread_mm", self.spread.mm.into());
        put("spread_deg", self.spread.deg.into());
        for c in &self.closed_forms {
            put(
                &format!("{}_to_refined_mm", c.method.replace('-', "_")),
                c.to_refined.mm.into(),
            );
        }
        let comment = "Hand-eye calibration: T_flange_camera, the camera optical frame (x right, \
                       y down,\nz forward) in the tool flange frame. Written by `physcell calib \
                       hand-eye`.";
        Written::to(out, |out| write_pose_file(out, pose, provenance, comment))
    }
}

impl fmt::Display for HandEyeReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} views accepted of {} tried",
            self.accepted_views,
            self.views.len()
        )?;
        for (i, v) in self.views.iter().enumerate() {
            match &v.reason {
                Some(reason) => writeln!(f, "  view {i:2}: refused: {reason}")?,
                None => writeln!(
                    f,
                    "  view {i:2}: {:2} tags, {:4.1}° oblique, residual {:.3} px",
                    v.tags.unwrap_or(0),
                    v.obliquity_deg.unwrap_or(f64::NAN),
                    v.refined_rms_px.unwrap_or(f64::NAN)
                )?,
            }
        }
        for c in &self.closed_forms {
            writeln!(
                f,
                "  {:12} {:.2} mm, {:.3}° from the refined result",
                c.method, c.to_refined.mm, c.to_refined.deg
            )?;
        }
        write!(
            f,
            "refined: rms {:.3} px, spread (1σ) {:.3} mm, {:.4}°",
            self.rms_px, self.spread.mm, self.spread.deg
        )
    }
}

/// The surface as one view saw it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurfaceViewReport {
    /// The cell's view.
    pub view: String,
    /// Depth points on the plane.
    pub inliers: usize,
    /// Their RMS distance from it, mm.
    pub rms_mm: f64,
    /// Its height above the combined plane at the surface's centre, mm.
    pub offset_mm: f64,
    /// Its tilt from the combined plane, degrees.
    pub tilt_deg: f64,
}

/// What a surface measurement found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurfaceReport {
    /// The result: `T_world_surface`.
    pub surface: PoseReport,
    /// How far it moved along the old normal, mm.
    pub height_change_mm: f64,
    /// How far it tilted, degrees.
    pub tilt_change_deg: f64,
    /// Each view's plane.
    pub views: Vec<SurfaceViewReport>,
}

impl SurfaceReport {
    /// The report of `run`.
    pub fn of(run: &SurfaceRun) -> Self {
        SurfaceReport {
            surface: PoseReport::from(&run.surface_pose),
            height_change_mm: run.height_change * 1000.0,
            tilt_change_deg: run.tilt_change.to_degrees(),
            views: run
                .views
                .iter()
                .map(|v| SurfaceViewReport {
                    view: v.name.clone(),
                    inliers: v.inliers,
                    rms_mm: v.rms * 1000.0,
                    offset_mm: v.offset_from_combined * 1000.0,
                    tilt_deg: v.tilt_from_combined.to_degrees(),
                })
                .collect(),
        }
    }

    /// Writes `pose` (the run's result) to `out`, when given, with this report as its
    /// provenance; see [`HandEyeReport::write`].
    ///
    /// # Errors
    /// See [`write_pose_file`].
    pub fn write(
        &self,
        out: Option<&Path>,
        pose: &Isometry3<f64>,
        command: &str,
        cell: &Path,
    ) -> Result<Written, WriteError> {
        let mut provenance = origin(command, cell);
        provenance.insert(
            "views".into(),
            toml::Value::Array(self.views.iter().map(|v| v.view.clone().into()).collect()),
        );
        provenance.insert(
            "view_offsets_mm".into(),
            numbers(self.views.iter().map(|v| v.offset_mm)),
        );
        provenance.insert(
            "inlier_rms_mm".into(),
            numbers(self.views.iter().map(|v| v.rms_mm)),
        );
        let comment = "Resting surface: T_world_surface, its top centre (z up, out of the \
                       surface).\nWritten by `physcell calib surface`.";
        Written::to(out, |out| write_pose_file(out, pose, provenance, comment))
    }
}

impl fmt::Display for SurfaceReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for v in &self.views {
            writeln!(
                f,
                "  {:8} {:6} points, rms {:.2} mm, {:+.3} mm and {:.4}° from the combined plane",
                v.view, v.inliers, v.rms_mm, v.offset_mm, v.tilt_deg
            )?;
        }
        write!(
            f,
            "surface moved {:+.2} mm along its normal, tilted {:.3}°",
            self.height_change_mm, self.tilt_change_deg
        )
    }
}

/// One view of a drift check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckViewReport {
    /// The cell's view.
    pub view: String,
    /// Tags seen (a view that saw the board).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tags: Option<usize>,
    /// RMS distance of its corners from their mean over the views, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_mm: Option<f64>,
    /// The largest, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_mm: Option<f64>,
    /// Why a view was refused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refused: Option<String>,
}

/// What a drift check found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckReport {
    /// RMS over every corner of every accepted view, mm.
    pub rms_mm: f64,
    /// The largest, mm.
    pub max_mm: f64,
    /// Per view.
    pub views: Vec<CheckViewReport>,
}

impl CheckReport {
    /// The report of `run`.
    pub fn of(run: &CheckRun) -> Self {
        CheckReport {
            rms_mm: run.rms * 1000.0,
            max_mm: run.max * 1000.0,
            views: run
                .views
                .iter()
                .map(|v| match &v.seen {
                    Ok(tags) => CheckViewReport {
                        view: v.name.clone(),
                        tags: Some(*tags),
                        rms_mm: Some(v.rms * 1000.0),
                        max_mm: Some(v.max * 1000.0),
                        refused: None,
                    },
                    Err(e) => CheckViewReport {
                        view: v.name.clone(),
                        tags: None,
                        rms_mm: None,
                        max_mm: None,
                        refused: Some(e.to_string()),
                    },
                })
                .collect(),
        }
    }
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for v in &self.views {
            match &v.refused {
                Some(reason) => writeln!(f, "  {:8} refused: {reason}", v.view)?,
                None => writeln!(
                    f,
                    "  {:8} {:2} tags: corners {:.2} mm rms, {:.2} mm at most from the views' mean",
                    v.view,
                    v.tags.unwrap_or(0),
                    v.rms_mm.unwrap_or(f64::NAN),
                    v.max_mm.unwrap_or(f64::NAN)
                )?,
            }
        }
        write!(
            f,
            "the views put the board's corners {:.2} mm apart (rms), {:.2} mm at most",
            self.rms_mm, self.max_mm
        )
    }
}

/// Where a run's result went: nowhere unless it was asked to.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Written {
    /// The result file.
    pub written: Option<PathBuf>,
    /// Where the file it replaced was kept.
    pub previous_kept_as: Option<PathBuf>,
}

impl Written {
    fn to(
        out: Option<&Path>,
        write: impl FnOnce(&Path) -> Result<Option<PathBuf>, WriteError>,
    ) -> Result<Self, WriteError> {
        let Some(out) = out else {
            return Ok(Written::default());
        };
        Ok(Written {
            previous_kept_as: write(out)?,
            written: Some(out.to_path_buf()),
        })
    }
}

impl fmt::Display for Written {
    /// Nothing when nothing was written.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(out) = &self.written {
            write!(f, "written: {}", out.display())?;
        }
        if let Some(old) = &self.previous_kept_as {
            write!(f, "\nprevious file kept as {}", old.display())?;
        }
        Ok(())
    }
}

/// A run's answer as JSON — what `physcell calib … --json` prints and a daemon's `calib`
/// request answers: the report's fields, `truth` where the simulator knows it, and where the
/// result went.
pub fn answer(
    report: &impl Serialize,
    truth: Option<serde_json::Value>,
    written: &Written,
) -> serde_json::Value {
    // The reports are plain numbers, strings and lists: they always serialise.
    let mut answer = serde_json::to_value(report).expect("a report serialises");
    if let Some(truth) = truth {
        answer["truth"] = truth;
    }
    answer["written"] = serde_json::json!(written.written);
    answer["previous_kept_as"] = serde_json::json!(written.previous_kept_as);
    answer
}

/// The provenance every result starts with: what made it, on which cell.
fn origin(command: &str, cell: &Path) -> toml::Table {
    let mut table = toml::Table::new();
    table.insert("command".into(), command.into());
    table.insert("cell".into(), cell.display().to_string().into());
    table
}

fn numbers(values: impl Iterator<Item = f64>) -> toml::Value {
    toml::Value::Array(values.map(toml::Value::from).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_check_report_reads_back_as_it_was_written() {
        let report = CheckReport {
            rms_mm: 0.3,
            max_mm: 0.7,
            views: vec![
                CheckViewReport {
                    view: "top".into(),
                    tags: Some(24),
                    rms_mm: Some(0.3),
                    max_mm: Some(0.7),
                    refused: None,
                },
                CheckViewReport {
                    view: "left".into(),
                    tags: None,
                    rms_mm: None,
                    max_mm: None,
                    refused: Some("no board".into()),
                },
            ],
        };
        let json = serde_json::to_value(&report).unwrap();
        // A refused view carries its reason and nothing else.
        assert_eq!(
            json["views"][1],
            serde_json::json!({"view": "left", "refused": "no board"})
        );
        let back: CheckReport = serde_json::from_value(json).unwrap();
        assert_eq!(back, report);
        let text = back.to_string();
        assert!(text.contains("left     refused: no board"), "{text}");
        assert!(text.contains("0.30 mm apart"), "{text}");
    }
}
