//! `physcell bench ipc` and `physcell bench record`: shared-memory frame latency against a
//! Unix socket, and a long recording through a running daemon.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use physcell::assembly::open_backend;
use physcell::daemon::{Daemon, DaemonOptions};
use physcell::ipc::control::Command;
use physcell::ipc::frames::{FramePublisher, FrameSubscriber, unix_ns};
use physcell::ipc::{ControlClient, ServiceNames, node};

/// Frame sizes measured: a 64 KiB strip, VGA RGB-D (the cell's camera), and 4× that.
const SIZES: [(u32, u32); 3] = [(128, 102), (640, 480), (1280, 960)];

/// p50, p99 and max of `samples` (µs).
fn percentiles(mut samples: Vec<f64>) -> Value {
    samples.sort_by(f64::total_cmp);
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
    json!({"p50_us": at(0.5), "p99_us": at(0.99), "max_us": at(1.0)})
}

/// Publish → receive latency over iceoryx2: a publisher thread sends `n` frames 1 ms apart,
/// stamping each just before `send`; the subscriber busy-polls and notes the delay. Filling
/// the frame is not part of it (the camera renders into the sample before it is stamped).
fn iceoryx2_latency(width: u32, height: u32, n: usize) -> anyhow::Result<Vec<f64>> {
    let names = ServiceNames::new(&format!("bench-ipc-{}", std::process::id()))?;
    let service = names.rgbd(&format!("{width}x{height}"))?;
    let node = node(&format!("bench-ipc-{}", std::process::id()))?;
    let publisher = FramePublisher::new(&node, &service, width, height)?;
    let subscriber = FrameSubscriber::new(&node, &service)?;
    let done = Arc::new(AtomicBool::new(false));
    let sender_done = done.clone();
    let sender = std::thread::spawn(move || -> anyhow::Result<()> {
        for i in 0..n {
            std::thread::sleep(Duration::from_millis(1));
            publisher
                .publish_with(|planes| {
                    planes.header.frame_id = i as u64;
                    Ok::<_, ()>(())
                })?
                .ok();
        }
        sender_done.store(true, Ordering::Release);
        Ok(())
    });
    let mut latencies = Vec::with_capacity(n);
    while latencies.len() < n {
        if let Some(frame) = subscriber.receive()? {
            let now = unix_ns();
            latencies.push(now.saturating_sub(frame.header().publish_unix_ns) as f64 / 1e3);
        } else if done.load(Ordering::Acquire) && latencies.len() < n {
            // Every frame was sent; one overwritten in the queue is lost, not late.
            if subscriber.receive()?.is_none() {
                break;
            }
        }
    }
    sender
        .join()
        .map_err(|_| anyhow::anyhow!("sender panicked"))??;
    Ok(latencies)
}

/// The same frames through a Unix socket: a 16-byte header (timestamp, length) and the
/// payload, written whole and read whole into a preallocated buffer.
fn socket_latency(bytes: usize, n: usize) -> anyhow::Result<Vec<f64>> {
    let (mut tx, mut rx) = UnixStream::pair()?;
    let sender = std::thread::spawn(move || -> std::io::Result<()> {
        let payload = vec![7u8; bytes];
        for _ in 0..n {
            std::thread::sleep(Duration::from_millis(1));
            let mut header = [0u8; 16];
            header[..8].copy_from_slice(&unix_ns().to_le_bytes());
            header[8..].copy_from_slice(&(bytes as u64).to_le_bytes());
            tx.write_all(&header)?;
            tx.write_all(&payload)?;
        }
        Ok(())
    });
    let mut buffer = vec![0u8; bytes];
    let mut latencies = Vec::with_capacity(n);
    for _ in 0..n {
        let mut header = [0u8; 16];
        rx.read_exact(&mut header)?;
        rx.read_exact(&mut buffer)?;
        let sent = u64::from_le_bytes(header[..8].try_into().expect("8 bytes"));
        latencies.push(unix_ns().saturating_sub(sent) as f64 / 1e3);
    }
    sender
        .join()
        .map_err(|_| anyhow::anyhow!("sender panicked"))??;
    Ok(latencies)
}

