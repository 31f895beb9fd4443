//! Picking in DART: a plan from the rendered frame lifts its target in simulation, a
//! plan without a trajectory is an outcome, and lifting another object than the target
//! is a failure (`WrongObject`).

mod common;

use common::plan_seed;
use tog::planning::{
    GraspPlan, ParryChecker, PlanOutcome, PlannerConfig, QpPlanner, RobotModel, UR5E_2F85_URDF,
};
use tog::sim::{PickOutcome, PickParams, dart_or_skip, execute_plan, robot_base_pose};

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
    let (scene, id, plan) = (ep.scene, ep.target, ep.plan);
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
