//! The hot loops allocate nothing once warmed up: the control loop, trimmed ICP and LCP,
//! rendering, and the scene search's expansion and score.
//!
//! One binary without libtest (`harness = false` in Cargo.toml): the counting allocator sees
//! every thread, so the checks run one after another on the main thread, and no test runner
//! starts threads (which allocates) while one of them counts. `cargo test` passes its filter
//! and libtest's flags to every test binary; the filter selects checks by name as libtest does
//! (a substring, or the whole name with `--exact`), `--skip` leaves some out, `--list` lists.

#[path = "../common/mod.rs"]
mod common;
mod counting;
#[path = "../render/common.rs"]
mod render_scene;
#[path = "../pose/shapes.rs"]
mod shapes;

mod control_loop;
mod icp_and_lcp;
mod rendering;
mod search;

#[global_allocator]
static GLOBAL: counting::Counting = counting::Counting;

/// Every check, by name.
const CHECKS: [(&str, fn()); 4] = [
    (
        "control_loop_does_not_allocate_after_start",
        control_loop::control_loop_does_not_allocate_after_start,
    ),
    (
        "icp_and_lcp_do_not_allocate_after_warm_up",
        icp_and_lcp::icp_and_lcp_do_not_allocate_after_warm_up,
    ),
    (
        "rendering_does_not_allocate_after_warm_up",
        rendering::rendering_does_not_allocate_after_warm_up,
    ),
    (
        "expansion_and_render_score_do_not_allocate_after_warm_up",
        search::expansion_and_render_score_do_not_allocate_after_warm_up,
    ),
];

/// libtest's flags that take a value as the next argument.
const FLAGS_WITH_VALUE: [&str; 6] = [
    "--skip",
    "--test-threads",
    "--color",
    "--format",
    "--logfile",
    "-Z",
];

fn main() {
    let mut filters = Vec::new();
    let mut skips = Vec::new();
    let (mut exact, mut list) = (false, false);
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--exact" => exact = true,
            "--list" => list = true,
            "--skip" => skips.extend(args.next()),
            flag if FLAGS_WITH_VALUE.contains(&flag) => {
                args.next();
            }
            flag if flag.starts_with('-') => {}
            _ => filters.push(arg),
        }
    }
    let matches = |name: &str, pattern: &String| {
        if exact {
            name == pattern
        } else {
            name.contains(pattern.as_str())
        }
    };
    let selected: Vec<_> = CHECKS
        .iter()
        .filter(|(name, _)| filters.is_empty() || filters.iter().any(|f| matches(name, f)))
        .filter(|(name, _)| !skips.iter().any(|s| matches(name, s)))
        .collect();
    if list {
        for (name, _) in &selected {
            println!("{name}: test");
        }
        return;
    }
    println!("\nrunning {} tests", selected.len());
    let started = std::time::Instant::now();
    for (name, check) in &selected {
        print!("test {name} ... ");
        std::io::Write::flush(&mut std::io::stdout()).ok();
        check();
        println!("ok");
    }
    println!(
        "\ntest result: ok. {} passed; 0 failed; {} filtered out; finished in {:.2}s\n",
        selected.len(),
        CHECKS.len() - selected.len(),
        started.elapsed().as_secs_f64()
    );
}
