//! Collision checking: the parry backend on known geometry, the robot collider, and
//! (feature `coal`) parry and coal agreeing on random primitive pairs.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tog_planning::robot::Geometry;
use tog_planning::{
    BoxObstacle, CheckOptions, CollisionChecker, Obstacle, ObstacleParams, Obstacles, ParryChecker,
    PlanningScene, RobotCollider, RobotModel, ShapeQuery, VoxelCloud,
};

const HOME: [f64; 7] = tog_planning::UR5E_READY;

fn random_shape(rng: &mut ChaCha8Rng) -> Geometry {
    let r = |rng: &mut ChaCha8Rng| rng.random_range(0.01..0.08);
    match rng.random_range(0..4) {
        0 => Geometry::Box {
            half_extents: Vector3::new(r(rng), r(rng), r(rng)),
        },
        1 => Geometry::Cylinder {
            radius: r(rng),
            length: 2.0 * r(rng),
        },
        2 => Geometry::Capsule {
            radius: r(rng),
            length: 2.0 * r(rng),
        },
        _ => Geometry::Sphere { radius: r(rng) },
    }
}

fn random_pose(rng: &mut ChaCha8Rng, spread: f64) -> Isometry3<f64> {
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let rot = UnitQuaternion::from_scaled_axis(axis * 2.0);
    Isometry3::from_parts(
        Translation3::new(
            rng.random_range(-spread..spread),
            rng.random_range(-spread..spread),
            rng.random_range(-spread..spread),
        ),
        rot,
    )
}

#[test]
fn parry_distances_of_known_pairs() {
    let b = Geometry::Box {
        half_extents: Vector3::new(0.1, 0.1, 0.1),
    };
    let s = Geometry::Sphere { radius: 0.05 };
    let c = Geometry::Cylinder {
        radius: 0.05,
        length: 0.4,
    };
    let q = |a, pa, bb, pb| ShapeQuery {
        a,
        pose_a: pa,
        b: bb,
        pose_b: pb,
    };
    let p = ParryChecker
        .proximities(&[
            q(
                &b,
                Isometry3::identity(),
                &s,
                Isometry3::translation(0.3, 0.0, 0.0),
            ),
            q(
                &b,
                Isometry3::identity(),
                &s,
                Isometry3::translation(0.12, 0.0, 0.0),
            ),
            // URDF cylinders run along z: its end is 0.2 above its centre
            q(
                &c,
                Isometry3::identity(),
                &s,
                Isometry3::translation(0.0, 0.0, 0.3),
            ),
            q(
                &c,
                Isometry3::identity(),
                &s,
                Isometry3::translation(0.0, 0.3, 0.0),
            ),
        ])
        .expect("primitives");
    assert!((p[0].distance - 0.15).abs() < 1e-9, "{:?}", p[0]);
    assert!((p[0].normal - Vector3::x()).norm() < 1e-9);
    assert!((p[0].point_a - Point3::new(0.1, 0.0, 0.0)).norm() < 1e-9);
    assert!(
        (p[1].distance + 0.03).abs() < 1e-9,
        "penetration: {:?}",
        p[1]
    );
    assert!((p[2].distance - 0.05).abs() < 1e-9, "{:?}", p[2]);
    assert!((p[3].distance - 0.2).abs() < 1e-9, "{:?}", p[3]);
    let mesh = Geometry::Mesh {
        filename: "x.stl".into(),
        scale: Vector3::repeat(1.0),
    };
    let e = ParryChecker
        .proximities(&[q(&mesh, Isometry3::identity(), &s, Isometry3::identity())])
        .expect_err("meshes are not primitives");
    assert!(e.to_string().contains("primitive"), "{e}");
}

#[test]
fn robot_is_free_at_home_and_hits_a_box_through_its_wrist() {
    let robot = RobotModel::ur5e_2f85();
    let collider = RobotCollider::new(&robot, "tool0").expect("primitives only");
    assert!(
        !collider.self_pairs().is_empty(),
        "the arm's non-adjacent links are checked"
    );
    assert!(
        collider
            .self_pairs()
            .iter()
            .all(|(a, b)| !(a.contains("finger") && b.contains("finger"))),
        "the two fingers are siblings on the gripper and may touch"
    );
    let none = Obstacles::default();
    let hit = collider
        .first_collision(&ParryChecker, &HOME, &none, &CheckOptions::default(), 0.0)
        .expect("fk");
    assert!(hit.is_none(), "home is free of self-collision: {hit:?}");
    let wrist = robot.link_pose(&HOME, "wrist_2_link").expect("link");
    let obstacles = Obstacles {
        boxes: vec![BoxObstacle::new(
            "crate",
            wrist,
            Vector3::new(0.02, 0.02, 0.02),
        )],
        ..Obstacles::default()
    };
    let hit = collider
        .first_collision(
            &ParryChecker,
            &HOME,
            &obstacles,
            &CheckOptions::default(),
            0.0,
        )
        .expect("fk")
        .expect("a box at the wrist collides");
    assert_eq!(hit.with, Obstacle::Box(0));
    assert!(hit.proximity.distance < 0.0);
    assert!(collider.describe(&hit, &obstacles).contains("vs crate"));
    // folding the elbow onto the upper arm is a self-collision
    let mut folded = HOME;
    folded[2] = 3.1;
    let hit = collider
        .first_collision(&ParryChecker, &folded, &none, &CheckOptions::default(), 0.0)
        .expect("fk");
    assert!(
        matches!(hit, Some(ref h) if matches!(h.with, Obstacle::Link(_))),
        "elbow at 3.1 rad folds the forearm into the upper arm: {hit:?}"
    );
}

