//! The conformance kits on every built-in detector and guidance plugin. A plugin author
//! runs the same checks on their own implementation with the same two macros.

use tog::core::AntipodalDetector;
use tog::core::tognet::TogNetDetector;
use tog::guidance::{GuidanceModule, MaskGuidance};
use tog::plugins::ClickGuidance;

tog_core::detector_conformance!(antipodal, AntipodalDetector::default());
tog_core::detector_conformance!(
    tognet,
    TogNetDetector::pretrained().expect("the embedded TOGNet weights load")
);

tog_guidance::guidance_conformance!(click, ClickGuidance::default());
tog_guidance::guidance_conformance!(mask, MaskGuidance::default());
tog_guidance::guidance_conformance!(
    guidance_module,
    GuidanceModule::new()
        .with(ClickGuidance::default())
        .with(MaskGuidance::default())
);
tog_guidance::guidance_conformance!(
    guidance_module_from_toml,
    GuidanceModule::from_toml(
        &tog::plugins::registry(),
        "[[plugin]]\nname = \"click\"\n[[plugin]]\nname = \"mask\"\n"
    )
    .expect("valid config")
);
