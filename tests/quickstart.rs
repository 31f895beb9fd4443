//! The quickstart's path end to end (scene → render → click → antipodal grasps), judged
//! against the scene's exact geometry: grasps exist, sit on the clicked object and do
//! not collide.

use tog::core::{AntipodalDetector, CameraIntrinsics, GraspDetector, GraspSet};
use tog::guidance::{Cue, Guidance};
use tog::plugins::ClickGuidance;
use tog::sim::{
    SceneParams, TabletopScene, ViewParams, check_grasps, first_visible, render,
    sample_camera_pose, visible_center,
};

fn run(seed: u64) -> (usize, f64, f64) {
    let scene = TabletopScene::generate(seed, &SceneParams::default()).expect("valid params");
    let camera = sample_camera_pose(seed, &ViewParams::default()).expect("valid view");
    let out = render(&scene, &CameraIntrinsics::d435_640x480(), &camera).expect("renders");
    let (id, (u, v)) = first_visible(&scene, &out.labels, 400).expect("some object is visible");
    let target = ClickGuidance::default()
        .locate(&out.frame, &Cue::pixel(f64::from(u), f64::from(v)))
        .expect("click on a visible object");
    let detector = AntipodalDetector::default();
    let grasps = detector.detect(&out.frame, &target).expect("valid target");
    let gripper = detector.config().collision.gripper;
    let checks =
        check_grasps(&scene, &camera, grasps.as_slice(), id, &gripper).expect("valid scene");
    let n = grasps.len().max(1) as f64;
    let on = checks
        .iter()
        .filter(|c| c.distance_to_target <= 0.01)
        .count() as f64
        / n;
    let free = checks.iter().filter(|c| c.collision_free()).count() as f64 / n;
    (grasps.len(), on, free)
}

#[test]
fn click_to_grasps_on_rendered_scenes() {
    for seed in [0, 7, 21, 42] {
        let (n, on, free) = run(seed);
        assert!(n >= 5, "seed {seed}: {n} grasps");
        assert!(on >= 0.9, "seed {seed}: {on} on target");
        assert!(free >= 0.99, "seed {seed}: {free} collision-free");
    }
}

#[test]
fn grasps_npy_is_a_float64_n_by_17_array() {
    let scene = TabletopScene::generate(3, &SceneParams::default()).expect("valid params");
    let camera = sample_camera_pose(3, &ViewParams::default()).expect("valid view");
    let out = render(&scene, &CameraIntrinsics::d435_640x480(), &camera).expect("renders");
    let ((u, v), _) = visible_center(&out.labels, 0).expect("visible");
    let target = ClickGuidance::default()
        .locate(&out.frame, &Cue::pixel(f64::from(u), f64::from(v)))
        .expect("located");
    let grasps = AntipodalDetector::default()
        .detect(&out.frame, &target)
        .expect("detects");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("grasps.npy");
    grasps.write_npy(&path).expect("writes");
    let bytes = std::fs::read(&path).expect("reads");
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let header = String::from_utf8_lossy(&bytes[10..128]);
    assert!(header.contains("'descr': '<f8'"), "{header}");
    assert!(header.contains("'fortran_order': False"), "{header}");
    // numpy writes "(N, 17)"
    assert!(
        header.contains(&format!("'shape': ({}, 17", grasps.len())),
        "{header}"
    );
    assert_eq!(GraspSet::read_npy(&path).expect("reads back"), grasps);
}
