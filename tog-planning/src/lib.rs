#![doc = include_str!("../README.md")]

pub mod planner;

pub use planner::{
    BoxObstacle, GraspPlan, JointTrajectory, Phase, PlanOutcome, PlanRequest, Planner,
    PlanningScene, RejectReason, Rejection, RobotState, Stage, TrajectoryPoint,
};
