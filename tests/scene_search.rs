//! The scene search on a generated three-object dependency scene (real domain): among 25
//! hypotheses per object, all but one far off, MCTS finds and refines the right one for every
//! object; the result is the same for a seed whatever the number of threads; physics keeps
//! the objects out of the table; budgets and small trees stop the search; bad options are
//! refused; the score credits an object only for its own detection's pixels and does not
//! charge it for depth the sensor did not return; box detections get second hypotheses from
//! the points the other objects leave.

use std::sync::atomic::AtomicBool;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use physcell::camera::RgbdFrame;
use physcell::dataset::eval_scenes::{EvalOptions, EvaluationJob};
use physcell::dataset::generate::DatasetSource;
use physcell::dataset::reader::BopDataset;
use physcell::detect::DetectedInstance;
use physcell::detect::Detection;
use physcell::geometry::mesh_ops::MeshOps;
use physcell::geometry::uniform_rotation;
use physcell::objects::ObjectId;
use physcell::perception::pipeline::{Assets, EstimateOptions, prepare_image};
use physcell::pose::hypotheses::PoseModel;
use physcell::pose::plane::Plane;
use physcell::pose::segment::{SegmentOptions, extract_segment, frame_surface_plane};
use physcell::pose::shape_symmetry::{error_up_to, shape_symmetries};
use physcell::search::expand::{Placed, SearchContext, Workspace, expand};
use physcell::search::problem::{Observation, SearchObject, observed_pixels};
use physcell::search::score::{TreePixels, render_score};
use physcell::search::{SceneEstimate, SearchError, SearchMethod, SearchOptions, search_scene};
use physcell::sim::arrangement::{ArrangeOptions, SceneCategory};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One view of a generated three-object scene: the frame, each visible instance's truth and
/// visible mask, and the matching models.
struct View {
    frame: RgbdFrame,
    instances: Vec<(ObjectId, Isometry3<f64>, Vec<bool>)>,
    models: Vec<PoseModel>,
}

fn three_dependency_view() -> &'static View {
    static VIEW: std::sync::OnceLock<View> = std::sync::OnceLock::new();
    VIEW.get_or_init(|| {
        let f = crate::common::builtin_world();
        let dir = tempfile::tempdir().unwrap();
        let source = DatasetSource {
            cell: &f.cell,
            library: &f.library,
            set: &f.set,
            domain: &f.cell.camera_domain,
        };
        let options = EvalOptions {
            categories: vec![SceneCategory::ThreeDependency],
            per_category: 1,
            seed: 5,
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
        // The view that sees the most of the least visible object.
        let best = reader
            .image_ids()
            .max_by_key(|&im| {
                (0..3)
                    .map(|k| reader.load_masks(im, k).unwrap().visib.unwrap().count())
                    .min()
                    .unwrap()
            })
            .unwrap();
        let gts = &reader.annotations().gt[&best];
        let instances = gts
            .iter()
            .enumerate()
            .map(|(k, gt)| {
                let mask = reader.load_masks(best, k).unwrap().visib.unwrap();
                (ObjectId(gt.obj_id), gt.pose(), mask.pixels)
            })
            .collect::<Vec<_>>();
        let models = instances
            .iter()
            .map(|(id, _, _)| PoseModel::from_object(f.library.get(*id).unwrap(), None).unwrap())
            .collect();
        View {
            frame: reader.load_frame(best).unwrap(),
            instances,
            models,
        }
    })
}

/// The built-in library's matching models and bodies, with a fixed 120-base matcher.
fn library_assets() -> Assets {
    library_assets_with_bases(120)
}

/// The library's assets with a matcher of at most `bases` bases per segment.
fn library_assets_with_bases(bases: usize) -> Assets {
    let cache = physcell::physics::ConvexCache::on_disk(
        crate::common::repo().join("target/test-hull-cache"),
    );
    let matcher = physcell::pose::super4pcs::Super4pcsOptions::deterministic(bases, 0);
    Assets::new(&crate::common::builtin_world().library, &cache, &matcher).unwrap()
}

