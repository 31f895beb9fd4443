//! The conformance kit for [`Planner`] implementations (feature `conformance`).
//!
//! Every check is a public function over `&dyn Planner` and a [`PlannerFixture`] (the
//! robot the planner drives, a start state, a scene with a table, a reachable grasp)
//! that panics with a message saying what the contract wants when the planner breaks
//! it; [`planner_conformance!`](crate::planner_conformance) turns them into one
//! `#[test]` each:
//!
//! ```ignore
//! tog_planning::planner_conformance!(my_planner, MyPlanner::new(), tog_planning::conformance::PlannerFixture::ur5e_2f85());
//! ```
//!
//! What is checked: a reachable grasp is planned; the trajectory starts at the state,
//! its times increase, it stays within the position and velocity limits (the stated
//! velocities and the finite differences between waypoints), it is continuous, and its
//! grasp waypoint (the last [`Phase::Approach`] point) puts the tool frame on
//! [`GraspPlan::tcp_goal`], which lies on the grasp's approach line; an empty set is
//! [`PlanOutcome::NoGrasps`]; an unreachable grasp is an outcome with a rejection, never
//! an `Err`, and a reachable one after it is still planned; a state of the wrong shape,
//! a non-finite grasp or camera pose is an `Err`. Not API-stable: checks may be added.

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use tog_core::{Grasp, GraspSet};

use crate::planner::{
    BoxObstacle, GraspPlan, Phase, PlanOutcome, PlanRequest, Planner, PlanningScene, RobotState,
};
use crate::robot::RobotModel;

/// Position tolerance of the grasp waypoint, metres.
pub const POSITION_TOLERANCE: f64 = 1e-3;
/// Orientation tolerance of the grasp waypoint, radians (0.5°).
pub const ANGLE_TOLERANCE: f64 = 0.008_726_646;

/// What the checks run on.
#[derive(Clone, Debug)]
pub struct PlannerFixture {
    /// The robot the planner drives (its limits and FK are what is checked).
    pub robot: RobotModel,
    /// The link the planner puts on the grasp.
    pub tcp_link: String,
    /// The start.
    pub state: RobotState,
    /// `T_base←camera`.
    pub camera_to_base: Isometry3<f64>,
    /// The scene (a table, a few points of the target).
    pub scene: PlanningScene,
    /// A grasp the robot can execute, camera frame.
    pub reachable: Grasp,
    /// A grasp no robot of this size reaches, camera frame.
    pub unreachable: Grasp,
}

impl PlannerFixture {
    /// The shipped UR5e + 2F-85 at its ready pose, a camera 0.6 m above the table
    /// looking down, and a top-down grasp on a 5 cm block in front of the robot.
    pub fn ur5e_2f85() -> Self {
        let robot = RobotModel::ur5e_2f85();
        let state = RobotState::of(&robot, &crate::robot::UR5E_READY);
        // camera looking straight down (z_cam = −z_base) from 0.6 m above the block
        let rot = nalgebra::UnitQuaternion::from_rotation_matrix(
            &nalgebra::Rotation3::from_matrix(&Matrix3::from_columns(&[
                Vector3::new(0.0, -1.0, 0.0),
                Vector3::new(-1.0, 0.0, 0.0),
                Vector3::new(0.0, 0.0, -1.0),
            ])),
        );
        let camera_to_base =
            Isometry3::from_parts(nalgebra::Translation3::new(-0.3, -0.5, 0.65), rot);
        let base_to_camera = camera_to_base.inverse();
        let block = Point3::new(-0.3, -0.5, 0.025);
        let points: Vec<Point3<f64>> = (0..49)
            .map(|i| {
                Point3::new(
                    block.x - 0.015 + (i % 7) as f64 * 0.005,
                    block.y - 0.015 + (i / 7) as f64 * 0.005,
                    0.05,
                )
            })
            .collect();
        let scene = PlanningScene {
            target_points: (0..points.len()).collect(),
            points,
            boxes: vec![BoxObstacle::new(
                "table",
                Isometry3::translation(-0.3, -0.4, -0.02),
                Vector3::new(0.4, 0.4, 0.02),
            )],
        };
        // top-down in the base frame: approach −z, closing along y
        let in_base = |p: Point3<f64>| {
            let mut g = Grasp::from_pose(&Isometry3::identity(), 0.05, 0.02, 1.0);
            g.rotation = Matrix3::from_columns(&[
                Vector3::new(0.0, 0.0, -1.0),
                Vector3::new(0.0, 1.0, 0.0),
                Vector3::new(-1.0, 0.0, 0.0),
            ]);
            g.translation = p.coords;
            g.transformed(&base_to_camera)
        };
        Self {
            robot,
            tcp_link: "tcp".into(),
            state,
            camera_to_base,
            scene,
            reachable: in_base(Point3::new(block.x, block.y, 0.035)),
            unreachable: in_base(Point3::new(3.0, 0.0, 0.035)),
        }
    }

