//! Evaluation scenes: the physical dependency test recovers hand-built stacks, every category
//! comes out with its structure and all objects resting, seeds repeat, and a bin scene packs
//! instances of one object inside its walls.

use crate::common::builtin_world as fixture;
use physcell::physics::CellPhysics;

use std::sync::OnceLock;
use std::time::Instant;

use nalgebra::{Isometry3, Point3, Vector3};
use physcell::cell::Cell;
use physcell::objects::ObjectId;
use physcell::physics::ObjectSet;
use physcell::physics::{PhysicsBody, PhysicsOptions, PhysicsWorld, Support, box_body};
use physcell::sim::arrangement::{
    ArrangeError, ArrangeOptions, Arrangement, SceneCategory, arrange,
};
use physcell::sim::dependency::{DependencyGraph, DependencyOptions};
use physcell::sim::drop::{DropSpec, Release, ReleaseError, release_objects};
use physcell::sim::packing::packable;

/// The bin variant of the built-in cell.
fn bin_cell() -> &'static Cell {
    static BIN: OnceLock<Cell> = OnceLock::new();
    BIN.get_or_init(|| Cell::load(&crate::common::repo().join("sim/bin-cell.toml")).unwrap())
}

fn spec(cell: &Cell) -> DropSpec {
    DropSpec {
        surface_pose: cell.config.surface_pose,
        extent: cell.config.surface.extent,
        drop_height: 0.15,
    }
}

fn scene(category: SceneCategory, seed: u64, options: &ArrangeOptions) -> Arrangement {
    let f = fixture();
    let cell = if category.in_bin() {
        bin_cell()
    } else {
        &f.cell
    };
    let mut physics = PhysicsWorld::new(&cell.supports(), cell.physics_options());
    arrange(
        category,
        &f.set,
        &mut physics,
        &spec(cell),
        options,
        &mut crate::common::rng(seed),
    )
    .unwrap_or_else(|e| panic!("seed {seed}: {e}"))
}

fn table_physics() -> PhysicsWorld {
    let table = Support::Table {
        pose: Isometry3::translation(0.5, 0.0, 0.0),
        extent: [0.6, 0.6],
        thickness: 0.04,
    };
    PhysicsWorld::new(&[table], PhysicsOptions::default())
}

fn measure(objects: &[(&PhysicsBody, Isometry3<f64>)]) -> DependencyGraph {
    DependencyGraph::measure(&mut table_physics(), objects, &DependencyOptions::default()).unwrap()
}

#[test]
fn hand_built_stacks_depend_bottom_up_and_separate_boxes_not_at_all() {
    let big = box_body(Vector3::new(0.14, 0.14, 0.05), 0.4, 0.6);
    let mid = box_body(Vector3::new(0.10, 0.08, 0.04), 0.3, 0.6);
    let small = box_body(Vector3::new(0.06, 0.06, 0.03), 0.1, 0.6);
    let at = |x, z| Isometry3::translation(x, 0.0, z);

    let two = measure(&[(&big, at(0.5, 0.025)), (&mid, at(0.5, 0.07))]);
    assert_eq!(two.layers(), vec![vec![0], vec![1]]);
    assert_eq!((two.depends_on(0), two.depends_on(1)), (&[][..], &[0][..]));

    // Listed top first: the order comes from the physics, not the input.
    let three = measure(&[
        (&small, at(0.5, 0.105)),
        (&big, at(0.5, 0.025)),
        (&mid, at(0.5, 0.07)),
    ]);
    assert_eq!(three.layers(), vec![vec![1], vec![2], vec![0]]);
    // Removing the bottom box drops the top one too.
    assert_eq!(three.depends_on(0), &[1, 2]);

    let apart = measure(&[(&big, at(0.35, 0.025)), (&mid, at(0.6, 0.02))]);
    assert_eq!(apart.layers(), vec![vec![0, 1]]);
    assert!(apart.has_no_dependencies());

    // On a 10 mm slab (a book): it drops only the slab's thickness, and still depends on it.
    let slab = box_body(Vector3::new(0.18, 0.11, 0.01), 0.12, 0.6);
    let thin = measure(&[(&mid, at(0.5, 0.03)), (&slab, at(0.5, 0.005))]);
    assert_eq!(thin.layers(), vec![vec![1], vec![0]]);

    // Side by side, touching: contact alone is no dependency.
    let touching = measure(&[(&big, at(0.5, 0.025)), (&mid, at(0.62, 0.02))]);
    assert!(touching.has_no_dependencies(), "{touching:?}");
}

