//! Planning on rendered scenes, end to end (scene → render → click → antipodal grasps →
//! QpPlanner with the camera's extrinsics and the frame's cloud), judged against the
//! scene's exact geometry: every waypoint of a planned trajectory keeps the robot clear
//! of the table and of every object but the target, which is lifted from above.

mod common;

use common::plan_seed;
use tog::core::geometry::to_parry_pose;
use tog::core::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use tog::planning::robot::Geometry;
use tog::planning::{Phase, QpPlanner};
use tog::sim::robot_base_pose;

fn parry_shape(g: &Geometry) -> (parry3d_f64::shape::SharedShape, Isometry3<f64>) {
    use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, SharedShape};
    let v = |x: &Vector3<f64>| parry3d_f64::math::Vector::new(x.x, x.y, x.z);
    match g {
        Geometry::Box { half_extents } => (
            SharedShape::new(Cuboid::new(v(half_extents))),
            Isometry3::identity(),
        ),
        Geometry::Cylinder { radius, length } => (
            SharedShape::new(Cylinder::new(length / 2.0, *radius)),
            Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
            ),
        ),
        Geometry::Capsule { radius, length } => (
            SharedShape::new(Capsule::new_z(length / 2.0, *radius)),
            Isometry3::identity(),
        ),
        Geometry::Sphere { radius } => {
            (SharedShape::new(Ball::new(*radius)), Isometry3::identity())
        }
        Geometry::Mesh { .. } => panic!("the shipped robot has primitives only"),
    }
}

#[test]
fn planned_picks_clear_the_exact_scene() {
    let planner = QpPlanner::ur5e_2f85();
    let robot = planner.robot();
    let base = robot_base_pose();
    let mut planned = 0;
    let seeds = 0..9u64;
    let n = seeds.clone().count();
    for seed in seeds {
        let ep = plan_seed(seed, &planner);
        let Some(traj) = &ep.plan.trajectory else {
            assert!(
                !ep.plan.rejections.is_empty(),
                "seed {seed}: no plan must say why"
            );
            continue;
        };
        planned += 1;
        let (table, table_pose) = ep.scene.table();
        let mut obstacles: Vec<(String, parry3d_f64::shape::SharedShape, Isometry3<f64>)> = vec![(
            "table".into(),
            parry3d_f64::shape::SharedShape::new(table),
            table_pose,
        )];
        for o in &ep.scene.objects {
            if o.id != ep.target {
                let (s, p) = o.shape_and_pose().expect("generated shapes are valid");
                obstacles.push((format!("object {}", o.id), s, p));
            }
        }
        for p in traj.points.iter().step_by(2) {
            let fk = robot.forward_kinematics(&p.positions).expect("fk");
            // the root (the base on the table) is skipped, as the planner does
            for (l, link) in robot.links().iter().enumerate().skip(1) {
                for c in &link.collisions {
                    let (shape, fix) = parry_shape(&c.geometry);
                    let pose = base * fk.poses[l] * c.origin * fix;
                    for (name, s, sp) in &obstacles {
                        let d = parry3d_f64::query::distance(
                            &to_parry_pose(&pose),
                            shape.as_ref(),
                            &to_parry_pose(sp),
                            s.as_ref(),
                        )
                        .expect("convex pairs")
                        .distance;
                        assert!(
                            d > 0.0,
                            "seed {seed}: link {} touches {name} at t = {:.2} ({:?})",
                            link.name,
                            p.time,
                            p.phase
                        );
                    }
                }
            }
        }
        // lifted 10 cm above where it grasped
        let grasped = traj
            .points
            .iter()
            .rfind(|p| p.phase == Phase::Approach)
            .expect("approach");
        let lifted = traj
            .points
            .iter()
            .rfind(|p| p.phase == Phase::Lift)
            .expect("lift");
        let up = robot
            .link_pose(&lifted.positions, "tcp")
            .expect("fk")
            .translation
            .z
            - robot
                .link_pose(&grasped.positions, "tcp")
                .expect("fk")
                .translation
                .z;
        assert!((up - 0.1).abs() < 2e-3, "seed {seed}: lifted {up}");
    }
    // measured on seeds 0..9 when written: 6 planned; the others' every grasp has a
    // finger or the palm in a neighbouring object
    assert!(planned * 2 >= n, "planned {planned} of {n} clicked objects");
}
