//! The error type shared by every TOG crate.
//!
//! `Err` is for bad input and broken backends only. Things a caller is expected to
//! inspect (an empty grasp set, an unreachable grasp, an IK that did not converge) are
//! returned as values, never as errors.

use std::path::PathBuf;

/// Result alias used across TOG.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in TOG, with the fields a caller needs to react.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Two images (or an image and the intrinsics) disagree on their size.
    #[error(
        "size mismatch: {what} is {}x{} but {}x{} was expected; resize or crop it so that every image of the frame matches the camera intrinsics",
        got.0, got.1, expected.0, expected.1
    )]
    SizeMismatch {
        /// Which buffer was wrong (`"depth"`, `"mask"`, ...).
        what: &'static str,
        /// Expected `(width, height)` in pixels.
        expected: (u32, u32),
        /// Actual `(width, height)` in pixels.
        got: (u32, u32),
    },

    /// A buffer does not hold `width * height * channels` values.
    #[error("{what} has {got} values but a {width}x{height} image needs {expected}")]
    BufferLength {
        /// Which buffer was wrong.
        what: &'static str,
        /// Image width in pixels.
        width: u32,
        /// Image height in pixels.
        height: u32,
        /// Number of values needed.
        expected: usize,
        /// Number of values given.
        got: usize,
    },

    /// A depth reading is NaN, infinite or negative.
    #[error(
        "invalid depth {value} m at pixel ({u}, {v}): depth must be finite and >= 0 (0 = no reading); \
         use DepthImage::from_metres_lossy to mark NaN, infinite or negative readings as missing"
    )]
    InvalidDepth {
        /// Pixel column.
        u: u32,
        /// Pixel row.
        v: u32,
        /// The offending value, in metres.
        value: f32,
    },

    /// A pixel coordinate lies outside the image.
    #[error(
        "pixel ({u}, {v}) is outside the {width}x{height} image; pixel coordinates run from (0, 0) to (width - 1, height - 1)"
    )]
    PixelOutOfBounds {
        /// Column that was asked for.
        u: f64,
        /// Row that was asked for.
        v: f64,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },

    /// No valid depth reading near a pixel.
    #[error(
        "no valid depth within {radius} px of pixel ({u}, {v}); pick a pixel on a surface the depth camera sees, \
         or fill the depth holes first"
    )]
    NoValidDepth {
        /// Column that was asked for.
        u: f64,
        /// Row that was asked for.
        v: f64,
        /// Search radius in pixels.
        radius: u32,
    },

    /// A target has no usable pixels or points.
    #[error("empty target: {reason}")]
    EmptyTarget {
        /// What was missing.
        reason: String,
    },

    /// Camera intrinsics that cannot describe a pinhole camera.
    #[error("invalid camera intrinsics: {reason}")]
    InvalidIntrinsics {
        /// What was wrong.
        reason: String,
    },

    /// A graspnet `(N, 17)` array that does not describe grasps.
    #[error("invalid grasp array: {reason}")]
    InvalidGraspArray {
        /// What was wrong.
        reason: String,
    },

    /// A parameter outside its valid range.
    #[error("invalid argument `{name}`: {reason}")]
    InvalidArgument {
        /// Parameter name.
        name: &'static str,
        /// What was wrong and what is allowed.
        reason: String,
    },

    /// A guidance plugin was given a cue it does not handle.
    #[error("guidance plugin `{plugin}` does not accept {cue} cues; it accepts: {accepted}")]
    UnsupportedCue {
        /// Plugin name.
        plugin: String,
        /// Kind of the refused cue.
        cue: String,
        /// Kinds the plugin accepts.
        accepted: String,
    },

    /// A registry lookup for a name nobody registered.
    #[error("unknown plugin `{name}`; registered plugins: {available}")]
    UnknownPlugin {
        /// The name asked for.
        name: String,
        /// Comma-separated list of registered names.
        available: String,
    },

    /// A plugin configuration that does not parse or validate.
    #[error("invalid configuration for `{plugin}`: {reason}")]
    Config {
        /// Plugin name.
        plugin: String,
        /// What was wrong.
        reason: String,
    },

    /// A file could not be read or written.
    #[error("cannot access {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        #[source]
        source: std::io::Error,
    },

    /// A file was read but its contents are not what they should be.
    #[error("cannot decode {}: {reason}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },

    /// A network checkpoint does not fit the network: a tensor is missing, has the wrong
    /// shape or type, or is not one of the network's.
    #[error("TOGNet checkpoint {origin}: tensor `{tensor}` {reason}")]
    CheckpointTensor {
        /// Where the checkpoint came from (a path, or "the embedded weights").
        origin: String,
        /// The tensor's name, PyTorch style (`layer1.0.conv1.weight`).
        tensor: String,
        /// What is wrong with it.
        reason: String,
    },

    /// A network checkpoint cannot be read at all (not safetensors, truncated, no config).
    #[error("TOGNet checkpoint {origin}: {reason}")]
    Checkpoint {
        /// Where the checkpoint came from.
        origin: String,
        /// What is wrong.
        reason: String,
    },

    /// A robot description (URDF) that cannot be used.
    #[error("invalid robot description {origin}: {reason}")]
    InvalidRobot {
        /// Where it came from (a path, or "<string>").
        origin: String,
        /// What is wrong and what to do.
        reason: String,
    },

    /// A gesture cue, but no usable pointing hand in the frame.
    #[error("no pointing hand found: {reason}")]
    NoHand {
        /// What was missing (no palm detected, landmarks below the presence threshold,
        /// no depth under the index finger, ...) and what to do.
        reason: String,
    },

    /// A pointing (or gaze) ray that meets no object of the scene.
    #[error("the ray hits nothing: {reason}")]
    RayMiss {
        /// Why, and what to do.
        reason: String,
    },

    /// A language instruction that names nothing present in the frame.
    #[error("cannot ground \"{instruction}\": {reason}")]
    NotGrounded {
        /// The instruction as given.
        instruction: String,
        /// What was not understood or not found.
        reason: String,
    },

    /// A cue that fits several objects about equally well.
    #[error("\"{cue}\" is ambiguous: {} fit about equally well ({}); add a colour, a position or a click", candidates.len(), candidates.join(", "))]
    Ambiguous {
        /// The cue as given.
        cue: String,
        /// The candidates, best first, each described ("the red box on the left, score 0.82").
        candidates: Vec<String>,
    },

    /// A model or external backend failed.
    #[error("backend `{name}` failed: {source}")]
    Backend {
        /// Backend name.
        name: String,
        /// The backend's own error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl Error {
    /// Shorthand for [`Error::InvalidArgument`].
    pub fn invalid_argument(name: &'static str, reason: impl Into<String>) -> Self {
        Error::InvalidArgument {
            name,
            reason: reason.into(),
        }
    }

    /// Shorthand for [`Error::EmptyTarget`].
    pub fn empty_target(reason: impl Into<String>) -> Self {
        Error::EmptyTarget {
            reason: reason.into(),
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// Shorthand for [`Error::Format`].
    pub fn format(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            reason: reason.into(),
        }
    }
}
