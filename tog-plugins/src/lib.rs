#![doc = include_str!("../README.md")]

pub mod click;
pub mod fusion;
pub mod hands;
pub mod language;
#[cfg(feature = "open-vocab")]
pub mod open_vocab;
pub mod pointing;
mod surface;

pub use click::{ClickConfig, ClickGuidance};
pub use fusion::{FusionConfig, FusionGuidance};
pub use hands::{FixedLandmarks, Hand, HandLandmarker, Roi};
#[cfg(feature = "mediapipe")]
pub use hands::{MediaPipeConfig, MediaPipeHands};
pub use language::{LanguageConfig, LanguageGuidance};
#[cfg(feature = "open-vocab")]
pub use open_vocab::{OpenVocabConfig, OpenVocabGuidance};
pub use pointing::{PointingConfig, PointingGuidance};

use serde::Deserialize;
use tog_core::registry::{empty_config, parse_config};
use tog_guidance::{GuidanceModule, GuidanceRegistry};

/// Which hand landmarker the registry's `"pointing"` plugin reads gestures with.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LandmarkerChoice {
    /// MediaPipe Hands (feature `mediapipe`, the default when it is on).
    #[cfg_attr(feature = "mediapipe", default)]
    Mediapipe,
    /// None: the plugin takes rays only (the default without `mediapipe`).
    #[cfg_attr(not(feature = "mediapipe"), default)]
    None,
}

/// TOML configuration of the registry's `"pointing"` plugin.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PointingPluginConfig {
    /// `"mediapipe"` or `"none"` (rays only).
    pub landmarker: LandmarkerChoice,
    /// MediaPipe's settings (with `landmarker = "mediapipe"`; default
    /// [`MediaPipeConfig::for_tabletop`]).
    #[cfg(feature = "mediapipe")]
    pub mediapipe: MediaPipeConfig,
    /// The pointing plugin's own settings.
    pub pointing: PointingConfig,
}

impl Default for PointingPluginConfig {
    fn default() -> Self {
        Self {
            landmarker: LandmarkerChoice::default(),
            #[cfg(feature = "mediapipe")]
            mediapipe: MediaPipeConfig::for_tabletop(),
            pointing: PointingConfig::default(),
        }
    }
}

impl PointingPluginConfig {
    /// Builds the plugin (loads the hand models when asked for).
    pub fn build(&self) -> tog_core::Result<PointingGuidance> {
        match self.landmarker {
            #[cfg(feature = "mediapipe")]
            LandmarkerChoice::Mediapipe => PointingGuidance::new(
                self.pointing,
                std::sync::Arc::new(MediaPipeHands::new(self.mediapipe.clone())?),
            ),
            #[cfg(not(feature = "mediapipe"))]
            LandmarkerChoice::Mediapipe => Err(tog_core::Error::Config {
                plugin: "pointing".into(),
                reason: "landmarker = \"mediapipe\" needs tog-plugins' `mediapipe` feature; enable it or use landmarker = \"none\"".into(),
            }),
            LandmarkerChoice::None => PointingGuidance::rays_only(self.pointing),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InnerPlugin {
    name: String,
    #[serde(default)]
    config: Option<toml::Value>,
}

/// `plugins` and the [`FusionConfig`] keys beside it (checked by `FusionConfig`'s own
/// `deny_unknown_fields`: serde's does not combine with `flatten`).
#[derive(Deserialize)]
struct FusionPluginConfig {
    #[serde(default)]
    plugins: Vec<InnerPlugin>,
    #[serde(flatten)]
    fusion: toml::Table,
}

fn build_fusion(cfg: &toml::Value) -> tog_core::Result<FusionGuidance> {
    let file: FusionPluginConfig = parse_config("fusion", cfg)?;
    if file.plugins.is_empty() {
        return Err(tog_core::Error::Config {
            plugin: "fusion".into(),
            reason:
                "list the plugins to fuse with, e.g. [[plugin.config.plugins]] name = \"language\""
                    .into(),
        });
    }
    let inner = registry();
    let mut module = GuidanceModule::new();
    for p in &file.plugins {
        if p.name == "fusion" {
            return Err(tog_core::Error::Config {
                plugin: "fusion".into(),
                reason: "fusion plugins do not nest".into(),
            });
        }
        module.push(inner.build(&p.name, p.config.as_ref().unwrap_or(&empty_config()))?);
    }
    FusionGuidance::new(
        parse_config("fusion", &toml::Value::Table(file.fusion))?,
        module,
    )
}

/// Registers this crate's plugins in a guidance registry: `"click"`, `"language"`,
/// `"pointing"` ([`PointingPluginConfig`]), `"fusion"` (see [`fusion`]) and, with the
/// `open-vocab` feature, `"open-vocab"`.
pub fn register(registry: &mut GuidanceRegistry) {
    registry.register("click", |cfg| {
        Ok(Box::new(ClickGuidance::new(parse_config("click", cfg)?)?))
    });
    registry.register("language", |cfg| {
        Ok(Box::new(LanguageGuidance::new(parse_config(
            "language", cfg,
        )?)?))
    });
    registry.register("pointing", |cfg| {
        let c: PointingPluginConfig = parse_config("pointing", cfg)?;
        Ok(Box::new(c.build()?))
    });
    registry.register("fusion", |cfg| Ok(Box::new(build_fusion(cfg)?)));
    #[cfg(feature = "open-vocab")]
    registry.register("open-vocab", |cfg| {
        Ok(Box::new(OpenVocabGuidance::new(parse_config(
            "open-vocab",
            cfg,
        )?)?))
    });
}

/// tog-guidance's built-in registry plus this crate's plugins.
pub fn registry() -> GuidanceRegistry {
    let mut r = tog_guidance::builtin_registry();
    register(&mut r);
    r
}
