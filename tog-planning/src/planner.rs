//! The `Planner` trait: candidate grasps, the robot's state and the scene in, a grasp
//! plan (which grasp, and the joint trajectory that executes it) out.
//!
//! # For planner authors
//! - Grasps arrive in the **camera frame**, best first; `PlanRequest::camera_to_base`
//!   takes them to the robot base frame. Try them in order and plan the first feasible
//!   one.
//! - A grasp you cannot execute is an outcome, not an error: record it in
//!   [`GraspPlan::rejections`] with why ([`RejectReason`]), and move on. When none is
//!   feasible return [`PlanOutcome::NoFeasibleGrasp`]; for an empty set
//!   [`PlanOutcome::NoGrasps`].
//! - `Err` is for requests that make no sense: a state whose joint count or names do not
//!   match the robot, non-finite values, a broken backend.
//! - A returned trajectory starts at `PlanRequest::state`, stays within the robot's
//!   joint position and velocity limits, is continuous, and its grasp waypoint reaches
//!   the grasp within your stated tolerance.
//!
//! # For callers
//! - Inspect [`GraspPlan::outcome`] first; [`GraspPlan::trajectory`] is `Some` only when
//!   a grasp was planned. [`GraspPlan::rejections`] says what happened to every grasp
//!   tried before it.
//! - Planners are `Send + Sync` and object-safe; `&T`, `Box<T>`, `Arc<T>` are planners.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};
use tog_core::{Error, Grasp, GraspSet, Mask, PointCloud, Result, RgbdFrame};

/// Joint positions of the robot, by name (radians or metres).
#[derive(Clone, Debug, PartialEq)]
pub struct RobotState {
    /// Joint names, in the order of `positions`.
    pub joint_names: Vec<String>,
    /// Joint positions.
    pub positions: Vec<f64>,
}

impl RobotState {
    /// `robot`'s state at `positions` (one per degree of freedom, in
    /// [`RobotModel::dof_names`](crate::RobotModel::dof_names) order).
    pub fn of(robot: &crate::RobotModel, positions: &[f64]) -> Self {
        Self {
            joint_names: robot.dof_names().iter().map(|s| s.to_string()).collect(),
            positions: positions.to_vec(),
        }
    }
}

/// An obstacle box in the base frame.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxObstacle {
    /// What it is (`"table"`), for rejection reasons.
    pub name: String,
    /// `T_base←box`.
    pub pose: Isometry3<f64>,
    /// Half extents, metres.
    pub half_extents: Vector3<f64>,
}

impl BoxObstacle {
    /// A box called `name` at `pose` with these half extents.
    pub fn new(name: impl Into<String>, pose: Isometry3<f64>, half_extents: Vector3<f64>) -> Self {
        Self {
            name: name.into(),
            pose,
            half_extents,
        }
    }
}

/// What the robot must not hit, in the robot base frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlanningScene {
    /// Observed points (e.g. the frame's cloud), base frame, metres.
    pub points: Vec<Point3<f64>>,
    /// Known boxes (the table, walls).
    pub boxes: Vec<BoxObstacle>,
    /// Index of the points belonging to the target, which the fingers may touch.
    pub target_points: Vec<usize>,
}

impl PlanningScene {
    /// The scene a frame shows, in the robot base frame: every pixel with depth
    /// (through the frame's `camera_to_base`), the target's pixels marked (`target`
    /// must have the frame's size), plus known boxes (the table).
    ///
    /// `Err` when the frame has no extrinsics (attach them with
    /// [`RgbdFrame::with_camera_to_base`]) or the mask's size differs.
    pub fn from_frame(
        frame: &RgbdFrame,
        target: Option<&Mask>,
        boxes: Vec<BoxObstacle>,
    ) -> Result<Self> {
        let camera_to_base = frame_extrinsics(frame)?;
        if let Some(m) = target
            && m.size() != frame.size()
        {
            return Err(Error::SizeMismatch {
                what: "target mask",
                expected: frame.size(),
                got: m.size(),
            });
        }
        let cloud = PointCloud::from_frame(frame);
        let mut target_points = Vec::new();
        let points = cloud
            .points()
            .iter()
            .zip(cloud.pixels())
            .enumerate()
            .map(|(i, (p, &(u, v)))| {
                if target.is_some_and(|m| m.get(u, v)) {
                    target_points.push(i);
                }
                camera_to_base * p
            })
            .collect();
        Ok(Self {
            points,
            boxes,
            target_points,
        })
    }
}

