//! The scene search on a generated three-object dependency scene of the built-in cell (real
//! domain, first view, ground-truth boxes as detections, ~25 hypotheses per object): one
//! expansion (points explained + ICP + settle), one render score, and a whole 250-expansion
//! MCTS. Run with `RAYON_NUM_THREADS=1` and `=2` for the parallel speed-up.

use std::hint::black_box;
use std::sync::atomic::AtomicBool;

use criterion::{Criterion, criterion_group, criterion_main};
use physcell::cell::Cell;
use physcell::dataset::eval_scenes::{EvalOptions, EvaluationJob};
use physcell::dataset::generate::DatasetSource;
use physcell::dataset::reader::BopDataset;
use physcell::detect::oracle::{OracleKind, oracle_detections};
use physcell::objects::ObjectLibrary;
use physcell::perception::pipeline::{Assets, EstimateOptions, prepare_image};
use physcell::physics::ConvexCache;
use physcell::physics::ObjectSet;
use physcell::pose::super4pcs::Super4pcsOptions;
use physcell::search::expand::{Placed, SearchContext, Workspace, expand};
use physcell::search::score::{TreePixels, render_score};
use physcell::search::{SearchMethod, search_scene};
use physcell::sim::arrangement::{ArrangeOptions, SceneCategory};

fn repo() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bench(c: &mut Criterion) {
    let cell = Cell::load(&repo().join("sim/cell.toml")).unwrap();
    let library = ObjectLibrary::load(&cell.config.objects_dir).unwrap();
    let cache = ConvexCache::default_location();
    let set = ObjectSet::new(&library, &cache).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let source = DatasetSource {
        cell: &cell,
        library: &library,
        set: &set,
        domain: &cell.camera_domain,
    };
    let options = EvalOptions {
        categories: vec![SceneCategory::ThreeDependency],
        per_category: 1,
        seed: 3,
        arrange: ArrangeOptions::default(),
        drop_height: 0.15,
        world_pose: true,
    };
    EvaluationJob::prepare(dir.path(), source, options)
        .unwrap()
        .run(&|_| {}, &AtomicBool::new(false))
        .unwrap();
    let data = BopDataset::open(dir.path()).unwrap();
    let reader = data.open_scene("test", 0).unwrap();
    let matcher = Super4pcsOptions {
        time_budget: None,
        max_bases: Some(200),
        ..Super4pcsOptions::default()
    };
    let assets = Assets::new(&library, &cache, &matcher).unwrap();
    let estimate = EstimateOptions::default();
    // The first view in which all three objects are detected and have hypotheses.
    let frames: Vec<_> = reader
        .image_ids()
        .map(|im| {
            let frame = reader.load_frame(im).unwrap();
            let detections =
                oracle_detections(&reader.ground_truth(im).unwrap(), OracleKind::Box, 200);
            (frame, detections)
        })
        .collect();
    let image = frames
        .iter()
        .map(|(frame, detections)| prepare_image(frame, detections, &assets, &estimate).unwrap())
        .find(|image| image.objects.len() == 3)
        .expect("a view with three objects with hypotheses");
    let context = SearchContext {
        observation: &image.observation,
        objects: &image.objects,
        options: &estimate.search,
    };
    let mut workspace = Workspace::new(&context);
    let mut placed = Vec::new();
    for object in 0..2 {
        let h = image.objects[object].hypotheses[0].0;
        let pose = expand(&context, &mut workspace, &placed, object, &h).unwrap();
        placed.push(Placed { object, pose });
    }
    let third = image.objects[2].hypotheses[0].0;
    c.bench_function("expansion_third_object_on_two_placed", |b| {
        b.iter(|| expand(&context, &mut workspace, black_box(&placed), 2, &third).unwrap());
    });
    let pose = expand(&context, &mut workspace, &placed, 2, &third).unwrap();
    placed.push(Placed { object: 2, pose });
    let pixels = TreePixels::new(&context, &[0, 1, 2]);
    c.bench_function("render_score_three_objects", |b| {
        b.iter(|| render_score(&context, &mut workspace, &pixels, black_box(&placed)).unwrap());
    });
    let mut group = c.benchmark_group("search");
    group.sample_size(10);
    group.bench_function("mcts_3_objects_250_expansions", |b| {
        b.iter(|| {
            search_scene(
                &image.observation,
                &image.objects,
                SearchMethod::Mcts,
                &estimate.search,
            )
            .unwrap()
        });
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