#[test]
fn every_category_has_its_structure_with_all_objects_resting() {
    let f = fixture();
    let options = ArrangeOptions::default();
    for category in SceneCategory::TABLE_TOP {
        let start = Instant::now();
        let mut attempts = 0;
        let seeds = 4u64;
        for seed in 0..seeds {
            let a = scene(category, seed, &options);
            attempts += a.attempts;
            assert_eq!(a.category, category);
            assert_eq!(a.placements.len(), 3);
            assert!(a.placements.iter().all(|p| p.resting), "{a:?}");
            let shape: Vec<usize> = a.dependency_order.iter().map(Vec::len).collect();
            let expected: &[usize] = match category {
                SceneCategory::Independent => &[3],
                SceneCategory::TwoDependency => &[2, 1],
                _ => &[1, 1, 1],
            };
            assert_eq!(shape, expected, "{category} seed {seed}: {a:?}");
            // Distinct objects, centres inside the table's extent.
            let mut ids: Vec<ObjectId> = a.placements.iter().map(|p| p.object_id).collect();
            ids.sort();
            ids.dedup();
            assert_eq!(ids.len(), 3);
            let to_surface = f.cell.config.surface_pose.inverse();
            for p in &a.placements {
                let c = to_surface * Point3::from(p.pose.translation.vector);
                let [ex, ey] = f.cell.config.surface.extent;
                assert!(c.x.abs() <= ex / 2.0 && c.y.abs() <= ey / 2.0 && c.z > 0.0);
            }
        }
        let n = seeds as f64;
        println!(
            "{category}: {:.1} ms per scene, {:.2} attempts per scene ({} seeds)",
            start.elapsed().as_secs_f64() * 1e3 / n,
            attempts as f64 / n,
            seeds
        );
    }
}

#[test]
fn the_same_seed_gives_the_same_scene_and_another_seed_another() {
    let options = ArrangeOptions::default();
    for category in [SceneCategory::Independent, SceneCategory::ThreeDependency] {
        let a = scene(category, 11, &options);
        assert_eq!(a, scene(category, 11, &options));
        assert_ne!(a.placements, scene(category, 12, &options).placements);
    }
}

#[test]
fn a_bin_scene_packs_instances_of_one_object_inside_its_walls() {
    let f = fixture();
    let options = ArrangeOptions::default();
    let start = Instant::now();
    let seeds = 3u64;
    let mut attempts = 0;
    for seed in 0..seeds {
        let a = scene(SceneCategory::Bin, seed, &options);
        attempts += a.attempts;
        check_bin(&a, options.bin_instances);
    }
    let n = seeds as f64;
    println!(
        "bin: {:.1} ms per scene, {:.2} attempts per scene ({} seeds, {} instances)",
        start.elapsed().as_secs_f64() * 1e3 / n,
        attempts as f64 / n,
        seeds,
        options.bin_instances
    );
    // A chosen object, fewer instances.
    let tape = f.library.by_name("scotch_duct_tape").unwrap().id;
    let a = scene(
        SceneCategory::Bin,
        7,
        &ArrangeOptions::default()
            .with_bin_object(tape)
            .with_bin_instances(5),
    );
    check_bin(&a, 5);
    assert_eq!(a.placements[0].object_id, tape);
}

