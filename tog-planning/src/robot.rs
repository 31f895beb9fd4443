//! Robot models from URDF (read with urdf-rs): a kinematic tree of links and joints,
//! forward kinematics of every link and the geometric Jacobian of any link.
//!
//! Any tree of revolute, continuous, prismatic and fixed joints loads, not only our
//! UR5e + 2F-85 ([`RobotModel::ur5e_2f85`], `assets/ur5e_2f85.urdf`). Mimic joints
//! follow their source joint (`multiplier · q + offset`) and are not degrees of freedom.
//! Floating, planar and spherical joints are refused with [`Error::InvalidRobot`], as is
//! anything that is not a tree (two roots, a link with two parents, a cycle, a joint
//! naming a link that does not exist).
//!
//! Conventions: a joint's `origin` places its frame in the parent link's frame
//! (`xyz`, then `rpy` as URDF: `R = Rz(yaw) · Ry(pitch) · Rx(roll)`); the child link's
//! frame is the joint frame moved by the joint value (a rotation about `axis` by `q`
//! radians, or a translation along it by `q` metres). Poses are `T_base←link`, where the
//! base is the root link's frame. Joint vectors `q` list the degrees of freedom in
//! [`RobotModel::dof_names`] order.

use std::path::Path;

use nalgebra::{Isometry3, Matrix6xX, Translation3, Unit, UnitQuaternion, Vector3};
use tog_core::{Error, Result};

/// The embedded UR5e + Robotiq 2F-85 description.
pub const UR5E_2F85_URDF: &str = include_str!("../assets/ur5e_2f85.urdf");

/// The shipped robot's ready pose (elbow up, tool pointing down, fingers closed), one
/// value per degree of freedom: the start of our examples, tests and benchmarks.
pub const UR5E_READY: [f64; 7] = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0, 0.0];

/// How a joint moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, within limits.
    Revolute,
    /// Rotation about the axis, unlimited.
    Continuous,
    /// Translation along the axis, within limits.
    Prismatic,
    /// No motion.
    Fixed,
}

/// Position and speed limits of a joint (radians or metres, per second).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lowest position (`-∞` for continuous joints).
    pub lower: f64,
    /// Highest position (`+∞` for continuous joints).
    pub upper: f64,
    /// Largest speed (`+∞` when the URDF gives none).
    pub velocity: f64,
    /// Largest force or torque, N or N·m (`+∞` when the URDF gives none).
    pub effort: f64,
}

/// A joint copying another's motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mimic {
    /// Degree of freedom it follows (index into `q`).
    pub dof: usize,
    /// `q_mimic = multiplier · q[dof] + offset`.
    pub multiplier: f64,
    /// See `multiplier`.
    pub offset: f64,
}

/// A joint of the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// URDF name.
    pub name: String,
    /// How it moves.
    pub kind: JointKind,
    /// Parent link index.
    pub parent: usize,
    /// Child link index.
    pub child: usize,
    /// Joint frame in the parent link's frame.
    pub origin: Isometry3<f64>,
    /// Motion axis in the joint frame (unit).
    pub axis: Unit<Vector3<f64>>,
    /// Limits.
    pub limits: JointLimits,
    /// Its degree of freedom (index into `q`), `None` for fixed and mimic joints.
    pub dof: Option<usize>,
    /// Set for a mimic joint.
    pub mimic: Option<Mimic>,
}

/// A primitive (or mesh) collision shape of a link.
#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    /// Box with these half extents, metres.
    Box {
        /// Half extents.
        half_extents: Vector3<f64>,
    },
    /// Cylinder along the shape frame's z.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Length.
        length: f64,
    },
    /// Capsule along z (`length` between the sphere centres).
    Capsule {
        /// Radius.
        radius: f64,
        /// Length.
        length: f64,
    },
    /// Sphere.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// A mesh file (not loaded here).
    Mesh {
        /// As written in the URDF.
        filename: String,
        /// Per-axis scale.
        scale: Vector3<f64>,
    },
}

/// One collision element of a link.
#[derive(Clone, Debug, PartialEq)]
pub struct Collision {
    /// Shape frame in the link frame.
    pub origin: Isometry3<f64>,
    /// The shape.
    pub geometry: Geometry,
}