    fn plan(&self, planner: &dyn Planner, grasps: &GraspSet) -> tog_core::Result<GraspPlan> {
        planner.plan(&PlanRequest {
            grasps,
            camera_to_base: &self.camera_to_base,
            state: &self.state,
            scene: &self.scene,
        })
    }
}

fn set(grasps: &[Grasp]) -> GraspSet {
    grasps.iter().copied().collect()
}

/// The name is non-empty.
pub fn has_a_name(planner: &dyn Planner, _fx: &PlannerFixture) {
    assert!(
        !planner.name().is_empty(),
        "a planner needs a non-empty name"
    );
}

/// An empty grasp set is [`PlanOutcome::NoGrasps`], not an error.
pub fn empty_set_is_no_grasps(planner: &dyn Planner, fx: &PlannerFixture) {
    let plan = fx.plan(planner, &GraspSet::default()).unwrap_or_else(|e| {
        panic!(
            "{}: an empty grasp set must be an outcome: {e}",
            planner.name()
        )
    });
    assert_eq!(plan.outcome, PlanOutcome::NoGrasps, "{}", planner.name());
    assert!(
        plan.trajectory.is_none(),
        "{}: no grasp, no trajectory",
        planner.name()
    );
}

fn planned(planner: &dyn Planner, fx: &PlannerFixture) -> GraspPlan {
    let plan = fx
        .plan(planner, &set(std::slice::from_ref(&fx.reachable)))
        .unwrap_or_else(|e| {
            panic!(
                "{}: planning the fixture's grasp failed: {e}",
                planner.name()
            )
        });
    assert_eq!(
        plan.outcome,
        PlanOutcome::Planned { grasp_index: 0 },
        "{}: the fixture's grasp is reachable; rejections: {:?}",
        planner.name(),
        plan.rejections
    );
    assert!(
        plan.trajectory.is_some(),
        "{}: a planned grasp has a trajectory",
        planner.name()
    );
    plan
}

/// A reachable grasp is planned, and the trajectory starts at the state with
/// increasing times and the robot's joint names.
pub fn plans_reachable_grasp(planner: &dyn Planner, fx: &PlannerFixture) {
    let plan = planned(planner, fx);
    let traj = plan.trajectory.as_ref().expect("checked");
    let names: Vec<&str> = traj.joint_names.iter().map(String::as_str).collect();
    assert_eq!(
        names,
        fx.robot.dof_names(),
        "{}: joint names",
        planner.name()
    );
    let first = traj.points.first().expect("a trajectory has points");
    for (n, v) in fx.state.joint_names.iter().zip(&fx.state.positions) {
        let d = names.iter().position(|m| m == n).expect("same names");
        assert!(
            (first.positions[d] - v).abs() < 1e-9,
            "{}: the trajectory must start at the state ({n}: {} vs {v})",
            planner.name(),
            first.positions[d]
        );
    }
    assert!(
        first.time.abs() < 1e-12,
        "{}: it starts at t = 0",
        planner.name()
    );
    for w in traj.points.windows(2) {
        assert!(
            w[1].time > w[0].time,
            "{}: times must increase ({} then {})",
            planner.name(),
            w[0].time,
            w[1].time
        );
    }
    for p in &traj.points {
        assert_eq!(
            p.positions.len(),
            names.len(),
            "{}: one position per joint",
            planner.name()
        );
        assert_eq!(
            p.velocities.len(),
            names.len(),
            "{}: one velocity per joint",
            planner.name()
        );
    }
}

