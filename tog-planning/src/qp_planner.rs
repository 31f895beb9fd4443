//! [`QpPlanner`]: grasp selection and trajectories on [`QpIk`] and a
//! [`CollisionChecker`].
//!
//! For each candidate, best first (camera frame → base frame through the request's
//! extrinsics):
//! 1. too wide for the gripper → [`RejectReason::TooWide`]; farther from the first joint
//!    than the arm's chain is long → [`RejectReason::OutOfReach`];
//! 2. IK of the tcp at the grasp (from the current state, with restarts), then at the
//!    pre-grasp (`pre_grasp_distance` back along the approach, from the grasp solution,
//!    so both are on one branch); both symmetric jaw orientations are tried;
//! 3. joint-limit margins at both; the whole robot, the fingers open to the grasp's
//!    width plus `opening_margin` (where that collides at the pre-grasp or on the approach,
//!    the candidate is tried again with `min_opening_margin`), against the scene
//!    (boxes, cloud and target voxels, itself) at the pre-grasp (scene points within
//!    `target_dilation` of the target count as the target);
//! 4. transit current → pre-grasp in joint space: the straight line if it is collision
//!    free (checked every `transit_resolution` rad), else the path the IK takes with
//!    collision velocity dampers, shortcut and checked the same way;
//! 5. the approach: a straight tcp line, IK every `cartesian_step`, checked with the
//!    fingers allowed to touch the target; close; lift `lift_height` straight up; retreat
//!    to the start configuration in joint space (carrying the object: the gripper is not
//!    checked against the cloud);
//! 6. time parameterisation: every joint within `velocity_scale` × its velocity limit and
//!    `acceleration` rad/s² (m/s² for prismatic joints); each segment starts and ends at
//!    rest, the Cartesian ones follow their dense IK path with one profile.
//!
//! The first candidate that survives is planned; every earlier one is in
//! [`GraspPlan::rejections`] with its reason.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use tog_core::{Error, Grasp, Result};

use crate::collision::{
    CheckOptions, CollisionChecker, CollisionDampers, DamperConfig, ObstacleParams, Obstacles,
    ParryChecker, RobotCollider,
};
use crate::ik::{IkConfig, IkSolution, QpIk, SolveOptions};
use crate::planner::{
    GraspPlan, JointTrajectory, Phase, PlanOutcome, PlanRequest, Planner, RejectReason, Rejection,
    Stage, TrajectoryPoint,
};
use crate::robot::{JointKind, RobotModel};

