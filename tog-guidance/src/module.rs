//! The Multimodal Guidance Module: registered plugins behind one [`Guidance`], built in
//! code or from a TOML file.
//!
//! ```toml
//! [[plugin]]
//! name = "click"
//! [plugin.config]
//! search_radius_px = 4
//!
//! [[plugin]]
//! name = "mask"
//! ```

use serde::Deserialize;
use tog_core::registry::{Registry, empty_config, parse_config};
use tog_core::{Error, Mask, Result, RgbdFrame, Target};

use crate::cue::{Cue, CueKind};
use crate::guidance::Guidance;
use crate::mask::MaskGuidance;

/// Name → constructor for guidance plugins.
pub type GuidanceRegistry = Registry<dyn Guidance>;

/// A registry with the plugins of this crate (`"mask"`). `tog-plugins` adds its own with
/// `tog_plugins::register`.
pub fn builtin_registry() -> GuidanceRegistry {
    let mut r = GuidanceRegistry::new("guidance");
    r.register("mask", |cfg| {
        Ok(Box::new(MaskGuidance::new(parse_config("mask", cfg)?)?))
    });
    r
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModuleFile {
    #[serde(default)]
    plugin: Vec<PluginEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PluginEntry {
    name: String,
    #[serde(default)]
    config: Option<toml::Value>,
}

/// Several guidance plugins behind one: a cue goes to the first plugin that accepts it.
#[derive(Default)]
pub struct GuidanceModule {
    plugins: Vec<Box<dyn Guidance>>,
}

impl GuidanceModule {
    /// An empty module.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a plugin (tried after the ones already added).
    pub fn with(mut self, plugin: impl Guidance + 'static) -> Self {
        self.plugins.push(Box::new(plugin));
        self
    }

    /// Adds a boxed plugin.
    pub fn push(&mut self, plugin: Box<dyn Guidance>) {
        self.plugins.push(plugin);
    }

    /// Builds the module from a TOML description (see the [module docs](self)).
    pub fn from_toml(registry: &GuidanceRegistry, text: &str) -> Result<Self> {
        let file: ModuleFile = toml::from_str(text).map_err(|e| Error::Config {
            plugin: "guidance module".into(),
            reason: e.to_string(),
        })?;
        let mut module = Self::new();
        for entry in file.plugin {
            let cfg = entry.config.unwrap_or_else(empty_config);
            module.push(registry.build(&entry.name, &cfg)?);
        }
        Ok(module)
    }

    /// Names of the plugins, in dispatch order.
    pub fn plugin_names(&self) -> Vec<&str> {
        self.plugins.iter().map(|p| p.name()).collect()
    }
}

impl Guidance for GuidanceModule {
    fn name(&self) -> &str {
        "guidance-module"
    }

    fn accepts(&self, cue: &Cue) -> bool {
        self.plugins.iter().any(|p| p.accepts(cue))
    }

    #[tracing::instrument(name = "guidance_locate", skip_all, fields(cue = %cue.kind()))]
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        self.dispatch(cue)?.locate(frame, cue)
    }

    fn score_candidates(
        &self,
        frame: &RgbdFrame,
        cue: &Cue,
        candidates: &[Mask],
    ) -> Result<Vec<f64>> {
        self.dispatch(cue)?.score_candidates(frame, cue, candidates)
    }
}

impl GuidanceModule {
    /// The first plugin that accepts `cue`.
    fn dispatch(&self, cue: &Cue) -> Result<&dyn Guidance> {
        match self.plugins.iter().find(|p| p.accepts(cue)) {
            Some(p) => Ok(p.as_ref()),
            None => Err(Error::UnsupportedCue {
                plugin: format!("guidance module [{}]", self.plugin_names().join(", ")),
                cue: cue.kind().to_string(),
                accepted: CueKind::ALL
                    .iter()
                    .filter(|k| self.plugins.iter().any(|p| accepts_kind(p.as_ref(), **k)))
                    .map(|k| k.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    }
}

/// Whether a plugin accepts a representative cue of `kind` (for messages).
fn accepts_kind(p: &dyn Guidance, kind: CueKind) -> bool {
    crate::cue::representative_cues()
        .iter()
        .any(|c| c.kind() == kind && p.accepts(c))
}
