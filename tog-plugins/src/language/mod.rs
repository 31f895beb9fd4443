//! The weight-free language plugin: a free-text instruction ("the small red cup on the
//! left") is parsed by rules into the descriptors of a target ([`parse`]), and scene
//! instances are matched against them by geometry and colour; [`colour`] names an
//! instance's pixels with the basic colour terms in a way that survives shading. Nothing
//! here needs model weights, so it is the default when no detector is installed.

pub mod colour;
pub mod ground;
pub mod instances;
pub mod parse;

pub use ground::{Candidate, Grounding, LanguageConfig, LanguageGuidance, ground};
pub use instances::{Instance, InstanceParams, ShapeFeatures, segment_instances};
