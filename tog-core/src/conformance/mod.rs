//! The conformance kit for [`GraspDetector`] implementations (feature `conformance`).
//!
//! Every check is a public function over `&dyn GraspDetector` that panics with a
//! message saying what the contract wants when the detector breaks it; the
//! [`detector_conformance!`](crate::detector_conformance) macro turns them into one
//! `#[test]` each:
//!
//! ```ignore
//! tog_core::detector_conformance!(my_detector, MyDetector::new());
//! ```
//!
//! The checks run on [`fixture::fixture_scene`], a box and a cylinder on a table. Not
//! API-stable: checks may be added.

pub mod fixture;

use nalgebra::{Matrix3, Point3};

use crate::detector::GraspDetector;
use crate::frame::RgbdFrame;
use crate::grasp::GraspSet;
use crate::images::{DepthImage, Mask};
use crate::target::Target;
use fixture::{FixtureScene, fixture_scene};

/// Largest width any detector may return, metres (graspnetAPI clips at 0.1).
pub const MAX_WIDTH: f64 = 0.1;
/// A grasp point counts as "on the target" within this distance of its surface, metres.
pub const ON_TARGET_DISTANCE: f64 = 0.02;
/// Fraction of grasps that must be on the target.
pub const ON_TARGET_FRACTION: f64 = 0.9;

fn detect_fixture(d: &dyn GraspDetector) -> (FixtureScene, GraspSet) {
    let scene = fixture_scene();
    let grasps = d
        .detect(&scene.frame, &scene.target)
        .unwrap_or_else(|e| panic!("{}: detect failed on the fixture scene: {e}", d.name()));
    (scene, grasps)
}

/// The detector finds at least one grasp on an easy, fully visible box.
pub fn finds_grasps_on_fixture(d: &dyn GraspDetector) {
    let (_, g) = detect_fixture(d);
    assert!(
        !g.is_empty(),
        "{}: no grasp on the fixture's 6 × 4.5 × 4 cm box",
        d.name()
    );
}

/// Every value of every grasp is finite.
pub fn grasps_are_finite(d: &dyn GraspDetector) {
    let (_, gs) = detect_fixture(d);
    for (i, g) in gs.iter().enumerate() {
        assert!(
            g.to_row().iter().all(|x| x.is_finite()),
            "{}: grasp {i} has a non-finite value: {g:?}",
            d.name()
        );
    }
}

/// Rotations are orthonormal with determinant +1 (to 1e-6).
pub fn rotations_are_orthonormal(d: &dyn GraspDetector) {
    let (_, gs) = detect_fixture(d);
    for (i, g) in gs.iter().enumerate() {
        let err = (g.rotation.transpose() * g.rotation - Matrix3::identity()).amax();
        assert!(
            err < 1e-6 && (g.rotation.determinant() - 1.0).abs() < 1e-6,
            "{}: grasp {i} rotation is not a rotation (‖RᵀR − I‖ = {err:e}, det = {})",
            d.name(),
            g.rotation.determinant()
        );
    }
}

/// Widths lie in `[0, MAX_WIDTH]`, heights and depths are ≥ 0.
pub fn widths_in_range(d: &dyn GraspDetector) {
    let (_, gs) = detect_fixture(d);
    for (i, g) in gs.iter().enumerate() {
        assert!(
            (0.0..=MAX_WIDTH).contains(&g.width) && g.height >= 0.0 && g.depth >= 0.0,
            "{}: grasp {i} has width {} (allowed [0, {MAX_WIDTH}]), height {}, depth {}",
            d.name(),
            g.width,
            g.height,
            g.depth
        );
    }
}

/// Grasps come sorted by score, best first.
pub fn sorted_by_score(d: &dyn GraspDetector) {
    let (_, gs) = detect_fixture(d);
    for (i, w) in gs.as_slice().windows(2).enumerate() {
        assert!(
            w[0].score >= w[1].score,
            "{}: grasps {i} and {} are out of order ({} < {})",
            d.name(),
            i + 1,
            w[0].score,
            w[1].score
        );
    }
}

/// At least [`ON_TARGET_FRACTION`] of the grasp points lie within [`ON_TARGET_DISTANCE`]
/// of the target's surface, and the best grasp does.
pub fn grasps_near_target(d: &dyn GraspDetector) {
    let (scene, gs) = detect_fixture(d);
    assert!(
        !gs.is_empty(),
        "{}: no grasp on the fixture target",
        d.name()
    );
    let dist: Vec<f64> = gs
        .iter()
        .map(|g| scene.distance_to_object(0, &g.point()))
        .collect();
    let near = dist.iter().filter(|&&x| x <= ON_TARGET_DISTANCE).count();
    let frac = near as f64 / gs.len() as f64;
    assert!(
        frac >= ON_TARGET_FRACTION,
        "{}: only {near}/{} grasp points within {ON_TARGET_DISTANCE} m of the target surface",
        d.name(),
        gs.len()
    );
    assert!(
        dist[0] <= ON_TARGET_DISTANCE,
        "{}: the best grasp is {} m from the target",
        d.name(),
        dist[0]
    );
}