/// 25 hypotheses: the truth moved by 3° and 6 mm (ICP's and the settle's job), and 24 far off — turned by at
/// least 30° or shifted by 2–4 cm — shuffled, with random LCPs.
fn hypotheses(truth: &Isometry3<f64>, rng: &mut ChaCha8Rng) -> Vec<(Isometry3<f64>, f64)> {
    let near = Isometry3::from_parts(
        Translation3::new(0.004, -0.003, 0.003),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 3f64.to_radians()),
    ) * truth;
    let mut h = vec![(near, rng.random_range(0.3..0.9))];
    while h.len() < 25 {
        let turn = uniform_rotation(rng);
        let shift = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        )
        .normalize()
            * rng.random_range(0.02..0.04);
        let far = if turn.angle() > 30f64.to_radians() && h.len() % 2 == 0 {
            Isometry3::from_parts(truth.translation, turn * truth.rotation)
        } else {
            Isometry3::from_parts(
                Translation3::from(truth.translation.vector + shift),
                truth.rotation,
            )
        };
        h.push((far, rng.random_range(0.3..0.9)));
    }
    for i in (1..h.len()).rev() {
        h.swap(i, rng.random_range(0..=i));
    }
    h
}

/// The resting surface of the view (the table fills it).
fn table(view: &View) -> Plane {
    frame_surface_plane(&view.frame, &SegmentOptions::default()).expect("the table fills the view")
}

/// Instance `k` of the view as a search object seen through `detection`.
fn search_object<'a>(
    view: &'a View,
    k: usize,
    detection: &Detection,
    surface: &Plane,
    hypotheses: Vec<(Isometry3<f64>, f64)>,
) -> SearchObject<'a> {
    let f = crate::common::builtin_world();
    let id = &view.instances[k].0;
    let segment_options = SegmentOptions {
        surface: Some(*surface),
        ..SegmentOptions::default()
    };
    let segment = extract_segment(&view.frame, detection, &segment_options).unwrap();
    let (pixels, roi) = observed_pixels(&view.frame, detection, Some(surface), 0.005).unwrap();
    SearchObject {
        object_id: *id,
        mesh: &f.set.meshes[id],
        model: &view.models[k],
        body: &f.set.bodies[id],
        segment: segment.cloud.points,
        pixels,
        roi,
        hypotheses,
    }
}

/// Instance `k` of the view seen through its visible mask, `hypothesis` its only hypothesis.
fn masked_object<'a>(
    view: &'a View,
    k: usize,
    surface: &Plane,
    hypothesis: Isometry3<f64>,
) -> SearchObject<'a> {
    let detection = Detection::Mask(view.instances[k].2.clone());
    search_object(view, k, &detection, surface, vec![(hypothesis, 1.0)])
}

/// The search's ICP with no iterations: expansions keep their hypotheses' poses (up to the
/// settle).
fn icp_off() -> physcell::pose::icp::IcpOptions {
    physcell::pose::icp::IcpOptions {
        max_iterations: 0,
        ..SearchOptions::default().icp
    }
}

/// Instances 0 and 1 at their true poses, each seen through the other's visible mask.
fn swapped_mask_objects<'a>(view: &'a View, surface: &Plane) -> Vec<SearchObject<'a>> {
    [(0, 1), (1, 0)]
        .iter()
        .map(|&(k, mask_of)| {
            let swapped = Detection::Mask(view.instances[mask_of].2.clone());
            search_object(view, k, &swapped, surface, vec![(view.instances[k].1, 1.0)])
        })
        .collect()
}

