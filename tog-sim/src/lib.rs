#![doc = include_str!("../README.md")]

pub mod annotate;
#[cfg(feature = "dart")]
pub mod clutter;
pub mod collision_labels;
#[cfg(feature = "dart")]
pub mod dart;
#[cfg(feature = "dart")]
pub mod dataset;
pub mod eval;
pub mod force_closure;
pub mod ground_truth;
pub mod hand;
pub mod model_files;
pub mod objects;
#[cfg(feature = "dart")]
pub mod pick;
#[cfg(feature = "mcap")]
pub mod record;
pub mod render;
pub mod scene;
pub mod sensor;
pub mod shape;
pub mod wrist;

pub use annotate::{AnnotationParams, annotate_model, annotate_shape, surface_points};
#[cfg(feature = "dart")]
pub use clutter::{
    ClutterParams, CollisionDetector, SettleParams, SettleReport, generate_settled, settle,
};
pub use collision_labels::{EvalGripper, collision_labels};
#[cfg(feature = "dart")]
pub use dart::{DartInfo, dart_info, dart_or_skip};
#[cfg(feature = "dart")]
pub use dataset::{DatasetParams, DatasetWriter, SceneReport};
pub use eval::baselines::{OracleDetector, RandomDetector, SceneMasked};
pub use eval::{
    ApAccumulator, ApSummary, EvalParams, EvalView, ModelCache, eval_target, eval_view,
    precision_table,
};
pub use ground_truth::{
    GraspCheck, RestingReport, check_grasp, check_grasps, distance_to_object, resting_report,
};
pub use hand::{HandParams, HandPart, PointingHand};
pub use objects::{ObjectModel, Split, library, model, models_of};
#[cfg(feature = "dart")]
pub use pick::{
    FingerTouch, HandMotion, PickFrame, PickOutcome, PickParams, PickReport, execute_plan,
    motion_in_hand,
};
#[cfg(feature = "mcap")]
pub use record::{EpisodeRecording, record_episode};
pub use render::{HAND_LABEL, RenderOutput, render, render_with_hand};
pub use scene::{
    Primitive, SceneObject, SceneParams, TABLE_HALF_EXTENTS, TabletopScene, ViewParams,
    first_visible, robot_base_pose, sample_camera_pose, visible_center,
};
pub use sensor::{CapParams, SensorModel, cap_views};
pub use shape::{ConvexHull, ObjectShape, Piece, PieceGeometry};
pub use wrist::{ObservationView, WristCamera};