#[test]
fn cloud_voxels_and_the_target_are_separate_obstacles() {
    let robot = RobotModel::ur5e_2f85();
    let collider = RobotCollider::new(&robot, "tool0").expect("primitives only");
    let tcp = robot.link_pose(&HOME, "tcp").expect("link");
    // a point between the (closed) fingertips, and one at the forearm
    let forearm = robot.link_pose(&HOME, "forearm_link").expect("link");
    let scene = PlanningScene {
        points: vec![
            Point3::from(tcp.translation.vector),
            Point3::from(forearm.translation.vector) + Vector3::new(0.0, 0.0, 0.0),
        ],
        boxes: Vec::new(),
        target_points: vec![0],
    };
    let obstacles = Obstacles::from_scene(&scene, 0.01).expect("valid");
    assert_eq!((obstacles.cloud.len(), obstacles.target.len()), (1, 1));
    let fk = robot.forward_kinematics(&HOME).expect("fk");
    let opts = CheckOptions {
        max_distance: 0.0,
        ..CheckOptions::default()
    };
    let hits = collider
        .hits(&ParryChecker, &fk, &obstacles, &opts)
        .expect("hits");
    assert!(hits.iter().any(|h| h.with == Obstacle::Target));
    assert!(hits.iter().any(|h| h.with == Obstacle::Cloud));
    let grasping = CheckOptions {
        gripper_vs_target: false,
        ..opts
    };
    let hits = collider
        .hits(&ParryChecker, &fk, &obstacles, &grasping)
        .expect("hits");
    assert!(
        hits.iter().all(|h| h.with != Obstacle::Target),
        "the fingers may touch the target while grasping: {hits:?}"
    );
    let bad = PlanningScene {
        target_points: vec![5],
        ..scene
    };
    assert!(
        Obstacles::from_scene(&bad, 0.01).is_err(),
        "index out of range"
    );
    assert!(VoxelCloud::new(Vec::new(), 0.0).is_err(), "zero voxel size");
    assert!(
        VoxelCloud::new(Vec::new(), f64::NAN).is_err(),
        "NaN voxel size"
    );
}

#[test]
fn voxel_balls_sit_on_the_observed_surface() {
    // a flat patch at z = 0.0012, inside the voxel [0, 0.01)³: the grid centre would put
    // the ball at z = 0.005, 3.8 mm above the surface; its points' mean keeps it on it
    let patch: Vec<Point3<f64>> = (0..5)
        .flat_map(|i| {
            (0..5).map(move |j| {
                Point3::new(0.001 + 0.002 * i as f64, 0.001 + 0.002 * j as f64, 0.0012)
            })
        })
        .collect();
    let lone = Point3::new(0.034, 0.021, 0.0);
    let cloud = VoxelCloud::new(
        patch
            .iter()
            .copied()
            .chain([lone, Point3::new(f64::NAN, 0.0, 0.0)]),
        0.01,
    )
    .expect("valid");
    assert_eq!(
        cloud.len(),
        2,
        "one ball per occupied voxel, the NaN point skipped"
    );
    let c = cloud.centres()[0];
    assert!(
        (c - Point3::new(0.005, 0.005, 0.0012)).norm() < 1e-12,
        "{c}"
    );
    assert!((cloud.centres()[1] - lone).norm() < 1e-12);
    assert_eq!(
        cloud.within(&Point3::new(0.005, 0.005, 0.004), 0.003),
        vec![0]
    );
}

