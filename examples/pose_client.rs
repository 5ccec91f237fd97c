//! A minimal pose client: subscribes to a running daemon's pose service and prints every
//! estimate as it arrives (the latest one first: the service keeps it for late joiners).
//!
//! ```sh
//! cargo run --release --bin physcelld &                 # the daemon on sim/cell.toml
//! cargo run --release --example pose_client -- sim-cell
//! cargo run --release -- client estimate --view top    # in another terminal
//! ```

use std::time::Duration;

use physcell::ipc::services::pose_service;
use physcell::ipc::{ServiceNames, node};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let cell = std::env::args().nth(1).unwrap_or_else(|| "sim-cell".into());
    let names = ServiceNames::new(&cell)?;
    let node = node(&format!("pose-client-{}", std::process::id()))?;
    let service = pose_service(&node, &names, false)?;
    let subscriber = service
        .subscriber_builder()
        .create()
        .map_err(|e| format!("{}: {e:?}", names.poses()))?;
    println!("waiting for estimates on {}", names.poses());
    loop {
        while let Some(sample) = subscriber
            .receive()
            .map_err(|e| format!("{}: {e:?}", names.poses()))?
        {
            let estimate = sample.payload();
            println!(
                "estimate {} of frame {} ({:.2} s):",
                estimate.estimate_id, estimate.frame_id, estimate.seconds
            );
            for p in estimate.used() {
                let [x, y, z] = p.world.translation;
                let [qx, qy, qz, qw] = p.world.rotation_xyzw;
                println!(
                    "  object {} #{}: score {:.2}, world xyz [{x:.4}, {y:.4}, {z:.4}] m, \
                     quat xyzw [{qx:.4}, {qy:.4}, {qz:.4}, {qw:.4}]",
                    p.object_id, p.instance, p.score
                );
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}
