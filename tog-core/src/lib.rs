#![doc = include_str!("../README.md")]

pub mod antipodal;
pub mod camera;
pub mod cloud;
pub mod collision;
#[cfg(feature = "conformance")]
pub mod conformance;
pub mod detector;
pub mod error;
pub mod frame;
pub mod geometry;
pub mod grasp;
pub mod gripper;
pub mod images;
pub mod io;
pub mod nms;
pub mod patch;
pub mod plane;
pub mod registry;
pub mod sampling;
pub mod target;
pub mod tognet;
pub mod voxel;

/// The deep-learning framework TOGNet runs on (for training loops and custom devices).
#[cfg(feature = "tognet")]
pub use burn;
pub use nalgebra;

pub use antipodal::{AntipodalConfig, AntipodalDetector};
pub use camera::CameraIntrinsics;
pub use cloud::PointCloud;
pub use collision::{CollisionFilter, CollisionParams, CollisionReport};
pub use detector::GraspDetector;
pub use error::{Error, Result};
pub use frame::RgbdFrame;
pub use grasp::{Grasp, GraspSet};
pub use gripper::{GripperModel, Housing};
pub use images::{DepthImage, LabelImage, Mask, RgbImage};
pub use nms::NmsParams;
pub use patch::{PatchBatch, PatchParams, crop_patches};
pub use plane::{Plane, PlaneParams, fit_dominant_plane};
pub use target::Target;

/// The types most programs need.
pub mod prelude {
    pub use crate::{
        AntipodalDetector, CameraIntrinsics, Error, Grasp, GraspDetector, GraspSet, GripperModel,
        Mask, NmsParams, PointCloud, Result, RgbdFrame, Target,
    };
    pub use nalgebra::{Isometry3, Point3, Vector3};
}