#[test]
fn a_densely_packed_bin_stands_10_to_20_boxes_and_cylinders_side_by_side_in_layers() {
    let f = fixture();
    let packable = packable(&f.set);
    let names: Vec<&str> = packable
        .iter()
        .map(|id| f.library.get(*id).unwrap().name.as_str())
        .collect();
    // Boxes and cans pack; the ball, the tape roll and the necked bottles do not.
    assert!(names.contains(&"kleenex_tissue_box") && names.contains(&"jane_eyre_dvd"));
    assert!(!names.contains(&"rawlings_baseball") && !names.contains(&"scotch_duct_tape"));
    let mut options = ArrangeOptions::default();
    options.pack.wall_height = bin_cell().config.surface.wall_height.unwrap();
    for seed in 0..3 {
        let a = scene(SceneCategory::DenselyPacked, seed, &options);
        let n = a.placements.len();
        assert!((10..=20).contains(&n), "seed {seed}: {n} instances");
        let kinds: std::collections::BTreeSet<ObjectId> =
            a.placements.iter().map(|p| p.object_id).collect();
        assert!((1..=3).contains(&kinds.len()) && kinds.iter().all(|k| packable.contains(k)));
        check_packed(&a);
        // Packed, not scattered: most instances touch a neighbour of their own layer.
        let touching = (0..n)
            .filter(|&i| {
                (0..n).any(|j| {
                    let (pi, pj) = (&a.placements[i], &a.placements[j]);
                    i != j
                        && physcell::physics::separation(
                            &f.set.bodies[&pi.object_id],
                            &pi.pose,
                            &f.set.bodies[&pj.object_id],
                            &pj.pose,
                        )
                        .is_some_and(|d| d < 0.008)
                })
            })
            .count();
        assert!(
            touching * 10 >= n * 9,
            "seed {seed}: {touching} of {n} touch"
        );
    }
    // The same seed, the same bin.
    let again = scene(SceneCategory::DenselyPacked, 1, &options);
    assert_eq!(again, scene(SceneCategory::DenselyPacked, 1, &options));
}

/// Every instance resting with every mesh vertex inside the walls (±3 mm of contact slop)
/// and above the floor, and listed once in the dependency order.
fn check_packed(a: &Arrangement) {
    let f = fixture();
    let to_bin = bin_cell().config.surface_pose.inverse();
    let [ex, ey] = bin_cell().config.surface.extent;
    for p in &a.placements {
        assert!(p.resting);
        for v in &f.set.meshes[&p.object_id].positions {
            let q = to_bin * p.pose * Point3::new(v[0] as f64, v[1] as f64, v[2] as f64);
            assert!(
                q.x.abs() <= ex / 2.0 + 0.003 && q.y.abs() <= ey / 2.0 + 0.003 && q.z > -0.003,
                "vertex at {q:?} outside the bin"
            );
        }
    }
    let mut order: Vec<usize> = a.dependency_order.concat();
    order.sort();
    assert_eq!(order, (0..a.placements.len()).collect::<Vec<_>>());
}

#[test]
fn the_bin_cell_views_look_into_the_bin() {
    assert!(matches!(bin_cell().support(), Support::Bin { .. }));
    let to_bin = bin_cell().config.surface_pose.inverse();
    let [ex, ey] = bin_cell().config.surface.extent;
    for view in &bin_cell().views {
        // The optical axis (camera z) meets the floor inside the walls.
        let origin = to_bin * Point3::from(view.camera_pose.translation.vector);
        let axis = to_bin * (view.camera_pose.rotation * Vector3::z());
        let hit = origin + axis * (-origin.z / axis.z);
        assert!(
            axis.z < 0.0 && hit.x.abs() < ex / 2.0 && hit.y.abs() < ey / 2.0,
            "view {} meets the floor at {hit:?}",
            view.name
        );
    }
}

fn check_bin(a: &Arrangement, instances: usize) {
    assert_eq!(a.placements.len(), instances);
    let id = a.placements[0].object_id;
    assert!(a.placements.iter().all(|p| p.object_id == id));
    check_packed(a);
}

