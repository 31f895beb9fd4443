//! The conformance kits on every built-in detector, guidance plugin and planner. A plugin author
//! runs the same checks on their own implementation with the same two macros.

use tog::core::AntipodalDetector;
use tog::core::tognet::TogNetDetector;
use tog::guidance::{GuidanceModule, MaskGuidance};
use tog::plugins::{ClickGuidance, LanguageGuidance, PointingConfig, PointingGuidance};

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

mod new_plugins {
    use std::sync::Arc;

    use tog::core::nalgebra::{Point3, Unit};
    use tog::guidance::conformance::{FixtureScene, default_cues};
    use tog::guidance::{Cue, GuidanceModule};
    use tog::plugins::{
        FixedLandmarks, FusionConfig, FusionGuidance, LanguageGuidance, PointingConfig,
        PointingGuidance,
    };

    /// A ray from 60 % of the way to the red box's centre, at it.
    pub fn ray_at_red_box(scene: &FixtureScene) -> Cue {
        let c = Point3::from(scene.objects[0].pose.translation.vector);
        let origin = c + (Point3::origin() - c) * 0.4;
        Cue::Ray {
            origin,
            direction: Unit::new_normalize(c - origin),
        }
    }

    pub fn ray_cues(scene: &FixtureScene) -> Vec<Cue> {
        vec![ray_at_red_box(scene)]
    }

    /// "The red box", a ray at it, and both fused; "the object" (ambiguous alone) with the ray.
    pub fn fused_cues(scene: &FixtureScene) -> Vec<Cue> {
        vec![
            Cue::Fused(vec![Cue::text("the red box"), ray_at_red_box(scene)]),
            Cue::Fused(vec![Cue::text("the object"), ray_at_red_box(scene)]),
            Cue::Fused(vec![Cue::text("the red one")]),
        ]
    }

    pub fn all_cues(scene: &FixtureScene) -> Vec<Cue> {
        let mut c = default_cues(scene);
        c.extend(fused_cues(scene));
        c.push(ray_at_red_box(scene));
        c
    }

    pub fn fusion() -> FusionGuidance {
        FusionGuidance::new(
            FusionConfig::default(),
            GuidanceModule::new()
                .with(LanguageGuidance::default())
                .with(PointingGuidance::rays_only(PointingConfig::default()).expect("valid")),
        )
        .expect("valid")
    }

    pub fn pointing_with_no_hand() -> PointingGuidance {
        PointingGuidance::new(
            PointingConfig::default(),
            Arc::new(FixedLandmarks::default()),
        )
        .expect("valid")
    }
}

tog_guidance::guidance_conformance!(language, LanguageGuidance::default());
tog_guidance::guidance_conformance!(
    pointing_rays,
    PointingGuidance::rays_only(PointingConfig::default()).expect("valid"),
    new_plugins::ray_cues
);
tog_guidance::guidance_conformance!(
    pointing_with_landmarker,
    new_plugins::pointing_with_no_hand(),
    new_plugins::ray_cues
);
tog_guidance::guidance_conformance!(fusion, new_plugins::fusion(), new_plugins::fused_cues);
tog_guidance::guidance_conformance!(
    all_plugins_from_toml,
    GuidanceModule::from_toml(
        &tog::plugins::registry(),
        r#"
[[plugin]]
name = "click"
[[plugin]]
name = "mask"
[[plugin]]
name = "language"
[[plugin]]
name = "pointing"
[plugin.config]
landmarker = "none"
[[plugin]]
name = "fusion"
[[plugin.config.plugins]]
name = "language"
[[plugin.config.plugins]]
name = "pointing"
[plugin.config.plugins.config]
landmarker = "none"
"#
    )
    .expect("valid config"),
    new_plugins::all_cues
);

tog_planning::planner_conformance!(
    qp_planner,
    tog::planning::QpPlanner::ur5e_2f85(),
    tog::planning::conformance::PlannerFixture::ur5e_2f85()
);
