#![doc = include_str!("../README.md")]

pub mod ik;
pub mod planner;
pub mod robot;

pub use ik::{IkConfig, IkOutcome, IkSolution, QpIk};
pub use planner::{
    BoxObstacle, GraspPlan, JointTrajectory, Phase, PlanOutcome, PlanRequest, Planner,
    PlanningScene, RejectReason, Rejection, RobotState, Stage, TrajectoryPoint,
};
pub use robot::{
    Collision, Geometry, Joint, JointKind, JointLimits, Link, LinkPoses, Mimic, RobotModel,
    UR5E_2F85_URDF,
};
