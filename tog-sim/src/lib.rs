#![doc = include_str!("../README.md")]

pub mod ground_truth;
pub mod render;
pub mod scene;

pub use ground_truth::{GraspCheck, check_grasp, distance_to_object};
pub use render::{RenderOutput, render};
pub use scene::{
    Primitive, SceneObject, SceneParams, TabletopScene, ViewParams, sample_camera_pose,
    visible_center,
};
