//! BOP results CSV: `scene_id,im_id,obj_id,score,R,t,time`, one row per estimated instance;
//! R is 9 numbers row-major and t 3 numbers in mm, each space-separated; time is the seconds
//! spent on the whole image (the same on every row of an image).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Isometry3;

use super::bop::{BopError, pose_from_bop, pose_to_bop, write_atomic};

/// One estimated instance.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRow {
    /// Scene id.
    pub scene_id: u32,
    /// Image id.
    pub im_id: u32,
    /// Object id.
    pub obj_id: u32,
    /// Confidence.
    pub score: f64,
    /// `T_camera_model`, metres.
    pub pose: Isometry3<f64>,
    /// Seconds spent on the image.
    pub time: f64,
}

const HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

/// Formats rows as a BOP results CSV.
pub fn format_results(rows: &[ResultRow]) -> String {
    let mut out = format!("{HEADER}\n");
    for r in rows {
        let (rot, t) = pose_to_bop(&r.pose);
        let join = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.9}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        writeln!(
            out,
            "{},{},{},{:.6},{},{},{:.6}",
            r.scene_id,
            r.im_id,
            r.obj_id,
            r.score,
            join(&rot),
            join(&t),
            r.time
        )
        .expect("write to string");
    }
    out
}

/// Writes a results CSV atomically.
pub fn write_results(path: &Path, rows: &[ResultRow]) -> Result<(), BopError> {
    write_atomic(path, format_results(rows).as_bytes())
}

/// A results row with the 1-based line it was read from, so that a consumer finding something
/// wrong with it (an object without a model, a scene the dataset lacks) can say where.
#[derive(Debug, Clone, PartialEq)]
pub struct NumberedRow {
    /// 1-based line in the file.
    pub line: usize,
    /// The row.
    pub row: ResultRow,
}

/// Reads a results CSV, naming the line and field of any error.
pub fn read_results(path: &Path) -> Result<Vec<ResultRow>, BopError> {
    Ok(read_results_numbered(path)?
        .into_iter()
        .map(|n| n.row)
        .collect())
}

/// [`read_results`], keeping each row's line number.
pub fn read_results_numbered(path: &Path) -> Result<Vec<NumberedRow>, BopError> {
    let text = std::fs::read_to_string(path).map_err(|source| BopError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_results_numbered(&text).map_err(|message| BopError::Invalid {
        path: path.to_path_buf(),
        message,
    })
}

/// Parses results CSV text.
pub fn parse_results(text: &str) -> Result<Vec<ResultRow>, String> {
    Ok(parse_results_numbered(text)?
        .into_iter()
        .map(|n| n.row)
        .collect())
}

/// Parses results CSV text, keeping each row's line number.
pub fn parse_results_numbered(text: &str) -> Result<Vec<NumberedRow>, String> {
    let mut rows = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (n == 0 && line.starts_with("scene_id")) {
            continue;
        }
        let at = |field: &str, msg: String| format!("line {}: {field}: {msg}", n + 1);
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 7 {
            return Err(format!(
                "line {}: expected 7 comma-separated fields ({HEADER}), found {}",
                n + 1,
                f.len()
            ));
        }
        let int = |i: usize, name: &str| {
            f[i].trim()
                .parse::<u32>()
                .map_err(|e| at(name, e.to_string()))
        };
        let num = |i: usize, name: &str| {
            f[i].trim()
                .parse::<f64>()
                .map_err(|e| at(name, e.to_string()))
        };
        let nums = |i: usize, name: &str, k: usize| -> Result<Vec<f64>, String> {
            let v: Result<Vec<f64>, _> = f[i].split_whitespace().map(str::parse::<f64>).collect();
            let v = v.map_err(|e| at(name, e.to_string()))?;
            if v.len() != k || !v.iter().all(|x| x.is_finite()) {
                return Err(at(
                    name,
                    format!("expected {k} finite numbers, found {:?}", f[i]),
                ));
            }
            Ok(v)
        };
        let rot: [f64; 9] = nums(4, "R", 9)?.try_into().expect("9 numbers");
        let t: [f64; 3] = nums(5, "t", 3)?.try_into().expect("3 numbers");
        let row = ResultRow {
            scene_id: int(0, "scene_id")?,
            im_id: int(1, "im_id")?,
            obj_id: int(2, "obj_id")?,
            score: num(3, "score")?,
            pose: pose_from_bop(&rot, &t),
            time: num(6, "time")?,
        };
        rows.push(NumberedRow { line: n + 1, row });
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn round_trip_and_errors() {
        let pose = Isometry3::from_parts(
            Translation3::new(0.1, -0.02, 0.7),
            UnitQuaternion::from_euler_angles(0.3, 0.2, -1.0),
        );
        let rows = vec![ResultRow {
            scene_id: 1,
            im_id: 4,
            obj_id: 12,
            score: 0.75,
            pose,
            time: 1.25,
        }];
        let back = parse_results(&format_results(&rows)).unwrap();
        assert_eq!(back.len(), 1);
        let (dp, dr) = crate::geometry::pose_error(&back[0].pose, &pose);
        assert!(dp < 1e-9 && dr < 1e-8);
        assert_eq!(
            (back[0].scene_id, back[0].obj_id, back[0].time),
            (1, 12, 1.25)
        );
        let e = parse_results(
            "scene_id,im_id,obj_id,score,R,t,time\n1,2,3,0.5,1 0 0 0 1 0 0 0,0 0 1,0.1",
        )
        .unwrap_err();
        assert!(e.starts_with("line 2: R: expected 9 finite numbers"), "{e}");
        assert!(parse_results("1,2,3").unwrap_err().contains("expected 7"));
    }
}