/// Settings of [`QpPlanner`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// The frame placed on the grasp (between the fingertip pads; z = approach, y =
    /// closing direction).
    pub tcp_link: String,
    /// Everything at or below this link is the end effector (may touch the target).
    pub end_effector_link: String,
    /// The finger joint (its value is half the opening); `None` for no gripper dof.
    pub finger_joint: Option<String>,
    /// Widest opening, metres.
    pub max_width: f64,
    /// The fingers open to the grasp's width plus this (at most `max_width`) before the
    /// approach, metres.
    pub opening_margin: f64,
    /// Where the fingers opened by `opening_margin` collide at the pre-grasp or on the
    /// approach, the grasp is tried again opened by this (≤ `opening_margin`), metres.
    pub min_opening_margin: f64,
    /// How far the fingertips reach past the tcp along the approach, metres: the tcp
    /// goes to `grasp point + (depth − fingertip_offset) · approach`.
    pub fingertip_offset: f64,
    /// Pre-grasp distance back along the approach, metres.
    pub pre_grasp_distance: f64,
    /// Lift height, metres.
    pub lift_height: f64,
    /// Step of the Cartesian approach and lift, metres.
    pub cartesian_step: f64,
    /// Largest joint change between collision checks on a joint-space segment, rad.
    pub transit_resolution: f64,
    /// A joint closer than this to a limit rejects the grasp, rad (m).
    pub joint_margin: f64,
    /// The robot must keep this far from obstacles, metres. 0 since 2026-12-25 (3 mm
    /// before): in the simulated pick benchmark the 3 mm clearance made the planner pass
    /// over the detector's best grasps for later, worse ones (84 + 96 episodes of scenes
    /// 100-131, TOGNet: 149 picks at 3 mm, 153 at 1.5 mm, 157 at 0, the approach
    /// collisions in DART 0 → 1). A real robot whose calibration or depth is off by
    /// millimetres wants that much here.
    pub collision_margin: f64,
    /// Voxel size of the scene cloud, metres (each occupied voxel is checked as a ball
    /// of radius `voxel / 2`). 5 mm since 2026-12-24 (1 cm before): on the 303-episode
    /// pick benchmark it turned approach collisions into picks for every detector
    /// measured (TOGNet 228 → 234, target-antipodal 209 → 222), for ~0.1 s more planning
    /// an episode.
    pub voxel: f64,
    /// Scene points this close to the target's count as the target (the mask's
    /// boundary misses a ring of the object's pixels), metres.
    pub target_dilation: f64,
    /// Scene points within this of a known box (the table's own surface points, with
    /// the depth noise) are left to the box, metres.
    pub box_tolerance: f64,
    /// Fraction of each joint's velocity limit the trajectory uses.
    pub velocity_scale: f64,
    /// Joint acceleration limit, rad/s² (m/s²).
    pub acceleration: f64,
    /// Sampling period of the trajectory, seconds.
    pub sample_dt: f64,
    /// Time to close the fingers, seconds.
    pub close_time: f64,
    /// The fingers are commanded this much narrower than the grasp width, metres.
    pub squeeze: f64,
    /// Go back to the start configuration after the lift.
    pub retreat: bool,
    /// The IK (its `restarts` are used for the grasp pose only).
    pub ik: IkConfig,
    /// The IK's time step on the damped transit path, seconds.
    pub transit_dt: f64,
    /// Collision dampers of the transit.
    pub dampers: DamperConfig,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            tcp_link: "tcp".into(),
            end_effector_link: "tool0".into(),
            finger_joint: Some("left_finger_joint".into()),
            max_width: 0.085,
            opening_margin: 0.02,
            min_opening_margin: 0.006,
            fingertip_offset: 0.01,
            pre_grasp_distance: 0.10,
            lift_height: 0.10,
            cartesian_step: 0.005,
            transit_resolution: 0.02,
            joint_margin: 0.01,
            collision_margin: 0.0,
            voxel: 0.005,
            target_dilation: 0.01,
            box_tolerance: 0.005,
            velocity_scale: 0.5,
            acceleration: 2.0,
            sample_dt: 0.02,
            close_time: 0.8,
            squeeze: 0.01,
            retreat: true,
            ik: IkConfig {
                restarts: 8,
                ..IkConfig::default()
            },
            transit_dt: 0.03,
            dampers: DamperConfig::default(),
        }
    }
}

impl PlannerConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        self.ik.validate()?;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let ok = pos(self.max_width)
            && nonneg(self.opening_margin)
            && nonneg(self.min_opening_margin)
            && self.min_opening_margin <= self.opening_margin
            && self.fingertip_offset.is_finite()
            && nonneg(self.pre_grasp_distance)
            && nonneg(self.lift_height)
            && pos(self.cartesian_step)
            && pos(self.transit_resolution)
            && nonneg(self.joint_margin)
            && nonneg(self.collision_margin)
            && pos(self.voxel)
            && nonneg(self.target_dilation)
            && nonneg(self.box_tolerance)
            && pos(self.velocity_scale)
            && self.velocity_scale <= 1.0
            && pos(self.acceleration)
            && pos(self.sample_dt)
            && nonneg(self.close_time)
            && nonneg(self.squeeze)
            && pos(self.transit_dt)
            && pos(self.dampers.influence_distance)
            && nonneg(self.dampers.safety_distance)
            && self.dampers.safety_distance < self.dampers.influence_distance
            && pos(self.dampers.gain);
        if ok {
            Ok(())
        } else {
            Err(Error::Config {
                plugin: "qp-planner".into(),
                reason: format!(
                    "distances, steps, times and limits must be finite and > 0 (margins >= 0), \
                     velocity_scale <= 1, min_opening_margin <= opening_margin, dampers' safety \
                     < influence; got {self:?}"
                ),
            })
        }
    }
}

/// The QP-IK grasp planner (see the [module docs](self)).
pub struct QpPlanner {
    robot: RobotModel,
    config: PlannerConfig,
    checker: Box<dyn CollisionChecker>,
    tcp: usize,
    finger: Option<usize>,
    /// Upper bound of the distance from the first joint to the tcp.
    reach: f64,
    /// Origin of the first moving joint at the zero configuration.
    shoulder: Point3<f64>,
}

