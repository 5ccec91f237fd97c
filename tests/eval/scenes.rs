//! `scenes generate`: evaluation scenes of each category with their support order, listing
//! every object in every image, rendered with the cell's camera domain, passing the check.

use crate::common::builtin_world as fixture;

use std::sync::atomic::AtomicBool;

use physcell::dataset::bop::read_scene_annotations;
use physcell::dataset::check::{CheckOptions, check_dataset};
use physcell::dataset::eval_scenes::{EvalOptions, EvaluationJob};
use physcell::dataset::generate::DatasetSource;
use physcell::sim::arrangement::{ArrangeOptions, SceneCategory};

#[test]
fn each_category_gets_its_support_order_and_every_object_in_every_image() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let source = DatasetSource {
        cell: &f.cell,
        library: &f.library,
        set: &f.set,
        domain: &f.cell.camera_domain,
    };
    let options = EvalOptions {
        categories: SceneCategory::TABLE_TOP.to_vec(),
        per_category: 1,
        seed: 11,
        arrange: ArrangeOptions::default(),
        drop_height: 0.15,
        world_pose: true,
    };
    let job = EvaluationJob::prepare(dir.path(), source, options).unwrap();
    assert_eq!(job.pending(), &[0, 1, 2]);
    job.run(&|_| {}, &AtomicBool::new(false)).unwrap();
    let expected_layers = [1, 2, 3];
    for (scene, category) in SceneCategory::TABLE_TOP.iter().enumerate() {
        let scene_dir = dir.path().join(format!("test/{scene:06}"));
        let meta: serde_json::Value =
            serde_json::from_slice(&std::fs::read(scene_dir.join("scene_meta.json")).unwrap())
                .unwrap();
        assert_eq!(meta["category"], category.as_str());
        let order: Vec<Vec<usize>> =
            serde_json::from_value(meta["dependency_order"].clone()).unwrap();
        assert_eq!(
            order.len(),
            expected_layers[scene],
            "{category:?}: {order:?}"
        );
        let mut all: Vec<usize> = order.concat();
        all.sort_unstable();
        assert_eq!(all, vec![0, 1, 2], "every object in one layer");
        let a = read_scene_annotations(&scene_dir).unwrap();
        assert_eq!(a.gt.len(), f.cell.views.len());
        for gts in a.gt.values() {
            let ids: Vec<u32> = gts.iter().map(|g| g.obj_id).collect();
            assert_eq!(ids.len(), 3, "every object listed in every image");
            assert_eq!(ids, a.gt[&0].iter().map(|g| g.obj_id).collect::<Vec<_>>());
        }
    }
    let report = check_dataset(dir.path(), &CheckOptions::default()).unwrap();
    assert!(report.is_ok(), "{report}");
}
