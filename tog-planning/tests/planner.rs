//! QpPlanner beyond the conformance kit: an obstacle between the start and the grasp is
//! avoided, every rejection says why, bad input is a typed error, the time
//! parameterisation keeps the acceleration limit, frames without extrinsics are refused.

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use tog_core::{CameraIntrinsics, DepthImage, Error, Grasp, GraspSet, Mask, RgbImage, RgbdFrame};
use tog_planning::robot::Geometry;
use tog_planning::{
    BoxObstacle, CheckOptions, GraspPlan, Obstacles, ParryChecker, Phase, PlanOutcome, PlanRequest,
    Planner, PlannerConfig, PlanningScene, QpPlanner, RejectReason, RobotCollider, RobotModel,
    RobotState, ShapeQuery, frame_extrinsics,
};

const HOME: [f64; 7] = tog_planning::UR5E_READY;
const TARGET: [f64; 3] = [-0.3, -0.5, 0.05];

fn state(q: &[f64]) -> RobotState {
    RobotState::of(&RobotModel::ur5e_2f85(), q)
}

/// A top-down grasp (approach −z, closing y) at `p`, base frame.
fn top_down(p: [f64; 3], width: f64) -> Grasp {
    let mut g = Grasp::from_pose(&Isometry3::identity(), width, 0.02, 1.0);
    g.rotation = Matrix3::from_columns(&[-Vector3::z(), Vector3::y(), -Vector3::x()]);
    g.translation = Vector3::from(p);
    g
}

fn table() -> BoxObstacle {
    BoxObstacle::new(
        "table",
        Isometry3::translation(-0.4, -0.4, -0.02),
        Vector3::new(0.3, 0.3, 0.02),
    )
}

fn scene(boxes: Vec<BoxObstacle>) -> PlanningScene {
    // the top of a 3 × 3 cm block under the grasp: the target
    let points: Vec<Point3<f64>> = (0..100)
        .map(|i| {
            Point3::new(
                TARGET[0] - 0.015 + (i % 10) as f64 * 0.003,
                TARGET[1] - 0.015 + (i / 10) as f64 * 0.003,
                0.06,
            )
        })
        .collect();
    PlanningScene {
        target_points: (0..points.len()).collect(),
        points,
        boxes,
    }
}

fn plan(planner: &QpPlanner, grasps: &[Grasp], scene: &PlanningScene) -> GraspPlan {
    let set: GraspSet = grasps.iter().cloned().collect();
    planner
        .plan(&PlanRequest {
            grasps: &set,
            camera_to_base: &Isometry3::identity(),
            state: &state(&HOME),
            scene,
        })
        .expect("a valid request")
}

/// Smallest distance from any collision shape of the robot at `q` to the box.
fn distance_to(robot: &RobotModel, q: &[f64], b: &BoxObstacle) -> f64 {
    let fk = robot.forward_kinematics(q).expect("fk");
    let bg = Geometry::Box {
        half_extents: b.half_extents,
    };
    let mut best = f64::INFINITY;
    for (l, link) in robot.links().iter().enumerate().skip(1) {
        for c in &link.collisions {
            let d = ParryChecker
                .proximity(&ShapeQuery {
                    a: &c.geometry,
                    pose_a: fk.poses[l] * c.origin,
                    b: &bg,
                    pose_b: b.pose,
                })
                .expect("primitives")
                .distance;
            best = best.min(d);
        }
    }
    best
}

