//! Hand landmarks: the 21 keypoints of each hand in an RGB image, for the pointing
//! plugin (index finger MCP → PIP → DIP → TIP gives the pointing ray).
//!
//! [`HandLandmarker`] is the seam: [`MediaPipeHands`] (feature `mediapipe`) runs Google's
//! MediaPipe Hands models, [`FixedLandmarks`] returns keypoints the caller already has
//! (from their own tracker, or ground truth in tests), and `()` never finds a hand.
//!
//! # Coordinates
//! Image points are continuous pixel coordinates with **integer values at pixel
//! centres**, as everywhere in TOG ([`tog_core::CameraIntrinsics::pixel`] rounds them):
//! pixel `(u, v)` covers `[u − 0.5, u + 0.5) × [v − 0.5, v + 0.5)`. MediaPipe's own
//! normalised coordinates relate to them by `x_mp = (u + 0.5) / width`. Landmarks may
//! lie outside the image: the model extrapolates fingers cut off by the border.
//!
//! # For implementers
//! - `landmarks` takes any image a [`RgbImage`] can hold, 1×1 and extreme aspect ratios
//!   included, and must not panic on any of them (nor on any model output).
//! - Return every hand found, **best first**, each with finite coordinates. No hand is
//!   an outcome, `Ok(vec![])`, never an error.
//! - `Err` is for broken backends only (a model that fails to run); say what failed.
//! - Fill [`Hand`] in the conventions documented on its fields; a field your tracker
//!   does not estimate gets the neutral value documented there.
//! - Be deterministic for the same image, and callable from several threads (`&self`).
//!
//! # For callers
//! - Landmarkers are `Send + Sync` and object-safe; `&T`, `Box<T>` and `Arc<T>` are
//!   landmarkers too.
//! - An empty `Vec` means no hand: the pointing plugin turns it into
//!   [`tog_core::Error::NoHand`].
//! - Index [`Hand::landmarks`] with the constants of this module ([`INDEX_TIP`], ...).
//!   Check that a landmark is inside the image before reading depth under it.

use std::sync::Arc;

use nalgebra::{Point2, Point3, Vector2};
use tog_core::{Result, RgbImage};

#[cfg(feature = "mediapipe")]
pub mod mediapipe;

#[cfg(feature = "mediapipe")]
pub use mediapipe::{
    LandmarkTensors, MediaPipeConfig, MediaPipeHands, MediaPipeVariant, PalmDetection, PalmTensors,
    roi_from_landmarks,
};

/// Number of landmarks of a hand.
pub const NUM_LANDMARKS: usize = 21;

/// Wrist.
pub const WRIST: usize = 0;
/// Thumb carpometacarpal joint.
pub const THUMB_CMC: usize = 1;
/// Thumb metacarpophalangeal joint.
pub const THUMB_MCP: usize = 2;
/// Thumb interphalangeal joint.
pub const THUMB_IP: usize = 3;
/// Thumb tip.
pub const THUMB_TIP: usize = 4;
/// Index finger metacarpophalangeal joint (knuckle).
pub const INDEX_MCP: usize = 5;
/// Index finger proximal interphalangeal joint.
pub const INDEX_PIP: usize = 6;
/// Index finger distal interphalangeal joint.
pub const INDEX_DIP: usize = 7;
/// Index finger tip.
pub const INDEX_TIP: usize = 8;
/// Middle finger metacarpophalangeal joint.
pub const MIDDLE_MCP: usize = 9;
/// Middle finger proximal interphalangeal joint.
pub const MIDDLE_PIP: usize = 10;
/// Middle finger distal interphalangeal joint.
pub const MIDDLE_DIP: usize = 11;
/// Middle finger tip.
pub const MIDDLE_TIP: usize = 12;
/// Ring finger metacarpophalangeal joint.
pub const RING_MCP: usize = 13;
/// Ring finger proximal interphalangeal joint.
pub const RING_PIP: usize = 14;
/// Ring finger distal interphalangeal joint.
pub const RING_DIP: usize = 15;
/// Ring finger tip.
pub const RING_TIP: usize = 16;
/// Little finger metacarpophalangeal joint.
pub const PINKY_MCP: usize = 17;
/// Little finger proximal interphalangeal joint.
pub const PINKY_PIP: usize = 18;
/// Little finger distal interphalangeal joint.
pub const PINKY_DIP: usize = 19;
/// Little finger tip.
pub const PINKY_TIP: usize = 20;

/// The index finger from knuckle to tip, the landmarks a pointing ray is fitted to.
pub const INDEX_FINGER: [usize; 4] = [INDEX_MCP, INDEX_PIP, INDEX_DIP, INDEX_TIP];

/// A rotated square of the image, the region a landmark model looked at.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Roi {
    /// Centre, image pixels (integer = pixel centre).
    pub center: Point2<f64>,
    /// Side of the square, pixels.
    pub size: f64,
    /// Rotation of the square in the image plane, radians, in `(−π, π]`; positive turns
    /// it clockwise on screen (image y points down). 0 = upright.
    pub rotation: f64,
}

