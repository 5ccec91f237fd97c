//! Every `physcell bench` command runs once, on the smallest input that exercises it, and
//! prints the JSON BENCHMARKS.md's figures are read from: a smoke test (a benchmark's numbers
//! are measured, not asserted), so that a broken bench fails CI rather than the next person
//! who wants a figure. `bench estimate` runs in
//! `cli::commands::estimate_then_eval_scores_the_scene_search_on_ground_truth_boxes`, on the
//! scenes that test generates.

use serde_json::Value;

use crate::common::{physcell, test_cell};

/// Runs `physcell bench ARGS --json` and parses what it prints.
fn bench(args: &[&str]) -> Value {
    let mut all = vec!["bench"];
    all.extend_from_slice(args);
    all.push("--json");
    let (code, stdout, err) = physcell(&all);
    assert_eq!(code, 0, "bench {args:?}: {err}");
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("bench {args:?}: {e}: {stdout}"))
}

#[test]
fn bench_control_reports_the_loops_jitter() {
    let v = bench(&["control", "--seconds", "1"]);
    assert!(v["ticks"].as_u64().unwrap() > 0, "{v}");
    assert!(v["moves"].as_u64().unwrap() > 0, "{v}");
    let (p50, p99) = (
        v["jitter_p50_us"].as_f64().unwrap(),
        v["jitter_p99_us"].as_f64().unwrap(),
    );
    assert!(
        p50 <= p99 && p99 <= v["jitter_max_us"].as_f64().unwrap(),
        "{v}"
    );
}

#[test]
fn bench_ik_reports_per_call_times() {
    let v = bench(&["ik", "--targets", "50"]);
    assert_eq!(v["targets"], 50, "{v}");
    assert!(v["solved"].as_u64().unwrap() >= 45, "{v}");
    assert!(
        v["p50_us"].as_f64().unwrap() <= v["p99_us"].as_f64().unwrap(),
        "{v}"
    );
}

#[test]
fn bench_ipc_reports_both_transports_at_three_sizes() {
    let v = bench(&["ipc", "--samples", "20"]);
    let sizes = v["sizes"].as_array().unwrap();
    assert_eq!(sizes.len(), 3, "{v}");
    for s in sizes {
        let received = s["received"].as_u64().unwrap();
        assert!(received > 0 && received <= 20, "{s}");
        for transport in ["iceoryx2", "unix_socket"] {
            assert!(s[transport]["p50_us"].as_f64().unwrap() > 0.0, "{s}");
        }
    }
}

#[test]
fn bench_record_counts_every_published_frame() {
    let cell = test_cell("bench-record", Some(5.0));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bench.mcap");
    let v = bench(&[
        "record",
        "--cell",
        cell.path.to_str().unwrap(),
        "--seconds",
        "2",
        "--estimate-every",
        "100",
        "--out",
        out.to_str().unwrap(),
    ]);
    let recorded = v["frames_recorded"].as_u64().unwrap();
    assert!(recorded > 0, "{v}");
    assert!(out.is_file());
    assert!(
        recorded + v["dropped_frames"].as_u64().unwrap() <= v["frames_published"].as_u64().unwrap(),
        "{v}"
    );
}

#[test]
fn bench_daemon_reports_latency_and_the_truth_error() {
    let cell = test_cell("bench-daemon", Some(5.0));
    let v = bench(&[
        "daemon",
        "--cell",
        cell.path.to_str().unwrap(),
        "--estimates",
        "1",
        "--status-clients",
        "1",
        "--record",
        "off",
    ]);
    assert_eq!(v["estimates"], 1, "{v}");
    assert_eq!(v["per_estimate"].as_array().unwrap().len(), 1, "{v}");
    assert!(v["latency_s"]["p50"].as_f64().unwrap() > 0.0, "{v}");
    assert!(v["sim_truth_error"]["objects"].as_u64().is_some(), "{v}");
}

#[test]
fn bench_pick_reports_the_answers_and_the_cycle() {
    let cell = test_cell("bench-pick", Some(5.0));
    let v = bench(&[
        "pick",
        "--cell",
        cell.path.to_str().unwrap(),
        "--picks",
        "1",
        "--objects",
        "2",
        "--estimate-budget",
        "1.0",
    ]);
    let picks = v["picks"].as_u64().unwrap();
    assert!(picks >= 1, "{v}");
    assert_eq!(v["answers"].as_array().unwrap().len() as u64, picks, "{v}");
    let counted: u64 = v["reasons"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    assert_eq!(counted, picks, "{v}");
    assert!(v["collisions"].as_u64().is_some(), "{v}");
}

#[test]
fn bench_cell_estimates_judges_every_view_against_the_truth() {
    let cell = test_cell("bench-cell-estimates", Some(3.0));
    let v = bench(&[
        "cell-estimates",
        "--cell",
        cell.path.to_str().unwrap(),
        "--worlds",
        "1",
        "--objects",
        "2",
        "--detector",
        "sim-mask",
    ]);
    let estimates = v["per_estimate"].as_array().unwrap();
    assert_eq!(
        v["estimates"].as_u64().unwrap() as usize,
        estimates.len(),
        "{v}"
    );
    assert!(estimates.len() >= 2, "one estimate per view: {v}");
    // Two objects dropped, each judged from every view.
    assert!(
        estimates
            .iter()
            .all(|e| e["truth"].as_array().unwrap().len() == 2),
        "{v}"
    );
    let (found, counted) = (
        v["found"].as_u64().unwrap(),
        v["objects_counted"].as_u64().unwrap(),
    );
    assert!(counted > 0 && found <= counted, "{v}");
    // The truth's masks are uncalibrated, so every detection is trusted: replayed at
    // threshold 0 the estimates publish exactly what the daemon did.
    let at_zero = &v["by_detection_threshold"][0];
    assert_eq!(at_zero["threshold"], 0.0, "{v}");
    assert_eq!(at_zero["found_rate"], v["found_rate"], "{v}");
    assert_eq!(
        at_zero["false_per_20_estimates"], v["false_per_20_estimates"],
        "{v}"
    );
}
