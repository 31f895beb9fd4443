//! A URDF robot in DART: what DART makes of the file (its degrees of freedom, which it
//! drives as mimic actuators) and its forward kinematics, so the URDF tog-planning plans
//! with is checked to be the robot DART simulates.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use serde::Deserialize;
use tog_core::{Error, Result};

use super::call_json;

/// A degree of freedom as DART loaded it.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct DartDof {
    /// The joint's name.
    pub name: String,
    /// Position limits.
    pub lower: f64,
    /// Position limits.
    pub upper: f64,
    /// Velocity limit.
    pub velocity: f64,
    /// DART drives it as a mimic of another joint.
    pub mimic: bool,
}

/// [`robot_kinematics`]'s answer.
#[derive(Clone, Debug, PartialEq)]
pub struct DartKinematics {
    /// DART's degrees of freedom, root welded (no free joint).
    pub dofs: Vec<DartDof>,
    /// Body nodes.
    pub bodies: usize,
    /// Per configuration, `T_world←link` of each link asked for (world = the root).
    pub poses: Vec<BTreeMap<String, Isometry3<f64>>>,
}

#[derive(Deserialize)]
struct Reply {
    dofs: Vec<DartDof>,
    bodies: usize,
    poses: Vec<BTreeMap<String, Vec<f64>>>,
}

fn isometry(m: &[f64]) -> Result<Isometry3<f64>> {
    if m.len() != 16 {
        return Err(Error::Backend {
            name: "dartpy".into(),
            source: format!("a pose of {} values, not 16", m.len()).into(),
        });
    }
    let m = Matrix4::from_row_slice(m);
    let r = Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
    Ok(Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}

/// Loads `urdf` in DART (root welded to the world), sets each configuration's joint
/// positions by name, and returns the poses of `links`.
pub fn robot_kinematics(
    urdf: &str,
    configurations: &[BTreeMap<String, f64>],
    links: &[&str],
) -> Result<DartKinematics> {
    let spec = serde_json::json!({
        "urdf": urdf,
        "configurations": configurations,
        "links": links,
    });
    let reply: Reply = serde_json::from_str(&call_json("robot_kinematics", &spec.to_string())?)
        .map_err(|e| Error::Backend {
            name: "dartpy".into(),
            source: format!("robot_kinematics replied with bad JSON: {e}").into(),
        })?;
    let poses = reply
        .poses
        .into_iter()
        .map(|m| {
            m.into_iter()
                .map(|(k, v)| Ok((k, isometry(&v)?)))
                .collect::<Result<BTreeMap<_, _>>>()
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(DartKinematics {
        dofs: reply.dofs,
        bodies: reply.bodies,
        poses,
    })
}
