#![doc = include_str!("../README.md")]

#[cfg(feature = "conformance")]
pub mod conformance;
pub mod cue;
pub mod guidance;
pub mod mask;
pub mod module;
pub mod sampling;
pub mod segment;

pub use cue::{Cue, CueKind};
pub use guidance::{Guidance, overlap, unsupported};
pub use mask::{MaskConfig, MaskGuidance};
pub use module::{GuidanceModule, GuidanceRegistry, builtin_registry};
pub use sampling::{DEFAULT_REGION_CENTRES, farthest_point_indices, sample_region_centres};
pub use segment::{SegmentParams, grow_surface};

/// The types most programs need.
pub mod prelude {
    pub use crate::{Cue, CueKind, Guidance, GuidanceModule, MaskGuidance};
}
