//! Compile-time plugin registries: a name maps to a constructor that takes the plugin's
//! TOML configuration, so an app can build its pipeline from a config file.
//!
//! ```
//! use tog_core::registry::{Registry, detector_registry, parse_config};
//! use tog_core::{AntipodalDetector, GraspDetector};
//!
//! // the built-in detectors, and one more under another name
//! let mut detectors = detector_registry();
//! detectors.register("antipodal-wide", |cfg| {
//!     let mut config: tog_core::AntipodalConfig = parse_config("antipodal-wide", cfg)?;
//!     config.friction = 0.8;
//!     Ok(Box::new(AntipodalDetector::new(config)?))
//! });
//! let cfg: toml::Value = toml::from_str("num_samples = 200").unwrap();
//! let d = detectors.build("antipodal", &cfg).unwrap();
//! assert_eq!(d.name(), "antipodal");
//! assert!(detectors.build("nope", &cfg).is_err());
//! // typos in a config are errors, not silently ignored
//! let typo: toml::Value = toml::from_str("num_sample = 200").unwrap();
//! assert!(detectors.build("antipodal", &typo).is_err());
//! ```

use std::collections::BTreeMap;

use serde::de::DeserializeOwned;

use crate::antipodal::AntipodalDetector;
use crate::detector::GraspDetector;
use crate::error::{Error, Result};

/// Builds a plugin from its TOML configuration.
pub type Constructor<T> = Box<dyn Fn(&toml::Value) -> Result<Box<T>> + Send + Sync>;

/// Name → constructor, for one kind of plugin (`T` is usually `dyn SomeTrait`).
pub struct Registry<T: ?Sized> {
    kind: &'static str,
    entries: BTreeMap<String, Constructor<T>>,
}

impl<T: ?Sized> Registry<T> {
    /// An empty registry; `kind` names the plugin kind in errors ("detector", "guidance").
    pub fn new(kind: &'static str) -> Self {
        Self {
            kind,
            entries: BTreeMap::new(),
        }
    }

    /// Registers (or replaces) a constructor.
    pub fn register(
        &mut self,
        name: impl Into<String>,
        ctor: impl Fn(&toml::Value) -> Result<Box<T>> + Send + Sync + 'static,
    ) -> &mut Self {
        self.entries.insert(name.into(), Box::new(ctor));
        self
    }

    /// Builds plugin `name` from `config` (a TOML table; an empty table means defaults).
    pub fn build(&self, name: &str, config: &toml::Value) -> Result<Box<T>> {
        let ctor = self.entries.get(name).ok_or_else(|| Error::UnknownPlugin {
            name: format!("{} {name}", self.kind),
            available: self.names().join(", "),
        })?;
        ctor(config)
    }

    /// Registered names, sorted.
    pub fn names(&self) -> Vec<String> {
        self.entries.keys().cloned().collect()
    }

    /// Whether `name` is registered.
    pub fn contains(&self, name: &str) -> bool {
        self.entries.contains_key(name)
    }
}

impl<T: ?Sized> std::fmt::Debug for Registry<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Registry")
            .field("kind", &self.kind)
            .field("names", &self.names())
            .finish()
    }
}

/// Deserialises a plugin configuration, mapping TOML errors to [`Error::Config`] that
/// name the plugin. Use `#[serde(deny_unknown_fields, default)]` on `C` so typos are
/// caught and missing keys take defaults.
pub fn parse_config<C: DeserializeOwned>(plugin: &str, config: &toml::Value) -> Result<C> {
    C::deserialize(config.clone()).map_err(|e| Error::Config {
        plugin: plugin.to_string(),
        reason: e.to_string(),
    })
}

/// An empty TOML table: "all defaults".
pub fn empty_config() -> toml::Value {
    toml::Value::Table(toml::map::Map::new())
}

/// A registry holding this crate's detectors: `"antipodal"` ([`AntipodalDetector`],
/// configured by [`crate::AntipodalConfig`]).
pub fn detector_registry() -> Registry<dyn GraspDetector> {
    let mut r: Registry<dyn GraspDetector> = Registry::new("detector");
    r.register("antipodal", |cfg| {
        Ok(Box::new(AntipodalDetector::new(parse_config(
            "antipodal",
            cfg,
        )?)?))
    });
    r
}
