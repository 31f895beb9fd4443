//! The one place where nalgebra meets parry's glam-based math types.
//!
//! TOG's public API speaks nalgebra (`Isometry3<f64>`, `Point3<f64>`); parry3d-f64 0.31
//! speaks glam (`DVec3`, `DQuat`, `Pose3`). Convert here and nowhere else.

use nalgebra::{Isometry3, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};

/// nalgebra vector → parry vector.
pub fn to_parry_vector(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

/// nalgebra point → parry vector (parry uses vectors for points).
pub fn to_parry_point(p: &Point3<f64>) -> Vector {
    Vector::new(p.x, p.y, p.z)
}

/// parry vector → nalgebra vector.
pub fn from_parry_vector(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// parry vector → nalgebra point.
pub fn from_parry_point(v: Vector) -> Point3<f64> {
    Point3::new(v.x, v.y, v.z)
}

/// nalgebra isometry → parry pose.
pub fn to_parry_pose(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        to_parry_vector(&iso.translation.vector),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

/// parry pose → nalgebra isometry.
pub fn from_parry_pose(pose: &Pose) -> Isometry3<f64> {
    let r = pose.rotation;
    Isometry3::from_parts(
        Translation3::from(from_parry_vector(pose.translation)),
        UnitQuaternion::from_quaternion(Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}

/// Camera pose `T_world←camera` looking from `eye` at `target`, OpenCV axes (x right,
/// y down, z forward), with world +z appearing up in the image. Falls back to world x
/// as the image's right when looking straight down.
pub fn look_at(eye: &Point3<f64>, target: &Point3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let up = Vector3::z();
    let x = z.cross(&up).try_normalize(1e-9).unwrap_or_else(Vector3::x);
    let y = z.cross(&x);
    let r = Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn pose_round_trip_and_action_agree(
            axis in proptest::array::uniform3(-1.0f64..1.0),
            angle in -3.0f64..3.0,
            t in proptest::array::uniform3(-1.0f64..1.0),
            p in proptest::array::uniform3(-1.0f64..1.0),
        ) {
            let axis = Vector3::from(axis);
            prop_assume!(axis.norm() > 1e-3);
            let iso = Isometry3::new(Vector3::from(t), axis.normalize() * angle);
            let pose = to_parry_pose(&iso);
            let p = Point3::from(p);
            let a = iso.transform_point(&p);
            let b = from_parry_point(pose.transform_point(to_parry_point(&p)));
            prop_assert!((a - b).norm() < 1e-12);
            let back = from_parry_pose(&pose);
            prop_assert!((back.to_homogeneous() - iso.to_homogeneous()).amax() < 1e-12);
        }
    }
}
