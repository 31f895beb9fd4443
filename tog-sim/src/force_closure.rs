//! Two-contact force closure of a parallel-jaw grasp, the test GraspNet's labels and
//! graspnetAPI's evaluation (dex-net's `force_closure`) use.
//!
//! Each jaw touches the object at one soft-finger contact (a point contact with friction
//! plus torsional friction about the normal, so a two-contact grasp can resist torques
//! about the line between the contacts). Such a grasp is in force closure for a friction
//! coefficient μ when the line between the contacts lies inside both friction cones. The
//! cones are linearised with [`CONE_FACES`] faces (a regular pyramid inscribed in the
//! circular cone), as dex-net's `friction_cone` does, so a direction needs
//! `μ ≥ (tangential · face normal)_max / (normal · cos(π/faces))`.

use nalgebra::{Point3, Vector3};

/// Faces of the linearised friction cone.
pub const CONE_FACES: usize = 8;

/// The friction coefficients the labels are scored at: 0.1, 0.2, …, 1.2.
pub const FRICTION_STEPS: [f32; 12] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2];

/// A contact between a jaw and the object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Contact point.
    pub point: Point3<f64>,
    /// Outward unit surface normal at the point.
    pub normal: Vector3<f64>,
}

/// The smallest μ at which a force along `-direction` pushed into a contact with outward
/// `normal` lies in its [`CONE_FACES`]-face friction cone; `None` when the push does not
/// press into the surface at all. `direction` is the unit direction from the contact
/// out of the object along the closing line (the jaw pushes back along it).
pub fn required_friction(normal: &Vector3<f64>, direction: &Vector3<f64>) -> Option<f64> {
    let n = normal.normalize();
    let d = direction.normalize();
    let a = d.dot(&n);
    if a.is_nan() || a <= 1e-9 {
        return None;
    }
    let tangential = d - a * n;
    let (t1, t2) = tangent_basis(&n);
    let (p1, p2) = (tangential.dot(&t1) / a, tangential.dot(&t2) / a);
    let half = std::f64::consts::PI / CONE_FACES as f64;
    let worst = (0..CONE_FACES)
        .map(|k| {
            let phi = (2 * k + 1) as f64 * half;
            p1 * phi.cos() + p2 * phi.sin()
        })
        .fold(f64::NEG_INFINITY, f64::max);
    Some(worst.max(0.0) / half.cos())
}

/// The smallest friction coefficient at which the two contacts hold the object in force
/// closure (the line between them inside both linearised cones); `None` when a jaw does
/// not press into its contact or the contacts coincide.
pub fn antipodal_min_friction(c1: &Contact, c2: &Contact) -> Option<f64> {
    let line = c1.point - c2.point;
    let len = line.norm();
    if len.is_nan() || len <= 1e-9 {
        return None;
    }
    let d = line / len;
    // at c1 the jaw pushes along -d (towards c2): the outward direction is +d
    let mu1 = required_friction(&c1.normal, &d)?;
    let mu2 = required_friction(&c2.normal, &-d)?;
    Some(mu1.max(mu2))
}

/// GraspNet's score of a grasp needing friction `mu`: the smallest of
/// [`FRICTION_STEPS`] at which it holds, or `-1` when even 1.2 is not enough.
pub fn friction_score(mu: Option<f64>) -> f32 {
    match mu {
        Some(mu) => FRICTION_STEPS
            .iter()
            .copied()
            .find(|&s| f64::from(s) + 1e-9 >= mu)
            .unwrap_or(-1.0),
        None => -1.0,
    }
}

/// A fixed orthonormal tangent basis at a normal (the axis least aligned with `n`
/// crossed with it), so scores do not depend on call order.
pub fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = n.abs();
    let e = if a.x <= a.y && a.x <= a.z {
        Vector3::x()
    } else if a.y <= a.z {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let t1 = n.cross(&e).normalize();
    (t1, n.cross(&t1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contact(p: [f64; 3], n: [f64; 3]) -> Contact {
        Contact {
            point: Point3::from(p),
            normal: Vector3::from(n).normalize(),
        }
    }

    #[test]
    fn opposite_faces_need_no_friction() {
        let mu = antipodal_min_friction(
            &contact([0.02, 0.0, 0.0], [1.0, 0.0, 0.0]),
            &contact([-0.02, 0.0, 0.0], [-1.0, 0.0, 0.0]),
        );
        assert!(mu.expect("closes") < 1e-12);
        assert_eq!(friction_score(mu), 0.1);
    }

    #[test]
    fn tilted_normals_need_their_tangent_within_the_pyramid_bounds() {
        // normal tilted 30° from the line: the circular cone needs tan 30° = 0.577; the
        // inscribed 8-face pyramid needs between that and 0.577 / cos(22.5°) = 0.625
        let t = 30f64.to_radians();
        let mu = antipodal_min_friction(
            &contact([0.02, 0.0, 0.0], [t.cos(), t.sin(), 0.0]),
            &contact([-0.02, 0.0, 0.0], [-1.0, 0.0, 0.0]),
        )
        .expect("presses");
        assert!(mu >= t.tan() - 1e-12 && mu <= t.tan() / 22.5f64.to_radians().cos() + 1e-12);
        assert!(friction_score(Some(mu)) >= 0.6 && friction_score(Some(mu)) <= 0.7);
    }

    #[test]
    fn surfaces_facing_away_are_not_grasps() {
        // the normal at c1 points back towards c2: the jaw cannot press into it
        let mu = antipodal_min_friction(
            &contact([0.02, 0.0, 0.0], [-1.0, 0.0, 0.0]),
            &contact([-0.02, 0.0, 0.0], [-1.0, 0.0, 0.0]),
        );
        assert_eq!(mu, None);
        assert_eq!(friction_score(mu), -1.0);
        // 60° tilt needs tan 60° = 1.73 > 1.2
        let t = 60f64.to_radians();
        let mu = antipodal_min_friction(
            &contact([0.02, 0.0, 0.0], [t.cos(), 0.0, t.sin()]),
            &contact([-0.02, 0.0, 0.0], [-1.0, 0.0, 0.0]),
        );
        assert_eq!(friction_score(mu), -1.0);
    }
}
