//! `physcelld`, the cell daemon. For now it loads and validates the cell, reports it, and
//! runs until SIGINT or SIGTERM, then exits cleanly.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;

/// The physcell cell daemon.
#[derive(Debug, Parser)]
#[command(name = "physcelld", version, about)]
struct Args {
    /// Cell description.
    #[arg(long, default_value = "sim/cell.toml")]
    config: PathBuf,
    /// Load and validate the cell, then exit (exit status 0 if valid).
    #[arg(long)]
    check: bool,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        // Signals first, so that a SIGTERM during start-up is a clean shutdown too.
        let shutdown = shutdown_signal()?;
        let cell = physcell::cell::Cell::load(&args.config)
            .with_context(|| format!("loading cell {}", args.config.display()))?;
        for w in &cell.urdf.warnings {
            tracing::warn!("{w}");
        }
        tracing::info!(cell = %cell.config.name, views = cell.views.len(), "cell loaded and validated");
        if args.check {
            return Ok(());
        }
        tracing::info!("ready");
        let signal = shutdown.await;
        tracing::info!("received {signal}, shutting down");
        Ok(())
    })
}

/// Registers SIGINT and SIGTERM handlers; the future resolves on the first and names it.
fn shutdown_signal() -> anyhow::Result<impl std::future::Future<Output = &'static str>> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    Ok(async move {
        tokio::select! {
            _ = term.recv() => "SIGTERM",
            _ = int.recv() => "SIGINT",
        }
    })
}
