#![doc = include_str!("../README.md")]

pub mod click;
pub mod hands;
pub mod language;
pub mod pointing;
mod surface;

pub use click::{ClickConfig, ClickGuidance};
pub use hands::{FixedLandmarks, Hand, HandLandmarker, Roi};
#[cfg(feature = "mediapipe")]
pub use hands::{MediaPipeConfig, MediaPipeHands};
pub use language::{LanguageConfig, LanguageGuidance};
pub use pointing::{PointingConfig, PointingGuidance};

use tog_core::registry::parse_config;
use tog_guidance::GuidanceRegistry;

/// Registers this crate's plugins (`"click"`) in a guidance registry.
pub fn register(registry: &mut GuidanceRegistry) {
    registry.register("click", |cfg| {
        Ok(Box::new(ClickGuidance::new(parse_config("click", cfg)?)?))
    });
}

/// tog-guidance's built-in registry plus this crate's plugins.
pub fn registry() -> GuidanceRegistry {
    let mut r = tog_guidance::builtin_registry();
    register(&mut r);
    r
}
