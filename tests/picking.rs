//! Picking in DART: a plan from the rendered frame lifts its target in simulation, a
//! plan without a trajectory is an outcome, and lifting another object than the target
//! is a failure (`WrongObject`).

mod common;

use common::plan_seed;
use tog::core::GripperModel;
use tog::core::io::mcap::McapLog;
use tog::core::io::mcap::foxglove::messages::{FrameTransforms, SceneUpdate};
use tog::planning::{
    GraspPlan, ParryChecker, PlanOutcome, PlannerConfig, QpPlanner, RobotModel, UR5E_2F85_URDF,
};
use tog::sim::{
    EpisodeRecording, PickOutcome, PickParams, PickReport, dart_or_skip, execute_plan,
    record_episode, robot_base_pose,
};

/// Lift 15 cm: the success line is 10 cm and a held object settles a little in the
/// fingers.
fn planner() -> QpPlanner {
    let config = PlannerConfig {
        lift_height: 0.15,
        ..PlannerConfig::default()
    };
    QpPlanner::new(RobotModel::ur5e_2f85(), config, Box::new(ParryChecker)).expect("valid settings")
}

#[test]
fn planned_picks_lift_their_target_and_other_targets_count_as_wrong() {
    if !dart_or_skip("planned_picks_lift_their_target_and_other_targets_count_as_wrong") {
        return;
    }
    let robot = RobotModel::ur5e_2f85();
    let params = PickParams::default();
    let ep = plan_seed(4, &planner());
    let (scene, id, plan) = (&ep.scene, ep.target, &ep.plan);
    assert!(plan.is_planned(), "{:?}", plan.rejections);
    let recorded = PickParams {
        record: true,
        ..PickParams::default()
    };
    let report = execute_plan(
        scene,
        id,
        plan,
        &robot,
        UR5E_2F85_URDF,
        &robot_base_pose(),
        &recorded,
    )
    .expect("DART runs");
    assert_eq!(report.outcome, PickOutcome::Success, "{report:?}");
    assert!(report.target_lift >= 0.1, "{report:?}");
    assert!(report.held.contains(&id));
    check_recording(&ep, &report, &robot);
    // the same plan judged for another object: the lifted one is the wrong one
    let other = scene
        .objects
        .iter()
        .map(|o| o.id)
        .find(|&o| o != id)
        .expect("more objects");
    let report = execute_plan(
        scene,
        other,
        plan,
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
        scene,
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
            scene,
            99,
            plan,
            &robot,
            UR5E_2F85_URDF,
            &robot_base_pose(),
            &params
        )
        .is_err()
    );
}

/// The episode written to MCAP reads back with every topic, and its transforms show the
/// pick: the executed grasp, the robot's tcp where FK puts it, the target lifted.
fn check_recording(ep: &common::Episode, report: &PickReport, robot: &RobotModel) {
    let dir = tempfile::tempdir().expect("tempdir");
    let executed = match ep.plan.outcome {
        PlanOutcome::Planned { grasp_index } => Some(grasp_index),
        _ => None,
    };
    let path = record_episode(
        dir.path().join("episode.mcap"),
        &EpisodeRecording {
            scene: &ep.scene,
            frame: &ep.frame,
            target_mask: Some(&ep.mask),
            grasps: &ep.grasps,
            executed,
            gripper: GripperModel::robotiq_2f85(),
            robot,
            base: robot_base_pose(),
            wrist_camera: None,
            start: &common::HOME,
            report: Some(report),
            metadata: [("seed".to_owned(), "4".to_owned())].into(),
        },
    )
    .expect("records");
    let log = McapLog::read(&path).expect("reads back");
    for topic in [
        "/camera/rgb",
        "/camera/depth",
        "/camera/calibration",
        "/camera/points",
        "/target/mask",
        "/grasps",
        "/grasps/executed",
        "/scene/table",
        "/scene/objects",
        "/robot",
    ] {
        assert_eq!(log.count(topic), 1, "{topic}");
    }
    assert!(!report.frames.is_empty());
    assert_eq!(log.metadata["episode"]["outcome"], "success");
    assert_eq!(log.metadata["episode"]["seed"], "4");
    let grasps = &log.decode::<SceneUpdate>("/grasps").expect("decodes")[0].1;
    assert_eq!(grasps.entities.len(), ep.grasps.len());
    let objects = &log
        .decode::<SceneUpdate>("/scene/objects")
        .expect("decodes")[0]
        .1;
    assert_eq!(objects.entities.len(), ep.scene.objects.len());
    let links = &log.decode::<SceneUpdate>("/robot").expect("decodes")[0].1;
    assert!(links.entities.len() >= 8, "{}", links.entities.len());

    let tf = log.decode::<FrameTransforms>("/tf").expect("decodes");
    let last_frame = report.frames.last().expect("frames");
    let (t_last, last) = tf.last().expect("transforms");
    assert!((t_last - last_frame.time).abs() < 1e-6);
    let find = |msg: &FrameTransforms, child: &str| {
        msg.transforms
            .iter()
            .find(|t| t.child_frame_id == child)
            .and_then(|t| t.translation)
            .unwrap_or_else(|| panic!("{child} missing"))
    };
    let tcp = find(last, "tcp");
    let want = robot
        .link_pose(&last_frame.q, "tcp")
        .expect("fk")
        .translation
        .vector;
    assert!((tcp.x - want.x).abs() + (tcp.y - want.y).abs() + (tcp.z - want.z).abs() < 1e-9);
    let target = format!("object_{}", ep.target);
    let z0 = find(&tf[0].1, &target).z;
    let z1 = find(last, &target).z;
    assert!(z1 - z0 >= 0.1, "the recorded target rose {:.3} m", z1 - z0);
}
