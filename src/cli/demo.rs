//! `physcell demo`: the main job on a cell, as far as it is built
//! ([`physcell::assembly::demo`] runs it), printed as text or JSON.

use std::path::Path;

use serde_json::Value;

use physcell::assembly::demo::{BUILTIN_DETECTOR, run_demo};

pub fn run(cell_path: &Path, recordings: Option<&Path>, json_out: bool) -> anyhow::Result<i32> {
    let demo = run_demo(cell_path, recordings)?;
    if json_out {
        println!("{}", serde_json::to_string_pretty(&demo)?);
        return Ok(0);
    }
    let views = demo["views"].as_array().cloned().unwrap_or_default();
    println!(
        "cell {}: {} viewpoints, robot {}",
        demo["cell"],
        views.len().saturating_sub(1),
        demo["robot"]
    );
    let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    for v in &views {
        let xyz = &v["camera_xyz"];
        let q: Vec<f64> = v["camera_wxyz"]
            .as_array()
            .into_iter()
            .flatten()
            .map(f)
            .collect();
        println!(
            "  {:<6} {:.2} s  camera xyz = [{:.4}, {:.4}, {:.4}] m  quat wxyz = {:.4?}  (off target {:.1e} m, {:.1e} rad)",
            v["view"].as_str().unwrap_or("?"),
            f(&v["duration_s"]),
            f(&xyz[0]),
            f(&xyz[1]),
            f(&xyz[2]),
            q,
            f(&v["position_error_m"]),
            f(&v["rotation_error_rad"])
        );
    }
    let stats = &demo["control_loop"];
    println!(
        "control loop: {} ticks at {:.0} Hz, period jitter p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        stats["ticks"],
        f(&demo["control_rate_hz"]),
        f(&stats["jitter_p50_us"]),
        f(&stats["jitter_p99_us"]),
        f(&stats["jitter_max_us"])
    );
    let detections = &demo["detections"];
    if detections.is_null() {
        println!("no built-in detector next to the cell file ({BUILTIN_DETECTOR})");
    } else {
        println!(
            "detector {} ({}, {:.0} ms): {} of {} visible objects found (box IoU ≥ 0.5)",
            detections["model"].as_str().unwrap_or("?"),
            detections["backend"].as_str().unwrap_or("?"),
            f(&detections["ms"]),
            detections["found"],
            detections["visible_objects"]
        );
        for d in detections["objects"].as_array().into_iter().flatten() {
            println!(
                "  {:<32} score {:.2}, IoU {:.2}",
                d["name"].as_str().unwrap_or("?"),
                f(&d["score"]),
                f(&d["iou"])
            );
        }
    }
    println!(
        "perceived in the {:?} view (visible masks as detections; errors to the truth):",
        views
            .first()
            .and_then(|v| v["view"].as_str())
            .unwrap_or("?")
    );
    for o in demo["objects"].as_array().into_iter().flatten() {
        println!(
            "  {:<32} {:>3} hypotheses, best {:5.1}° {:5.1} mm, nearest in set {:5.1}° {:5.1} mm; scene search {:5.1}° {:5.1} mm",
            o["name"].as_str().unwrap_or("?"),
            o["hypotheses"],
            f(&o["best_rotation_deg"]),
            f(&o["best_translation_mm"]),
            f(&o["set_rotation_deg"]),
            f(&o["set_translation_mm"]),
            f(&o["search_rotation_deg"]),
            f(&o["search_translation_mm"]),
        );
    }
    print_daemon(&demo["daemon"]);
    Ok(0)
}

fn print_daemon(d: &serde_json::Value) {
    let e = &d["estimate"];
    println!(
        "daemon (services {}/…): estimate {} from the {} view on frame {}, {:.2} s, detector + scene search:",
        d["services"]["control"]
            .as_str()
            .unwrap_or("?")
            .trim_end_matches("/control"),
        e["estimate_id"],
        e["moved"]["view"].as_str().unwrap_or("?"),
        e["frame_id"],
        e["seconds"].as_f64().unwrap_or(f64::NAN)
    );
    for line in super::client::estimate_lines(e) {
        println!("  {line}");
    }
    let r = &d["recording"];
    println!(
        "recording: {} ({} frames at {:.1} Hz, {} dropped, {:.0} MB) — open it in Foxglove, or `physcell replay` it",
        r["path"].as_str().unwrap_or("?"),
        r["stats"]["frames"],
        d["frame_rate_hz"].as_f64().unwrap_or(f64::NAN),
        r["dropped_frames"],
        r["bytes"].as_f64().unwrap_or(0.0) / 1e6
    );
}