/// The render score of `placed` as the search scores the tree `tree` (indices into
/// `objects`).
fn tree_score(
    observation: &Observation,
    objects: &[SearchObject<'_>],
    options: &SearchOptions,
    tree: &[usize],
    placed: &[Placed],
) -> f64 {
    let context = SearchContext {
        observation,
        objects,
        options,
    };
    let mut workspace = Workspace::new(&context);
    let pixels = TreePixels::new(&context, tree);
    render_score(&context, &mut workspace, &pixels, placed).unwrap()
}

/// The instance of the view whose lowest point is lowest in the world frame: the one resting
/// on the table (checked).
fn resting_instance(view: &View, world_from_camera: &Isometry3<f64>) -> usize {
    let f = crate::common::builtin_world();
    let height_of_lowest_point = |k: usize| {
        let (id, truth, _) = &view.instances[k];
        f.set.meshes[id]
            .positions
            .iter()
            .map(|p| (world_from_camera * truth * nalgebra::Point3::from(p.map(f64::from))).z)
            .fold(f64::MAX, f64::min)
    };
    let k = (0..view.instances.len())
        .min_by(|&a, &b| height_of_lowest_point(a).total_cmp(&height_of_lowest_point(b)))
        .unwrap();
    assert!(
        height_of_lowest_point(k).abs() < 0.003,
        "instance {k} rests on the table"
    );
    k
}

fn search(view: &View, options: &SearchOptions, method: SearchMethod) -> SceneEstimate {
    let surface = table(view);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let objects: Vec<SearchObject<'_>> = (0..view.instances.len())
        .map(|k| {
            let (_, truth, mask) = &view.instances[k];
            let detection = Detection::Mask(mask.clone());
            search_object(view, k, &detection, &surface, hypotheses(truth, &mut rng))
        })
        .collect();
    let observation = Observation::new(&view.frame, Some(&surface));
    search_scene(&observation, &objects, method, options).unwrap()
}

#[test]
fn mcts_finds_and_refines_the_right_hypothesis_of_every_object() {
    let view = three_dependency_view();
    let found = search(view, &SearchOptions::default(), SearchMethod::Mcts);
    assert_eq!(found.estimates.len(), 3);
    let f = crate::common::builtin_world();
    for e in &found.estimates {
        let (id, truth, _) = &view.instances[e.object];
        let shape = shape_symmetries(&f.library.get(*id).unwrap().mesh, 0.002);
        let (r, t) = error_up_to(&e.pose, truth, &shape);
        assert!(
            r < 5f64.to_radians() && t < 0.005,
            "object {id}: {:.1}° {:.1} mm, score {:.2}",
            r.to_degrees(),
            t * 1000.0,
            e.score
        );
        assert!(e.score > 0.5, "object {id}: score {}", e.score);
    }
    // The dependency graph put the three objects in one tree.
    assert_eq!(found.trees.len(), 1, "{:?}", found.trees);
    let tree = &found.trees[0];
    let searched = tree.expansions - tree.polish_expansions;
    assert!((250..250 + 2 * 3).contains(&searched), "{searched}");
    assert!(
        tree.anytime.windows(2).all(|w| w[0].1 <= w[1].1),
        "the anytime best never gets worse"
    );
}

#[test]
fn the_same_seed_gives_the_same_scene_on_one_thread_and_on_two() {
    let view = three_dependency_view();
    let options = SearchOptions {
        max_expansions: Some(60),
        seed: 4,
        ..SearchOptions::default()
    };
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| search(view, &options, SearchMethod::Mcts))
    };
    // Everything but the wall-clock time.
    let timeless = |mut s: SceneEstimate| {
        s.trees.iter_mut().for_each(|t| {
            t.seconds = 0.0;
            t.polish_seconds = 0.0;
        });
        s
    };
    let one = timeless(on(1));
    assert_eq!(one, timeless(on(2)));
    let other_seed = search(
        view,
        &SearchOptions {
            seed: 5,
            ..options.clone()
        },
        SearchMethod::Mcts,
    );
    assert_ne!(one.trees[0].anytime, other_seed.trees[0].anytime);
}