/// The frame's `T_base←camera`, or an error that says how to attach it.
pub fn frame_extrinsics(frame: &RgbdFrame) -> Result<Isometry3<f64>> {
    frame.camera_to_base().copied().ok_or_else(|| {
        Error::invalid_argument(
            "frame",
            "the frame has no camera pose in the robot base frame, so its grasps cannot be \
             planned; attach the extrinsics with RgbdFrame::with_camera_to_base",
        )
    })
}

/// A planning request.
#[derive(Clone, Copy, Debug)]
pub struct PlanRequest<'a> {
    /// Candidate grasps, camera frame, best first.
    pub grasps: &'a GraspSet,
    /// `T_base←camera`.
    pub camera_to_base: &'a Isometry3<f64>,
    /// The robot's current joint state (the trajectory's start).
    pub state: &'a RobotState,
    /// Obstacles.
    pub scene: &'a PlanningScene,
}

/// Phase of a grasp trajectory a waypoint belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Phase {
    /// Current state → pre-grasp (joint space).
    ToPreGrasp,
    /// Pre-grasp → grasp (straight line along the approach).
    Approach,
    /// Closing the fingers.
    Close,
    /// Lifting the object.
    Lift,
    /// Moving away.
    Retreat,
}

impl Phase {
    /// A stable snake-case name (`"to_pre_grasp"`, `"approach"`, …) for logs and files.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::ToPreGrasp => "to_pre_grasp",
            Phase::Approach => "approach",
            Phase::Close => "close",
            Phase::Lift => "lift",
            Phase::Retreat => "retreat",
        }
    }
}

/// One waypoint of a joint trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryPoint {
    /// Time from the start, seconds.
    pub time: f64,
    /// Joint positions.
    pub positions: Vec<f64>,
    /// Joint velocities.
    pub velocities: Vec<f64>,
    /// Gripper opening, metres.
    pub gripper_width: f64,
    /// Phase.
    pub phase: Phase,
}

/// A time-parameterised joint trajectory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointTrajectory {
    /// Joint names, in the order of every waypoint's positions.
    pub joint_names: Vec<String>,
    /// Waypoints, increasing in time.
    pub points: Vec<TrajectoryPoint>,
}

/// Stage of planning a grasp at which it failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum Stage {
    /// The pre-grasp pose (back along the approach).
    PreGrasp,
    /// The grasp pose.
    Grasp,
    /// The approach between them.
    Approach,
    /// The lift.
    Lift,
    /// The joint-space move from the current state.
    Transit,
    /// The move back after the lift.
    Retreat,
}

impl Stage {
    /// The stage's snake-case name (`pre_grasp`, `grasp`, `approach`, `lift`, `transit`,
    /// `retreat`), as logs and benchmark tables print it.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::PreGrasp => "pre_grasp",
            Stage::Grasp => "grasp",
            Stage::Approach => "approach",
            Stage::Lift => "lift",
            Stage::Transit => "transit",
            Stage::Retreat => "retreat",
        }
    }
}

