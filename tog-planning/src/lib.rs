#![doc = include_str!("../README.md")]

#[cfg(feature = "coal")]
pub mod coal;
pub mod collision;
#[cfg(feature = "conformance")]
pub mod conformance;
pub mod ik;
pub mod planner;
#[cfg(feature = "coal")]
pub mod python;
pub mod qp_planner;
pub mod robot;

pub use collision::{
    CheckOptions, CollisionChecker, CollisionDampers, DamperConfig, Hit, Obstacle, ObstacleParams,
    Obstacles, ParryChecker, Proximity, RobotCollider, ShapeQuery, VoxelCloud,
};
pub use ik::{
    IkConfig, IkOutcome, IkSolution, LinearConstraint, QpIk, SolveOptions, StepConstraints,
};
pub use planner::{
    BoxObstacle, GraspPlan, JointTrajectory, Phase, PlanOutcome, PlanRequest, Planner,
    PlanningScene, RejectReason, Rejection, RobotState, Stage, TrajectoryPoint, frame_extrinsics,
};
pub use qp_planner::{PlannerConfig, QpPlanner};
pub use robot::{
    Collision, Geometry, Joint, JointKind, JointLimits, Link, LinkPoses, Mimic, RobotModel,
    UR5E_2F85_URDF, UR5E_READY,
};