pub fn ipc(samples: usize, json_out: bool) -> anyhow::Result<i32> {
    let mut rows = Vec::new();
    for (w, h) in SIZES {
        let bytes = physcell::ipc::layout::FrameHeaderV1::payload_bytes(w, h);
        let shm = iceoryx2_latency(w, h, samples)?;
        let received = shm.len();
        let socket = socket_latency(bytes, samples)?;
        rows.push(json!({
            "width": w, "height": h, "bytes": bytes, "received": received,
            "iceoryx2": percentiles(shm), "unix_socket": percentiles(socket),
        }));
    }
    if json_out {
        println!("{}", json!({"samples": samples, "sizes": rows}));
    } else {
        println!("publish → receive latency, {samples} frames each (µs: p50 / p99 / max)");
        for r in &rows {
            let f = |t: &str, k: &str| r[t][k].as_f64().unwrap_or(f64::NAN);
            println!(
                "  {:>9} B  iceoryx2 {:>7.1} / {:>7.1} / {:>8.1}   unix socket {:>8.1} / {:>8.1} / {:>8.1}",
                r["bytes"].as_u64().unwrap_or(0),
                f("iceoryx2", "p50_us"),
                f("iceoryx2", "p99_us"),
                f("iceoryx2", "max_us"),
                f("unix_socket", "p50_us"),
                f("unix_socket", "p99_us"),
                f("unix_socket", "max_us"),
            );
        }
    }
    Ok(0)
}

/// Runs a daemon on `cell` in this process, records for `seconds` as `request` asks (a
/// `record start` request) while estimating every `estimate_every` seconds, and reports what
/// the recording holds against what the camera published, its size per frame and the
/// recorder thread's CPU.
pub fn record(
    cell: &Path,
    seconds: f64,
    estimate_every: f64,
    request: &serde_json::Value,
    json_out: bool,
) -> anyhow::Result<i32> {
    let daemon = Daemon::start(&DaemonOptions::new(cell.to_path_buf()), open_backend)?
        .serve_in_background()?;
    let shared = daemon.shared.clone();
    let client = ControlClient::connect_within(&shared.names, Duration::from_secs(60))?;
    let timeout = Duration::from_secs(120);
    let frames_before = shared.health.frames.load(Ordering::Relaxed);
    let started = client.call(
        &Command::StartRecording {
            request: Some(request.to_string()),
        },
        timeout,
    )?;
    anyhow::ensure!(started.ok, "start recording: {}", started.body);
    let begin = Instant::now();
    let mut estimates = 0;
    let mut next_estimate = 0.0;
    while begin.elapsed().as_secs_f64() < seconds {
        if begin.elapsed().as_secs_f64() >= next_estimate {
            let view = shared.cell.views[estimates % shared.cell.views.len()]
                .name
                .clone();
            let r = client.call(&Command::Estimate { view: Some(view) }, timeout)?;
            anyhow::ensure!(r.ok, "estimate: {}", r.body);
            estimates += 1;
            next_estimate += estimate_every;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // The recorder thread's CPU, read while it runs (its entry goes when it ends).
    let recorder_cpu_s = super::bench_daemon::thread_cpu_seconds()
        .get("recorder")
        .copied()
        .unwrap_or(0.0);
    let summary = client.call(&Command::StopRecording, timeout)?;
    let frames_published = shared.health.frames.load(Ordering::Relaxed) - frames_before;
    anyhow::ensure!(summary.ok, "stop recording: {}", summary.body);
    daemon.stop()?;
    let s = &summary.body;
    let frames = s["stats"]["frames"].as_f64().unwrap_or(0.0).max(1.0);
    let recorded_s = s["seconds"].as_f64().unwrap_or(1.0);
    let report = json!({
        "profile": started.body["profile"], "images": started.body["images"],
        "bytes_per_frame": s["bytes"].as_f64().unwrap_or(0.0) / frames,
        "recorder_cpu_s": recorder_cpu_s, "recorder_cpu_share": recorder_cpu_s / recorded_s,
        "seconds": s["seconds"], "frames_recorded": s["stats"]["frames"],
        "frames_published": frames_published, "dropped_frames": s["dropped_frames"],
        "dropped_other": s["dropped_other"], "joint_states": s["stats"]["joint_states"],
        "estimates": s["stats"]["estimates"], "bytes": s["bytes"],
        "frame_rate_hz": s["stats"]["frames"].as_f64().unwrap_or(0.0) / s["seconds"].as_f64().unwrap_or(1.0),
        "path": s["path"],
    });
    if json_out {
        println!("{report}");
    } else {
        println!(
            "recorded {:.1} s ({} profile, {} images): {} frames ({:.1} Hz; {} published), {} dropped, {} joint-state samples, {} estimates, {:.0} MB ({:.0} kB a frame; recorder {:.0} % of a core) → {}",
            report["seconds"].as_f64().unwrap_or(0.0),
            report["profile"].as_str().unwrap_or("?"),
            report["images"].as_str().unwrap_or("?"),
            report["frames_recorded"],
            report["frame_rate_hz"].as_f64().unwrap_or(0.0),
            frames_published,
            report["dropped_frames"],
            report["joint_states"],
            report["estimates"],
            report["bytes"].as_f64().unwrap_or(0.0) / 1e6,
            report["bytes_per_frame"].as_f64().unwrap_or(0.0) / 1e3,
            100.0 * report["recorder_cpu_share"].as_f64().unwrap_or(0.0),
            report["path"].as_str().unwrap_or("?"),
        );
    }
    Ok(0)
}