/// Why a grasp was not planned.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum RejectReason {
    /// Inverse kinematics did not reach the pose.
    IkFailed {
        /// Where.
        stage: Stage,
        /// Remaining position error, metres.
        position_error: f64,
        /// Remaining orientation error, radians.
        orientation_error: f64,
    },
    /// The robot or gripper would collide.
    Collision {
        /// Where.
        stage: Stage,
        /// With what ("table", "scene cloud", "link wrist_3 vs forearm").
        with: String,
    },
    /// A joint would come closer to a limit than the margin allows.
    JointLimit {
        /// Where.
        stage: Stage,
        /// The joint.
        joint: String,
    },
    /// Wider than the gripper opens.
    TooWide {
        /// The grasp's width, metres.
        width: f64,
    },
    /// Outside the robot's reach.
    OutOfReach {
        /// Distance from the base, metres.
        distance: f64,
    },
}

impl RejectReason {
    /// The reason's kind and stage without its numbers, for histograms:
    /// `ik_failed@grasp`, `collision@approach`, `joint_limit@pre_grasp`, `too_wide`,
    /// `out_of_reach`.
    pub fn class(&self) -> String {
        match self {
            RejectReason::IkFailed { stage, .. } => format!("ik_failed@{}", stage.as_str()),
            RejectReason::Collision { stage, .. } => format!("collision@{}", stage.as_str()),
            RejectReason::JointLimit { stage, .. } => format!("joint_limit@{}", stage.as_str()),
            RejectReason::TooWide { .. } => "too_wide".into(),
            RejectReason::OutOfReach { .. } => "out_of_reach".into(),
        }
    }
}

/// One grasp that was tried and rejected.
#[derive(Clone, Debug, PartialEq)]
pub struct Rejection {
    /// Index into the request's grasps.
    pub grasp_index: usize,
    /// Why.
    pub reason: RejectReason,
}

/// How planning ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum PlanOutcome {
    /// Grasp `grasp_index` was planned.
    Planned {
        /// Index into the request's grasps.
        grasp_index: usize,
    },
    /// Every grasp was rejected (see the rejections).
    NoFeasibleGrasp,
    /// The request held no grasp.
    NoGrasps,
}

/// The result of planning.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspPlan {
    /// How planning ended.
    pub outcome: PlanOutcome,
    /// The planned grasp, base frame.
    pub grasp: Option<Grasp>,
    /// The tool pose (base frame) the trajectory's grasp waypoint (the last
    /// [`Phase::Approach`] point) reaches: its z axis is the grasp's approach and its
    /// origin lies on the approach line through the grasp point.
    pub tcp_goal: Option<Isometry3<f64>>,
    /// The trajectory executing it.
    pub trajectory: Option<JointTrajectory>,
    /// Every grasp tried and rejected, in the order tried.
    pub rejections: Vec<Rejection>,
}

impl GraspPlan {
    /// A plan that found nothing.
    pub fn failed(outcome: PlanOutcome, rejections: Vec<Rejection>) -> Self {
        Self {
            outcome,
            grasp: None,
            tcp_goal: None,
            trajectory: None,
            rejections,
        }
    }

    /// Whether a grasp was planned.
    pub fn is_planned(&self) -> bool {
        matches!(self.outcome, PlanOutcome::Planned { .. })
    }
}

/// Plans the execution of a grasp (see the [module docs](self) for the contract).
pub trait Planner: Send + Sync {
    /// A short stable name.
    fn name(&self) -> &str;
    /// Plans the first feasible grasp of the request.
    fn plan(&self, request: &PlanRequest<'_>) -> Result<GraspPlan>;
}

impl<T: Planner + ?Sized> Planner for &T {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn plan(&self, request: &PlanRequest<'_>) -> Result<GraspPlan> {
        (**self).plan(request)
    }
}

impl<T: Planner + ?Sized> Planner for Box<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn plan(&self, request: &PlanRequest<'_>) -> Result<GraspPlan> {
        (**self).plan(request)
    }
}

impl<T: Planner + ?Sized> Planner for Arc<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn plan(&self, request: &PlanRequest<'_>) -> Result<GraspPlan> {
        (**self).plan(request)
    }
}
