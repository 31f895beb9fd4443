//! QP IK on the UR5e: reachable targets sampled by FK converge within 1 mm / 0.5°, joint
//! limits hold, unreachable and bad targets are outcomes or typed errors.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tog_core::Error;
use tog_planning::RobotModel;
use tog_planning::ik::{IkConfig, IkOutcome, QpIk};

/// A usual ready pose of the arm (elbow up, tool pointing down), finger closed.
const HOME: [f64; 7] = tog_planning::UR5E_READY;

fn random_reachable(rng: &mut ChaCha8Rng, robot: &RobotModel) -> (Vec<f64>, Isometry3<f64>) {
    // within ±1 rad of home on every arm joint: the same IK branch, as a planner asks
    let q: Vec<f64> = HOME
        .iter()
        .enumerate()
        .map(|(i, h)| {
            if i < 6 {
                h + rng.random_range(-1.0..1.0)
            } else {
                0.0
            }
        })
        .collect();
    let t = robot.link_pose(&q, "tcp").expect("fk");
    (q, t)
}

#[test]
fn reachable_targets_converge_from_home() {
    let robot = RobotModel::ur5e_2f85();
    let ik = QpIk::new(&robot, "tcp", IkConfig::default()).expect("valid");
    assert_eq!(
        ik.active_dofs(),
        [0, 1, 2, 3, 4, 5],
        "the finger does not move the tcp"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let n = 200;
    let mut ok = 0;
    for _ in 0..n {
        let (_, target) = random_reachable(&mut rng, &robot);
        let s = ik.solve(&target, &HOME, None).expect("valid input");
        if s.converged() {
            ok += 1;
            assert!(s.position_error <= 1e-3 && s.angle_error <= 0.5f64.to_radians());
            let reached = robot.link_pose(&s.q, "tcp").expect("fk");
            assert!((reached.translation.vector - target.translation.vector).norm() <= 1e-3);
        }
        let limits = robot.dof_limits();
        for (v, l) in s.q.iter().zip(&limits) {
            assert!(*v >= l.lower - 1e-12 && *v <= l.upper + 1e-12);
        }
        assert_eq!(s.q[6], 0.0, "inactive joints stay put");
    }
    assert!(ok * 100 >= n * 99, "{ok} of {n} converged");
}

#[test]
fn joint_limits_bind_and_the_qp_respects_them() {
    let robot = RobotModel::ur5e_2f85();
    // a target that needs the elbow beyond +π is reached by another branch or not at all,
    // never by leaving the limits; squeeze the elbow's limit to make the bound active
    let urdf = tog_planning::UR5E_2F85_URDF.replace(
        "lower=\"-3.141592653589793\" upper=\"3.141592653589793\"",
        "lower=\"-3.141592653589793\" upper=\"1.7\"",
    );
    let tight = RobotModel::from_urdf_str(&urdf, "tight elbow").expect("valid");
    let ik = QpIk::new(&tight, "tcp", IkConfig::default()).expect("valid");
    let mut q = HOME.to_vec();
    q[2] = 2.2;
    let target = robot.link_pose(&q, "tcp").expect("fk");
    let s = ik.solve(&target, &HOME, None).expect("valid");
    assert!(s.q[2] <= 1.7 + 1e-12, "elbow at {}", s.q[2]);
    assert!(s.qp_solves > 0, "the bound was active, so clarabel ran");
}

#[test]
fn unreachable_and_bad_targets() {
    let robot = RobotModel::ur5e_2f85();
    let ik = QpIk::new(&robot, "tcp", IkConfig::default()).expect("valid");
    let far = Isometry3::from_parts(Translation3::new(3.0, 0.0, 0.5), UnitQuaternion::identity());
    let s = ik.solve(&far, &HOME, None).expect("valid input");
    assert!(
        matches!(s.outcome, IkOutcome::MaxIterations | IkOutcome::Stalled),
        "{:?}",
        s.outcome
    );
    assert!(
        s.position_error > 1.0,
        "3 m away is out of reach: {}",
        s.position_error
    );
    let nan = Isometry3::from_parts(
        Translation3::from(Vector3::new(f64::NAN, 0.0, 0.0)),
        UnitQuaternion::identity(),
    );
    assert!(matches!(
        ik.solve(&nan, &HOME, None),
        Err(Error::InvalidArgument { .. })
    ));
    assert!(matches!(
        ik.solve(&far, &HOME[..3], None),
        Err(Error::InvalidArgument { .. })
    ));
    let mut outside = HOME.to_vec();
    outside[2] = 4.0;
    let s = ik.solve(&far, &outside, None).expect("valid input");
    assert!(
        matches!(s.outcome, IkOutcome::Infeasible { .. }),
        "{:?}",
        s.outcome
    );
    assert!(matches!(
        QpIk::new(&robot, "nowhere", IkConfig::default()),
        Err(Error::InvalidArgument { .. })
    ));
    assert!(matches!(
        QpIk::new(
            &robot,
            "tcp",
            IkConfig {
                dt: 0.0,
                ..IkConfig::default()
            }
        ),
        Err(Error::Config { .. })
    ));
}

#[test]
fn pose_error_is_finite_for_nearly_equal_rotations() {
    // a rotation matrix's acos((trace - 1) / 2) turns NaN when rounding lifts the trace
    // above 3; the IK's error must stay finite (and small) down to the last iterations
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..20_000 {
        let axis = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let base = UnitQuaternion::from_scaled_axis(axis * 3.0);
        let angle = 10f64.powf(rng.random_range(-9.0..-5.0));
        let tiny = UnitQuaternion::from_scaled_axis(axis.normalize() * angle);
        let a = Isometry3::from_parts(Translation3::new(0.4, 0.1, 0.2), base);
        let b = Isometry3::from_parts(Translation3::new(0.4, 0.1, 0.2), tiny * base);
        let e = tog_planning::ik::pose_error(&b, &a);
        assert!(e.iter().all(|v| v.is_finite()), "{e:?} for angle {angle}");
        let r = e.fixed_rows::<3>(3).norm();
        assert!(
            (r - angle).abs() < 1e-9,
            "rotation error {r} for angle {angle}"
        );
    }
}
