//! The pointing plugin on the conformance fixture: rays given directly, hands given as
//! keypoints, and the errors for no hand and for rays that miss.

use std::sync::Arc;

use nalgebra::{Point2, Point3, Unit, Vector3};
use tog_core::conformance::fixture::{FixtureScene, fixture_scene};
use tog_core::{Error, Target};
use tog_guidance::{Cue, Guidance};
use tog_plugins::hands::NUM_LANDMARKS;
use tog_plugins::pointing::fit_line;
use tog_plugins::{FixedLandmarks, PointingConfig, PointingGuidance};

fn on_object(scene: &FixtureScene, t: &Target, id: u16) -> f64 {
    let n = t.mask.count().max(1);
    let on = t
        .mask
        .pixels()
        .filter(|&(u, v)| scene.labels.get(u, v) == Some(id + 1))
        .count();
    on as f64 / n as f64
}

/// A ray from 25 cm before object `id`'s centre (towards the camera and up), at it.
fn ray_at(scene: &FixtureScene, id: usize) -> Cue {
    let c = Point3::from(scene.objects[id].pose.translation.vector);
    let origin = c + (Point3::origin() - c) * 0.4;
    Cue::Ray {
        origin,
        direction: Unit::new_normalize(c - origin),
    }
}

#[test]
fn a_ray_at_each_object_designates_it() {
    let scene = fixture_scene();
    let p = PointingGuidance::rays_only(PointingConfig::default()).expect("valid");
    for id in [0usize, 1] {
        let t = p.locate(&scene.frame, &ray_at(&scene, id)).expect("hits");
        let on = on_object(&scene, &t, id as u16);
        assert!(on > 0.9, "object {id}: {on:.2} of the mask on it");
        assert!(t.confidence > 0.5, "{}", t.confidence);
        for s in &t.seeds {
            assert!(
                scene.distance_to_object(id, s) < 0.01,
                "seed {s} off object {id}"
            );
        }
    }
}

#[test]
fn rays_that_hit_nothing_are_ray_miss() {
    let scene = fixture_scene();
    let p = PointingGuidance::rays_only(PointingConfig::default()).expect("valid");
    let c = Point3::from(scene.objects[0].pose.translation.vector);
    let origin = c + (Point3::origin() - c) * 0.4;
    for (what, direction) in [
        ("back at the camera", -Vector3::z()),
        ("away from the table", origin - c),
        ("sideways above the table", Vector3::x()),
    ] {
        let cue = Cue::Ray {
            origin,
            direction: Unit::new_normalize(direction),
        };
        match p.locate(&scene.frame, &cue) {
            Err(Error::RayMiss { reason }) => assert!(reason.contains("deg"), "{reason}"),
            other => panic!("{what}: want RayMiss, got {:?}", other.map(|t| t.label)),
        }
    }
    let nan = Cue::Ray {
        origin: Point3::new(f64::NAN, 0.0, 0.0),
        direction: Vector3::z_axis(),
    };
    assert!(p.locate(&scene.frame, &nan).is_err());
}

#[test]
fn no_hand_in_the_image_is_no_hand() {
    let scene = fixture_scene();
    for (what, lm) in [
        (
            "a landmarker that finds nothing",
            FixedLandmarks::new(vec![]),
        ),
        ("a hand below min_presence", {
            let mut h =
                tog_plugins::Hand::from_image_points([Point2::new(10.0, 10.0); NUM_LANDMARKS])
                    .expect("finite");
            h.presence = 0.1;
            FixedLandmarks::new(vec![h])
        }),
        (
            "a hand outside the image",
            FixedLandmarks::from_image_points([Point2::new(-500.0, -500.0); NUM_LANDMARKS])
                .expect("finite"),
        ),
    ] {
        let p = PointingGuidance::new(PointingConfig::default(), Arc::new(lm)).expect("valid");
        match p.locate(&scene.frame, &Cue::Gesture) {
            Err(Error::NoHand { reason }) => assert!(!reason.is_empty()),
            other => panic!("{what}: want NoHand, got {:?}", other.map(|t| t.label)),
        }
    }
    let rays = PointingGuidance::rays_only(PointingConfig::default()).expect("valid");
    assert!(!rays.accepts(&Cue::Gesture));
    assert!(matches!(
        rays.locate(&scene.frame, &Cue::Gesture),
        Err(Error::UnsupportedCue { .. })
    ));
    assert!(matches!(
        rays.locate(&scene.frame, &Cue::text("that one")),
        Err(Error::UnsupportedCue { .. })
    ));
}

#[test]
fn the_fitted_line_recovers_a_noisy_finger() {
    let d = Vector3::new(1.0, 2.0, -0.5).normalize();
    let base = Point3::new(0.1, -0.2, 0.5);
    let pts: Vec<Point3<f64>> = (0..4)
        .map(|i| {
            let wobble = Vector3::new(0.0, 0.0, if i % 2 == 0 { 1e-4 } else { -1e-4 });
            base + d * (0.03 * f64::from(i)) + wobble
        })
        .collect();
    let (_, dir, rms) = fit_line(&pts).expect("fits");
    assert!(dir.dot(&d) > 0.9999, "direction {dir:?}");
    assert!(rms < 2e-4, "rms {rms}");
    assert!(fit_line(&pts[..1]).is_none());
    assert!(fit_line(&[base, Point3::new(f64::NAN, 0.0, 0.0)]).is_none());
}

#[test]
fn bad_configs_are_errors() {
    for bad in [
        PointingConfig {
            max_angle_deg: 0.0,
            ..Default::default()
        },
        PointingConfig {
            max_angle_deg: 95.0,
            ..Default::default()
        },
        PointingConfig {
            min_hit_points: 0,
            ..Default::default()
        },
        PointingConfig {
            min_presence: 2.0,
            ..Default::default()
        },
    ] {
        assert!(matches!(
            PointingGuidance::rays_only(bad),
            Err(Error::Config { .. })
        ));
    }
}