/// Positions and velocities (stated and between waypoints) stay within the limits.
pub fn stays_within_limits(planner: &dyn Planner, fx: &PlannerFixture) {
    let plan = planned(planner, fx);
    let traj = plan.trajectory.as_ref().expect("checked");
    let limits = fx.robot.dof_limits();
    let names = fx.robot.dof_names();
    for p in &traj.points {
        for (d, l) in limits.iter().enumerate() {
            assert!(
                p.positions[d] >= l.lower - 1e-9 && p.positions[d] <= l.upper + 1e-9,
                "{}: {} at {} is outside [{}, {}] at t = {}",
                planner.name(),
                names[d],
                p.positions[d],
                l.lower,
                l.upper,
                p.time
            );
            assert!(
                p.velocities[d].abs() <= l.velocity * (1.0 + 1e-6),
                "{}: {} moves at {} > {} at t = {}",
                planner.name(),
                names[d],
                p.velocities[d],
                l.velocity,
                p.time
            );
        }
    }
    for w in traj.points.windows(2) {
        let dt = w[1].time - w[0].time;
        for (d, l) in limits.iter().enumerate() {
            let v = (w[1].positions[d] - w[0].positions[d]).abs() / dt;
            assert!(
                v <= l.velocity * (1.0 + 1e-6),
                "{}: {} moves {} rad (m) in {dt} s between waypoints at t = {} (limit {} /s)",
                planner.name(),
                names[d],
                (w[1].positions[d] - w[0].positions[d]).abs(),
                w[0].time,
                l.velocity
            );
        }
    }
}

/// No jump between consecutive waypoints: each is within what the velocity limits
/// allow in the time between them (checked by [`stays_within_limits`]) and the
/// waypoints are dense (at most 0.1 rad or 2 cm of any joint between two).
pub fn is_continuous(planner: &dyn Planner, fx: &PlannerFixture) {
    let plan = planned(planner, fx);
    let traj = plan.trajectory.as_ref().expect("checked");
    let names = fx.robot.dof_names();
    for w in traj.points.windows(2) {
        for (d, name) in names.iter().enumerate() {
            let step = (w[1].positions[d] - w[0].positions[d]).abs();
            assert!(
                step <= 0.1,
                "{}: {name} jumps by {step} between t = {} and {}",
                planner.name(),
                w[0].time,
                w[1].time
            );
        }
    }
}

/// The grasp waypoint puts the tool frame on `tcp_goal` within 1 mm / 0.5°, and
/// `tcp_goal` lies on the grasp's approach line with its z along the approach.
pub fn reaches_the_grasp(planner: &dyn Planner, fx: &PlannerFixture) {
    let plan = planned(planner, fx);
    let traj = plan.trajectory.as_ref().expect("checked");
    let goal = plan
        .tcp_goal
        .unwrap_or_else(|| panic!("{}: a planned grasp states its tcp_goal", planner.name()));
    let at = traj
        .points
        .iter()
        .rev()
        .find(|p| p.phase == Phase::Approach)
        .unwrap_or_else(|| panic!("{}: no Approach waypoint", planner.name()));
    let pose = fx
        .robot
        .link_pose(&at.positions, &fx.tcp_link)
        .expect("fixture link");
    let e = crate::ik::pose_error(&goal, &pose);
    let (pe, ae) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
    assert!(
        pe <= POSITION_TOLERANCE && ae <= ANGLE_TOLERANCE,
        "{}: the grasp waypoint is {pe} m / {ae} rad from tcp_goal",
        planner.name()
    );
    let g = fx.reachable.transformed(&fx.camera_to_base);
    let approach = g.rotation.column(0).into_owned();
    let z = goal.rotation * Vector3::z();
    assert!(
        z.dot(&approach) > (1.0f64).to_radians().cos(),
        "{}: the tool's z must be the approach {approach:?}, is {z:?}",
        planner.name()
    );
    let r = goal.translation.vector - g.translation;
    let off_line = (r - approach * r.dot(&approach)).norm();
    assert!(
        off_line <= POSITION_TOLERANCE,
        "{}: tcp_goal is {off_line} m off the approach line",
        planner.name()
    );
    let grasp = plan.grasp.as_ref().expect("a planned grasp is returned");
    assert!(
        (grasp.translation - g.translation).norm() < 1e-9,
        "{}: GraspPlan::grasp is the chosen grasp in the base frame",
        planner.name()
    );
}