#[test]
fn plan_goes_around_an_obstacle_between_start_and_grasp() {
    let planner = QpPlanner::ur5e_2f85();
    let robot = planner.robot().clone();
    let grasp = top_down([TARGET[0], TARGET[1], 0.035], 0.04);
    // without the obstacle: the straight joint-space line
    let free = plan(
        &planner,
        std::slice::from_ref(&grasp),
        &scene(vec![table()]),
    );
    assert!(free.is_planned(), "{:?}", free.rejections);
    let traj = free.trajectory.expect("planned");
    let q_pre = traj
        .points
        .iter()
        .rfind(|p| p.phase == Phase::ToPreGrasp)
        .expect("transit")
        .positions
        .clone();
    // a 10 cm post on the tcp's straight path, 30 % of the way to the pre-grasp
    let a = robot
        .link_pose(&HOME, "tcp")
        .expect("fk")
        .translation
        .vector;
    let b = robot
        .link_pose(&q_pre, "tcp")
        .expect("fk")
        .translation
        .vector;
    let c = a + (b - a) * 0.3;
    let post = BoxObstacle::new(
        "post",
        Isometry3::translation(c.x, c.y, 0.2),
        Vector3::new(0.05, 0.05, 0.1),
    );
    let straight_min = (0..=100)
        .map(|k| {
            let t = k as f64 / 100.0;
            let q: Vec<f64> = HOME
                .iter()
                .zip(&q_pre)
                .map(|(x, y)| x + (y - x) * t)
                .collect();
            distance_to(&robot, &q, &post)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(
        straight_min < 0.0,
        "the test needs the straight line to go through the post ({straight_min})"
    );
    let around = plan(
        &planner,
        std::slice::from_ref(&grasp),
        &scene(vec![table(), post.clone()]),
    );
    assert_eq!(
        around.outcome,
        PlanOutcome::Planned { grasp_index: 0 },
        "{:?}",
        around.rejections
    );
    let traj = around.trajectory.expect("planned");
    let closest = traj
        .points
        .iter()
        .map(|p| distance_to(&robot, &p.positions, &post))
        .fold(f64::INFINITY, f64::min);
    assert!(
        closest >= planner.config().collision_margin - 1e-9,
        "every waypoint keeps the margin from the post: closest {closest} m"
    );
    let transit = traj
        .points
        .iter()
        .filter(|p| p.phase == Phase::ToPreGrasp)
        .count();
    assert!(transit > 2, "a detour, not a single segment");
}

#[test]
fn every_rejection_says_why() {
    let planner = QpPlanner::ur5e_2f85();
    let inside = BoxObstacle::new(
        "crate",
        Isometry3::translation(0.3, 0.4, 0.1),
        Vector3::new(0.1, 0.1, 0.1),
    );
    let grasps = [
        top_down([TARGET[0], TARGET[1], 0.035], 0.12), // wider than 85 mm
        top_down([2.0, 0.0, 0.035], 0.04),             // 2 m away
        top_down([0.3, 0.4, 0.1], 0.04),               // inside the crate
        // from below, through the table: no collision-free pre-grasp
        {
            let mut g = top_down([TARGET[0], TARGET[1], 0.035], 0.04);
            g.rotation = Matrix3::from_columns(&[Vector3::z(), Vector3::y(), Vector3::x()]);
            g
        },
        top_down([TARGET[0], TARGET[1], 0.035], 0.04), // fine
    ];
    let out = plan(&planner, &grasps, &scene(vec![table(), inside]));
    assert_eq!(
        out.outcome,
        PlanOutcome::Planned { grasp_index: 4 },
        "{:?}",
        out.rejections
    );
    let reasons: Vec<&RejectReason> = out.rejections.iter().map(|r| &r.reason).collect();
    assert_eq!(
        out.rejections
            .iter()
            .map(|r| r.grasp_index)
            .collect::<Vec<_>>(),
        [0, 1, 2, 3]
    );
    assert!(matches!(reasons[0], RejectReason::TooWide { width } if (*width - 0.12).abs() < 1e-12));
    assert!(matches!(reasons[1], RejectReason::OutOfReach { distance } if *distance > 1.5));
    assert!(
        matches!(reasons[2], RejectReason::Collision { with, .. } if with.contains("crate")),
        "{:?}",
        reasons[2]
    );
    assert!(
        matches!(reasons[3], RejectReason::Collision { with, .. } if with.contains("table"))
            || matches!(reasons[3], RejectReason::IkFailed { .. }),
        "{:?}",
        reasons[3]
    );
    assert!(out.grasp.is_some() && out.tcp_goal.is_some());
}

#[test]
fn bad_input_is_a_typed_error() {
    let planner = QpPlanner::ur5e_2f85();
    let set: GraspSet = vec![top_down([TARGET[0], TARGET[1], 0.035], 0.04)]
        .into_iter()
        .collect();
    let sc = scene(vec![table()]);
    // a start outside the joint limits
    let mut q = HOME;
    q[2] = 4.0;
    let e = planner
        .plan(&PlanRequest {
            grasps: &set,
            camera_to_base: &Isometry3::identity(),
            state: &state(&q),
            scene: &sc,
        })
        .expect_err("elbow beyond ±π");
    assert!(e.to_string().contains("elbow_joint"), "{e}");
    // a start in collision with the table
    let mut low = HOME;
    low[1] = 0.3;
    let e = planner
        .plan(&PlanRequest {
            grasps: &set,
            camera_to_base: &Isometry3::identity(),
            state: &state(&low),
            scene: &sc,
        })
        .expect_err("arm through the table");
    assert!(e.to_string().contains("starts in collision"), "{e}");
    // a target index out of range
    let bad = PlanningScene {
        target_points: vec![10_000],
        ..sc.clone()
    };
    assert!(
        planner
            .plan(&PlanRequest {
                grasps: &set,
                camera_to_base: &Isometry3::identity(),
                state: &state(&HOME),
                scene: &bad,
            })
            .is_err()
    );
    // settings
    let cfg = PlannerConfig {
        velocity_scale: 1.5,
        ..PlannerConfig::default()
    };
    assert!(matches!(
        QpPlanner::new(RobotModel::ur5e_2f85(), cfg, Box::new(ParryChecker)),
        Err(Error::Config { .. })
    ));
    let cfg = PlannerConfig {
        finger_joint: Some("thumb".into()),
        ..PlannerConfig::default()
    };
    let e = QpPlanner::new(RobotModel::ur5e_2f85(), cfg, Box::new(ParryChecker))
        .expect_err("no such joint");
    assert!(
        e.to_string().contains("left_finger_joint"),
        "lists the joints: {e}"
    );
    let cfg: Result<PlannerConfig, _> = toml::from_str("lift_hieght = 0.2");
    assert!(cfg.is_err(), "unknown keys are refused");
}

#[test]
fn trajectory_keeps_velocity_and_acceleration_limits() {
    let planner = QpPlanner::ur5e_2f85();
    let out = plan(
        &planner,
        &[top_down([TARGET[0], TARGET[1], 0.035], 0.04)],
        &scene(vec![table()]),
    );
    let traj = out.trajectory.expect("planned");
    let limits = planner.robot().dof_limits();
    let a_max = planner.config().acceleration;
    let v_scale = planner.config().velocity_scale;
    let phases = [
        Phase::ToPreGrasp,
        Phase::Approach,
        Phase::Close,
        Phase::Lift,
        Phase::Retreat,
    ];
    for ph in phases {
        assert!(
            traj.points.iter().any(|p| p.phase == ph),
            "phase {ph:?} present"
        );
    }
    let mut order = traj
        .points
        .iter()
        .map(|p| phases.iter().position(|x| *x == p.phase));
    let mut last = 0;
    assert!(
        order.all(|i| {
            let i = i.expect("known phase");
            let ok = i >= last;
            last = i;
            ok
        }),
        "phases in order"
    );
    for p in &traj.points {
        for (d, l) in limits.iter().enumerate() {
            assert!(p.velocities[d].abs() <= l.velocity * v_scale * (1.0 + 1e-9));
        }
    }
    // joint-space phases are straight segments: the stated velocities change within
    // the acceleration limit (with the sampling step's rounding)
    for w in traj.points.windows(2) {
        if w[0].phase == w[1].phase && matches!(w[0].phase, Phase::ToPreGrasp | Phase::Retreat) {
            let dt = w[1].time - w[0].time;
            for d in 0..limits.len() {
                let acc = (w[1].velocities[d] - w[0].velocities[d]).abs() / dt;
                assert!(acc <= a_max * 1.001, "{acc} rad/s² at t = {}", w[0].time);
            }
        }
    }
    // rest at the phase boundaries
    let first = traj.points.first().expect("points");
    let end = traj.points.last().expect("points");
    assert!(
        first
            .velocities
            .iter()
            .chain(&end.velocities)
            .all(|v| v.abs() < 1e-12)
    );
    // the fingers open to the width plus the margin for the approach, close on the grasp
    let approach = traj
        .points
        .iter()
        .find(|p| p.phase == Phase::Approach)
        .expect("approach");
    let open = 0.04 + planner.config().opening_margin;
    assert!(
        (approach.gripper_width - open).abs() < 1e-9,
        "{} vs {open}",
        approach.gripper_width
    );
    let lift = traj
        .points
        .iter()
        .find(|p| p.phase == Phase::Lift)
        .expect("lift");
    assert!(
        (lift.gripper_width - 0.03).abs() < 1e-9,
        "closed to width − squeeze: {}",
        lift.gripper_width
    );
    // the lift raises the tcp by the lift height
    let robot = planner.robot();
    let lifted = traj
        .points
        .iter()
        .rfind(|p| p.phase == Phase::Lift)
        .expect("lift");
    let grasped = traj
        .points
        .iter()
        .rfind(|p| p.phase == Phase::Approach)
        .expect("approach");
    let up = robot
        .link_pose(&lifted.positions, "tcp")
        .expect("fk")
        .translation
        .vector
        - robot
            .link_pose(&grasped.positions, "tcp")
            .expect("fk")
            .translation
            .vector;
    assert!((up - Vector3::new(0.0, 0.0, 0.1)).norm() < 2e-3, "{up:?}");
}

#[test]
fn frames_need_extrinsics_and_give_a_base_frame_scene() {
    let k = CameraIntrinsics::new(60.0, 60.0, 32.0, 24.0, 64, 48).expect("valid");
    let depth = DepthImage::new(64, 48, vec![0.5; 64 * 48]).expect("valid");
    let rgb = RgbImage::new(64, 48, vec![0; 64 * 48 * 3]).expect("valid");
    let frame = RgbdFrame::new(rgb, depth, k).expect("consistent");
    let e = frame_extrinsics(&frame).expect_err("no extrinsics");
    assert!(e.to_string().contains("with_camera_to_base"), "{e}");
    assert!(PlanningScene::from_frame(&frame, None, vec![]).is_err());
    let cam = Isometry3::translation(0.0, 0.0, 1.0);
    let frame = frame.with_camera_to_base(cam);
    let mask = Mask::from_fn(64, 48, |u, v| u < 8 && v < 8);
    let sc = PlanningScene::from_frame(&frame, Some(&mask), vec![table()]).expect("valid");
    assert_eq!(sc.points.len(), 64 * 48);
    assert_eq!(sc.target_points.len(), 64);
    assert!(
        sc.points.iter().all(|p| (p.z - 1.5).abs() < 1e-9),
        "base frame"
    );
    let small = Mask::empty(8, 8);
    assert!(PlanningScene::from_frame(&frame, Some(&small), vec![]).is_err());
    // the same scene through the collider
    let robot = RobotModel::ur5e_2f85();
    let collider = RobotCollider::new(&robot, "tool0").expect("primitives");
    let obstacles = Obstacles::from_scene(&sc, 0.01).expect("valid");
    assert!(
        collider
            .first_collision(
                &ParryChecker,
                &HOME,
                &obstacles,
                &CheckOptions::default(),
                0.0
            )
            .expect("fk")
            .is_none(),
        "a plane 1.5 m up is clear of the arm at home"
    );
}

#[test]
fn fingers_open_less_where_a_neighbour_stands_close() {
    // a 3 cm grasp; a neighbour's side 36 mm from its centre, from 1 to 7 cm up. Opened by
    // the full 2 cm margin the 12 mm finger reaches 37 mm out and sweeps into it on the
    // approach; opened by 6 mm it stays at 30 mm, 6 mm clear (3 mm margin).
    let width = 0.03;
    let mut sc = scene(vec![table()]);
    for i in 0..21 {
        for k in 0..31 {
            sc.points.push(Point3::new(
                TARGET[0] - 0.02 + i as f64 * 0.002,
                TARGET[1] + 0.036,
                0.01 + k as f64 * 0.002,
            ));
        }
    }
    let config = |min_opening_margin| PlannerConfig {
        voxel: 0.002,
        min_opening_margin,
        ..PlannerConfig::default()
    };
    let planner = |m| {
        QpPlanner::new(RobotModel::ur5e_2f85(), config(m), Box::new(ParryChecker)).expect("valid")
    };
    let grasp = top_down([TARGET[0], TARGET[1], 0.05], width);
    let wide_only = plan(&planner(0.02), &[grasp], &sc);
    assert_eq!(wide_only.outcome, PlanOutcome::NoFeasibleGrasp);
    assert!(
        matches!(
            &wide_only.rejections[0].reason,
            RejectReason::Collision { with, .. } if with.contains("finger") && with.contains("scene cloud")
        ),
        "{:?}",
        wide_only.rejections
    );
    let out = plan(&planner(0.006), &[grasp], &sc);
    assert_eq!(
        out.outcome,
        PlanOutcome::Planned { grasp_index: 0 },
        "{:?}",
        out.rejections
    );
    let traj = out.trajectory.expect("planned");
    let finger = traj
        .joint_names
        .iter()
        .position(|n| n == "left_finger_joint")
        .expect("finger dof");
    let approach: Vec<f64> = traj
        .points
        .iter()
        .filter(|p| p.phase == Phase::Approach)
        .map(|p| p.positions[finger])
        .collect();
    assert!(!approach.is_empty());
    for v in approach {
        assert!((v - (width + 0.006) / 2.0).abs() < 1e-9, "finger at {v}");
    }
    assert!(
        QpPlanner::new(
            RobotModel::ur5e_2f85(),
            config(0.03),
            Box::new(ParryChecker)
        )
        .is_err(),
        "min_opening_margin above opening_margin is refused"
    );
}
