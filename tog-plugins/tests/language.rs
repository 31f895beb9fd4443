//! The language plugin on the conformance fixture (a red box, object 0, and a blue
//! cylinder on a table): grounding, ambiguity and bad instructions.

use tog_core::conformance::fixture::{FixtureScene, fixture_scene};
use tog_core::{DepthImage, Error, RgbdFrame, Target};
use tog_guidance::{Cue, Guidance};
use tog_plugins::{LanguageConfig, LanguageGuidance};

/// Fraction of the target's mask on object `id`.
fn on_object(scene: &FixtureScene, t: &Target, id: u16) -> f64 {
    let n = t.mask.count().max(1);
    let on = t
        .mask
        .pixels()
        .filter(|&(u, v)| scene.labels.get(u, v) == Some(id + 1))
        .count();
    on as f64 / n as f64
}

fn locate(scene: &FixtureScene, text: &str) -> tog_core::Result<Target> {
    LanguageGuidance::default().locate(&scene.frame, &Cue::text(text))
}

#[test]
fn colour_category_and_shape_words_find_the_named_object() {
    let scene = fixture_scene();
    for (text, id) in [
        ("the red box", 0),
        ("give me the red one", 0),
        ("pick up the box", 0),
        ("the blue cylinder", 1),
        ("hand me the blue one", 1),
        ("the can", 1),
        ("the tall one", 1),
        ("the object on the right", 1),
        ("the leftmost object", 0),
        ("the box next to the blue cylinder", 0),
        ("not the red one", 1),
    ] {
        let t = locate(&scene, text).unwrap_or_else(|e| panic!("\"{text}\": {e}"));
        let on = on_object(&scene, &t, id);
        assert!(on > 0.9, "\"{text}\": {on:.2} of the mask on object {id}");
        assert!(t.seeds.len() >= 4, "\"{text}\": {} seeds", t.seeds.len());
        assert!((0.0..=1.0).contains(&t.confidence), "{}", t.confidence);
        let label = t.label.as_deref().unwrap_or("");
        assert!(label.contains(text), "label {label:?}");
    }
}

#[test]
fn grounding_reports_every_instance_and_the_margin() {
    let scene = fixture_scene();
    let g = LanguageGuidance::default()
        .ground(&scene.frame, "the red box")
        .expect("grounds");
    assert_eq!(g.candidates.len(), 2, "two objects on the table");
    assert!(!g.ambiguous);
    assert!(g.margin() > 0.5, "margin {}", g.margin());
    assert!(g.candidates[0].score > g.candidates[1].score);
    assert!(
        g.candidates[0].description.contains("red"),
        "{}",
        g.candidates[0].description
    );
}

#[test]
fn an_ambiguous_instruction_names_both_candidates() {
    let scene = fixture_scene();
    match locate(&scene, "the object") {
        Err(Error::Ambiguous { cue, candidates }) => {
            assert_eq!(cue, "the object");
            assert_eq!(candidates.len(), 2, "{candidates:?}");
            let all = candidates.join(" | ");
            assert!(all.contains("red") && all.contains("blue"), "{all}");
        }
        other => panic!("want Ambiguous, got {:?}", other.map(|t| t.label)),
    }
    let g = LanguageGuidance::default()
        .ground(&scene.frame, "the object")
        .expect("grounds");
    assert!(g.ambiguous);
}

#[test]
fn instructions_naming_nothing_present_say_what_was_not_found() {
    let scene = fixture_scene();
    for (text, expect) in [
        ("the green ball", "no object fits"),
        ("the yellow one", "no object fits"),
        ("", "names no object"),
        ("please", "names no object"),
        ("the flibbertigibbet", "flibbertigibbet"),
    ] {
        match locate(&scene, text) {
            Err(Error::NotGrounded {
                instruction,
                reason,
            }) => {
                assert_eq!(instruction, text);
                assert!(reason.contains(expect), "\"{text}\": {reason}");
            }
            other => panic!(
                "\"{text}\": want NotGrounded, got {:?}",
                other.map(|t| t.label)
            ),
        }
    }
}

#[test]
fn a_frame_without_depth_is_not_grounded_and_does_not_panic() {
    let scene = fixture_scene();
    let (w, h) = scene.frame.size();
    for value in [0.0f32, f32::NAN] {
        let depth = DepthImage::new(w, h, vec![value; (w * h) as usize]);
        let Ok(depth) = depth else { continue };
        let frame = RgbdFrame::new(scene.frame.rgb().clone(), depth, *scene.frame.intrinsics())
            .expect("sizes agree");
        let r = LanguageGuidance::default().locate(&frame, &Cue::text("the red box"));
        assert!(
            matches!(r, Err(Error::NotGrounded { .. })),
            "{value}: {:?}",
            r.map(|t| t.label)
        );
    }
}

#[test]
fn other_cues_are_unsupported_and_bad_configs_are_errors() {
    let scene = fixture_scene();
    let r = LanguageGuidance::default().locate(&scene.frame, &Cue::pixel(10.0, 10.0));
    assert!(matches!(r, Err(Error::UnsupportedCue { .. })));
    for bad in [
        LanguageConfig {
            ambiguity_margin: 1.5,
            ..Default::default()
        },
        LanguageConfig {
            near_sigma: 0.0,
            ..Default::default()
        },
        LanguageConfig {
            num_seeds: 0,
            ..Default::default()
        },
    ] {
        assert!(matches!(
            LanguageGuidance::new(bad),
            Err(Error::Config { .. })
        ));
    }
}
