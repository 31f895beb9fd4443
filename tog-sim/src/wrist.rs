//! The wrist-mounted RGB-D camera and the observation pose it looks from.
//!
//! The camera is rigidly mounted on the gripper: its pose is `T_world←base · FK_tcp(q) ·
//! mount`, so it follows the arm. Before a pick the arm moves to an observation pose
//! ([`WristCamera::observation_pose`]): the camera ~0.55 m above the table, its optical
//! axis tilted 30° from the vertical towards the table centre, inside the range of views
//! the data engine renders for training (0.5–0.7 m, 20–40°). The frame the guidance and the
//! detector see is rendered from the DART-settled scene at that camera pose.
//!
//! The camera is not part of the robot's collision model (the planning URDF has no camera
//! link): it sits inside the gripper's bounding volume behind the fingers.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use tog_core::geometry::look_at;
use tog_core::{CameraIntrinsics, Error, Result};
use tog_planning::{IkConfig, QpIk, RobotModel, UR5E_READY};

/// A camera fixed to the robot's tcp.
#[derive(Clone, Debug, PartialEq)]
pub struct WristCamera {
    /// The sensor's intrinsics.
    pub intrinsics: CameraIntrinsics,
    /// `T_tcp←camera` (camera optical frame: x right, y down, z forward).
    pub mount: Isometry3<f64>,
    /// Link the camera is fixed to.
    pub link: String,
}

impl Default for WristCamera {
    /// A RealSense D435 (640 × 480) looking along the approach axis, 8 cm to the side of
    /// the fingers (tcp x) and 14 cm behind the fingertips, on the flange side.
    fn default() -> Self {
        Self {
            intrinsics: CameraIntrinsics::d435_640x480(),
            mount: Isometry3::from_parts(
                Translation3::new(0.08, 0.0, -0.14),
                UnitQuaternion::identity(),
            ),
            link: "tcp".into(),
        }
    }
}

/// Where the observation pose puts the camera (world = table frame, metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObservationView {
    /// Camera centre.
    pub eye: Point3<f64>,
    /// The point on the table the optical axis goes through.
    pub look: Point3<f64>,
}

impl Default for ObservationView {
    /// 0.55 m above the table, 0.32 m from the table centre towards the robot's left side:
    /// a 30° tilt.
    fn default() -> Self {
        let h: f64 = 0.55;
        let horizontal = h * 30f64.to_radians().tan();
        let dir = Vector3::new(-1.0, 1.0, 0.0).normalize();
        Self {
            eye: Point3::from(dir * horizontal + Vector3::z() * h),
            look: Point3::origin(),
        }
    }
}

impl WristCamera {
    /// `T_world←camera` for joints `q`, the robot's base at `base` (`T_world←base`).
    pub fn pose(
        &self,
        robot: &RobotModel,
        q: &[f64],
        base: &Isometry3<f64>,
    ) -> Result<Isometry3<f64>> {
        Ok(base * robot.link_pose(q, &self.link)? * self.mount)
    }

    /// Joints that put the camera at `view` (the camera's roll as the data engine's views:
    /// image x horizontal), solved with [`QpIk`] from the ready pose. Errors when the view
    /// is out of reach.
    pub fn observation_pose(
        &self,
        robot: &RobotModel,
        base: &Isometry3<f64>,
        view: &ObservationView,
    ) -> Result<Vec<f64>> {
        let camera = look_at(&view.eye, &view.look);
        let target = base.inverse() * camera * self.mount.inverse();
        let ik = QpIk::new(robot, &self.link, IkConfig::default())?;
        let q0: Vec<f64> = UR5E_READY
            .iter()
            .copied()
            .chain(std::iter::repeat(0.0))
            .take(robot.dof())
            .collect();
        let solution = ik.solve(&target, &q0, None)?;
        if !solution.converged() {
            return Err(Error::invalid_argument(
                "observation view",
                format!(
                    "the arm cannot put the camera at {:?} looking at {:?} ({:?}, {:.1} mm / {:.2}° off); \
                     move the view closer to the robot",
                    view.eye.coords.as_slice(),
                    view.look.coords.as_slice(),
                    solution.outcome,
                    solution.position_error * 1e3,
                    solution.angle_error.to_degrees()
                ),
            ));
        }
        Ok(solution.q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::robot_base_pose;

    #[test]
    fn the_observation_pose_puts_the_camera_where_asked() {
        let robot = RobotModel::ur5e_2f85();
        let base = robot_base_pose();
        let cam = WristCamera::default();
        let view = ObservationView::default();
        let q = cam
            .observation_pose(&robot, &base, &view)
            .expect("reachable");
        let pose = cam.pose(&robot, &q, &base).expect("fk");
        assert!(
            (pose.translation.vector - view.eye.coords).norm() < 2e-3,
            "{pose}"
        );
        let axis = pose.rotation * Vector3::z();
        let want = (view.look - view.eye).normalize();
        assert!(axis.angle(&want) < 1e-2, "{axis} vs {want}");
        // 0.55 m up, 30° from the vertical
        assert!((pose.translation.z - 0.55).abs() < 2e-3);
        assert!((axis.angle(&-Vector3::z()).to_degrees() - 30.0).abs() < 1.0);
        // within the joint limits
        for (v, l) in q.iter().zip(robot.dof_limits()) {
            assert!(*v >= l.lower - 1e-9 && *v <= l.upper + 1e-9);
        }
        // the camera follows the arm
        let mut q2 = q.clone();
        q2[0] += 0.1;
        let moved = cam.pose(&robot, &q2, &base).expect("fk");
        assert!((moved.translation.vector - pose.translation.vector).norm() > 0.02);
    }

    #[test]
    fn an_unreachable_view_is_an_error() {
        let robot = RobotModel::ur5e_2f85();
        let view = ObservationView {
            eye: Point3::new(2.0, 0.0, 0.5),
            look: Point3::origin(),
        };
        let err = WristCamera::default()
            .observation_pose(&robot, &robot_base_pose(), &view)
            .expect_err("out of reach");
        assert!(err.to_string().contains("cannot put the camera"), "{err}");
    }
}