impl Roi {
    /// The image point (pixels) of a point of the square given in normalised square
    /// coordinates (`(0, 0)` top-left corner, `(1, 1)` bottom-right, before rotation).
    pub fn to_image(&self, p: Point2<f64>) -> Point2<f64> {
        let (s, c) = self.rotation.sin_cos();
        let d = (p.coords - Vector2::new(0.5, 0.5)) * self.size;
        self.center + Vector2::new(c * d.x - s * d.y, s * d.x + c * d.y)
    }

    /// The upright square around `points` (a tenth of its side as margin), or `None`
    /// when a point is not finite or there is none.
    pub fn bounding(points: &[Point2<f64>]) -> Option<Roi> {
        let first = points.first()?;
        let (mut lo, mut hi) = (first.coords, first.coords);
        for p in points {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return None;
            }
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        let side = (hi - lo).max() * 1.1;
        Some(Roi {
            center: Point2::from((lo + hi) / 2.0),
            size: side.max(1.0),
            rotation: 0.0,
        })
    }
}

/// One hand: 21 landmarks in the image and in metres, with the model's confidences.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Hand {
    /// Landmarks in image pixels (continuous, integer = pixel centre), indexed by
    /// [`WRIST`], [`INDEX_TIP`], ... May lie outside the image.
    pub landmarks: [Point2<f64>; NUM_LANDMARKS],
    /// MediaPipe's relative depth of each landmark, in image pixels (the scale of x):
    /// 0 at the wrist, negative = nearer the camera than the wrist. Only the ordering
    /// and rough ratios are meaningful; 0 everywhere when unknown.
    pub depth_rel: [f64; NUM_LANDMARKS],
    /// Landmarks in metres, origin near the hand's centre, x and y along the image's
    /// axes (x right, y down), z away from the camera. All zero when unknown.
    pub world: [Point3<f64>; NUM_LANDMARKS],
    /// Probability that this is a hand, `[0, 1]`.
    pub presence: f64,
    /// Probability that this is a right hand, assuming an unmirrored camera image (not a
    /// selfie view), `[0, 1]`; 0.5 when unknown.
    pub right_handed: f64,
    /// The palm detector's score for this hand, `[0, 1]` (1 for given keypoints).
    pub palm_score: f64,
    /// The region the landmarks were estimated in.
    pub roi: Roi,
}

impl Hand {
    /// A hand from image keypoints alone (your own tracker, ground truth): depth and
    /// world landmarks zero (unknown), presence and palm score 1, handedness 0.5, the ROI
    /// the upright square around the points. `Err` when a keypoint is not finite.
    pub fn from_image_points(landmarks: [Point2<f64>; NUM_LANDMARKS]) -> Result<Hand> {
        let roi = Roi::bounding(&landmarks).ok_or_else(|| {
            tog_core::Error::invalid_argument("landmarks", "every keypoint must be finite")
        })?;
        Ok(Hand {
            landmarks,
            depth_rel: [0.0; NUM_LANDMARKS],
            world: [Point3::origin(); NUM_LANDMARKS],
            presence: 1.0,
            right_handed: 0.5,
            palm_score: 1.0,
            roi,
        })
    }

    /// The four index-finger points, knuckle to tip, in image pixels.
    pub fn index_finger(&self) -> [Point2<f64>; 4] {
        INDEX_FINGER.map(|i| self.landmarks[i])
    }
}

/// Finds hands and their landmarks in an RGB image (see the [module docs](self) for the
/// contract).
pub trait HandLandmarker: Send + Sync {
    /// The hands in `rgb`, best first; empty when there is none.
    fn landmarks(&self, rgb: &RgbImage) -> Result<Vec<Hand>>;
}

/// The no-op landmarker: never finds a hand.
impl HandLandmarker for () {
    fn landmarks(&self, _rgb: &RgbImage) -> Result<Vec<Hand>> {
        Ok(Vec::new())
    }
}

impl<T: HandLandmarker + ?Sized> HandLandmarker for &T {
    fn landmarks(&self, rgb: &RgbImage) -> Result<Vec<Hand>> {
        (**self).landmarks(rgb)
    }
}

impl<T: HandLandmarker + ?Sized> HandLandmarker for Box<T> {
    fn landmarks(&self, rgb: &RgbImage) -> Result<Vec<Hand>> {
        (**self).landmarks(rgb)
    }
}

impl<T: HandLandmarker + ?Sized> HandLandmarker for Arc<T> {
    fn landmarks(&self, rgb: &RgbImage) -> Result<Vec<Hand>> {
        (**self).landmarks(rgb)
    }
}

/// A landmarker that returns the hands it was given, whatever the image: for callers
/// with their own hand tracker, and for tests with ground-truth keypoints.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FixedLandmarks {
    hands: Vec<Hand>,
}

impl FixedLandmarks {
    /// Returns `hands` (best first) for every image.
    pub fn new(hands: Vec<Hand>) -> Self {
        Self { hands }
    }

    /// One hand given by its image keypoints (see [`Hand::from_image_points`]).
    pub fn from_image_points(landmarks: [Point2<f64>; NUM_LANDMARKS]) -> Result<Self> {
        Ok(Self::new(vec![Hand::from_image_points(landmarks)?]))
    }

    /// The hands returned.
    pub fn hands(&self) -> &[Hand] {
        &self.hands
    }
}

impl HandLandmarker for FixedLandmarks {
    fn landmarks(&self, _rgb: &RgbImage) -> Result<Vec<Hand>> {
        Ok(self.hands.clone())
    }
}
