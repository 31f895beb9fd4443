//! The URDF tog-planning plans with is the robot DART simulates: DART loads the shipped
//! UR5e + 2F-85 with the same joints, limits and mimic finger, and its forward kinematics
//! agrees with tog-planning's to 1e-9 on random configurations.

#![cfg(feature = "dart")]

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tog_planning::{RobotModel, UR5E_2F85_URDF};
use tog_sim::dart::robot::robot_kinematics;
use tog_sim::dart_or_skip;

#[test]
fn dart_loads_the_shipped_urdf_with_the_same_kinematics() {
    if !dart_or_skip("dart_loads_the_shipped_urdf_with_the_same_kinematics") {
        return;
    }
    let robot = RobotModel::ur5e_2f85();
    let limits = robot.dof_limits();
    let names = robot.dof_names();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let qs: Vec<Vec<f64>> = (0..20)
        .map(|_| {
            limits
                .iter()
                .map(|l| rng.random_range(l.lower.max(-3.2)..l.upper.min(3.2)))
                .collect()
        })
        .collect();
    let configurations: Vec<BTreeMap<String, f64>> = qs
        .iter()
        .map(|q| {
            let mut m: BTreeMap<String, f64> = names
                .iter()
                .map(|n| n.to_string())
                .zip(q.iter().copied())
                .collect();
            // DART keeps the mimic finger as a dof of its own, driven by its actuator
            m.insert("right_finger_joint".into(), q[6]);
            m
        })
        .collect();
    let links: Vec<&str> = robot.links().iter().map(|l| l.name.as_str()).collect();
    let dart = robot_kinematics(UR5E_2F85_URDF, &configurations, &links).expect("DART loads it");
    assert_eq!(dart.bodies, robot.links().len());
    let dart_names: Vec<&str> = dart.dofs.iter().map(|d| d.name.as_str()).collect();
    assert_eq!(
        dart_names,
        [
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
            "left_finger_joint",
            "right_finger_joint"
        ]
    );
    for (d, l) in dart.dofs.iter().take(7).zip(&limits) {
        assert!(
            (d.lower - l.lower).abs() < 1e-12 && (d.upper - l.upper).abs() < 1e-12,
            "{d:?}"
        );
        assert!((d.velocity - l.velocity).abs() < 1e-12, "{d:?}");
        assert!(!d.mimic, "{d:?}");
    }
    assert!(
        dart.dofs[7].mimic,
        "the right finger mimics the left: {:?}",
        dart.dofs[7]
    );
    let mut worst = 0.0f64;
    for (q, poses) in qs.iter().zip(&dart.poses) {
        let fk = robot.forward_kinematics(q).expect("fk");
        for (i, link) in robot.links().iter().enumerate() {
            let d = poses[&link.name];
            let ours = fk.poses[i];
            let e = (d.translation.vector - ours.translation.vector).norm()
                + d.rotation.angle_to(&ours.rotation);
            worst = worst.max(e);
        }
    }
    assert!(worst < 1e-9, "DART and tog-planning disagree by {worst}");
}