impl std::fmt::Debug for QpPlanner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QpPlanner")
            .field("robot", &self.robot.name())
            .field("checker", &self.checker.name())
            .field("config", &self.config)
            .finish()
    }
}

/// What one candidate became.
enum Attempt {
    Plan(Box<JointTrajectory>, Isometry3<f64>),
    Reject(RejectReason),
}

impl QpPlanner {
    /// The shipped UR5e + 2F-85 with the default settings and the parry backend.
    pub fn ur5e_2f85() -> Self {
        Self::new(
            RobotModel::ur5e_2f85(),
            PlannerConfig::default(),
            Box::new(ParryChecker),
        )
        .expect("the shipped robot and the default settings are valid")
    }

    /// A planner for `robot` with `config`, checking collisions with `checker`.
    pub fn new(
        robot: RobotModel,
        config: PlannerConfig,
        checker: Box<dyn CollisionChecker>,
    ) -> Result<Self> {
        config.validate()?;
        let tcp = robot.require_link(&config.tcp_link)?;
        robot.require_link(&config.end_effector_link)?;
        RobotCollider::new(&robot, &config.end_effector_link)?;
        let finger = match &config.finger_joint {
            Some(name) => Some(
                robot
                    .dof_names()
                    .iter()
                    .position(|n| n == name)
                    .ok_or_else(|| Error::Config {
                        plugin: "qp-planner".into(),
                        reason: format!(
                            "finger_joint `{name}` is not a degree of freedom of `{}` (it has: {})",
                            robot.name(),
                            robot.dof_names().join(", ")
                        ),
                    })?,
            ),
            None => None,
        };
        // chain from the tcp to the root: the first moving joint and the summed offsets
        let fk0 = robot.forward_kinematics(&vec![0.0; robot.dof()])?;
        let mut reach = 0.0;
        let mut shoulder = Point3::origin();
        let mut cur = tcp;
        while let Some(j) = robot.links()[cur].parent_joint {
            let joint = &robot.joints()[j];
            if joint.kind != JointKind::Fixed {
                shoulder = Point3::from(fk0.joint_frames[j].translation.vector);
            }
            let up = fk0.poses[joint.parent].translation.vector;
            let down = fk0.poses[cur].translation.vector;
            reach += (down - up).norm();
            cur = joint.parent;
        }
        Ok(Self {
            robot,
            config,
            checker,
            tcp,
            finger,
            reach,
            shoulder,
        })
    }

