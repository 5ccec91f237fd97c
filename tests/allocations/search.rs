//! After warm-up, the search's own hot path — points explained, trimmed ICP, the render of a
//! scene hypothesis and its score — allocates nothing. The physics settle is left out
//! (`physics: None`): it runs inside rapier, whose world allocates in every step.

use std::sync::atomic::Ordering;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use physcell::config::CameraIntrinsics;
use physcell::geometry::mesh_ops::MeshOps;
use physcell::geometry::primitives::box_mesh;
use physcell::objects::{ObjectId, ObjectModel, Symmetries};
use physcell::physics::{Support, box_body};
use physcell::pose::hypotheses::PoseModel;
use physcell::render::{Instance, Renderer, Roi};
use physcell::search::SearchOptions;
use physcell::search::expand::{Placed, SearchContext, Workspace, expand};
use physcell::search::problem::{Observation, SearchObject};
use physcell::search::score::{TreePixels, render_score};

use crate::counting::ALLOCATIONS;

pub fn expansion_and_render_score_do_not_allocate_after_warm_up() {
    let k = CameraIntrinsics::pinhole(320, 240, [300.0, 300.0], [159.5, 119.5]);
    let size = [0.10, 0.07, 0.04];
    let mesh = box_mesh(size, [200, 120, 40]);
    let object = ObjectModel {
        id: ObjectId(1),
        name: "box".into(),
        diameter: mesh.diameter(),
        mesh: mesh.clone(),
        mass: 0.2,
        friction: 0.5,
        restitution: 0.0,
        symmetries: Symmetries::none(),
        source: Default::default(),
    };
    let model = PoseModel::from_object(&object, None).unwrap();
    let body = box_body(Vector3::new(size[0], size[1], size[2]), 0.2, 0.5);
    // Two boxes seen from 0.5 m, tilted; the observation is their rendering.
    let tilt = UnitQuaternion::from_euler_angles(2.6, 0.3, 0.4);
    let truths = [
        Isometry3::from_parts(Translation3::new(-0.05, 0.0, 0.5), tilt),
        Isometry3::from_parts(Translation3::new(0.06, 0.02, 0.52), tilt),
    ];
    let mut renderer = Renderer::new();
    let instances: Vec<Instance<'_>> = truths
        .iter()
        .enumerate()
        .map(|(i, t)| Instance::new(&mesh, *t, i as u16 + 1))
        .collect();
    renderer.render_depth(&k, &instances, None).unwrap();
    let depth = renderer.depth().to_vec();
    let ids = renderer.ids().to_vec();
    let objects: Vec<SearchObject<'_>> = (0..2u16)
        .map(|n| {
            let pixels: Vec<u32> = (0..ids.len() as u32)
                .filter(|&i| ids[i as usize] == n + 1)
                .collect();
            let segment = pixels
                .iter()
                .step_by(3)
                .map(|&i| {
                    let (x, y) = ((i % k.width) as f64, (i / k.width) as f64);
                    let z = f64::from(depth[i as usize]);
                    Point3::new((x - k.cx) / k.fx * z, (y - k.cy) / k.fy * z, z)
                })
                .collect();
            let near = Isometry3::translation(0.003, -0.002, 0.004) * truths[n as usize];
            SearchObject {
                object_id: ObjectId(1),
                mesh: &mesh,
                model: &model,
                body: &body,
                segment,
                pixels,
                roi: Roi::full(k.width, k.height),
                hypotheses: vec![(near, 0.8)],
            }
        })
        .collect();
    let observation = Observation {
        intrinsics: k,
        depth,
        world_from_camera: Isometry3::identity(),
        supports: vec![Support::Table {
            pose: Isometry3::translation(0.0, 0.0, -1.0),
            extent: [1.0, 1.0],
            thickness: 0.05,
        }],
    };
    let options = SearchOptions {
        physics: None,
        ..SearchOptions::default()
    };
    let context = SearchContext {
        observation: &observation,
        objects: &objects,
        options: &options,
    };
    let mut workspace = Workspace::new(&context);
    let pixels = TreePixels::new(&context, &[0, 1]);
    let mut placed: Vec<Placed> = Vec::with_capacity(2);
    // Places both objects from shifted hypotheses and scores the scene.
    macro_rules! run {
        ($shift:expr) => {{
            placed.clear();
            for object in 0..2 {
                let h = Isometry3::translation($shift, 0.0, 0.0) * objects[object].hypotheses[0].0;
                let pose = expand(&context, &mut workspace, &placed, object, &h).unwrap();
                placed.push(Placed { object, pose });
            }
            render_score(&context, &mut workspace, &pixels, &placed).unwrap()
        }};
    }
    let warm = run!(0.0);
    assert!(warm > 0.9, "refined boxes explain their rendering: {warm}");
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut total = 0.0;
    for step in 0..20 {
        total += run!(0.0002 * step as f64);
    }
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert!(total > 0.0);
    assert_eq!(allocations, 0, "expand + render_score allocated");
}
