//! The `GraspDetector` trait: a located target in an RGB-D frame in, scored 6-DoF
//! grasps on that target out.
//!
//! # For detector authors
//! - `detect` receives a frame whose images agree in size and whose depth is finite
//!   (guaranteed by [`RgbdFrame`]) and a [`Target`] produced by guidance. Call
//!   [`Target::validate_for`] first: a mask of the wrong size, an empty mask, a mask
//!   with no depth under it or non-finite seeds must give `Err`, never a panic.
//! - Return grasps in the **camera frame**, graspnetAPI's convention
//!   ([`crate::grasp`]): finite values, orthonormal rotations with determinant +1,
//!   widths in `[0, max_width]` of your gripper (at most 0.1 m), sorted by score, best
//!   first, with NMS applied.
//! - Grasps must be on the target: their grasp points near the target's surface, not on
//!   the neighbours.
//! - Finding no grasp is an outcome, not an error: return an empty [`GraspSet`].
//! - Be deterministic for the same inputs and configuration (seed any sampling).
//! - Run the kit in `tog_core::conformance` (feature `conformance`) on your detector:
//!   `tog_core::detector_conformance!(my_detector, MyDetector::default());`
//!
//! # For callers
//! - `Err` means the input was unusable (see [`crate::Error`]); an empty set means the
//!   detector found nothing feasible on this target.
//! - Detectors are `Send + Sync` and object-safe; `&T`, `Box<T>` and `Arc<T>` are
//!   detectors too, so `Box<dyn GraspDetector>` plugs anywhere.

use std::sync::Arc;

use crate::error::Result;
use crate::frame::RgbdFrame;
use crate::grasp::GraspSet;
use crate::target::Target;

/// Predicts grasps on a target (see the [module docs](self) for the contract).
pub trait GraspDetector: Send + Sync {
    /// A short stable name (`"antipodal"`, `"tognet"`), used in logs and benchmarks.
    fn name(&self) -> &str;
    /// Grasps on `target`, camera frame, best first.
    fn detect(&self, frame: &RgbdFrame, target: &Target) -> Result<GraspSet>;
}

impl<T: GraspDetector + ?Sized> GraspDetector for &T {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn detect(&self, frame: &RgbdFrame, target: &Target) -> Result<GraspSet> {
        (**self).detect(frame, target)
    }
}

impl<T: GraspDetector + ?Sized> GraspDetector for Box<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn detect(&self, frame: &RgbdFrame, target: &Target) -> Result<GraspSet> {
        (**self).detect(frame, target)
    }
}

impl<T: GraspDetector + ?Sized> GraspDetector for Arc<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn detect(&self, frame: &RgbdFrame, target: &Target) -> Result<GraspSet> {
        (**self).detect(frame, target)
    }
}
