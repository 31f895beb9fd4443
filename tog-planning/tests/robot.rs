//! The robot model: the shipped UR5e + 2F-85 against the UR5e's published DH parameters,
//! Jacobians against finite differences, other URDFs, and malformed ones.

use nalgebra::{Isometry3, Matrix4, Rotation3, Vector3};
use proptest::prelude::*;
use tog_core::Error;
use tog_planning::{JointKind, RobotModel};

/// UR5e DH parameters (Universal Robots): d, a, alpha.
const D: [f64; 6] = [0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996];
const A: [f64; 6] = [0.0, -0.425, -0.3922, 0.0, 0.0, 0.0];
const ALPHA: [f64; 6] = [
    std::f64::consts::FRAC_PI_2,
    0.0,
    0.0,
    std::f64::consts::FRAC_PI_2,
    -std::f64::consts::FRAC_PI_2,
    0.0,
];

/// The flange pose by the textbook DH product `Π Rz(θ) Tz(d) Tx(a) Rx(α)`.
fn dh_flange(q: &[f64]) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    for i in 0..6 {
        let (st, ct) = q[i].sin_cos();
        let (sa, ca) = ALPHA[i].sin_cos();
        #[rustfmt::skip]
        let m = Matrix4::new(
            ct, -st * ca, st * sa, A[i] * ct,
            st, ct * ca, -ct * sa, A[i] * st,
            0.0, sa, ca, D[i],
            0.0, 0.0, 0.0, 1.0,
        );
        t *= m;
    }
    t
}

fn arm_q(q6: &[f64]) -> Vec<f64> {
    let mut q = q6.to_vec();
    q.push(0.0); // the finger
    q
}

#[test]
fn the_shipped_robot_loads_with_six_arm_joints_and_a_mimicked_gripper() {
    let r = RobotModel::ur5e_2f85();
    assert_eq!(
        r.dof_names(),
        [
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
            "left_finger_joint"
        ]
    );
    let lim = r.dof_limits();
    assert!(
        (lim[2].upper - std::f64::consts::PI).abs() < 1e-12,
        "elbow ±π"
    );
    assert!(
        (lim[0].upper - std::f64::consts::TAU).abs() < 1e-12,
        "others ±2π"
    );
    assert!(
        (lim[6].upper - 0.0425).abs() < 1e-12,
        "85 mm stroke, two fingers"
    );
    assert!(
        lim[..6]
            .iter()
            .all(|l| (l.velocity - std::f64::consts::PI).abs() < 1e-12)
    );
    let right = r
        .joints()
        .iter()
        .find(|j| j.name == "right_finger_joint")
        .expect("exists");
    assert_eq!(right.kind, JointKind::Prismatic);
    assert!(right.dof.is_none() && right.mimic.is_some());
    assert!(
        r.links()
            .iter()
            .filter(|l| l.name != "tool0" && l.name != "tcp")
            .all(|l| !l.collisions.is_empty())
    );
}

#[test]
fn the_zero_pose_is_the_hand_computed_one() {
    // at q = 0 the UR5e's flange is at (a2 + a3, -(d4 + d6), d1 - d5), pointing along -y
    let r = RobotModel::ur5e_2f85();
    let t = r.link_pose(&[0.0; 7], "tool0").expect("fk");
    let p = t.translation.vector;
    let want = Vector3::new(-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997);
    assert!((p - want).norm() < 1e-9, "{p:?} vs {want:?}");
    let z = t.rotation * Vector3::z();
    assert!((z - (-Vector3::y())).norm() < 1e-9, "flange z {z:?}");
    // the tcp is 14 cm further along the flange's z
    let tcp = r
        .link_pose(&[0.0; 7], "tcp")
        .expect("fk")
        .translation
        .vector;
    assert!((tcp - (want - Vector3::y() * 0.14)).norm() < 1e-9);
}

