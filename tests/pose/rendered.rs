//! Alg. 2 on rendered views of the built-in objects: physically dropped clutter seen by the
//! simulated camera with the `real` sensor model, segments from the ground-truth visible
//! masks (so contamination comes from depth-edge noise, not detector errors), hypotheses
//! with each object's own symmetries, and the single-object baseline.

use crate::common::builtin_world as fixture;
use physcell::physics::CellPhysics;

use std::collections::BTreeMap;

use physcell::camera::RgbdFrame;
use physcell::dataset::labels::Listed;
use physcell::dataset::render_scene::{ImageRenderer, ImageSpec};
use physcell::detect::Detection;
use physcell::objects::ObjectId;
use physcell::physics::PhysicsWorld;
use physcell::pose::cluster::ClusterOptions;
use physcell::pose::hypotheses::{PoseModel, object_hypotheses, single_object_pose};
use physcell::pose::icp::{IcpOptions, IcpWorkspace};
use physcell::pose::segment::{SegmentOptions, extract_segment};
use physcell::pose::shape_symmetry::{error_up_to, shape_symmetries};
use physcell::pose::super4pcs::Super4pcsOptions;
use physcell::pose::surface::surface_plane;
use physcell::sim::drop::{DropSpec, random_drop, sim_scene};
use physcell::sim::scene::WorldLighting;

/// A seen instance: its segment's frame and mask, object and true pose.
struct Case {
    frame: RgbdFrame,
    mask: Vec<bool>,
    object: ObjectId,
    truth: nalgebra::Isometry3<f64>,
}

/// Well-visible instances (≥ 60 % visible, ≥ 1500 pixels) in the top and front views of
/// `scenes` drops of three objects.
fn cases(scenes: u64) -> Vec<Case> {
    let f = fixture();
    let supports = f.cell.supports();
    let mut physics = PhysicsWorld::new(&supports, f.cell.physics_options());
    let spec = DropSpec {
        surface_pose: f.cell.config.surface_pose,
        extent: f.cell.config.surface.extent,
        drop_height: 0.15,
    };
    let mut renderer = ImageRenderer::new();
    let mut out = Vec::new();
    for seed in 0..scenes {
        let placements = random_drop(
            &f.set,
            &mut physics,
            &spec,
            3,
            &mut crate::common::rng(seed),
        )
        .unwrap();
        let lighting = WorldLighting::constant(&spec.surface_pose);
        let world = sim_scene(&f.set, &placements, &supports, lighting.clone());
        for view in f.cell.views.iter().take(2) {
            let image = renderer
                .render(
                    &world,
                    &view.camera_pose,
                    &ImageSpec {
                        camera: &f.cell.config.camera,
                        domain: &f.cell.camera_domain,
                        lighting: &lighting,
                        albedo_gains: &[],
                        sensor_seed: seed,
                        listed: Listed::Seen,
                    },
                )
                .unwrap();
            let frame = image.to_frame(&f.cell.config.camera, 0);
            for label in &image.labels.instances {
                if label.info.visib_fract >= 0.6 && label.info.px_count_visib >= 1500 {
                    out.push(Case {
                        frame: frame.clone(),
                        mask: label.mask_visib.iter().map(|&m| m > 0).collect(),
                        object: ObjectId(label.obj_id),
                        truth: label.pose,
                    });
                }
            }
        }
    }
    out
}

#[test]
fn clustered_hypotheses_hold_the_true_pose_of_rendered_library_objects() {
    let f = fixture();
    let cases = cases(2);
    assert!(cases.len() >= 8, "{} cases", cases.len());
    let mut models: BTreeMap<ObjectId, PoseModel> = BTreeMap::new();
    let mut shapes = BTreeMap::new();
    let (mut clustered_ok, mut single_ok) = (0, 0);
    let mut ws = IcpWorkspace::new();
    for (i, case) in cases.iter().enumerate() {
        let object = f.library.get(case.object).unwrap();
        let model = models.entry(case.object).or_insert_with(|| {
            let matcher = Super4pcsOptions {
                time_budget: None,
                max_bases: Some(400),
                max_candidates: 2000,
                seed: i as u64,
                ..Super4pcsOptions::for_object_diameter(object.diameter)
            };
            PoseModel::from_object(object, Some(matcher)).unwrap()
        });
        // Even cases use the calibrated surface, odd ones fit it in the frame.
        let options = SegmentOptions {
            surface: (i % 2 == 0)
                .then(|| surface_plane(&case.frame.camera_pose, &f.cell.config.surface_pose)),
            ..SegmentOptions::default()
        };
        let segment =
            extract_segment(&case.frame, &Detection::Mask(case.mask.clone()), &options).unwrap();
        let h = object_hypotheses(model, &segment.cloud, &ClusterOptions::default()).unwrap();
        let shape = shapes
            .entry(case.object)
            .or_insert_with(|| shape_symmetries(&object.mesh, 0.002));
        // Depth alone cannot tell apart poses related by the shape's symmetries (a box seen
        // from above, turned half a turn): they count as the same pose here.
        let within = |pose: &nalgebra::Isometry3<f64>| {
            let (r, t) = error_up_to(pose, &case.truth, shape);
            r < 10f64.to_radians() && t < 0.02
        };
        if h.hypotheses.iter().any(|h| within(&h.pose)) {
            clustered_ok += 1;
        }
        let single =
            single_object_pose(model, &segment.cloud, &IcpOptions::default(), &mut ws).unwrap();
        if single.is_some_and(|s| within(&s.pose)) {
            single_ok += 1;
        }
    }
    let n = cases.len();
    eprintln!("rendered views: clustered {clustered_ok}/{n}, single baseline {single_ok}/{n}");
    // Floors at what is measured (11/12 and 10/12; the views are seeded).
    assert!(clustered_ok * 12 >= n * 11, "clustered {clustered_ok}/{n}");
    assert!(single_ok * 12 >= n * 10, "single {single_ok}/{n}");
}

