//! Picking in DART: a plan from the rendered frame lifts its target in simulation, a
//! plan without a trajectory is an outcome, and lifting another object than the target
//! is a failure (`WrongObject`).

use tog::core::{AntipodalDetector, CameraIntrinsics, GraspDetector};
use tog::guidance::{Cue, Guidance};
use tog::planning::{
    GraspPlan, ParryChecker, PlanOutcome, PlanRequest, Planner, PlannerConfig, PlanningScene,
    QpPlanner, RobotModel, RobotState, UR5E_2F85_URDF,
};
use tog::plugins::ClickGuidance;
use tog::sim::{
    PickOutcome, PickParams, SceneParams, TabletopScene, ViewParams, dart_or_skip, execute_plan,
    first_visible, render, robot_base_pose, sample_camera_pose,
};

const HOME: [f64; 7] = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0, 0.0];

/// Scene `seed`, its first well visible object clicked, grasps detected and planned.
fn plan(seed: u64) -> (TabletopScene, u16, GraspPlan) {
    let scene = TabletopScene::generate(seed, &SceneParams::default()).expect("valid params");
    let camera = sample_camera_pose(seed, &ViewParams::default());
    let out = render(&scene, &CameraIntrinsics::d435_640x480(), &camera).expect("renders");
    let world_to_base = robot_base_pose().inverse();
    let camera_to_base = world_to_base * camera;
    let frame = out.frame.clone().with_camera_to_base(camera_to_base);
    let (id, (u, v)) = first_visible(&scene, &out.labels, 400).expect("some object is visible");
    let target = ClickGuidance::default()
        .locate(&frame, &Cue::pixel(f64::from(u), f64::from(v)))
        .expect("click on a visible object");
    let grasps = AntipodalDetector::default()
        .detect(&frame, &target)
        .expect("valid target");
    let planning_scene = PlanningScene::from_frame(
        &frame,
        Some(&target.mask),
        vec![scene.table_obstacle(&world_to_base)],
    )
    .expect("extrinsics");
    // lift 15 cm: the success line is 10 cm and a held object settles a little in the
    // fingers
    let config = PlannerConfig {
        lift_height: 0.15,
        ..PlannerConfig::default()
    };
    let planner = QpPlanner::new(RobotModel::ur5e_2f85(), config, Box::new(ParryChecker))
        .expect("valid settings");
    let plan = planner
        .plan(&PlanRequest {
            grasps: &grasps,
            camera_to_base: &camera_to_base,
            state: &RobotState::of(planner.robot(), &HOME),
            scene: &planning_scene,
        })
        .expect("a valid request");
    (scene, id, plan)
}

#[test]
fn planned_picks_lift_their_target_and_other_targets_count_as_wrong() {
    if !dart_or_skip("planned_picks_lift_their_target_and_other_targets_count_as_wrong") {
        return;
    }
    let robot = RobotModel::ur5e_2f85();
    let params = PickParams::default();
    let (scene, id, plan) = plan(4);
    assert!(plan.is_planned(), "{:?}", plan.rejections);
    let report = execute_plan(
        &scene,
        id,
        &plan,
        &robot,
        UR5E_2F85_URDF,
        &robot_base_pose(),
        &params,
    )
    .expect("DART runs");
    assert_eq!(report.outcome, PickOutcome::Success, "{report:?}");
    assert!(report.target_lift >= 0.1, "{report:?}");
    assert!(report.held.contains(&id));
    // the same plan judged for another object: the lifted one is the wrong one
    let other = scene
        .objects
        .iter()
        .map(|o| o.id)
        .find(|&o| o != id)
        .expect("more objects");
    let report = execute_plan(
        &scene,
        other,
        &plan,
        &robot,
        UR5E_2F85_URDF,
        &robot_base_pose(),
        &params,
    )
    .expect("DART runs");
    assert_eq!(
        report.outcome,
        PickOutcome::WrongObject { id },
        "{report:?}"
    );
    // no trajectory: an outcome, not an error
    let failed = GraspPlan::failed(PlanOutcome::NoFeasibleGrasp, Vec::new());
    let report = execute_plan(
        &scene,
        id,
        &failed,
        &robot,
        UR5E_2F85_URDF,
        &robot_base_pose(),
        &params,
    )
    .expect("an outcome");
    assert_eq!(report.outcome, PickOutcome::NoFeasiblePlan);
    // an unknown target is a typed error
    assert!(
        execute_plan(
            &scene,
            99,
            &plan,
            &robot,
            UR5E_2F85_URDF,
            &robot_base_pose(),
            &params
        )
        .is_err()
    );
}
