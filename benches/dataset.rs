//! Dataset generation, by stage: the sensor model on a 640×480 render, and one whole
//! `physics-lit` scene (drop, five viewpoints rendered and labeled) of the built-in cell.
//! The throughput target (labeled images per second, all cores, files written) is measured
//! by `physcell dataset generate --json` (see BENCHMARKS.md).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use physcell::cell::Cell;
use physcell::config::Domain;
use physcell::dataset::generate::{
    DatasetSource, GenerationJob, GenerationMode, GenerationOptions,
};
use physcell::objects::ObjectLibrary;
use physcell::physics::ConvexCache;
use physcell::physics::ObjectSet;
use physcell::sim::{CleanImages, apply_sensor_model};

fn repo() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bench(c: &mut Criterion) {
    let cell = Cell::load(&repo().join("sim/cell.toml")).unwrap();
    let camera = cell.config.camera;
    let n = (camera.width * camera.height) as usize;
    // A tilted plane 0.4–0.7 m away with an object in the middle: edges, slopes, two ids.
    let depth: Vec<f32> = (0..n)
        .map(|i| {
            let (x, y) = (i % camera.width as usize, i / camera.width as usize);
            let inside = (200..440).contains(&x) && (140..340).contains(&y);
            0.4 + 0.3 * y as f32 / camera.height as f32 - if inside { 0.05 } else { 0.0 }
        })
        .collect();
    let ids: Vec<u16> = depth.iter().map(|&z| if z < 0.5 { 1 } else { 0 }).collect();
    let rgb = vec![150u8; n * 3];
    let (mut raw, mut out) = (vec![0u16; n], vec![0u8; n * 3]);
    let real = Domain::load(&repo().join("sim/domains/real.toml")).unwrap();
    c.bench_function("sensor_model_640x480_real", |b| {
        b.iter(|| {
            apply_sensor_model(
                &real,
                &camera,
                CleanImages {
                    depth: black_box(&depth),
                    instance: &ids,
                    rgb: &rgb,
                    object_of_instance: &[],
                },
                7,
                &mut raw,
                &mut out,
            )
        });
    });

    let library = ObjectLibrary::load(&cell.config.objects_dir).unwrap();
    let set = ObjectSet::new(&library, &ConvexCache::default_location()).unwrap();
    let out_dir = std::env::temp_dir().join(format!("physcell-bench-{}", std::process::id()));
    let source = DatasetSource {
        cell: &cell,
        library: &library,
        set: &set,
        domain: &cell.training_domain,
    };
    let job = GenerationJob::prepare(
        &out_dir,
        source,
        GenerationOptions::new(GenerationMode::PhysicsLit, 0, 1),
    )
    .unwrap();
    let mut worker = job.worker();
    let mut scene = 0;
    let mut g = c.benchmark_group("dataset");
    g.sample_size(20);
    g.bench_function("physics_lit_scene_5_views", |b| {
        b.iter(|| {
            scene += 1;
            job.generate_scene(&mut worker, scene).unwrap()
        });
    });
    g.finish();
    std::fs::remove_dir_all(&out_dir).ok();
}

criterion_group!(benches, bench);
criterion_main!(benches);