#[test]
fn the_fingers_open_symmetrically() {
    let r = RobotModel::ur5e_2f85();
    let mut q = vec![0.0; 7];
    q[6] = 0.04;
    let fk = r.forward_kinematics(&q).expect("fk");
    let l = fk.poses[r.link_index("left_finger").expect("link")];
    let rt = fk.poses[r.link_index("right_finger").expect("link")];
    assert!(((l.translation.vector - rt.translation.vector).norm() - 0.08).abs() < 1e-9);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn fk_matches_the_dh_parameters(q in prop::collection::vec(-3.1f64..3.1, 6)) {
        let r = RobotModel::ur5e_2f85();
        let t = r.link_pose(&arm_q(&q), "wrist_3_link").expect("fk").to_homogeneous();
        let want = dh_flange(&q);
        prop_assert!((t - want).abs().max() < 1e-9, "{} vs {}", t, want);
    }

    #[test]
    fn the_jacobian_matches_finite_differences(q in prop::collection::vec(-3.1f64..3.1, 7)) {
        let r = RobotModel::ur5e_2f85();
        let mut q = q;
        q[6] = q[6].abs() * 0.01;
        let jac = r.jacobian(&q, "tcp").expect("jacobian");
        let h = 1e-6;
        for i in 0..7 {
            let (mut a, mut b) = (q.clone(), q.clone());
            a[i] += h;
            b[i] -= h;
            let ta: Isometry3<f64> = r.link_pose(&a, "tcp").expect("fk");
            let tb: Isometry3<f64> = r.link_pose(&b, "tcp").expect("fk");
            let v = (ta.translation.vector - tb.translation.vector) / (2.0 * h);
            // the rotation vector of the small ΔR from its skew part (acos-based angles
            // lose precision near zero)
            let dr = Rotation3::from(ta.rotation * tb.rotation.inverse()).into_inner();
            let skew = (dr - dr.transpose()) / 2.0;
            let w = Vector3::new(skew[(2, 1)], skew[(0, 2)], skew[(1, 0)]) / (2.0 * h);
            let col = jac.column(i);
            let (lin, ang) = (col.fixed_rows::<3>(0).into_owned(), col.fixed_rows::<3>(3).into_owned());
            prop_assert!((lin - v).norm() < 1e-6, "joint {} linear {} vs {}", i, lin, v);
            prop_assert!((ang - w).norm() < 1e-6, "joint {} angular {} vs {}", i, ang, w);
        }
    }
}

const PLANAR: &str = r#"
<robot name="planar">
  <link name="base"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="tip"/>
  <joint name="j1" type="continuous">
    <parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="tool" type="fixed">
    <parent link="l2"/><child link="tip"/><origin xyz="0.3 0 0"/>
  </joint>
</robot>"#;

#[test]
fn any_serial_arm_loads() {
    let r = RobotModel::from_urdf_str(PLANAR, "planar").expect("valid");
    assert_eq!(r.dof(), 2);
    assert!(r.dof_limits()[0].upper.is_infinite());
    let (a, b) = (0.4f64, -0.9f64);
    let p = r.link_pose(&[a, b], "tip").expect("fk").translation.vector;
    let want = Vector3::new(
        0.5 * a.cos() + 0.3 * (a + b).cos(),
        0.5 * a.sin() + 0.3 * (a + b).sin(),
        0.0,
    );
    assert!((p - want).norm() < 1e-12);
}

#[test]
fn malformed_urdfs_and_bad_joint_vectors_are_typed_errors() {
    let cases = [
        ("not xml", "this is not a robot".to_string()),
        ("no links", "<robot name=\"x\"></robot>".to_string()),
        (
            "a missing link",
            PLANAR.replace("<child link=\"l2\"/>", "<child link=\"l9\"/>"),
        ),
        (
            "two roots",
            PLANAR.replace(
                "<link name=\"tip\"/>",
                "<link name=\"tip\"/><link name=\"stray\"/>",
            ),
        ),
        (
            "a zero axis",
            PLANAR.replace(
                "<axis xyz=\"0 0 1\"/>\n    <limit",
                "<axis xyz=\"0 0 0\"/>\n    <limit",
            ),
        ),
        (
            "bad limits",
            PLANAR.replace("lower=\"-2\" upper=\"2\"", "lower=\"2\" upper=\"-2\""),
        ),
        (
            "a floating joint",
            PLANAR.replace("type=\"continuous\"", "type=\"floating\""),
        ),
        (
            "a link with two parents",
            PLANAR.replace(
                "<parent link=\"l2\"/><child link=\"tip\"/>",
                "<parent link=\"l2\"/><child link=\"l1\"/>",
            ),
        ),
    ];
    for (what, text) in cases {
        match RobotModel::from_urdf_str(&text, what) {
            Err(Error::InvalidRobot { origin, reason }) => {
                assert_eq!(origin, what);
                assert!(!reason.is_empty());
            }
            other => panic!(
                "{what}: want InvalidRobot, got {:?}",
                other.map(|r| r.dof())
            ),
        }
    }
    let missing = RobotModel::from_urdf_file(std::path::Path::new("/nonexistent/robot.urdf"));
    assert!(matches!(missing, Err(Error::Io { .. })));
    let r = RobotModel::ur5e_2f85();
    for q in [vec![0.0; 3], vec![f64::NAN; 7]] {
        assert!(matches!(
            r.forward_kinematics(&q),
            Err(Error::InvalidArgument { .. })
        ));
    }
    assert!(matches!(
        r.jacobian(&[0.0; 7], "hand"),
        Err(Error::InvalidArgument { .. })
    ));
}
