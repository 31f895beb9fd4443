//! The evaluator on a written scene: ground-truth grasps score near the protocol's
//! ceiling, random grasps near zero, the result is deterministic, and bad input gives
//! typed errors. (Agreement with graspnetAPI itself is `scripts/check-graspnet.sh`, run
//! by `.ci/run`.) Needs DART to write the scene; skips without it unless
//! `TOG_REQUIRE_DART=1`.

use std::collections::BTreeMap;

use tog_core::io::graspnet::GraspNetDataset;
use tog_core::{Error, GraspDetector, GraspSet, Target};
use tog_sim::eval::{ApAccumulator, EvalParams, EvalView, ModelCache};
use tog_sim::{
    DatasetParams, DatasetWriter, OracleDetector, RandomDetector, dart_or_skip, eval_target,
    eval_view, precision_table,
};

fn params() -> DatasetParams {
    let mut p = DatasetParams {
        views: 2,
        ..DatasetParams::default()
    };
    p.intrinsics = p.intrinsics.scaled(320, 180).expect("valid");
    p.annotation.point_spacing = 0.01;
    p
}

#[test]
fn oracle_scores_high_random_low_and_bad_input_is_typed() {
    if !dart_or_skip("oracle_scores_high_random_low_and_bad_input_is_typed") {
        return;
    }
    let dir = tempfile::tempdir().expect("tempdir");
    DatasetWriter::new(dir.path(), 5, params())
        .expect("writer")
        .write_scene(100, &mut |_| {})
        .expect("scene 100");
    let ds = GraspNetDataset::open(dir.path()).expect("open");
    let scene = ds.scene(100, "realsense").expect("scene");
    let mut labels = BTreeMap::new();
    for &id in &scene.object_ids {
        labels.insert(id, ds.grasp_labels(id).expect("labels"));
    }
    let collisions = ds.collision_labels(100).expect("collisions");
    let eval = EvalParams::default();
    let mut cache = ModelCache::new(&ds, &eval);
    let targets = scene.targets().expect("targets").expect("written");
    let (mut oracle_acc, mut random_acc) = (ApAccumulator::default(), ApAccumulator::default());
    for t in &targets {
        let frame = scene.frame(t.ann).expect("frame");
        let mask = scene.label(t.ann).expect("label").mask_of(t.obj_id as u16);
        let target = Target::new(mask, Vec::new()).with_object_id(t.obj_id as i32);
        let view = EvalView::new(&scene, t.ann, &mut cache, &eval).expect("view");

        let oracle = OracleDetector::for_view(&scene, t.ann, &labels, &collisions, 0.4, 50, 1)
            .expect("oracle");
        let good = oracle.detect(&frame, &target).expect("oracle grasps");
        assert!(!good.is_empty(), "the oracle has grasps on {t:?}");
        assert!(good.iter().all(|g| g.object_id == t.obj_id as i32));
        let r = eval_target(&view, &good, t.obj_id, &eval).expect("eval");
        assert_eq!(r.grasps.len(), r.quality.len());
        assert!(r.grasps.len() <= eval.target_top_k);
        oracle_acc.add(&precision_table(
            std::slice::from_ref(&r),
            eval.target_top_k,
        ));
        // deterministic
        assert_eq!(eval_target(&view, &good, t.obj_id, &eval).expect("eval"), r);

        let random = RandomDetector {
            seed: t.ann as u64,
            ..RandomDetector::default()
        }
        .detect(&frame, &target)
        .expect("random grasps");
        assert_eq!(random.len(), 50);
        let r = eval_target(&view, &random, t.obj_id, &eval).expect("eval");
        random_acc.add(&precision_table(&[r], eval.target_top_k));

        // scene level on the same grasps: at most 10 per object, 50 in all
        let per_object = eval_view(&view, &good, &eval).expect("eval");
        assert_eq!(per_object.len(), scene.object_ids.len());
        assert!(per_object.iter().all(|o| o.grasps.len() <= eval.per_object));

        // nothing to score is an outcome, not an error
        let none = eval_target(&view, &GraspSet::new(), t.obj_id, &eval).expect("empty");
        assert!(none.grasps.is_empty());
        let table = precision_table(
            &eval_view(&view, &GraspSet::new(), &eval).expect("eval"),
            50,
        );
        assert!(table.iter().flatten().all(|&p| p == 0.0));
        // an object the view does not hold
        assert!(matches!(
            eval_target(&view, &good, 999, &eval),
            Err(Error::InvalidArgument { .. })
        ));
    }
    let (o, r) = (oracle_acc.summary(), random_acc.summary());
    assert_eq!(o.images, targets.len());
    assert!(o.ap >= 80.0, "oracle AP {o:?}");
    assert!(r.ap <= 5.0, "random AP {r:?}");

    // a corrupt SDF or PLY names the file
    let obj = scene.object_ids[0];
    let model_dir = dir.path().join("models").join(format!("{obj:03}"));
    std::fs::write(model_dir.join("textured.sdf"), "3 3\n").expect("write");
    let mut fresh = ModelCache::new(&ds, &eval);
    match EvalView::new(&scene, 0, &mut fresh, &eval) {
        Err(e @ Error::Format { .. }) => assert!(e.to_string().contains("textured.sdf"), "{e}"),
        other => panic!("expected a format error, got {other:?}"),
    }
    std::fs::write(model_dir.join("nontextured.ply"), "ply\nformat ascii 1.0\n").expect("write");
    match EvalView::new(&scene, 0, &mut fresh, &eval) {
        Err(e @ Error::Format { .. }) => assert!(e.to_string().contains("nontextured.ply"), "{e}"),
        other => panic!("expected a format error, got {other:?}"),
    }
}