#[test]
fn releases_take_repeats_and_positions_and_refuse_unknown_objects() {
    let f = fixture();
    let mut physics = PhysicsWorld::new(&f.cell.supports(), f.cell.physics_options());
    let spec = spec(&f.cell);
    let dove = f.library.by_name("dove_beauty_bar").unwrap().id;
    let xy = [[-0.15, -0.2], [0.0, 0.0], [0.15, 0.2]];
    let releases: Vec<Release> = xy.iter().map(|&p| Release::at(dove, p)).collect();
    let placed = release_objects(
        &f.set,
        &mut physics,
        &spec,
        &[],
        &releases,
        &mut crate::common::rng(1),
    )
    .unwrap();
    assert_eq!(placed.len(), 3);
    let to_surface = spec.surface_pose.inverse();
    for (k, p) in placed.iter().enumerate() {
        assert_eq!(p.object_id, dove);
        assert!(p.resting);
        let c = to_surface * Point3::from(p.pose.translation.vector);
        // A bar may tumble a few centimetres from where it lands; it ends nearest its aim.
        let off = |t: [f64; 2]| (c.x - t[0]).hypot(c.y - t[1]);
        let nearest = (0..xy.len()).min_by(|&a, &b| off(xy[a]).total_cmp(&off(xy[b])));
        assert_eq!(nearest, Some(k), "aimed at {:?}, rests at {c:?}", xy[k]);
    }
    let err = release_objects(
        &f.set,
        &mut physics,
        &spec,
        &placed,
        &[Release::anywhere(ObjectId(999))],
        &mut crate::common::rng(1),
    )
    .unwrap_err();
    assert_eq!(
        err,
        ReleaseError::UnknownObject {
            index: 3,
            id: ObjectId(999)
        }
    );
}

#[test]
fn categories_parse_and_bad_requests_are_named() {
    for c in SceneCategory::ALL {
        assert_eq!(c.as_str().parse::<SceneCategory>(), Ok(c));
    }
    let e = "stacked".parse::<SceneCategory>().unwrap_err();
    assert!(e.to_string().contains("\"stacked\""), "{e}");

    let f = fixture();
    let mut physics = PhysicsWorld::new(&f.cell.supports(), f.cell.physics_options());
    let mut run = |set: &ObjectSet, category, options: &ArrangeOptions| {
        arrange(
            category,
            set,
            &mut physics,
            &spec(&f.cell),
            options,
            &mut crate::common::rng(0),
        )
        .unwrap_err()
    };
    let two = ObjectSet {
        ids: f.set.ids[..2].to_vec(),
        meshes: Default::default(),
        bodies: f.set.ids[..2]
            .iter()
            .map(|id| (*id, f.set.bodies[id].clone()))
            .collect(),
        max_diameter: f.set.max_diameter,
    };
    let defaults = ArrangeOptions::default();
    assert_eq!(
        run(&two, SceneCategory::TwoDependency, &defaults),
        ArrangeError::TooFewObjects {
            category: SceneCategory::TwoDependency,
            needed: 3,
            available: 2
        }
    );
    assert_eq!(
        run(
            &f.set,
            SceneCategory::Bin,
            &defaults.clone().with_bin_object(ObjectId(999))
        ),
        ArrangeError::UnknownObject(ObjectId(999))
    );
    let e = run(
        &f.set,
        SceneCategory::Independent,
        &defaults.clone().with_max_attempts(0),
    );
    assert!(e.to_string().contains("max_attempts = 0"), "{e}");
    // An extent too small for three objects apart: every proposal fails.
    let mut tiny = spec(&f.cell);
    tiny.extent = [0.05, 0.05];
    let e = arrange(
        SceneCategory::Independent,
        &f.set,
        &mut physics,
        &tiny,
        &defaults.clone().with_max_attempts(3),
        &mut crate::common::rng(0),
    )
    .unwrap_err();
    assert_eq!(
        e,
        ArrangeError::Unsatisfied {
            category: SceneCategory::Independent,
            attempts: 3
        }
    );
    assert_eq!(
        e.to_string(),
        "independent: no proposal had the category's structure in 3 attempts"
    );
}
