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

/// A scene of one red convex ellipsoid (id 0) with these semi-axes along its x, y and z,
/// sampled on `rings` + 1 polar rings about its x axis of 2 × `rings` points each, at
/// `pose` in the world.
fn lone_ellipsoid(
    semi_axes: [f64; 3],
    rings: u32,
    pose: tog::core::nalgebra::Isometry3<f64>,
) -> tog::sim::TabletopScene {
    use std::f64::consts::PI;
    use tog::core::nalgebra::Point3;
    use tog::sim::{ObjectShape, SceneObject, TabletopScene};
    let [a, b, c] = semi_axes;
    let mut points = Vec::new();
    for i in 0..=rings {
        let polar = PI * f64::from(i) / f64::from(rings);
        for j in 0..2 * rings {
            let azimuth = PI * f64::from(j) / f64::from(rings);
            points.push(Point3::new(
                a * polar.cos(),
                b * polar.sin() * azimuth.cos(),
                c * polar.sin() * azimuth.sin(),
            ));
        }
    }
    let shape = ObjectShape::convex(&points).expect("an ellipsoid's points span a volume");
    TabletopScene {
        seed: 0,
        objects: vec![SceneObject::new(
            0,
            shape,
            "ellipsoid",
            pose,
            ("red", [200, 40, 40]),
        )],
    }
}

/// Runs `plan` on object 0 of `scene` in DART, the UR5e + 2F-85 at the benchmark's base.
fn execute_on_table(
    scene: &tog::sim::TabletopScene,
    plan: &GraspPlan,
    params: &PickParams,
) -> PickReport {
    execute_plan(
        scene,
        0,
        plan,
        &RobotModel::ur5e_2f85(),
        UR5E_2F85_URDF,
        &robot_base_pose(),
        params,
    )
    .expect("DART runs")
}

/// Plans `grasp` (world frame) with only the table around: the scene's one object is
/// the target, and the planning scene has no cloud.
fn plan_alone_on_table(
    planner: &QpPlanner,
    scene: &tog::sim::TabletopScene,
    grasp: tog::core::Grasp,
) -> GraspPlan {
    use tog::planning::{PlanRequest, Planner, PlanningScene, RobotState};
    let world_to_base = robot_base_pose().inverse();
    let plan = planner
        .plan(&PlanRequest {
            grasps: &tog::core::GraspSet::from(vec![grasp]),
            camera_to_base: &world_to_base,
            state: &RobotState::of(planner.robot(), &common::HOME),
            scene: &PlanningScene {
                points: Vec::new(),
                boxes: vec![scene.table_obstacle(&world_to_base)],
                target_points: Vec::new(),
            },
        })
        .expect("a valid request");
    assert!(plan.is_planned(), "{:?}", plan.rejections);
    plan
}

/// A long ellipsoid held 3 cm off its centre touches each pad at one point. Without the
/// soft-finger torsion (`torsion_patch_radius` 0) it swings about the line between the
/// contacts as it is lifted, as DART's point contacts let it; with the default 5 mm
/// patches it stays as it was grasped and is held; with patches too small for its
/// weight's torque it turns.
#[test]
fn soft_finger_torsion_keeps_an_off_centre_grasp_from_swinging() {
    use std::f64::consts::FRAC_PI_2;
    use tog::core::Grasp;
    use tog::core::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
    use tog::sim::motion_in_hand;

    if !dart_or_skip("soft_finger_torsion_keeps_an_off_centre_grasp_from_swinging") {
        return;
    }
    // semi-axes 6 × 2.5 × 2.5 cm, long axis along the world's y, resting on the table
    let (a, b) = (0.06, 0.025);
    let pose = Isometry3::from_parts(
        Translation3::new(0.05, 0.0, b),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2),
    );
    let scene = lone_ellipsoid([a, b, b], 16, pose);
    // top-down, closing across it 3 cm from its centre, the fingertips 7 mm below its
    // widest section; the grasp in the world frame (the "camera" is the world)
    let grasp = Grasp::from_axes(
        &Point3::new(0.05, 0.03, 0.03),
        &-Vector3::z(),
        &Vector3::x(),
        0.07,
        0.012,
        1.0,
    )
    .expect("orthogonal axes");
    let plan = plan_alone_on_table(&planner(), &scene, grasp);
    let robot = RobotModel::ur5e_2f85();
    let run = |radius: f64| {
        let params = PickParams {
            torsion_patch_radius: radius,
            record: true,
            ..PickParams::default()
        };
        let report = execute_on_table(&scene, &plan, &params);
        let motion = motion_in_hand(&report, &plan, &robot, &robot_base_pose(), &scene, 0, "tcp")
            .expect("known target and link")
            .expect("poses kept after the lift began");
        (report, motion)
    };
    let (point_contacts, swung) = run(0.0);
    assert!(
        swung.max_rotation_deg > 10.0,
        "point contacts: {swung:?}, {:?}",
        point_contacts.outcome
    );
    let default_radius = PickParams::default().torsion_patch_radius;
    assert!(default_radius > 0.0);
    let (report, held) = run(default_radius);
    assert_eq!(report.outcome, PickOutcome::Success, "{report:?}");
    assert!(held.max_rotation_deg < 3.0, "{held:?}");
    assert!(held.after_lift_start > 1.0, "{held:?}");
    // a 0.5 mm patch holds ~10 mN·m against the ~28 mN·m of the weight 3 cm off the
    // line: the target slides round at that limit
    let (_, slid) = run(0.0005);
    assert!(slid.max_rotation_deg > 10.0, "{slid:?}");
}

