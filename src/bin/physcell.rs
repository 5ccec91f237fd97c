//! The `physcell` command line.

use clap::Parser;

/// mimalloc keeps freed memory for reuse where glibc returns large blocks to the kernel:
/// training allocates and frees tensors of tens of MB every step, and with glibc a third of
/// a step went to page faults (BENCHMARKS.md, "Segmenter training").
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            // `RUST_LOG` as given (`debug`, `warn`, `physcell=debug`), INFO without it.
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"))
                // ONNX Runtime logs every allocation and graph pass at INFO.
                .add_directive("ort=warn".parse().expect("valid directive")),
        )
        .init();
    let cli = physcell_cli::Cli::parse();
    match physcell_cli::run(cli) {
        Ok(code) => std::process::ExitCode::from(code as u8),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}

#[path = "../cli/mod.rs"]
mod physcell_cli;