#[test]
fn settled_objects_do_not_go_through_the_table_and_the_ablation_skips_the_settle() {
    let view = three_dependency_view();
    let f = crate::common::builtin_world();
    let surface = frame_surface_plane(&view.frame, &SegmentOptions::default()).unwrap();
    let world_from_camera = physcell::search::problem::gravity_frame(&surface);
    let lowest = |found: &SceneEstimate| {
        found
            .estimates
            .iter()
            .map(|e| {
                let mesh = &f.set.meshes[&view.instances[e.object].0];
                mesh.positions
                    .iter()
                    .map(|p| {
                        let q = nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                        (world_from_camera * e.pose * q).z
                    })
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(f64::INFINITY, f64::min)
    };
    let options = SearchOptions {
        max_expansions: Some(40),
        ..SearchOptions::default()
    };
    let settled = search(view, &options, SearchMethod::Heuristic);
    // Convex hulls may sink a hair into the slab; nothing goes through it.
    assert!(
        lowest(&settled) > -0.004,
        "lowest point {}",
        lowest(&settled)
    );
    let free = search(
        view,
        &SearchOptions {
            physics: None,
            ..options
        },
        SearchMethod::Heuristic,
    );
    assert_eq!(free.estimates.len(), 3);
    assert!(free.trees[0].expansions - free.trees[0].polish_expansions <= 40 + 3);
}

#[test]
fn a_small_tree_is_searched_exhaustively_and_the_search_stops() {
    let view = three_dependency_view();
    let f = crate::common::builtin_world();
    let (id, truth, mask) = &view.instances[0];
    let surface = frame_surface_plane(&view.frame, &SegmentOptions::default()).unwrap();
    let detection = Detection::Mask(mask.clone());
    let segment = extract_segment(
        &view.frame,
        &detection,
        &SegmentOptions {
            surface: Some(surface),
            ..SegmentOptions::default()
        },
    )
    .unwrap();
    let (pixels, roi) = observed_pixels(&view.frame, &detection, Some(&surface), 0.005).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let object = SearchObject {
        object_id: *id,
        mesh: &f.set.meshes[id],
        model: &view.models[0],
        body: &f.set.bodies[id],
        segment: segment.cloud.points,
        pixels,
        roi,
        hypotheses: hypotheses(truth, &mut rng).into_iter().take(4).collect(),
    };
    let observation = Observation::new(&view.frame, Some(&surface));
    let found = search_scene(
        &observation,
        std::slice::from_ref(&object),
        SearchMethod::Mcts,
        &SearchOptions {
            max_expansions: Some(1000),
            ..SearchOptions::default()
        },
    )
    .unwrap();
    assert_eq!(
        found.trees[0].expansions - found.trees[0].polish_expansions,
        4,
        "each hypothesis once, then stop"
    );
    assert_eq!(found.trees[0].iterations, 4);
}

#[test]
fn options_out_of_range_are_refused() {
    let view = three_dependency_view();
    let observation = Observation::new(&view.frame, None);
    for bad in [
        SearchOptions {
            exploration: f64::NAN,
            ..SearchOptions::default()
        },
        SearchOptions {
            depth_tolerance: 0.0,
            ..SearchOptions::default()
        },
        SearchOptions {
            batch: 0,
            ..SearchOptions::default()
        },
        SearchOptions {
            max_expansions: None,
            time_budget: None,
            ..SearchOptions::default()
        },
    ] {
        let e = search_scene(&observation, &[], SearchMethod::Mcts, &bad).unwrap_err();
        assert!(matches!(e, SearchError::Options { .. }), "{e}");
    }
}

/// The score does not credit an object for pixels another detection observes: objects 0 and
/// 1 placed at their true poses, but each with the other's mask as its detection, explain
/// none of their detections' pixels. The paper's score (`owned_pixels: false`) credits them
/// for the pixels they cover all the same.
#[test]
fn an_object_is_not_credited_for_pixels_another_detection_observes() {
    let view = three_dependency_view();
    let surface = table(view);
    let objects = swapped_mask_objects(view, &surface);
    let observation = Observation::new(&view.frame, Some(&surface));
    let scores = |owned_pixels| {
        let options = SearchOptions {
            owned_pixels,
            polish: false,
            physics: None,
            icp: icp_off(),
            ..SearchOptions::default()
        };
        let found = search_scene(&observation, &objects, SearchMethod::Mcts, &options).unwrap();
        assert_eq!(found.trees.len(), 1, "both objects in one tree");
        found.estimates.iter().map(|e| e.score).collect::<Vec<_>>()
    };
    let (owned, paper) = (scores(true), scores(false));
    for (o, p) in owned.iter().zip(&paper) {
        assert!(*o < 0.1, "owned pixels: {owned:?}");
        assert!(*p > 0.3, "the paper's score: {paper:?}");
    }
}

/// The same with the other detection in another tree: its pixels are not free for an object
/// rendered over them either.
#[test]
fn detections_of_other_trees_own_their_pixels() {
    let view = three_dependency_view();
    let surface = table(view);
    let objects = swapped_mask_objects(view, &surface);
    let observation = Observation::new(&view.frame, Some(&surface));
    let placed = [Placed {
        object: 0,
        pose: view.instances[0].1,
    }];
    // Object 0 searched as a tree of its own; object 1's detection covers where it is.
    let score = |owned_pixels| {
        let options = SearchOptions {
            owned_pixels,
            ..SearchOptions::default()
        };
        tree_score(&observation, &objects, &options, &[0], &placed)
    };
    let (owned, paper) = (score(true), score(false));
    assert!(owned < 0.1, "owned pixels: {owned}");
    assert!(paper > 0.3, "the paper's score: {paper}");
}

/// Depth the sensor did not return is no evidence against a pose: with a third of an object's
/// visible pixels turned into holes (as grazing faces and depth edges are), the true scene
/// scores as it did on the whole depth image.
#[test]
fn the_true_scene_is_not_charged_for_missing_depth() {
    let view = three_dependency_view();
    let surface = table(view);
    let width = view.frame.intrinsics.width as usize;
    let mask = &view.instances[0].2;
    let rows: Vec<usize> = (0..mask.len())
        .filter(|&i| mask[i])
        .map(|i| i / width)
        .collect();
    let cut = rows[0] + (rows[rows.len() - 1] - rows[0]) / 3;
    let mut holed = view.frame.clone();
    for (i, _) in mask
        .iter()
        .enumerate()
        .filter(|(i, m)| **m && i / width < cut)
    {
        holed.depth[i] = 0;
    }
    let score = |frame: &RgbdFrame| {
        let objects: Vec<SearchObject<'_>> = (0..view.instances.len())
            .map(|k| {
                let (_, truth, mask) = &view.instances[k];
                let detection = Detection::Mask(mask.clone());
                let mut object = search_object(view, k, &detection, &surface, vec![(*truth, 1.0)]);
                (object.pixels, object.roi) =
                    observed_pixels(frame, &detection, Some(&surface), 0.005).unwrap();
                object
            })
            .collect();
        let placed: Vec<Placed> = (0..view.instances.len())
            .map(|object| Placed {
                object,
                pose: view.instances[object].1,
            })
            .collect();
        let observation = Observation::new(frame, Some(&surface));
        let options = SearchOptions::default();
        tree_score(&observation, &objects, &options, &[0, 1, 2], &placed)
    };
    let (whole, with_holes) = (score(&view.frame), score(&holed));
    assert!(whole > 0.8, "true scene on the whole depth: {whole}");
    assert!(
        (whole - with_holes).abs() < 0.02,
        "whole {whole}, with holes {with_holes}"
    );
}

/// The settle makes the scene physically consistent without moving an object off its data:
/// the stack's bottom object, hypothesised 4 mm above the table, is settled onto it; with the
/// table modelled 8 mm too low (as when an undetected slab lies under it) it keeps the pose
/// its points give instead of dropping.
#[test]
fn the_settle_is_kept_only_where_it_fits_the_points() {
    let view = three_dependency_view();
    let surface = table(view);
    let base = Observation::new(&view.frame, Some(&surface));
    let world_from_camera = base.world_from_camera;
    let k = resting_instance(view, &world_from_camera);
    let truth = view.instances[k].1;
    let raised = |dz: f64| {
        world_from_camera.inverse() * Translation3::new(0.0, 0.0, dz) * world_from_camera * truth
    };
    let objects = [masked_object(view, k, &surface, truth)];
    let options = SearchOptions {
        icp: icp_off(),
        ..SearchOptions::default()
    };
    let settle = |table_height: f64, hypothesis: Isometry3<f64>| {
        let mut observation = base.clone();
        observation.supports = vec![physcell::physics::Support::Table {
            pose: Isometry3::translation(0.0, 0.0, table_height),
            extent: [4.0, 4.0],
            thickness: 0.05,
        }];
        let context = SearchContext {
            observation: &observation,
            objects: &objects,
            options: &options,
        };
        let mut workspace = Workspace::new(&context);
        let pose = expand(&context, &mut workspace, &[], 0, &hypothesis).unwrap();
        (pose.translation.vector - truth.translation.vector).norm()
    };
    let onto_the_table = settle(0.0, raised(0.004));
    assert!(
        onto_the_table < 0.002,
        "settled {onto_the_table} m from the truth"
    );
    let kept = settle(-0.008, truth);
    assert!(
        kept < 0.0005,
        "dropped {kept} m onto a support that is not there"
    );
}

/// Box detections of the stacked view get second hypotheses from the points the other
/// objects' best hypotheses leave unexplained: the first ones are kept as they were, and at
/// least one box (one holds another object's points) gets more.
#[test]
fn box_detections_get_second_hypotheses_from_the_points_others_leave() {
    let view = three_dependency_view();
    // The CLI's and the daemon's bases: with 120, one of the three boxes gets no candidate
    // at all (measured), and the peel has nothing to add.
    let assets = library_assets_with_bases(200);
    let width = view.frame.intrinsics.width as usize;
    let detections: Vec<DetectedInstance> = view
        .instances
        .iter()
        .map(|(id, _, mask)| {
            let (xs, ys): (Vec<usize>, Vec<usize>) = (0..mask.len())
                .filter(|&i| mask[i])
                .map(|i| (i % width, i / width))
                .unzip();
            let (x0, y0) = (*xs.iter().min().unwrap(), *ys.iter().min().unwrap());
            let (x1, y1) = (*xs.iter().max().unwrap(), *ys.iter().max().unwrap());
            let bbox = [x0, y0, x1 - x0 + 1, y1 - y0 + 1].map(|v| v as u32);
            DetectedInstance {
                object_id: *id,
                score: 1.0,
                bbox,
                detection: Detection::Box(bbox),
            }
        })
        .collect();
    let hypotheses = |peel_boxes| {
        let options = EstimateOptions {
            peel_boxes,
            ..EstimateOptions::default()
        };
        let image = prepare_image(&view.frame, &detections, &assets, &options).unwrap();
        image
            .detection_of
            .iter()
            .zip(&image.objects)
            .map(|(&d, o)| (d, o.hypotheses.clone()))
            .collect::<Vec<_>>()
    };
    let (once, peeled) = (hypotheses(false), hypotheses(true));
    assert_eq!(once.len(), peeled.len());
    let mut more = 0;
    for ((d, first), (d2, with_second)) in once.iter().zip(&peeled) {
        assert_eq!(d, d2);
        assert_eq!(
            first[..],
            with_second[..first.len()],
            "detection {d}: first ones kept"
        );
        more += usize::from(with_second.len() > first.len());
    }
    assert!(
        more >= 1,
        "{:?}",
        peeled.iter().map(|(_, h)| h.len()).collect::<Vec<_>>()
    );
}

/// The resting instance's only hypothesis is the truth turned a quarter turn about a model
/// axis, the others' are their truths. For a turn that the search alone keeps (ICP and the
/// settle cannot undo it), the polish turns the object back.
#[test]
fn the_polish_turns_an_object_back_by_a_quarter_turn_no_hypothesis_had() {
    let view = three_dependency_view();
    let f = crate::common::builtin_world();
    let surface = table(view);
    let observation = Observation::new(&view.frame, Some(&surface));
    let k = resting_instance(view, &observation.world_from_camera);
    let (id, truth, _) = &view.instances[k];
    let shape = shape_symmetries(&f.library.get(*id).unwrap().mesh, 0.002);
    let centre = f.set.meshes[id].bounds().unwrap().center().coords;
    let error = |turned: Isometry3<f64>, polish: bool| {
        let objects: Vec<SearchObject<'_>> = (0..view.instances.len())
            .map(|j| {
                masked_object(
                    view,
                    j,
                    &surface,
                    if j == k { turned } else { view.instances[j].1 },
                )
            })
            .collect();
        let options = SearchOptions {
            polish,
            ..SearchOptions::default()
        };
        let found = search_scene(&observation, &objects, SearchMethod::Mcts, &options).unwrap();
        let e = found.estimates.iter().find(|e| e.object == k).unwrap();
        error_up_to(&e.pose, truth, &shape)
    };
    let mut kept_by_the_search = 0;
    for axis in [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()] {
        for quarter in [1.0, -1.0] {
            let turned = truth
                * Translation3::from(centre)
                * UnitQuaternion::from_axis_angle(&axis, quarter * std::f64::consts::FRAC_PI_2)
                * Translation3::from(-centre);
            let (unpolished, _) = error(turned, false);
            let (r, t) = error(turned, true);
            if unpolished < 30f64.to_radians() {
                continue;
            }
            kept_by_the_search += 1;
            assert!(
                r < 3f64.to_radians() && t < 0.004,
                "polished: {:.1}° {:.1} mm",
                r.to_degrees(),
                t * 1000.0
            );
        }
    }
    assert!(kept_by_the_search > 0, "the search alone undid every turn");
}

/// The polish scores its trials on several workspaces at once and judges them in the
/// one-at-a-time order: with one workspace and with three it keeps the same moves on a scene
/// whose resting instance is turned a quarter turn and shifted 6 mm, and they raise its score.
#[test]
fn the_polish_on_three_workspaces_keeps_what_it_keeps_on_one() {
    use physcell::search::polish::polish_scene;
    let view = three_dependency_view();
    let f = crate::common::builtin_world();
    let surface = table(view);
    let observation = Observation::new(&view.frame, Some(&surface));
    let k = resting_instance(view, &observation.world_from_camera);
    let truth = view.instances[k].1;
    let centre = f.set.meshes[&view.instances[k].0]
        .bounds()
        .unwrap()
        .center()
        .coords;
    let disturbed = truth
        * Translation3::from(centre)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2)
        * Translation3::from(-centre)
        * Translation3::new(0.006, 0.0, 0.0);
    let objects: Vec<SearchObject<'_>> = (0..view.instances.len())
        .map(|j| masked_object(view, j, &surface, view.instances[j].1))
        .collect();
    let options = SearchOptions::default();
    let context = SearchContext {
        observation: &observation,
        objects: &objects,
        options: &options,
    };
    let order: Vec<usize> = (0..objects.len()).collect();
    let pixels = TreePixels::new(&context, &order);
    let placed: Vec<Placed> = order
        .iter()
        .map(|&j| Placed {
            object: j,
            pose: if j == k {
                disturbed
            } else {
                view.instances[j].1
            },
        })
        .collect();
    let polish_on = |workspaces: usize| {
        let mut w: Vec<Workspace> = (0..workspaces).map(|_| Workspace::new(&context)).collect();
        let reward = render_score(&context, &mut w[0], &pixels, &placed).unwrap();
        let polished = polish_scene(&context, &mut w, &pixels, &placed, reward, None).unwrap();
        (polished, reward)
    };
    let (one, start) = polish_on(1);
    let (three, _) = polish_on(3);
    assert_eq!(one, three);
    assert!(one.moves > 0 && one.reward > start, "{one:?} from {start}");
}

/// Without ICP and the settle, nothing but the polish moves an object: one shifted 1.3 cm
/// along the table and turned 5° about gravity is slid and turned back by its pattern search.
#[test]
fn the_polish_slides_an_object_back_along_the_surface() {
    let view = three_dependency_view();
    let surface = table(view);
    let observation = Observation::new(&view.frame, Some(&surface));
    let world_from_camera = observation.world_from_camera;
    let k = resting_instance(view, &world_from_camera);
    let truth = view.instances[k].1;
    let moved = world_from_camera.inverse()
        * Isometry3::from_parts(
            Translation3::new(0.011, -0.007, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 5f64.to_radians()),
        )
        * world_from_camera
        * truth;
    let objects = [masked_object(view, k, &surface, moved)];
    let error = |polish: bool| {
        let options = SearchOptions {
            polish,
            physics: None,
            icp: icp_off(),
            ..SearchOptions::default()
        };
        let found = search_scene(&observation, &objects, SearchMethod::Mcts, &options).unwrap();
        let pose = found.estimates[0].pose;
        (
            pose.rotation.angle_to(&truth.rotation),
            (pose.translation.vector - truth.translation.vector).norm(),
        )
    };
    let (_, unpolished) = error(false);
    assert!(unpolished > 0.01, "{unpolished} m");
    let (r, t) = error(true);
    assert!(
        r < 1.5f64.to_radians() && t < 0.002,
        "polished: {:.2}° {:.2} mm",
        r.to_degrees(),
        t * 1000.0
    );
}

/// One detection per instance of `view`: its visible mask, score 1.
fn mask_detections(view: &View) -> Vec<DetectedInstance> {
    view.instances
        .iter()
        .map(|(id, _, mask)| DetectedInstance {
            object_id: *id,
            score: 1.0,
            bbox: [0, 0, 1, 1],
            detection: Detection::Mask(mask.clone()),
        })
        .collect()
}

/// Every detection ends as an estimate or a reason: a mask of ten pixels and a mask of the
/// wrong size have no segment, and the real objects are estimated.
#[test]
fn every_detection_ends_as_an_estimate_or_a_reason() {
    use physcell::perception::pipeline::{DropReason, Method, estimate_image};
    let view = three_dependency_view();
    let assets = library_assets();
    let n = view.frame.depth.len();
    let mut detections = mask_detections(view);
    // Ten pixels: too few points for a segment.
    let mut tiny = vec![false; n];
    for p in tiny.iter_mut().skip(n / 2).take(10) {
        *p = true;
    }
    let id = view.instances[0].0;
    let extra = |detection| DetectedInstance {
        object_id: id,
        score: 0.5,
        bbox: [0, 0, 1, 1],
        detection,
    };
    detections.push(extra(Detection::Mask(tiny)));
    detections.push(extra(Detection::Mask(vec![true; 7])));
    for method in [Method::Single, Method::Mcts] {
        let mut options = EstimateOptions {
            method,
            ..EstimateOptions::default()
        };
        options.search.max_expansions = Some(30);
        options.search.polish = false;
        let estimate = estimate_image(&view.frame, &detections, &assets, &options).unwrap();
        let mut accounted: Vec<usize> = estimate
            .estimates
            .iter()
            .map(|e| e.detection)
            .chain(estimate.dropped.iter().map(|d| d.detection))
            .collect();
        accounted.sort_unstable();
        assert_eq!(
            accounted,
            (0..detections.len()).collect::<Vec<_>>(),
            "{method:?}"
        );
        let reason = |i: usize| {
            estimate
                .dropped
                .iter()
                .find(|d| d.detection == i)
                .map(|d| d.reason)
        };
        assert_eq!(reason(3), Some(DropReason::NoSegment), "{method:?}");
        assert_eq!(reason(4), Some(DropReason::NoSegment), "{method:?}");
        assert_eq!(
            estimate.estimates.len(),
            3,
            "{method:?}: {:?}",
            estimate.dropped
        );
        assert!(estimate.surface.plane.is_some(), "the table is found");
    }
}

/// The anytime mode returns what it has when its budget ends: with a millisecond, the matching
/// is cut and says so, every detection still ends as an estimate or a reason (a detection
/// left without candidates says the time ran out), and the deterministic mode cuts nothing.
#[test]
fn an_anytime_estimate_reports_what_its_budget_cut() {
    use physcell::perception::pipeline::{BudgetCuts, DropReason, estimate_image};
    let view = three_dependency_view();
    let assets = library_assets();
    let detections = mask_detections(view);
    let mut options = EstimateOptions {
        budget: Some(std::time::Duration::from_millis(1)),
        ..EstimateOptions::default()
    };
    options.search.max_expansions = Some(30);
    let hurried = estimate_image(&view.frame, &detections, &assets, &options).unwrap();
    assert!(
        hurried.budget_cuts.matching >= 1,
        "{:?}",
        hurried.budget_cuts
    );
    assert_eq!(
        hurried.estimates.len() + hurried.dropped.len(),
        detections.len()
    );
    for d in &hurried.dropped {
        assert_eq!(d.reason, DropReason::NoCandidate);
        assert!(d.detail.contains("time budget"), "{}", d.detail);
    }
    options.budget = None;
    let steady = estimate_image(&view.frame, &detections, &assets, &options).unwrap();
    assert_eq!(steady.budget_cuts, BudgetCuts::default());
    assert_eq!(steady.estimates.len(), detections.len());
}