#[test]
fn bad_detections_are_clear_errors() {
    let f = fixture();
    let k = &f.cell.config.camera;
    let n = (k.width * k.height) as usize;
    let frame = RgbdFrame {
        frame_id: 0,
        timestamp_ns: 0,
        intrinsics: *k,
        camera_pose: nalgebra::Isometry3::identity(),
        rgb: vec![0; n * 3],
        depth: vec![0; n],
    };
    let e = extract_segment(
        &frame,
        &Detection::Mask(vec![true; 10]),
        &SegmentOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("mask has 10 pixels"), "{e}");
    let e = extract_segment(
        &frame,
        &Detection::Box([600, 0, 100, 10]),
        &SegmentOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("outside the 640×480 frame"), "{e}");
    let e = extract_segment(
        &frame,
        &Detection::Box([0, 0, 10, 10]),
        &SegmentOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("back-projection"), "{e}");
}

/// Meshes from other projects (LINEMOD scans, APC models), each held alone 0.5 m in front of
/// the top view's camera at random orientations over the table, rendered with the `real`
/// sensor model: the clustered hypotheses hold the true pose.
#[test]
fn linemod_and_apc_meshes_are_recovered_from_rendered_views() {
    use nalgebra::{Isometry3, Translation3};
    use physcell::geometry::mesh_io::load_mesh;
    use physcell::geometry::mesh_ops::MeshOps;
    use physcell::objects::{ObjectModel, Symmetries};
    use physcell::sim::scene::PlacedObject;
    use std::sync::Arc;

    let Some(corpus) = crate::common::full_corpus("real models rendered in the cell") else {
        return;
    };
    let f = fixture();
    let linemod = crate::common::linemod_models(&corpus);
    let apc = crate::common::apc_objects(&corpus);
    let paths = [
        linemod[0].clone(),
        linemod[7].clone(),
        crate::common::apc_obj(&apc[2]),
        crate::common::apc_obj(&apc[9]),
    ];
    let supports = f.cell.supports();
    let background = sim_scene(
        &f.set,
        &[],
        &supports,
        WorldLighting::constant(&f.cell.config.surface_pose),
    );
    let view = &f.cell.views[0];
    let mut renderer = ImageRenderer::new();
    let mut rng = crate::common::rng(21);
    let (mut ok, mut n) = (0, 0);
    for (i, path) in paths.iter().enumerate() {
        let mesh = load_mesh(path).unwrap_or_else(|e| panic!("{e}")).mesh;
        let object = ObjectModel {
            id: ObjectId(100 + i as u32),
            name: format!("model{i}"),
            diameter: mesh.diameter(),
            mesh: mesh.clone(),
            mass: 0.2,
            friction: 0.5,
            restitution: 0.0,
            symmetries: Symmetries::none(),
            source: path.clone(),
        };
        let matcher = Super4pcsOptions {
            time_budget: None,
            max_bases: Some(400),
            max_candidates: 2000,
            seed: i as u64,
            ..Super4pcsOptions::for_object_diameter(object.diameter)
        };
        let model = PoseModel::from_object(&object, Some(matcher)).unwrap();
        let shape = shape_symmetries(&mesh, 0.002);
        let centre = mesh
            .bounds()
            .map(|b| nalgebra::center(&b.min, &b.max))
            .unwrap();
        for _ in 0..2 {
            let truth = Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 0.5),
                physcell::geometry::uniform_rotation(&mut rng),
            ) * Translation3::from(-centre.coords);
            let placed = PlacedObject {
                object_id: object.id.0,
                instance: 1,
                mesh: Arc::new(mesh.clone()),
                pose: view.camera_pose * truth,
            };
            let lighting = WorldLighting::constant(&f.cell.config.surface_pose);
            let image = renderer
                .render_pasted(
                    &background,
                    &[placed],
                    &view.camera_pose,
                    &ImageSpec {
                        camera: &f.cell.config.camera,
                        domain: &f.cell.camera_domain,
                        lighting: &lighting,
                        albedo_gains: &[],
                        sensor_seed: n,
                        listed: Listed::Seen,
                    },
                )
                .unwrap();
            let frame = image.to_frame(&f.cell.config.camera, 0);
            let mask: Vec<bool> = image.labels.instances[0]
                .mask_visib
                .iter()
                .map(|&m| m > 0)
                .collect();
            let segment =
                extract_segment(&frame, &Detection::Mask(mask), &SegmentOptions::default())
                    .unwrap();
            let h = object_hypotheses(&model, &segment.cloud, &ClusterOptions::default()).unwrap();
            let hit = h.hypotheses.iter().any(|h| {
                let (r, t) = error_up_to(&h.pose, &truth, &shape);
                r < 10f64.to_radians() && t < 0.02
            });
            ok += usize::from(hit);
            n += 1;
        }
    }
    eprintln!("LINEMOD/APC rendered views: clustered {ok}/{n}");
    // Every view, as measured (the views are seeded).
    assert_eq!(ok, n as usize, "clustered {ok}/{n}");
}
