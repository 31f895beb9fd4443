#![doc = include_str!("../README.md")]

pub use tog_core as core;
pub use tog_guidance as guidance;
pub use tog_planning as planning;
pub use tog_plugins as plugins;
pub use tog_sim as sim;