    /// The robot.
    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }
    /// The settings.
    pub fn config(&self) -> &PlannerConfig {
        &self.config
    }

    /// The tcp pose that executes `grasp` (base frame), for one of the two symmetric jaw
    /// orientations (`flip` turns it 180° about the approach).
    pub fn tcp_goal(&self, grasp: &Grasp, flip: bool) -> Isometry3<f64> {
        let r = grasp.rotation;
        let approach = r.column(0).into_owned();
        let mut closing = r.column(1).into_owned();
        if flip {
            closing = -closing;
        }
        // tcp axes: x = y × z, y = closing, z = approach
        let m = Matrix3::from_columns(&[closing.cross(&approach), closing, approach]);
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
        let origin = grasp.translation + approach * (grasp.depth - self.config.fingertip_offset);
        Isometry3::from_parts(Translation3::from(origin), rot)
    }

    fn check_request(&self, request: &PlanRequest<'_>) -> Result<Vec<f64>> {
        let state = request.state;
        let names = self.robot.dof_names();
        if state.joint_names.len() != state.positions.len() {
            return Err(Error::invalid_argument(
                "state",
                format!(
                    "{} joint names but {} positions",
                    state.joint_names.len(),
                    state.positions.len()
                ),
            ));
        }
        let mut q = vec![f64::NAN; names.len()];
        for (n, v) in state.joint_names.iter().zip(&state.positions) {
            let Some(d) = names.iter().position(|m| m == n) else {
                return Err(Error::invalid_argument(
                    "state",
                    format!(
                        "joint `{n}` is not a degree of freedom of `{}` (it has: {})",
                        self.robot.name(),
                        names.join(", ")
                    ),
                ));
            };
            q[d] = *v;
        }
        if let Some(d) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid_argument(
                "state",
                format!(
                    "joint `{}` is missing or not finite; give every degree of freedom ({})",
                    names[d],
                    names.join(", ")
                ),
            ));
        }
        let limits = self.robot.dof_limits();
        for (d, l) in limits.iter().enumerate() {
            if q[d] < l.lower - 1e-6 || q[d] > l.upper + 1e-6 {
                return Err(Error::invalid_argument(
                    "state",
                    format!(
                        "joint `{}` is at {:.4}, outside its limits [{:.4}, {:.4}]",
                        names[d], q[d], l.lower, l.upper
                    ),
                ));
            }
        }
        let c = request.camera_to_base;
        if !(c.translation.vector.iter().all(|v| v.is_finite())
            && c.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(Error::invalid_argument(
                "camera_to_base",
                "the camera's pose must be finite",
            ));
        }
        for (i, g) in request.grasps.iter().enumerate() {
            let finite = g.rotation.iter().all(|v| v.is_finite())
                && g.translation.iter().all(|v| v.is_finite())
                && g.width.is_finite()
                && g.depth.is_finite();
            if !finite {
                return Err(Error::invalid_argument(
                    "grasps",
                    format!("grasp {i} has a non-finite pose, width or depth"),
                ));
            }
        }
        Ok(q)
    }

    fn finger_value(&self, width: f64) -> f64 {
        match self.finger {
            Some(d) => {
                let l = self.robot.dof_limits()[d];
                (width / 2.0).clamp(l.lower, l.upper)
            }
            None => 0.0,
        }
    }

    fn with_finger(&self, q: &[f64], width: f64) -> Vec<f64> {
        let mut q = q.to_vec();
        if let Some(d) = self.finger {
            q[d] = self.finger_value(width);
        }
        q
    }

    /// Joint closest to its limit within the margin, if any (the finger is exempt).
    fn limit_violation(&self, q: &[f64]) -> Option<String> {
        let limits = self.robot.dof_limits();
        let names = self.robot.dof_names();
        (0..q.len())
            .filter(|&d| Some(d) != self.finger)
            .find(|&d| {
                q[d] < limits[d].lower + self.config.joint_margin
                    || q[d] > limits[d].upper - self.config.joint_margin
            })
            .map(|d| names[d].to_string())
    }

    /// First colliding configuration along the straight joint segment `a → b`.
    fn segment_collision(
        &self,
        collider: &RobotCollider<'_>,
        obstacles: &Obstacles,
        opts: &CheckOptions,
        a: &[f64],
        b: &[f64],
    ) -> Result<Option<String>> {
        let span = a
            .iter()
            .zip(b)
            .map(|(x, y)| (y - x).abs())
            .fold(0.0, f64::max);
        let steps = ((span / self.config.transit_resolution).ceil() as usize).max(1);
        for k in 1..=steps {
            let t = k as f64 / steps as f64;
            let q: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + (y - x) * t).collect();
            if let Some(hit) = collider.first_collision(
                self.checker.as_ref(),
                &q,
                obstacles,
                opts,
                self.config.collision_margin,
            )? {
                return Ok(Some(collider.describe(&hit, obstacles)));
            }
        }
        Ok(None)
    }

    /// Greedy shortcutting of a dense path: from each kept waypoint, jump to the
    /// farthest one reachable by a collision-free straight segment.
    fn shortcut(
        &self,
        collider: &RobotCollider<'_>,
        obstacles: &Obstacles,
        opts: &CheckOptions,
        path: &[Vec<f64>],
    ) -> Result<Option<Vec<Vec<f64>>>> {
        let mut out = vec![path[0].clone()];
        let mut i = 0;
        while i + 1 < path.len() {
            let mut next = None;
            for k in (i + 1..path.len()).rev() {
                if self
                    .segment_collision(collider, obstacles, opts, &path[i], &path[k])?
                    .is_none()
                {
                    next = Some(k);
                    break;
                }
            }
            let Some(k) = next else {
                return Ok(None);
            };
            out.push(path[k].clone());
            i = k;
        }
        Ok(Some(out))
    }

    /// A Cartesian straight line of the tcp from `q_start`'s pose by `offset` (base
    /// frame), IK every `cartesian_step`; `Err(reason)` if a step fails.
    fn cartesian(
        &self,
        ik: &QpIk<'_>,
        q_start: &[f64],
        goal: &Isometry3<f64>,
        stage: Stage,
    ) -> Result<std::result::Result<Vec<Vec<f64>>, RejectReason>> {
        let start = self.robot.forward_kinematics(q_start)?.poses[self.tcp];
        let dist = (goal.translation.vector - start.translation.vector).norm();
        let steps = ((dist / self.config.cartesian_step).ceil() as usize).max(1);
        let mut path = vec![q_start.to_vec()];
        let mut q = q_start.to_vec();
        for k in 1..=steps {
            let t = k as f64 / steps as f64;
            let pose = Isometry3::from_parts(
                Translation3::from(
                    start.translation.vector
                        + (goal.translation.vector - start.translation.vector) * t,
                ),
                start.rotation.slerp(&goal.rotation, t),
            );
            let sol = ik.solve_with(
                &pose,
                &q,
                &SolveOptions {
                    restarts: Some(0),
                    ..SolveOptions::default()
                },
            )?;
            // a jump of more than a few degrees per millimetres-step is a branch change
            let jump = sol
                .q
                .iter()
                .zip(&q)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            if !sol.converged() || jump > 0.35 {
                return Ok(Err(RejectReason::IkFailed {
                    stage,
                    position_error: sol.position_error,
                    orientation_error: sol.angle_error,
                }));
            }
            q = sol.q;
            path.push(q.clone());
        }
        Ok(Ok(path))
    }

    fn ik_reject(stage: Stage, sol: &IkSolution) -> Attempt {
        Attempt::Reject(RejectReason::IkFailed {
            stage,
            position_error: sol.position_error,
            orientation_error: sol.angle_error,
        })
    }

    fn attempt(
        &self,
        grasp: &Grasp,
        q0: &[f64],
        collider: &RobotCollider<'_>,
        obstacles: &Obstacles,
        flip: bool,
        opening_margin: f64,
    ) -> Result<Attempt> {
        let c = &self.config;
        let ik = QpIk::new(&self.robot, &c.tcp_link, c.ik)?;
        let goal = self.tcp_goal(grasp, flip);
        let approach = grasp.rotation.column(0).into_owned();
        let pre = Isometry3::from_parts(
            Translation3::from(goal.translation.vector - approach * c.pre_grasp_distance),
            goal.rotation,
        );
        let open = (grasp.width + opening_margin).min(c.max_width);
        let closed = (grasp.width - c.squeeze).max(0.0);
        let full = CheckOptions {
            max_distance: c.collision_margin,
            ..CheckOptions::default()
        };
        let grasping = CheckOptions {
            gripper_vs_target: false,
            ..full
        };
        let carrying = CheckOptions {
            gripper_vs_target: false,
            gripper_vs_cloud: false,
            arm_vs_target: false,
            ..full
        };
        // 2. IK at the grasp, then at the pre-grasp from there
        let at_grasp = ik.solve(&goal, &self.with_finger(q0, open), Some(q0))?;
        if !at_grasp.converged() {
            return Ok(Self::ik_reject(Stage::Grasp, &at_grasp));
        }
        let at_pre = ik.solve_with(
            &pre,
            &at_grasp.q,
            &SolveOptions {
                restarts: Some(0),
                ..SolveOptions::default()
            },
        )?;
        if !at_pre.converged() {
            return Ok(Self::ik_reject(Stage::PreGrasp, &at_pre));
        }
        // 3. margins and collisions at the pre-grasp
        for (stage, q) in [(Stage::Grasp, &at_grasp.q), (Stage::PreGrasp, &at_pre.q)] {
            if let Some(joint) = self.limit_violation(q) {
                return Ok(Attempt::Reject(RejectReason::JointLimit { stage, joint }));
            }
        }
        let mut q_pre = at_pre.q.clone();
        if let Some(hit) = collider.first_collision(
            self.checker.as_ref(),
            &q_pre,
            obstacles,
            &full,
            c.collision_margin,
        )? {
            return Ok(Attempt::Reject(RejectReason::Collision {
                stage: Stage::PreGrasp,
                with: collider.describe(&hit, obstacles),
            }));
        }
        // 4. transit: straight, else the damped IK path
        let q_start = q0.to_vec();
        let transit = match self.segment_collision(collider, obstacles, &full, &q_start, &q_pre)? {
            None => vec![q_start.clone(), q_pre.clone()],
            Some(first_hit) => {
                let dampers = CollisionDampers {
                    collider,
                    checker: self.checker.as_ref(),
                    obstacles,
                    options: full,
                    config: c.dampers,
                };
                let transit_ik = QpIk::new(
                    &self.robot,
                    &c.tcp_link,
                    IkConfig {
                        dt: c.transit_dt,
                        max_iterations: c.ik.max_iterations * 4,
                        ..c.ik
                    },
                )?;
                // the fingers keep their start value on the way and open at the end
                let sol = transit_ik.solve_with(
                    &pre,
                    &q_start,
                    &SolveOptions {
                        posture: Some(&q_pre),
                        constraints: Some(&dampers),
                        record_path: true,
                        restarts: Some(0),
                    },
                )?;
                let reject = || {
                    Attempt::Reject(RejectReason::Collision {
                        stage: Stage::Transit,
                        with: first_hit.clone(),
                    })
                };
                if !sol.converged() || self.limit_violation(&sol.q).is_some() {
                    return Ok(reject());
                }
                match self.shortcut(collider, obstacles, &full, &sol.path)? {
                    Some(mut p) => {
                        q_pre = self.with_finger(&sol.q, open);
                        if self
                            .segment_collision(collider, obstacles, &full, &sol.q, &q_pre)?
                            .is_some()
                        {
                            return Ok(reject());
                        }
                        p.push(q_pre.clone());
                        p
                    }
                    None => return Ok(reject()),
                }
            }
        };
        let q_pre_open = self.with_finger(&q_pre, open);
        // 5. approach, lift
        let approach_path = match self.cartesian(&ik, &q_pre_open, &goal, Stage::Approach)? {
            Ok(p) => p,
            Err(r) => return Ok(Attempt::Reject(r)),
        };
        for (a, b) in approach_path.iter().zip(approach_path.iter().skip(1)) {
            if let Some(hit) = self.segment_collision(collider, obstacles, &grasping, a, b)? {
                return Ok(Attempt::Reject(RejectReason::Collision {
                    stage: Stage::Approach,
                    with: hit,
                }));
            }
        }
        let q_grasp = approach_path
            .last()
            .cloned()
            .unwrap_or_else(|| q_pre_open.clone());
        let reached = self.robot.forward_kinematics(&q_grasp)?.poses[self.tcp];
        let q_closed = self.with_finger(&q_grasp, closed);
        let lift_goal = Isometry3::from_parts(
            Translation3::from(reached.translation.vector + Vector3::z() * c.lift_height),
            reached.rotation,
        );
        let lift_path = match self.cartesian(&ik, &q_closed, &lift_goal, Stage::Lift)? {
            Ok(p) => p,
            Err(r) => return Ok(Attempt::Reject(r)),
        };
        for (a, b) in lift_path.iter().zip(lift_path.iter().skip(1)) {
            if let Some(hit) = self.segment_collision(collider, obstacles, &carrying, a, b)? {
                return Ok(Attempt::Reject(RejectReason::Collision {
                    stage: Stage::Lift,
                    with: hit,
                }));
            }
        }
        let q_lifted = lift_path
            .last()
            .cloned()
            .unwrap_or_else(|| q_closed.clone());
        let retreat = if c.retreat {
            // straight back to the start, else through the pre-grasp and the transit
            // reversed; carrying the object either way
            let home = self.with_finger(q0, closed);
            let direct = vec![q_lifted.clone(), home.clone()];
            let mut back = vec![q_lifted.clone()];
            back.extend(transit.iter().rev().map(|q| self.with_finger(q, closed)));
            let mut chosen = None;
            for path in [direct, back] {
                let mut free = true;
                for w in path.windows(2) {
                    if self
                        .segment_collision(collider, obstacles, &carrying, &w[0], &w[1])?
                        .is_some()
                    {
                        free = false;
                        break;
                    }
                }
                if free {
                    chosen = Some(path);
                    break;
                }
            }
            match chosen {
                Some(p) => Some(p),
                None => {
                    let with = self
                        .segment_collision(collider, obstacles, &carrying, &q_lifted, &home)?
                        .unwrap_or_else(|| "the scene".into());
                    return Ok(Attempt::Reject(RejectReason::Collision {
                        stage: Stage::Retreat,
                        with,
                    }));
                }
            }
        } else {
            None
        };
        // 6. time
        let mut traj = JointTrajectory {
            joint_names: self
                .robot
                .dof_names()
                .iter()
                .map(|s| s.to_string())
                .collect(),
            points: Vec::new(),
        };
        for seg in transit.windows(2) {
            self.append(&mut traj, seg, Phase::ToPreGrasp);
        }
        self.append(&mut traj, &approach_path, Phase::Approach);
        self.append_close(&mut traj, &q_grasp, &q_closed);
        self.append(&mut traj, &lift_path, Phase::Lift);
        if let Some(r) = retreat {
            self.append(&mut traj, &r, Phase::Retreat);
        }
        Ok(Attempt::Plan(Box::new(traj), reached))
    }

    /// Appends a rest-to-rest profile along the piecewise-linear `path`.
    fn append(&self, traj: &mut JointTrajectory, path: &[Vec<f64>], phase: Phase) {
        let limits = self.robot.dof_limits();
        let vmax: Vec<f64> = limits
            .iter()
            .map(|l| l.velocity * self.config.velocity_scale)
            .collect();
        // s: time at full speed; |dq_j/ds| ≤ v_j by construction
        let seg_len: Vec<f64> = path
            .windows(2)
            .map(|w| {
                w[0].iter()
                    .zip(&w[1])
                    .zip(&vmax)
                    .map(|((a, b), v)| (b - a).abs() / v)
                    .fold(0.0, f64::max)
            })
            .collect();
        let total: f64 = seg_len.iter().sum();
        // ṡ ≤ 1, s̈ ≤ min_j a / v_j
        let sacc = vmax
            .iter()
            .map(|v| self.config.acceleration / v)
            .fold(f64::INFINITY, f64::min);
        let (t_acc, s_peak) = if total * sacc >= 1.0 {
            (1.0 / sacc, 1.0)
        } else {
            ((total / sacc).sqrt(), (total * sacc).sqrt())
        };
        let s_acc = 0.5 * s_peak * t_acc;
        let t_cruise = if s_peak >= 1.0 {
            (total - 2.0 * s_acc) / s_peak
        } else {
            0.0
        };
        let duration = 2.0 * t_acc + t_cruise;
        let profile = |t: f64| -> (f64, f64) {
            if t <= t_acc {
                (0.5 * sacc * t * t, sacc * t)
            } else if t <= t_acc + t_cruise {
                (s_acc + s_peak * (t - t_acc), s_peak)
            } else {
                let r = (duration - t).max(0.0);
                (total - 0.5 * sacc * r * r, sacc * r)
            }
        };
        let t0 = traj.points.last().map_or(0.0, |p| p.time);
        let skip_first = !traj.points.is_empty();
        let steps = ((duration / self.config.sample_dt).ceil() as usize).max(1);
        for k in 0..=steps {
            if k == 0 && skip_first {
                continue;
            }
            let t = duration * k as f64 / steps as f64;
            let (s, sd) = if k == steps { (total, 0.0) } else { profile(t) };
            // locate the segment
            let mut acc = 0.0;
            let mut seg = 0;
            while seg + 1 < seg_len.len() && acc + seg_len[seg] < s {
                acc += seg_len[seg];
                seg += 1;
            }
            let (a, b) = (&path[seg], &path[(seg + 1).min(path.len() - 1)]);
            let len = seg_len.get(seg).copied().unwrap_or(0.0);
            let u = if len > 0.0 {
                ((s - acc) / len).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let positions: Vec<f64> = a.iter().zip(b).map(|(x, y)| x + (y - x) * u).collect();
            let velocities: Vec<f64> = a
                .iter()
                .zip(b)
                .map(|(x, y)| if len > 0.0 { (y - x) / len * sd } else { 0.0 })
                .collect();
            let width = self.finger.map_or(0.0, |d| positions[d] * 2.0);
            traj.points.push(TrajectoryPoint {
                time: t0 + t,
                positions,
                velocities,
                gripper_width: width,
                phase,
            });
        }
    }

    fn append_close(&self, traj: &mut JointTrajectory, open: &[f64], closed: &[f64]) {
        let Some(d) = self.finger else {
            return;
        };
        let vmax = self.robot.dof_limits()[d].velocity * self.config.velocity_scale;
        let span = (closed[d] - open[d]).abs();
        let duration = self
            .config
            .close_time
            .max(span / vmax * 1.5)
            .max(self.config.sample_dt);
        let t0 = traj.points.last().map_or(0.0, |p| p.time);
        let steps = ((duration / self.config.sample_dt).ceil() as usize).max(1);
        for k in 1..=steps {
            // smoothstep: zero velocity at both ends, peak 1.5 × mean ≤ vmax
            let u = k as f64 / steps as f64;
            let s = u * u * (3.0 - 2.0 * u);
            let ds = 6.0 * u * (1.0 - u) / duration;
            let mut positions = open.to_vec();
            positions[d] = open[d] + (closed[d] - open[d]) * s;
            let mut velocities = vec![0.0; open.len()];
            velocities[d] = (closed[d] - open[d]) * ds;
            traj.points.push(TrajectoryPoint {
                time: t0 + duration * u,
                gripper_width: positions[d] * 2.0,
                positions,
                velocities,
                phase: Phase::Close,
            });
        }
    }
}