/// A link of the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// URDF name.
    pub name: String,
    /// The joint whose child it is (`None` for the root).
    pub parent_joint: Option<usize>,
    /// Collision elements.
    pub collisions: Vec<Collision>,
}

/// A robot as a kinematic tree (see the [module docs](self)).
#[derive(Clone, Debug, PartialEq)]
pub struct RobotModel {
    name: String,
    /// Parents before children, the root first.
    links: Vec<Link>,
    joints: Vec<Joint>,
    /// Joint index of each degree of freedom.
    dofs: Vec<usize>,
}

/// Every link's pose for one joint vector.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkPoses {
    /// `T_base←link`, by link index.
    pub poses: Vec<Isometry3<f64>>,
    /// Each joint's frame (before its motion) in the base frame, by joint index.
    pub joint_frames: Vec<Isometry3<f64>>,
}

fn pose_of(p: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = p.xyz.0;
    let [r, pi, ya] = p.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, pi, ya),
    )
}

impl RobotModel {
    /// The UR5e + Robotiq 2F-85 shipped in `assets/ur5e_2f85.urdf`: six arm joints and
    /// the left finger (the right one mimics it), frames `base_link`, `tool0` (flange),
    /// `tcp` (between the fingertips, z = approach, y = closing direction).
    pub fn ur5e_2f85() -> Self {
        Self::from_urdf_str(UR5E_2F85_URDF, "ur5e_2f85.urdf")
            .expect("the embedded URDF is valid (tested)")
    }