#[cfg(feature = "coal")]
#[test]
fn parry_and_coal_agree() {
    use tog_planning::coal::CoalChecker;
    let coal = match CoalChecker::new() {
        Ok(c) => c,
        Err(e) => {
            if std::env::var("TOG_REQUIRE_DART").is_ok_and(|v| v == "1") {
                panic!("TOG_REQUIRE_DART=1 but coal is unavailable: {e}");
            }
            eprintln!("skipped parry_and_coal_agree: {e}");
            return;
        }
    };
    assert_eq!(coal.version(), "3.0.3");
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let shapes: Vec<(Geometry, Geometry, Isometry3<f64>, Isometry3<f64>)> = (0..2000)
        .map(|_| {
            (
                random_shape(&mut rng),
                random_shape(&mut rng),
                random_pose(&mut rng, 0.02),
                random_pose(&mut rng, 0.15),
            )
        })
        .collect();
    let queries: Vec<ShapeQuery<'_>> = shapes
        .iter()
        .map(|(a, b, pa, pb)| ShapeQuery {
            a,
            pose_a: *pa,
            b,
            pose_b: *pb,
        })
        .collect();
    let p = ParryChecker.proximities(&queries).expect("parry");
    let c = coal.proximities(&queries).expect("coal");
    let (mut separated, mut penetrating, mut worst) = (0, 0, 0.0f64);
    for (i, (x, y)) in p.iter().zip(&c).enumerate() {
        if x.distance > 1e-4 {
            separated += 1;
            let d = (x.distance - y.distance).abs();
            worst = worst.max(d);
            assert!(
                d <= 1e-6,
                "pair {i} ({:?} vs {:?}): parry {} coal {}",
                queries[i].a,
                queries[i].b,
                x.distance,
                y.distance
            );
        } else if x.distance < -1e-4 {
            penetrating += 1;
            assert!(
                y.distance < 0.0,
                "pair {i}: parry penetrates by {} but coal says {}",
                -x.distance,
                y.distance
            );
        }
    }
    eprintln!(
        "{separated} separated pairs (worst |parry − coal| {worst:.2e} m), {penetrating} penetrating"
    );
    assert!(
        separated > 300 && penetrating > 300,
        "both kinds are covered"
    );
}

#[test]
fn points_next_to_the_target_join_it_when_dilated() {
    let scene = PlanningScene {
        points: vec![
            Point3::new(0.5, 0.0, 0.05),   // target
            Point3::new(0.505, 0.0, 0.05), // 5 mm off: the mask's missed boundary
            Point3::new(0.53, 0.0, 0.05),  // 3 cm off: a neighbour
        ],
        boxes: Vec::new(),
        target_points: vec![0],
    };
    let plain = Obstacles::from_scene(&scene, 0.002).expect("valid");
    assert_eq!((plain.target.len(), plain.cloud.len()), (1, 2));
    let dilated = Obstacles::from_scene_dilated(&scene, 0.002, 0.01).expect("valid");
    assert_eq!((dilated.target.len(), dilated.cloud.len()), (2, 1));
    assert!(Obstacles::from_scene_dilated(&scene, 0.002, f64::NAN).is_err());
}

#[test]
fn points_on_a_known_box_are_left_to_the_box() {
    // the table's top at z = 0, its noisy surface points within ±3 mm, an object 2 cm up
    let table = BoxObstacle::new(
        "table",
        Isometry3::translation(0.5, 0.0, -0.025),
        Vector3::new(0.5, 0.5, 0.025),
    );
    let scene = PlanningScene {
        points: vec![
            Point3::new(0.40, 0.00, 0.003),
            Point3::new(0.42, 0.05, -0.002),
            Point3::new(0.45, -0.05, 0.0),
            Point3::new(0.50, 0.00, 0.02),  // a neighbour's side
            Point3::new(1.20, 0.00, 0.001), // beyond the table's edge: not explained
            Point3::new(0.60, 0.00, 0.002), // the target's, kept whatever its height
        ],
        boxes: vec![table],
        target_points: vec![5],
    };
    let params = |box_tolerance| ObstacleParams {
        voxel: 0.002,
        target_dilation: 0.0,
        box_tolerance,
    };
    let kept = Obstacles::from_scene_with(&scene, &params(0.0)).expect("valid");
    assert_eq!((kept.cloud.len(), kept.target.len()), (5, 1));
    let left = Obstacles::from_scene_with(&scene, &params(0.005)).expect("valid");
    assert_eq!((left.cloud.len(), left.target.len()), (2, 1));
    let mut heights: Vec<f64> = left.cloud.centres().iter().map(|c| c.z).collect();
    heights.sort_by(f64::total_cmp);
    assert!(heights[0] < 0.003 && heights[1] > 0.015, "{heights:?}");
    assert!(Obstacles::from_scene_with(&scene, &params(-1.0)).is_err());
    assert!(Obstacles::from_scene_with(&scene, &params(f64::NAN)).is_err());
}
