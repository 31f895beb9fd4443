#![doc = include_str!("../README.md")]

#[cfg(feature = "dart")]
pub mod clutter;
#[cfg(feature = "dart")]
pub mod dart;
pub mod ground_truth;
pub mod objects;
pub mod render;
pub mod scene;
pub mod sensor;
pub mod shape;

#[cfg(feature = "dart")]
pub use clutter::{
    ClutterParams, CollisionDetector, SettleParams, SettleReport, generate_settled, settle,
};
#[cfg(feature = "dart")]
pub use dart::{DartInfo, dart_info, dart_or_skip};
pub use ground_truth::{
    GraspCheck, RestingReport, check_grasp, check_grasps, distance_to_object, resting_report,
};
pub use objects::{ObjectModel, Split, library, model, models_of};
pub use render::{RenderOutput, render};
pub use scene::{
    Primitive, SceneObject, SceneParams, TabletopScene, ViewParams, sample_camera_pose,
    visible_center,
};
pub use sensor::{CapParams, SensorModel, cap_views};
pub use shape::{ConvexHull, ObjectShape, Piece, PieceGeometry};
