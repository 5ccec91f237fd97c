//! `physcell train`: the built-in segmenter trained on BOP datasets and exported to ONNX.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use physcell::train::data::load_training_set;
use physcell::train::network::NetworkSpec;
use physcell::train::{
    DEFAULT_DEPTH, DEFAULT_SCALES, TrainOptions, checkpoint_paths, export_onnx, train,
};

use super::progress::images_bar;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// BOP dataset root (repeat to train on several).
    #[arg(long = "dataset", required = true)]
    datasets: Vec<PathBuf>,
    /// Split folder of each dataset.
    #[arg(long, default_value = "train")]
    split: String,
    /// Passes over the training set.
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Seed of initialisation, order and augmentation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Network input `WxH` (multiples of 2^(scales − 1)); frames are reduced to it.
    #[arg(long, default_value = "128x96")]
    input: String,
    /// Channels at full resolution (doubled at each coarser scale, up to ×8).
    #[arg(long, default_value_t = 12)]
    width: usize,
    /// Resolutions of the U-Net, each half the previous (2 to 6): more see more context
    /// around each pixel.
    #[arg(long, default_value_t = DEFAULT_SCALES)]
    scales: usize,
    /// Convolutions per encoder and decoder block below full resolution (1 to 4).
    #[arg(long, default_value_t = DEFAULT_DEPTH)]
    depth: usize,
    /// Batch-normalise every convolution but the head in training; the exported model has
    /// the statistics folded into its convolutions.
    #[arg(long)]
    batch_norm: bool,
    /// Images per step.
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Adam's initial learning rate (cosine-decayed).
    #[arg(long, default_value_t = 2e-3)]
    learning_rate: f64,
    /// Start from this model's weights (one `physcell train` exported, of the same classes
    /// and network settings) instead of random ones: fine-tuning. Use a lower
    /// `--learning-rate` than from scratch.
    #[arg(long, value_name = "MODEL")]
    init: Option<PathBuf>,
    /// Continue from `<out>.checkpoint.*` when present.
    #[arg(long)]
    resume: bool,
    /// The ONNX model to write.
    #[arg(long)]
    out: PathBuf,
    /// Print a JSON summary.
    #[arg(long)]
    json: bool,
}

/// mimalloc's `mi_option_purge_delay` and `mi_option_allow_large_os_pages` (v2 header;
/// libmimalloc-sys names only some options).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;
const MI_OPTION_ALLOW_LARGE_OS_PAGES: libmimalloc_sys::mi_option_t =
    libmimalloc_sys::mi_option_large_os_pages;

/// Training frees and reallocates the same tens of MB of tensors every step: keep freed
/// memory instead of returning it to the kernel (measured 30 → 18 s for the same run on
/// the bench set; BENCHMARKS.md).
fn keep_freed_memory() {
    // SAFETY: plain option setters of the global allocator, valid at any time.
    unsafe {
        libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1);
        libmimalloc_sys::mi_option_set(MI_OPTION_ALLOW_LARGE_OS_PAGES, 1);
    }
}

pub fn run(args: TrainArgs) -> anyhow::Result<i32> {
    keep_freed_memory();
    let input = parse_size(&args.input, args.scales)?;
    NetworkSpec::check_depth(args.depth).map_err(|e| anyhow::anyhow!("--depth: {e}"))?;
    let options = TrainOptions {
        epochs: args.epochs,
        seed: args.seed,
        input,
        width: args.width,
        scales: args.scales,
        depth: args.depth,
        batch_norm: args.batch_norm,
        batch: args.batch,
        learning_rate: args.learning_rate,
        init: args.init,
        ..TrainOptions::default()
    };
    // Stored a quarter larger than the input, so random crops keep most of the view.
    let store = (input.0 * 5 / 4, input.1 * 5 / 4);
    let started = Instant::now();
    let bar = images_bar(0);
    let set = load_training_set(&args.datasets, &args.split, store.0, store.1, &bar)
        .context("training set")?;
    bar.finish_and_clear();
    tracing::info!(
        "{} images, {} classes, loaded in {:.1} s",
        set.samples.len(),
        set.classes.len(),
        started.elapsed().as_secs_f64()
    );
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} steps ({per_sec}, eta {eta}) {msg}",
        )
        .expect("valid progress template"),
    );
    // Ctrl-C ends the process; the last epoch's checkpoint stays for `--resume`.
    let never = std::sync::atomic::AtomicBool::new(false);
    let trained = train(&set, &options, &args.out, args.resume, &never, &bar)?;
    bar.finish_and_clear();
    let bytes = export_onnx(&trained, &set, &options)?;
    let tmp = args.out.with_extension("onnx.partial");
    std::fs::write(&tmp, &bytes).with_context(|| format!("{}", tmp.display()))?;
    std::fs::rename(&tmp, &args.out).with_context(|| format!("{}", args.out.display()))?;
    let seconds = started.elapsed().as_secs_f64();
    let final_loss = trained
        .provenance
        .epoch_losses
        .last()
        .copied()
        .unwrap_or(f64::NAN);
    if args.json {
        println!(
            "{}",
            json!({"images": set.samples.len(), "classes": set.classes.len(),
                   "epochs": args.epochs, "epochs_run": trained.epochs_run,
                   "parameters": trained.network.parameter_count(),
                   "final_loss": final_loss, "epoch_losses": trained.provenance.epoch_losses,
                   "seconds": seconds, "model_bytes": bytes.len()})
        );
    } else {
        println!(
            "{} images, {} classes, {} epochs ({} run now), final loss {final_loss:.4}, {:.0} s → {} \
             ({} parameters, {:.2} MB; checkpoint {})",
            set.samples.len(),
            set.classes.len(),
            args.epochs,
            trained.epochs_run,
            seconds,
            args.out.display(),
            trained.network.parameter_count(),
            bytes.len() as f64 / 1e6,
            checkpoint_paths(&args.out).0.display()
        );
    }
    Ok(0)
}

/// `WxH`, both positive multiples of what a network of `scales` needs.
fn parse_size(text: &str, scales: usize) -> anyhow::Result<(usize, usize)> {
    let multiple =
        NetworkSpec::input_multiple(scales).map_err(|e| anyhow::anyhow!("--scales: {e}"))?;
    let parsed = text
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)));
    match parsed {
        Some((w, h)) if w > 0 && h > 0 && w % multiple == 0 && h % multiple == 0 => Ok((w, h)),
        _ => bail!(
            "--input {text:?}: expected WxH, both positive multiples of {multiple} for \
             {scales} scales (e.g. 128x96)"
        ),
    }
}