/// A grasp out of reach is an outcome with a rejection, never an `Err`; a reachable
/// grasp after it is still planned.
pub fn unreachable_is_an_outcome(planner: &dyn Planner, fx: &PlannerFixture) {
    let plan = fx
        .plan(planner, &set(std::slice::from_ref(&fx.unreachable)))
        .unwrap_or_else(|e| {
            panic!(
                "{}: an unreachable grasp must be an outcome: {e}",
                planner.name()
            )
        });
    assert_eq!(
        plan.outcome,
        PlanOutcome::NoFeasibleGrasp,
        "{}",
        planner.name()
    );
    assert!(plan.trajectory.is_none(), "{}", planner.name());
    assert_eq!(
        plan.rejections
            .iter()
            .map(|r| r.grasp_index)
            .collect::<Vec<_>>(),
        vec![0],
        "{}: the rejected grasp is reported with why",
        planner.name()
    );
    let plan = fx
        .plan(planner, &set(&[fx.unreachable, fx.reachable]))
        .unwrap_or_else(|e| panic!("{}: {e}", planner.name()));
    assert_eq!(
        plan.outcome,
        PlanOutcome::Planned { grasp_index: 1 },
        "{}: after a rejection the next grasp is tried; rejections {:?}",
        planner.name(),
        plan.rejections
    );
    assert_eq!(plan.rejections.len(), 1, "{}", planner.name());
}

/// A state with unknown or missing joints, or NaN positions, is an `Err`.
pub fn bad_state_is_an_error(planner: &dyn Planner, fx: &PlannerFixture) {
    let grasps = set(std::slice::from_ref(&fx.reachable));
    let mut bad = vec![];
    let mut s = fx.state.clone();
    s.positions[0] = f64::NAN;
    bad.push(("a NaN position", s));
    let mut s = fx.state.clone();
    s.joint_names[0] = "no_such_joint".into();
    bad.push(("an unknown joint", s));
    let mut s = fx.state.clone();
    s.positions.pop();
    s.joint_names.pop();
    bad.push(("a missing joint", s));
    for (what, state) in bad {
        let r = planner.plan(&PlanRequest {
            grasps: &grasps,
            camera_to_base: &fx.camera_to_base,
            state: &state,
            scene: &fx.scene,
        });
        assert!(
            r.is_err(),
            "{}: a state with {what} must be an Err",
            planner.name()
        );
    }
}

/// A grasp or a camera pose with NaN is an `Err`.
pub fn non_finite_input_is_an_error(planner: &dyn Planner, fx: &PlannerFixture) {
    let mut g = fx.reachable;
    g.translation.x = f64::NAN;
    assert!(
        fx.plan(planner, &set(&[g])).is_err(),
        "{}: a NaN grasp must be an Err",
        planner.name()
    );
    let mut cam = fx.camera_to_base;
    cam.translation.vector.y = f64::NAN;
    let grasps = set(std::slice::from_ref(&fx.reachable));
    let r = planner.plan(&PlanRequest {
        grasps: &grasps,
        camera_to_base: &cam,
        state: &fx.state,
        scene: &fx.scene,
    });
    assert!(
        r.is_err(),
        "{}: a NaN camera pose must be an Err",
        planner.name()
    );
}

/// One `#[test]` per check of the planner conformance kit:
/// `planner_conformance!(module_name, constructor_expr, fixture_expr)`.
#[macro_export]
macro_rules! planner_conformance {
    ($name:ident, $ctor:expr, $fixture:expr) => {
        #[allow(non_snake_case)]
        mod $name {
            #[allow(unused_imports)]
            use super::*;
            fn run(check: fn(&dyn $crate::Planner, &$crate::conformance::PlannerFixture)) {
                let planner: ::std::boxed::Box<dyn $crate::Planner> = ::std::boxed::Box::new($ctor);
                let fixture: $crate::conformance::PlannerFixture = $fixture;
                check(&*planner, &fixture);
            }
            #[test]
            fn has_a_name() {
                run($crate::conformance::has_a_name);
            }
            #[test]
            fn empty_set_is_no_grasps() {
                run($crate::conformance::empty_set_is_no_grasps);
            }
            #[test]
            fn plans_reachable_grasp() {
                run($crate::conformance::plans_reachable_grasp);
            }
            #[test]
            fn stays_within_limits() {
                run($crate::conformance::stays_within_limits);
            }
            #[test]
            fn is_continuous() {
                run($crate::conformance::is_continuous);
            }
            #[test]
            fn reaches_the_grasp() {
                run($crate::conformance::reaches_the_grasp);
            }
            #[test]
            fn unreachable_is_an_outcome() {
                run($crate::conformance::unreachable_is_an_outcome);
            }
            #[test]
            fn bad_state_is_an_error() {
                run($crate::conformance::bad_state_is_an_error);
            }
            #[test]
            fn non_finite_input_is_an_error() {
                run($crate::conformance::non_finite_input_is_an_error);
            }
        }
    };
}
