//! What guidance hands to a grasp detector: the target's image region and the 3D region
//! centres ("seeds") that TOGNet crops its patches around.

use nalgebra::Point3;

use crate::error::{Error, Result};
use crate::frame::RgbdFrame;
use crate::images::Mask;

/// A located target object.
///
/// `mask` covers the target's visible pixels as far as the guidance knows them (for a
/// click it is the surface segment around the click, for a ground-truth mask the mask
/// itself). `seeds` are region centres on the target's surface in the camera frame,
/// metres, ordered most-relevant first.
#[derive(Clone, Debug)]
pub struct Target {
    /// Pixels of the target, frame-sized.
    pub mask: Mask,
    /// Region centres on the target, camera frame, metres.
    pub seeds: Vec<Point3<f64>>,
    /// Human-readable label ("red box", "click at (320, 240)"), if any.
    pub label: Option<String>,
    /// How sure the guidance is, in `[0, 1]`.
    pub confidence: f64,
    /// Object id, when the guidance knows it (ground-truth masks in simulation).
    pub object_id: Option<i32>,
}

impl Target {
    /// A target from a mask and seeds, with confidence 1 and no label.
    pub fn new(mask: Mask, seeds: Vec<Point3<f64>>) -> Self {
        Self {
            mask,
            seeds,
            label: None,
            confidence: 1.0,
            object_id: None,
        }
    }

    /// Sets the label.
    pub fn with_label(mut self, label: impl Into<String>) -> Self {
        self.label = Some(label.into());
        self
    }

    /// Sets the confidence (clamped to `[0, 1]`).
    pub fn with_confidence(mut self, confidence: f64) -> Self {
        self.confidence = confidence.clamp(0.0, 1.0);
        self
    }

    /// Sets the object id.
    pub fn with_object_id(mut self, id: i32) -> Self {
        self.object_id = Some(id);
        self
    }

    /// Checks that the target can be used with `frame`: the mask has the frame's size,
    /// selects at least one pixel with depth, and every seed is finite and in front of
    /// the camera. Detectors call this first so bad targets become `Err`, not panics.
    pub fn validate_for(&self, frame: &RgbdFrame) -> Result<()> {
        if self.mask.size() != frame.size() {
            return Err(Error::SizeMismatch {
                what: "target mask",
                expected: frame.size(),
                got: self.mask.size(),
            });
        }
        if let Some(s) = self
            .seeds
            .iter()
            .find(|s| !(s.coords.iter().all(|c| c.is_finite()) && s.z > 0.0))
        {
            return Err(Error::invalid_argument(
                "target.seeds",
                format!("seed {s:?} is not a finite point in front of the camera"),
            ));
        }
        if self.mask.is_empty() {
            return Err(Error::empty_target(
                "the target mask selects no pixel; give the guidance a cue on a visible object",
            ));
        }
        if !self
            .mask
            .pixels()
            .any(|(u, v)| frame.depth().get(u, v).is_some())
        {
            return Err(Error::empty_target(format!(
                "none of the {} mask pixels has a depth reading",
                self.mask.count()
            )));
        }
        Ok(())
    }
}
