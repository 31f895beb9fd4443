//! Guidance end to end on rendered scenes: pointing from a rendered hand (ground-truth
//! keypoints and MediaPipe's), and several cues fused.

use std::sync::Arc;

use tog::core::conformance::fixture::fixture_scene;
use tog::core::nalgebra::{Point2, Point3, Unit};
use tog::core::{CameraIntrinsics, Error, LabelImage, Target};
use tog::guidance::{Cue, Guidance, GuidanceModule};
use tog::plugins::hands::{INDEX_FINGER, NUM_LANDMARKS};
use tog::plugins::{
    FixedLandmarks, FusionConfig, FusionGuidance, HandLandmarker, LanguageGuidance,
    MediaPipeConfig, MediaPipeHands, PointingConfig, PointingGuidance,
};
use tog::sim::{
    HandParams, PointingHand, RenderOutput, SceneParams, TabletopScene, ViewParams,
    render_with_hand, sample_camera_pose,
};

fn on_object(t: &Target, labels: &LabelImage, id: u16) -> bool {
    let n = t.mask.count();
    let on = t
        .mask
        .pixels()
        .filter(|&(u, v)| labels.get(u, v) == Some(id + 1))
        .count();
    n > 0 && 2 * on >= n
}

/// A render of scene `seed` with a hand pointing at its first object that a hand can
/// point at: the render, the target id, the hand's ground-truth image keypoints.
fn pointing_episode(seed: u64) -> Option<(RenderOutput, u16, [Point2<f64>; NUM_LANDMARKS])> {
    let k = CameraIntrinsics::d435_640x480();
    let scene = TabletopScene::generate(seed, &SceneParams::default()).ok()?;
    let cam = sample_camera_pose(seed, &ViewParams::default()).ok()?;
    for o in &scene.objects {
        let aim = o.top_center().expect("generated shapes are valid");
        let Some(hand) = (0..4)
            .filter_map(|s| {
                PointingHand::for_view(aim, &cam, &k, &HandParams::default(), seed * 16 + s)
            })
            .find(|h| !h.intersects_scene(&scene).expect("valid scene"))
        else {
            continue;
        };
        let out = render_with_hand(&scene, &k, &cam, Some(&hand)).ok()?;
        if out.labels.count_of(o.id) < 400 {
            continue;
        }
        let kp: Vec<Point2<f64>> = hand
            .keypoints_in_image(&k, &cam)
            .iter()
            .copied()
            .collect::<Option<_>>()?;
        return Some((out, o.id, kp.try_into().ok()?));
    }
    None
}

#[test]
fn pointing_with_ground_truth_keypoints_finds_the_object_in_rendered_scenes() {
    let (mut episodes, mut correct) = (0, 0);
    for seed in 0..8 {
        let Some((out, id, kp)) = pointing_episode(seed) else {
            continue;
        };
        let plugin = PointingGuidance::new(
            PointingConfig::default(),
            Arc::new(FixedLandmarks::from_image_points(kp).expect("finite")),
        )
        .expect("valid");
        episodes += 1;
        match plugin.locate(&out.frame, &Cue::Gesture) {
            Ok(t) if on_object(&t, &out.labels, id) => correct += 1,
            Ok(t) => eprintln!("seed {seed}: wrong object ({:?})", t.label),
            Err(e) => eprintln!("seed {seed}: {e}"),
        }
    }
    assert!(episodes >= 6, "only {episodes} scenes could place a hand");
    assert!(
        correct * 10 >= episodes * 9,
        "{correct} of {episodes} correct"
    );
}

#[test]
fn mediapipe_reads_a_rendered_hand_and_the_pointing_plugin_follows_it() {
    let hands =
        Arc::new(MediaPipeHands::new(MediaPipeConfig::for_tabletop()).expect("models load"));
    let mut report = Vec::new();
    let mut good = 0;
    for seed in 0..8 {
        let Some((out, id, truth)) = pointing_episode(seed) else {
            continue;
        };
        let found = hands.landmarks(out.frame.rgb()).expect("runs");
        let Some(h) = found.first() else {
            report.push(format!("seed {seed}: no hand"));
            continue;
        };
        let err = INDEX_FINGER
            .iter()
            .map(|&i| (h.landmarks[i] - truth[i]).norm())
            .fold(0.0, f64::max);
        let plugin =
            PointingGuidance::new(PointingConfig::default(), hands.clone()).expect("valid");
        let hit = plugin
            .locate(&out.frame, &Cue::Gesture)
            .is_ok_and(|t| on_object(&t, &out.labels, id));
        report.push(format!(
            "seed {seed}: presence {:.3}, index-finger error {err:.1} px, target {}",
            h.presence,
            if hit { "right" } else { "wrong" }
        ));
        good += usize::from(h.presence >= 0.8 && hit);
    }
    eprintln!("{}", report.join("\n"));
    // a floor under the figure measured when this was written (6 of 8), not a target
    assert!(
        good >= 5,
        "{good} renders read with presence >= 0.8 and the right target:\n{}",
        report.join("\n")
    );
}