impl Planner for QpPlanner {
    fn name(&self) -> &str {
        "qp-planner"
    }

    fn plan(&self, request: &PlanRequest<'_>) -> Result<GraspPlan> {
        let q0 = self.check_request(request)?;
        if request.grasps.is_empty() {
            return Ok(GraspPlan::failed(PlanOutcome::NoGrasps, Vec::new()));
        }
        let collider = RobotCollider::new(&self.robot, &self.config.end_effector_link)?;
        let obstacles = Obstacles::from_scene_with(
            request.scene,
            &ObstacleParams {
                voxel: self.config.voxel,
                target_dilation: self.config.target_dilation,
                box_tolerance: self.config.box_tolerance,
            },
        )?;
        if let Some(hit) = collider.first_collision(
            self.checker.as_ref(),
            &q0,
            &obstacles,
            &CheckOptions {
                gripper_vs_target: false,
                arm_vs_target: false,
                gripper_vs_cloud: false,
                ..CheckOptions::default()
            },
            0.0,
        )? {
            return Err(Error::invalid_argument(
                "state",
                format!(
                    "the robot starts in collision ({}); move it clear before planning",
                    collider.describe(&hit, &obstacles)
                ),
            ));
        }
        let mut rejections = Vec::new();
        for (i, g) in request.grasps.iter().enumerate() {
            let grasp = g.transformed(request.camera_to_base);
            if grasp.width > self.config.max_width {
                rejections.push(Rejection {
                    grasp_index: i,
                    reason: RejectReason::TooWide { width: grasp.width },
                });
                continue;
            }
            let distance =
                (self.tcp_goal(&grasp, false).translation.vector - self.shoulder.coords).norm();
            if distance > self.reach {
                rejections.push(Rejection {
                    grasp_index: i,
                    reason: RejectReason::OutOfReach { distance },
                });
                continue;
            }
            let mut last = None;
            let c = &self.config;
            for flip in [false, true] {
                // the full opening margin first; where the opened fingers would sweep
                // into a neighbour on the approach, the narrow one
                let narrow =
                    (c.min_opening_margin < c.opening_margin).then_some(c.min_opening_margin);
                for margin in std::iter::once(c.opening_margin).chain(narrow) {
                    match self.attempt(&grasp, &q0, &collider, &obstacles, flip, margin)? {
                        Attempt::Plan(traj, reached) => {
                            tracing::debug!(grasp = i, flip, margin, "planned");
                            return Ok(GraspPlan {
                                outcome: PlanOutcome::Planned { grasp_index: i },
                                grasp: Some(grasp),
                                tcp_goal: Some(reached),
                                trajectory: Some(*traj),
                                rejections,
                            });
                        }
                        Attempt::Reject(r) => {
                            let narrower_may_help = matches!(
                                r,
                                RejectReason::Collision {
                                    stage: Stage::Approach | Stage::PreGrasp,
                                    ..
                                }
                            );
                            last = Some(r);
                            if !narrower_may_help {
                                break;
                            }
                        }
                    }
                }
            }
            if let Some(reason) = last {
                rejections.push(Rejection {
                    grasp_index: i,
                    reason,
                });
            }
        }
        Ok(GraspPlan::failed(PlanOutcome::NoFeasibleGrasp, rejections))
    }
}
