//! Success rates and the paper's Table 1 on synthetic partial views of the four test shapes.
//!
//! `cargo run --release --example table1 -- [cases] [budget_ms=N | candidates=N] [medoid|max-lcp]`
//!
//! `candidates=N` is the deterministic configuration of the tests: no wall-clock budget, stop
//! at N candidates (or 3000 bases).
//!
//! Prints, per shape: the rate at which the best-LCP candidate is within 10° / 2 cm, the rate
//! at which the full set holds a candidate within 5°, the rate at which the clustered
//! hypotheses hold one within 10° / 2 cm, mean Table 1 errors, and timings.

use std::time::{Duration, Instant};

use physcell::pose::cluster::{ClusterOptions, Representative, cluster_candidates};
use physcell::pose::model::ModelIndex;
use physcell::pose::report::hypothesis_report;
use physcell::pose::super4pcs::{PairTable, Super4pcsOptions, match_segment};

#[path = "../tests/pose/shapes.rs"]
mod common;
use common::{Shape, ViewSpec, model, view};

/// CPU time this thread has run (Linux `schedstat`), so that figures taken on a shared machine
/// count only our own work; `None` elsewhere.
fn thread_cpu_time() -> Option<Duration> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    Some(Duration::from_nanos(
        s.split_whitespace().next()?.parse().ok()?,
    ))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let cases: u64 = args.get(1).map_or(Ok(40), |s| s.parse())?;
    let limit = args
        .get(2)
        .cloned()
        .unwrap_or_else(|| "budget_ms=300".into());
    let mut opts = Super4pcsOptions::default();
    if let Some(ms) = limit.strip_prefix("budget_ms=") {
        opts.time_budget = Some(Duration::from_millis(ms.parse()?));
        opts.max_bases = Some(usize::MAX);
    } else if let Some(n) = limit.strip_prefix("candidates=") {
        opts.time_budget = None;
        opts.max_bases = Some(3000);
        opts.max_candidates = n.parse()?;
    } else {
        return Err(format!("unknown limit {limit}").into());
    }
    let representative = match args.get(3).map(String::as_str) {
        Some("medoid") => Representative::Medoid,
        _ => Representative::MaxLcp,
    };
    println!("options: {opts:?}, representative {representative:?}");
    for shape in Shape::ALL {
        let m = ModelIndex::new(&model(shape))?;
        let t0 = Instant::now();
        let table = PairTable::new(&m, opts.model_spacing())?;
        let table_time = t0.elapsed();
        let rot = |a: &_, b: &_| shape.rotation_error(a, b);
        let (mut best_ok, mut any5, mut clus_ok) = (0, 0, 0);
        let mut sums = [0.0f64; 12];
        let mut match_time = Duration::ZERO;
        let mut cpu_time = Duration::ZERO;
        let mut cluster_time = Duration::ZERO;
        let mut ncand = 0usize;
        let mut bases = 0usize;
        for case in 0..cases {
            let v = view(shape, 1000 + case, ViewSpec::default());
            let o = Super4pcsOptions {
                seed: case,
                ..opts.clone()
            };
            let t = Instant::now();
            let c0 = thread_cpu_time();
            let r = match_segment(&m, &table, &v.segment, &o)?;
            match_time += t.elapsed();
            ncand += r.candidates.len();
            bases += r.stats.bases_tried;
            if r.candidates.is_empty() {
                println!("  {} case {case}: no candidates", shape.name());
                continue;
            }
            let t = Instant::now();
            let copts = ClusterOptions {
                seed: case,
                representative,
                ..Default::default()
            };
            let c = cluster_candidates(&r.candidates, &copts, rot)?;
            cluster_time += t.elapsed();
            if let (Some(a), Some(b)) = (c0, thread_cpu_time()) {
                cpu_time += b - a;
            }
            let rep = hypothesis_report(&r.candidates, &c.hypotheses, &v.truth, rot)?;
            let deg = |x: f64| x.to_degrees();
            if deg(rep.all_max_lcp.rotation) < 10.0 && rep.all_max_lcp.translation < 0.02 {
                best_ok += 1;
            }
            if deg(rep.all_min_rotation.rotation) < 5.0 {
                any5 += 1;
            }
            let clustered_hit = c.hypotheses.iter().any(|h| {
                let e = physcell::pose::report::pose_error(&h.pose, &v.truth, rot);
                deg(e.rotation) < 10.0 && e.translation < 0.02
            });
            if clustered_hit {
                clus_ok += 1;
            }
            for (k, e) in [
                rep.all_max_lcp,
                rep.all_min_rotation,
                rep.all_min_translation,
                rep.clustered_max_lcp,
                rep.clustered_min_rotation,
                rep.clustered_min_translation,
            ]
            .iter()
            .enumerate()
            {
                sums[2 * k] += deg(e.rotation);
                sums[2 * k + 1] += e.translation * 100.0;
            }
        }
        let n = cases as f64;
        println!(
            "{:12} table {:5} samples {:8} pairs built in {:6.1} ms",
            shape.name(),
            table.sample_count(),
            table.pair_count(),
            table_time.as_secs_f64() * 1e3
        );
        println!(
            "  best-LCP within 10°/2 cm: {best_ok}/{cases} ({:.0} %); set has one within 5°: {any5}/{cases} ({:.0} %); clustered has one within 10°/2 cm: {clus_ok}/{cases} ({:.0} %)",
            100.0 * best_ok as f64 / n,
            100.0 * any5 as f64 / n,
            100.0 * clus_ok as f64 / n
        );
        println!(
            "  mean per object: matching {:.1} ms, clustering {:.1} ms (wall); matching + clustering {:.1} ms CPU; {:.0} candidates, {:.0} bases",
            match_time.as_secs_f64() * 1e3 / n,
            cluster_time.as_secs_f64() * 1e3 / n,
            cpu_time.as_secs_f64() * 1e3 / n,
            ncand as f64 / n,
            bases as f64 / n
        );
        let rows = [
            "[All] max LCP",
            "[All] min rotation error",
            "[All] min translation error",
            "[Clustered] max LCP",
            "[Clustered] min rotation error",
            "[Clustered] min translation error",
        ];
        for (k, row) in rows.iter().enumerate() {
            println!(
                "  {row:34} {:6.2}° {:5.2} cm",
                sums[2 * k] / n,
                sums[2 * k + 1] / n
            );
        }
    }
    Ok(())
}