/// Bad targets are `Err`, not panics and not grasps: a mask of the wrong size, an empty
/// mask, a mask over pixels without depth and non-finite seeds.
pub fn bad_targets_are_errors(d: &dyn GraspDetector) {
    let scene = fixture_scene();
    let (w, h) = scene.frame.size();
    let seeds = scene.target.seeds.clone();
    let cases: Vec<(&str, Target)> = vec![
        (
            "mask of the wrong size",
            Target::new(Mask::empty(w / 2, h), seeds.clone()),
        ),
        ("empty mask", Target::new(Mask::empty(w, h), seeds.clone())),
        (
            "NaN seed",
            Target::new(
                scene.target.mask.clone(),
                vec![Point3::new(f64::NAN, 0.0, 0.5)],
            ),
        ),
        (
            "seed behind the camera",
            Target::new(scene.target.mask.clone(), vec![Point3::new(0.0, 0.0, -0.5)]),
        ),
    ];
    for (what, target) in cases {
        if let Ok(g) = d.detect(&scene.frame, &target) {
            panic!(
                "{}: a target with a {what} gave Ok({} grasps), want Err",
                d.name(),
                g.len()
            );
        }
    }
    // the same target on a frame whose depth is missing under the whole mask
    let depth: Vec<f32> = scene
        .frame
        .depth()
        .as_slice()
        .iter()
        .zip(scene.target.mask.as_slice())
        .map(|(&z, &m)| if m { 0.0 } else { z })
        .collect();
    let holed = RgbdFrame::new(
        scene.frame.rgb().clone(),
        DepthImage::new(w, h, depth).expect("depth stays finite"),
        *scene.frame.intrinsics(),
    )
    .expect("sizes agree");
    if let Ok(g) = d.detect(&holed, &scene.target) {
        panic!(
            "{}: a target whose mask has no depth under it gave Ok({} grasps), want Err",
            d.name(),
            g.len()
        );
    }
}

/// The same frame and target give the same grasps.
pub fn deterministic(d: &dyn GraspDetector) {
    let (scene, a) = detect_fixture(d);
    let b = d
        .detect(&scene.frame, &scene.target)
        .unwrap_or_else(|e| panic!("{}: {e}", d.name()));
    assert_eq!(a, b, "{}: two runs on the same input differ", d.name());
}

/// The names of every check, in the order the macro emits them.
pub const CHECKS: &[&str] = &[
    "finds_grasps_on_fixture",
    "grasps_are_finite",
    "rotations_are_orthonormal",
    "widths_in_range",
    "sorted_by_score",
    "grasps_near_target",
    "bad_targets_are_errors",
    "deterministic",
];

/// One `#[test]` per detector conformance check, in a module named `$name`.
///
/// `$ctor` is an expression that builds the detector (it runs once per test).
#[macro_export]
macro_rules! detector_conformance {
    ($name:ident, $ctor:expr) => {
        #[allow(non_snake_case)]
        mod $name {
            #[allow(unused_imports)]
            use super::*;
            fn detector() -> ::std::boxed::Box<dyn $crate::GraspDetector> {
                ::std::boxed::Box::new($ctor)
            }
            #[test]
            fn finds_grasps_on_fixture() {
                $crate::conformance::finds_grasps_on_fixture(&*detector());
            }
            #[test]
            fn grasps_are_finite() {
                $crate::conformance::grasps_are_finite(&*detector());
            }
            #[test]
            fn rotations_are_orthonormal() {
                $crate::conformance::rotations_are_orthonormal(&*detector());
            }
            #[test]
            fn widths_in_range() {
                $crate::conformance::widths_in_range(&*detector());
            }
            #[test]
            fn sorted_by_score() {
                $crate::conformance::sorted_by_score(&*detector());
            }
            #[test]
            fn grasps_near_target() {
                $crate::conformance::grasps_near_target(&*detector());
            }
            #[test]
            fn bad_targets_are_errors() {
                $crate::conformance::bad_targets_are_errors(&*detector());
            }
            #[test]
            fn deterministic() {
                $crate::conformance::deterministic(&*detector());
            }
        }
    };
}