#[test]
fn a_ray_breaks_the_tie_of_an_ambiguous_instruction() {
    let scene = fixture_scene();
    let language = LanguageGuidance::default();
    assert!(matches!(
        language.locate(&scene.frame, &Cue::text("the object")),
        Err(Error::Ambiguous { .. })
    ));
    let fusion = FusionGuidance::new(
        FusionConfig::default(),
        GuidanceModule::new()
            .with(language)
            .with(PointingGuidance::rays_only(PointingConfig::default()).expect("valid")),
    )
    .expect("valid");
    for id in [0usize, 1] {
        let c = Point3::from(scene.objects[id].pose.translation.vector);
        let origin = c + (Point3::origin() - c) * 0.4;
        let ray = Cue::Ray {
            origin,
            direction: Unit::new_normalize(c - origin),
        };
        let cues = vec![Cue::text("the object"), ray];
        let s = fusion.scores(&scene.frame, &cues).expect("scores");
        assert_eq!(s.per_cue.len(), 2);
        assert_eq!(s.instances.len(), 2);
        let t = fusion
            .locate(&scene.frame, &Cue::Fused(cues))
            .expect("fused");
        assert!(
            on_object(&t, &scene.labels, id as u16),
            "object {id}: {:?}",
            t.label
        );
    }
    // an empty or nested fused cue is an error, not a panic
    assert!(fusion.locate(&scene.frame, &Cue::Fused(vec![])).is_err());
    assert!(
        fusion
            .locate(
                &scene.frame,
                &Cue::Fused(vec![Cue::Fused(vec![Cue::text("the red box")])])
            )
            .is_err()
    );
    // a cue no inner plugin takes
    assert!(matches!(
        fusion.locate(&scene.frame, &Cue::Fused(vec![Cue::pixel(3.0, 3.0)])),
        Err(Error::UnsupportedCue { .. })
    ));
}

#[test]
fn the_registry_builds_every_plugin_from_toml_and_rejects_bad_configs() {
    let registry = tog::plugins::registry();
    for name in [
        "click",
        "mask",
        "language",
        "pointing",
        "fusion",
        "open-vocab",
    ] {
        assert!(registry.contains(name), "{name} is not registered");
    }
    let module = GuidanceModule::from_toml(
        &registry,
        r#"
[[plugin]]
name = "pointing"
[plugin.config.pointing]
max_angle_deg = 8.0
[[plugin]]
name = "fusion"
ambiguity_margin = 0.3
[[plugin.config.plugins]]
name = "language"
"#,
    );
    // `ambiguity_margin` belongs under [plugin.config]: the module file rejects it
    assert!(
        matches!(module, Err(Error::Config { .. })),
        "{:?}",
        module.err()
    );
    let module = GuidanceModule::from_toml(
        &registry,
        r#"
[[plugin]]
name = "pointing"
[plugin.config.pointing]
max_angle_deg = 8.0
[[plugin]]
name = "fusion"
[plugin.config]
ambiguity_margin = 0.3
[[plugin.config.plugins]]
name = "language"
"#,
    )
    .expect("valid");
    assert_eq!(module.plugin_names(), ["pointing", "fusion"]);
    assert!(
        module.accepts(&Cue::Gesture),
        "MediaPipe is the default landmarker"
    );
    for (what, text) in [
        ("no inner plugins", "[[plugin]]\nname = \"fusion\"\n"),
        (
            "nested fusion",
            "[[plugin]]\nname = \"fusion\"\n[[plugin.config.plugins]]\nname = \"fusion\"\n",
        ),
        (
            "a typo in the fusion config",
            "[[plugin]]\nname = \"fusion\"\n[plugin.config]\nambiguity_margn = 0.3\n[[plugin.config.plugins]]\nname = \"language\"\n",
        ),
        (
            "an unknown landmarker",
            "[[plugin]]\nname = \"pointing\"\n[plugin.config]\nlandmarker = \"openpose\"\n",
        ),
        (
            "a bad language value",
            "[[plugin]]\nname = \"language\"\n[plugin.config]\nmin_score = 2.0\n",
        ),
        (
            "missing open-vocab files",
            "[[plugin]]\nname = \"open-vocab\"\n[plugin.config]\ndetector = \"/nonexistent/gdino.onnx\"\nsam_encoder = \"/nonexistent/e.onnx\"\nsam_decoder = \"/nonexistent/d.onnx\"\nvocab = \"/nonexistent/vocab.txt\"\n",
        ),
    ] {
        match GuidanceModule::from_toml(&registry, text) {
            Err(Error::Config { .. } | Error::Io { .. }) => {}
            other => panic!(
                "{what}: want a Config or Io error, got {:?}",
                other.map(|m| m.plugin_names().len())
            ),
        }
    }
}