    /// Reads a URDF file.
    pub fn from_urdf_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_urdf_str(&text, &path.display().to_string())
    }

    /// Parses URDF text; `origin` names it in errors.
    pub fn from_urdf_str(text: &str, origin: &str) -> Result<Self> {
        let bad = |reason: String| Error::InvalidRobot {
            origin: origin.to_string(),
            reason,
        };
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| bad(format!("not a readable URDF: {e}")))?;
        if robot.links.is_empty() {
            return Err(bad("it has no links".into()));
        }
        let index_of = |name: &str| robot.links.iter().position(|l| l.name == name);
        for (i, l) in robot.links.iter().enumerate() {
            if robot.links[..i].iter().any(|o| o.name == l.name) {
                return Err(bad(format!("two links are named `{}`", l.name)));
            }
        }
        // parent and child of every joint, by URDF link index
        let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
        let mut ends = Vec::with_capacity(robot.joints.len());
        for (j, joint) in robot.joints.iter().enumerate() {
            let find = |name: &str, role: &str| {
                index_of(name).ok_or_else(|| {
                    bad(format!(
                        "joint `{}` names {role} link `{name}`, which does not exist",
                        joint.name
                    ))
                })
            };
            let (p, c) = (
                find(&joint.parent.link, "parent")?,
                find(&joint.child.link, "child")?,
            );
            if let Some(other) = parent_joint[c] {
                return Err(bad(format!(
                    "link `{}` is the child of two joints (`{}` and `{}`); a URDF is a tree",
                    joint.child.link, robot.joints[other].name, joint.name
                )));
            }
            parent_joint[c] = Some(j);
            ends.push((p, c));
        }
        let roots: Vec<usize> = (0..robot.links.len())
            .filter(|&i| parent_joint[i].is_none())
            .collect();
        let root = match roots.as_slice() {
            [r] => *r,
            [] => {
                return Err(bad(
                    "every link has a parent: the joints form a cycle".into()
                ));
            }
            many => {
                return Err(bad(format!(
                    "{} root links ({}); connect them with joints so that one link is the base",
                    many.len(),
                    many.iter()
                        .map(|&i| robot.links[i].name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
        };
        // breadth-first from the root: parents before children
        let mut order = vec![root];
        let mut k = 0;
        while k < order.len() {
            let l = order[k];
            for &(p, c) in &ends {
                if p == l {
                    order.push(c);
                }
            }
            k += 1;
        }
        if order.len() != robot.links.len() {
            return Err(bad(
                "some links are not reachable from the root: the joints form a cycle".into(),
            ));
        }
        let new_index: Vec<usize> = {
            let mut v = vec![0; robot.links.len()];
            for (new, &old) in order.iter().enumerate() {
                v[old] = new;
            }
            v
        };
        // joints in the order of their child links; degrees of freedom in that order
        let mut joint_order: Vec<usize> = (0..robot.joints.len()).collect();
        joint_order.sort_by_key(|&j| new_index[ends[j].1]);
        let mut joints: Vec<Joint> = Vec::with_capacity(robot.joints.len());
        let mut dofs = Vec::new();
        for &j in &joint_order {
            let u = &robot.joints[j];
            let kind = match u.joint_type {
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                ref other => {
                    return Err(bad(format!(
                        "joint `{}` is {other:?}; only revolute, continuous, prismatic and fixed joints are supported",
                        u.name
                    )));
                }
            };
            let origin = pose_of(&u.origin);
            if !origin.translation.vector.iter().all(|v| v.is_finite())
                || !origin.rotation.coords.iter().all(|v| v.is_finite())
            {
                return Err(bad(format!("joint `{}` has a non-finite origin", u.name)));
            }
            let axis = if kind == JointKind::Fixed {
                Vector3::z_axis()
            } else {
                let a = Vector3::from(u.axis.xyz.0);
                Unit::try_new(a, 1e-9)
                    .filter(|a| a.iter().all(|v| v.is_finite()))
                    .ok_or_else(|| {
                        bad(format!(
                            "joint `{}` has a zero or non-finite axis {a:?}",
                            u.name
                        ))
                    })?
            };
            let l = &u.limit;
            let effort = |e: f64| if e > 0.0 { e } else { f64::INFINITY };
            let limits = match kind {
                JointKind::Continuous => JointLimits {
                    lower: f64::NEG_INFINITY,
                    upper: f64::INFINITY,
                    velocity: if l.velocity > 0.0 {
                        l.velocity
                    } else {
                        f64::INFINITY
                    },
                    effort: effort(l.effort),
                },
                JointKind::Fixed => JointLimits {
                    lower: 0.0,
                    upper: 0.0,
                    velocity: 0.0,
                    effort: 0.0,
                },
                _ => {
                    if !(l.lower.is_finite() && l.upper.is_finite() && l.lower <= l.upper) {
                        return Err(bad(format!(
                            "joint `{}` has limits [{}, {}]; a revolute or prismatic joint needs finite lower <= upper",
                            u.name, l.lower, l.upper
                        )));
                    }
                    JointLimits {
                        lower: l.lower,
                        upper: l.upper,
                        velocity: if l.velocity > 0.0 {
                            l.velocity
                        } else {
                            f64::INFINITY
                        },
                        effort: effort(l.effort),
                    }
                }
            };
            let dof = (kind != JointKind::Fixed && u.mimic.is_none()).then(|| {
                dofs.push(joints.len());
                dofs.len() - 1
            });
            let (p, c) = ends[j];
            joints.push(Joint {
                name: u.name.clone(),
                kind,
                parent: new_index[p],
                child: new_index[c],
                origin,
                axis,
                limits,
                dof,
                mimic: None,
            });
        }
        // mimic joints point at their source's degree of freedom
        for (k, &j) in joint_order.iter().enumerate() {
            let Some(m) = &robot.joints[j].mimic else {
                continue;
            };
            if joints[k].kind == JointKind::Fixed {
                continue;
            }
            let source = joints
                .iter()
                .find(|o| o.name == m.joint)
                .and_then(|o| o.dof)
                .ok_or_else(|| {
                    bad(format!(
                        "joint `{}` mimics `{}`, which is not a movable, non-mimic joint",
                        joints[k].name, m.joint
                    ))
                })?;
            joints[k].mimic = Some(Mimic {
                dof: source,
                multiplier: m.multiplier.unwrap_or(1.0),
                offset: m.offset.unwrap_or(0.0),
            });
        }
        let mut links: Vec<Link> = order
            .iter()
            .map(|&old| {
                let l = &robot.links[old];
                Ok(Link {
                    name: l.name.clone(),
                    parent_joint: None,
                    collisions: l
                        .collision
                        .iter()
                        .map(|c| {
                            Ok(Collision {
                                origin: pose_of(&c.origin),
                                geometry: geometry_of(&c.geometry)
                                    .map_err(|r| bad(format!("link `{}`: {r}", l.name)))?,
                            })
                        })
                        .collect::<Result<Vec<_>>>()?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        for (j, joint) in joints.iter().enumerate() {
            links[joint.child].parent_joint = Some(j);
        }
        Ok(Self {
            name: robot.name,
            links,
            joints,
            dofs,
        })
    }

    /// The robot's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Links, parents before children (index 0 is the base).
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// Joints, in the order of their child links.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Number of degrees of freedom (movable joints that mimic nothing).
    pub fn dof(&self) -> usize {
        self.dofs.len()
    }

    /// Names of the degrees of freedom, in `q` order.
    pub fn dof_names(&self) -> Vec<&str> {
        self.dofs
            .iter()
            .map(|&j| self.joints[j].name.as_str())
            .collect()
    }

    /// The joint of each degree of freedom.
    pub fn dof_joint(&self, dof: usize) -> Option<&Joint> {
        self.dofs.get(dof).map(|&j| &self.joints[j])
    }

    /// Limits of each degree of freedom, in `q` order.
    pub fn dof_limits(&self) -> Vec<JointLimits> {
        self.dofs.iter().map(|&j| self.joints[j].limits).collect()
    }

    /// Index of the link called `name`.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// The link index of `name`, or an error listing the links.
    pub fn require_link(&self, name: &str) -> Result<usize> {
        self.link_index(name).ok_or_else(|| {
            Error::invalid_argument(
                "link",
                format!(
                    "robot `{}` has no link `{name}`; its links: {}",
                    self.name,
                    self.links
                        .iter()
                        .map(|l| l.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            )
        })
    }

    fn check_q(&self, q: &[f64]) -> Result<()> {
        if q.len() != self.dof() {
            return Err(Error::invalid_argument(
                "q",
                format!(
                    "robot `{}` has {} degrees of freedom ({}), got {} values",
                    self.name,
                    self.dof(),
                    self.dof_names().join(", "),
                    q.len()
                ),
            ));
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid_argument(
                "q",
                format!("joint `{}` is {}", self.dof_names()[i], q[i]),
            ));
        }
        Ok(())
    }

    /// The value of joint `j` for the degrees of freedom `q`.
    fn joint_value(&self, j: &Joint, q: &[f64]) -> f64 {
        match (j.dof, j.mimic) {
            (Some(d), _) => q[d],
            (None, Some(m)) => m.multiplier * q[m.dof] + m.offset,
            (None, None) => 0.0,
        }
    }

    /// Every link's pose and every joint's frame for `q`.
    pub fn forward_kinematics(&self, q: &[f64]) -> Result<LinkPoses> {
        self.check_q(q)?;
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        let mut joint_frames = vec![Isometry3::identity(); self.joints.len()];
        // joints are sorted by child, and children come after parents
        for (k, j) in self.joints.iter().enumerate() {
            let frame = poses[j.parent] * j.origin;
            let v = self.joint_value(j, q);
            let motion = match j.kind {
                JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&j.axis, v),
                ),
                JointKind::Prismatic => Isometry3::from_parts(
                    Translation3::from(j.axis.into_inner() * v),
                    UnitQuaternion::identity(),
                ),
                JointKind::Fixed => Isometry3::identity(),
            };
            joint_frames[k] = frame;
            poses[j.child] = frame * motion;
        }
        Ok(LinkPoses {
            poses,
            joint_frames,
        })
    }

    /// `T_base←link` of the link called `link`.
    pub fn link_pose(&self, q: &[f64], link: &str) -> Result<Isometry3<f64>> {
        let l = self.require_link(link)?;
        Ok(self.forward_kinematics(q)?.poses[l])
    }

    /// The geometric Jacobian of link `link`'s origin, base frame: rows 0–2 linear
    /// velocity, rows 3–5 angular velocity, one column per degree of freedom (mimic
    /// joints add into their source's column).
    pub fn jacobian(&self, q: &[f64], link: &str) -> Result<Matrix6xX<f64>> {
        let l = self.require_link(link)?;
        let fk = self.forward_kinematics(q)?;
        self.jacobian_from(&fk, l)
    }

    /// Checks that `fk` holds this robot's poses, as [`RobotModel::forward_kinematics`]
    /// returns them: one pose per link and one frame per joint.
    pub fn check_link_poses(&self, fk: &LinkPoses) -> Result<()> {
        if fk.poses.len() != self.links.len() || fk.joint_frames.len() != self.joints.len() {
            return Err(Error::invalid_argument(
                "fk",
                format!(
                    "robot `{}` has {} links and {} joints, but the link poses hold {} poses \
                     and {} joint frames; compute them with this robot's forward_kinematics",
                    self.name,
                    self.links.len(),
                    self.joints.len(),
                    fk.poses.len(),
                    fk.joint_frames.len()
                ),
            ));
        }
        Ok(())
    }

    /// [`RobotModel::jacobian`] from poses already computed, by link index; `Err` for a
    /// link index past the robot's links or poses of another robot
    /// ([`RobotModel::check_link_poses`]).
    pub fn jacobian_from(&self, fk: &LinkPoses, link: usize) -> Result<Matrix6xX<f64>> {
        self.check_link_poses(fk)?;
        if link >= self.links.len() {
            return Err(Error::invalid_argument(
                "link",
                format!(
                    "robot `{}` has links 0..{}, not {link}; look the index up with \
                     RobotModel::require_link",
                    self.name,
                    self.links.len()
                ),
            ));
        }
        let mut jac = Matrix6xX::zeros(self.dof());
        let p = fk.poses[link].translation.vector;
        let mut cur = link;
        while let Some(j) = self.links[cur].parent_joint {
            let joint = &self.joints[j];
            let (col, scale) = match (joint.dof, joint.mimic) {
                (Some(d), _) => (Some(d), 1.0),
                (None, Some(m)) => (Some(m.dof), m.multiplier),
                (None, None) => (None, 0.0),
            };
            if let Some(col) = col {
                let frame = &fk.joint_frames[j];
                let a = frame.rotation * joint.axis.into_inner();
                let (lin, ang) = match joint.kind {
                    JointKind::Revolute | JointKind::Continuous => {
                        (a.cross(&(p - frame.translation.vector)), a)
                    }
                    JointKind::Prismatic => (a, Vector3::zeros()),
                    JointKind::Fixed => (Vector3::zeros(), Vector3::zeros()),
                };
                for r in 0..3 {
                    jac[(r, col)] += scale * lin[r];
                    jac[(r + 3, col)] += scale * ang[r];
                }
            }
            cur = joint.parent;
        }
        Ok(jac)
    }
}

fn geometry_of(g: &urdf_rs::Geometry) -> std::result::Result<Geometry, String> {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let out = match g {
        urdf_rs::Geometry::Box { size } => {
            let s = Vector3::from(size.0);
            if !s.iter().all(|&v| positive(v)) {
                return Err(format!("a box of size {s:?}; sizes must be > 0"));
            }
            Geometry::Box {
                half_extents: s / 2.0,
            }
        }
        urdf_rs::Geometry::Cylinder { radius, length } => {
            if !(positive(*radius) && positive(*length)) {
                return Err(format!(
                    "a cylinder r = {radius}, l = {length}; both must be > 0"
                ));
            }
            Geometry::Cylinder {
                radius: *radius,
                length: *length,
            }
        }
        urdf_rs::Geometry::Capsule { radius, length } => {
            if !(positive(*radius) && length.is_finite() && *length >= 0.0) {
                return Err(format!("a capsule r = {radius}, l = {length}"));
            }
            Geometry::Capsule {
                radius: *radius,
                length: *length,
            }
        }
        urdf_rs::Geometry::Sphere { radius } => {
            if !positive(*radius) {
                return Err(format!("a sphere r = {radius}; it must be > 0"));
            }
            Geometry::Sphere { radius: *radius }
        }
        urdf_rs::Geometry::Mesh { filename, scale } => Geometry::Mesh {
            filename: filename.clone(),
            scale: scale
                .as_ref()
                .map_or(Vector3::repeat(1.0), |s| Vector3::from(s.0)),
        },
    };
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_link_index_or_foreign_poses_are_errors() {
        let robot = RobotModel::ur5e_2f85();
        let fk = robot.forward_kinematics(&UR5E_READY).expect("valid q");
        let tcp = robot
            .require_link("tcp")
            .expect("the shipped robot has a tcp");
        assert!(robot.jacobian_from(&fk, tcp).is_ok());
        let err = robot
            .jacobian_from(&fk, robot.links().len())
            .expect_err("link past the end");
        assert!(err.to_string().contains("link"), "{err}");
        let short = LinkPoses {
            poses: fk.poses[1..].to_vec(),
            joint_frames: fk.joint_frames.clone(),
        };
        let err = robot
            .jacobian_from(&short, tcp)
            .expect_err("a pose missing");
        assert!(err.to_string().contains("fk"), "{err}");
    }
}