/// `PickReport::finger_touches` says how squarely the pads met the target: a ball
/// grasped at its equator is pushed along the closing axis, one grasped with the
/// fingertips 15 mm above its centre is met by the fingertips' edges on its upper half,
/// where the surface normal points asin(15 / 30) = 30° off the axis.
#[test]
fn finger_touches_tell_a_square_contact_from_an_oblique_one() {
    use tog::core::Grasp;
    use tog::core::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

    if !dart_or_skip("finger_touches_tell_a_square_contact_from_an_oblique_one") {
        return;
    }
    let r = 0.03;
    let scene = lone_ellipsoid(
        [r; 3],
        24,
        Isometry3::from_parts(Translation3::new(0.05, 0.0, r), UnitQuaternion::identity()),
    );
    let planner = planner();
    // top-down, closing along x, the fingertips `tips` above the table
    let touches = |tips: f64| {
        let depth = 0.02;
        let grasp = Grasp::from_axes(
            &Point3::new(0.05, 0.0, tips + depth),
            &-Vector3::z(),
            &Vector3::x(),
            0.08,
            depth,
            1.0,
        )
        .expect("orthogonal axes");
        let plan = plan_alone_on_table(&planner, &scene, grasp);
        execute_on_table(&scene, &plan, &PickParams::default()).finger_touches
    };
    // the fingertips 1 cm below the centre: the pads' faces meet the equator
    let square = touches(r - 0.01);
    assert!(!square.is_empty(), "no finger pushed the ball");
    for (link, t) in &square {
        assert!(t.angle_deg < 8.0, "{link}: {t:?}");
        assert!(t.force > 0.0 && t.time > 0.0, "{link}: {t:?}");
    }
    // 15 mm above it: the fingertips' edges meet the upper half
    let oblique = touches(r + 0.015);
    assert!(!oblique.is_empty(), "no finger pushed the ball");
    for (link, t) in &oblique {
        assert!((20.0..40.0).contains(&t.angle_deg), "{link}: {t:?}");
    }
}

/// A negative or NaN soft-finger patch is a typed error that names the field, before
/// anything runs (no DART needed).
#[test]
fn a_bad_torsion_patch_radius_is_refused() {
    use tog::sim::{SceneParams, TabletopScene};
    let scene = TabletopScene::generate(0, &SceneParams::default()).expect("valid params");
    let plan = GraspPlan::failed(PlanOutcome::NoFeasibleGrasp, Vec::new());
    for r in [-0.001, f64::NAN, f64::INFINITY] {
        let params = PickParams {
            torsion_patch_radius: r,
            ..PickParams::default()
        };
        let err = execute_plan(
            &scene,
            0,
            &plan,
            &RobotModel::ur5e_2f85(),
            UR5E_2F85_URDF,
            &robot_base_pose(),
            &params,
        )
        .expect_err("a bad radius");
        assert!(err.to_string().contains("torsion_patch_radius"), "{err}");
    }
}
