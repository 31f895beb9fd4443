//! Cues: what a person gives the robot to say which object they mean.

use std::any::Any;
use std::fmt;
use std::sync::Arc;

use nalgebra::{Point3, Unit, Vector3};
use tog_core::Mask;

/// One piece of human guidance. Open-ended: plugins we have not thought of carry their
/// input in [`Cue::Custom`].
#[derive(Clone)]
#[non_exhaustive]
pub enum Cue {
    /// A language instruction ("give me the yellow bottle").
    Text(String),
    /// A click on the camera image, continuous pixel coordinates (integer = pixel centre).
    Pixel {
        /// Column.
        u: f64,
        /// Row.
        v: f64,
    },
    /// A ray already found (a pointing ray, gaze), camera frame.
    Ray {
        /// Ray origin, metres.
        origin: Point3<f64>,
        /// Ray direction.
        direction: Unit<Vector3<f64>>,
    },
    /// "Read the pointing hand from the frame."
    Gesture,
    /// A segmentation mask of the target (ground truth, or from another segmenter).
    Mask(Mask),
    /// Anything else; the plugin downcasts it.
    Custom(Arc<dyn Any + Send + Sync>),
    /// Several cues about the same target at once ("the red one" while pointing), for a
    /// plugin that fuses them (`tog_plugins::FusionGuidance`).
    Fused(Vec<Cue>),
}

/// The kind of a [`Cue`], for `accepts` and error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum CueKind {
    /// [`Cue::Text`]
    Text,
    /// [`Cue::Pixel`]
    Pixel,
    /// [`Cue::Ray`]
    Ray,
    /// [`Cue::Gesture`]
    Gesture,
    /// [`Cue::Mask`]
    Mask,
    /// [`Cue::Custom`]
    Custom,
    /// [`Cue::Fused`]
    Fused,
}

impl CueKind {
    /// Every kind.
    pub const ALL: [CueKind; 7] = [
        CueKind::Text,
        CueKind::Pixel,
        CueKind::Ray,
        CueKind::Gesture,
        CueKind::Mask,
        CueKind::Custom,
        CueKind::Fused,
    ];

    /// Lower-case name ("pixel").
    pub fn as_str(self) -> &'static str {
        match self {
            CueKind::Text => "text",
            CueKind::Pixel => "pixel",
            CueKind::Ray => "ray",
            CueKind::Gesture => "gesture",
            CueKind::Mask => "mask",
            CueKind::Custom => "custom",
            CueKind::Fused => "fused",
        }
    }
}

impl fmt::Display for CueKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Cue {
    /// The cue's kind.
    pub fn kind(&self) -> CueKind {
        match self {
            Cue::Text(_) => CueKind::Text,
            Cue::Pixel { .. } => CueKind::Pixel,
            Cue::Ray { .. } => CueKind::Ray,
            Cue::Gesture => CueKind::Gesture,
            Cue::Mask(_) => CueKind::Mask,
            Cue::Custom(_) => CueKind::Custom,
            Cue::Fused(_) => CueKind::Fused,
        }
    }

    /// A click at `(u, v)`.
    pub fn pixel(u: f64, v: f64) -> Self {
        Cue::Pixel { u, v }
    }

    /// A language instruction.
    pub fn text(s: impl Into<String>) -> Self {
        Cue::Text(s.into())
    }
}

impl fmt::Debug for Cue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Cue::Text(s) => f.debug_tuple("Text").field(s).finish(),
            Cue::Pixel { u, v } => f.debug_struct("Pixel").field("u", u).field("v", v).finish(),
            Cue::Ray { origin, direction } => f
                .debug_struct("Ray")
                .field("origin", origin)
                .field("direction", direction)
                .finish(),
            Cue::Gesture => f.write_str("Gesture"),
            Cue::Mask(m) => write!(f, "Mask({}x{}, {} px)", m.width(), m.height(), m.count()),
            Cue::Custom(_) => f.write_str("Custom(..)"),
            Cue::Fused(cues) => f.debug_tuple("Fused").field(cues).finish(),
        }
    }
}

/// One cue of every kind, with neutral contents, for asking a plugin which kinds it
/// takes (`accepts` should decide by kind; contents are checked by `locate`).
pub fn representative_cues() -> Vec<Cue> {
    vec![
        Cue::Text("the object".into()),
        Cue::Pixel { u: 0.0, v: 0.0 },
        Cue::Ray {
            origin: Point3::origin(),
            direction: Vector3::z_axis(),
        },
        Cue::Gesture,
        Cue::Mask(Mask::empty(1, 1)),
        Cue::Custom(Arc::new(())),
        Cue::Fused(vec![Cue::Text("the object".into()), Cue::Gesture]),
    ]
}
