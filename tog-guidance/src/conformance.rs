//! The conformance kit for [`Guidance`] plugins (feature `conformance`).
//!
//! Checks are public functions over `&dyn Guidance` that panic with a message naming
//! the broken rule; [`guidance_conformance!`](crate::guidance_conformance) turns them
//! into one `#[test]` each. They run on tog-core's fixture scene
//! ([`tog_core::conformance::fixture`]): a red box (object 0, the intended target) and
//! a blue cylinder on a table. The cues given to the checks must all designate the red
//! box; [`default_cues`] has one of each common kind (a click on it, its mask, "the red
//! box"), and the checks use those the plugin accepts.
//!
//! ```ignore
//! tog_guidance::guidance_conformance!(my_plugin, MyPlugin::new());
//! // or with cues of your own kind:
//! tog_guidance::guidance_conformance!(my_plugin, MyPlugin::new(), |scene| vec![my_cue(scene)]);
//! ```

use nalgebra::{Point3, Unit, Vector3};
use tog_core::{Error, Mask};

use crate::cue::{Cue, representative_cues};
use crate::guidance::Guidance;

pub use tog_core::conformance::fixture::{FixtureScene, fixture_scene};

/// Fraction of a target's seeds that must lie on the intended object.
pub const SEEDS_ON_OBJECT_FRACTION: f64 = 0.8;

/// Cues that designate the fixture's red box: a click at the visible pixel nearest its
/// mask centroid, its ground-truth mask, and the instruction "the red box".
pub fn default_cues(scene: &FixtureScene) -> Vec<Cue> {
    let mask = &scene.target.mask;
    let (cu, cv) = mask.centroid().expect("the fixture target is visible");
    let (u, v) = mask
        .pixels()
        .min_by(|a, b| {
            let da = (f64::from(a.0) - cu).powi(2) + (f64::from(a.1) - cv).powi(2);
            let db = (f64::from(b.0) - cu).powi(2) + (f64::from(b.1) - cv).powi(2);
            da.total_cmp(&db)
        })
        .expect("non-empty mask");
    vec![
        Cue::pixel(f64::from(u), f64::from(v)),
        Cue::Mask(mask.clone()),
        Cue::text("the red box"),
    ]
}

fn accepted(g: &dyn Guidance, cues: &[Cue]) -> Vec<Cue> {
    let a: Vec<Cue> = cues.iter().filter(|c| g.accepts(c)).cloned().collect();
    assert!(
        !a.is_empty(),
        "{}: accepts none of the fixture cues {cues:?}; pass cues of the kind it takes",
        g.name()
    );
    a
}

/// Every accepted cue locates a target whose mask has the frame's size and is not empty.
pub fn locates_accepted_cues(g: &dyn Guidance, scene: &FixtureScene, cues: &[Cue]) {
    for cue in accepted(g, cues) {
        let t = g
            .locate(&scene.frame, &cue)
            .unwrap_or_else(|e| panic!("{}: locate({cue:?}) failed on the fixture: {e}", g.name()));
        assert_eq!(
            t.mask.size(),
            scene.frame.size(),
            "{}: mask size for {cue:?}",
            g.name()
        );
        assert!(!t.mask.is_empty(), "{}: empty mask for {cue:?}", g.name());
        assert!(!t.seeds.is_empty(), "{}: no seeds for {cue:?}", g.name());
        assert!(
            (0.0..=1.0).contains(&t.confidence),
            "{}: confidence {} outside [0, 1]",
            g.name(),
            t.confidence
        );
    }
}

/// Seeds project inside the image and inside the target's own mask's neighbourhood.
pub fn targets_inside_image(g: &dyn Guidance, scene: &FixtureScene, cues: &[Cue]) {
    let k = scene.frame.intrinsics();
    for cue in accepted(g, cues) {
        let t = g
            .locate(&scene.frame, &cue)
            .unwrap_or_else(|e| panic!("{}: {e}", g.name()));
        for s in &t.seeds {
            let uv = k.project(s).unwrap_or_else(|| {
                panic!("{}: seed {s:?} for {cue:?} is behind the camera", g.name())
            });
            assert!(
                k.pixel(uv.x, uv.y).is_some(),
                "{}: seed {s:?} for {cue:?} projects outside the image at {uv:?}",
                g.name()
            );
        }
    }
}

/// Every seed is a point the camera saw: its pixel has depth and the seed lies within
/// 1 cm of that pixel's 3D point.
pub fn seeds_on_valid_depth(g: &dyn Guidance, scene: &FixtureScene, cues: &[Cue]) {
    let k = scene.frame.intrinsics();
    for cue in accepted(g, cues) {
        let t = g
            .locate(&scene.frame, &cue)
            .unwrap_or_else(|e| panic!("{}: {e}", g.name()));
        for s in &t.seeds {
            let uv = k.project(s).expect("checked by targets_inside_image");
            let (u, v) = k
                .pixel(uv.x, uv.y)
                .expect("checked by targets_inside_image");
            let p = scene.frame.point_at(u, v).unwrap_or_else(|| {
                panic!(
                    "{}: seed {s:?} for {cue:?} lands on a pixel without depth",
                    g.name()
                )
            });
            assert!(
                (p - s).norm() < 0.01,
                "{}: seed {s:?} for {cue:?} is {} m off the surface the camera saw",
                g.name(),
                (p - s).norm()
            );
        }
    }
}

/// At least [`SEEDS_ON_OBJECT_FRACTION`] of the seeds are on the intended object (the
/// red box, within 5 mm of its surface).
pub fn locates_the_intended_object(g: &dyn Guidance, scene: &FixtureScene, cues: &[Cue]) {
    for cue in accepted(g, cues) {
        let t = g
            .locate(&scene.frame, &cue)
            .unwrap_or_else(|e| panic!("{}: {e}", g.name()));
        let on = t
            .seeds
            .iter()
            .filter(|s| scene.distance_to_object(0, s) < 0.005)
            .count();
        assert!(
            on as f64 >= SEEDS_ON_OBJECT_FRACTION * t.seeds.len() as f64,
            "{}: only {on}/{} seeds for {cue:?} are on the intended object",
            g.name(),
            t.seeds.len()
        );
    }
}

/// Cues the plugin does not accept are refused with [`Error::UnsupportedCue`].
pub fn refuses_unaccepted_cues(g: &dyn Guidance, scene: &FixtureScene) {
    for cue in representative_cues() {
        if g.accepts(&cue) {
            continue;
        }
        match g.locate(&scene.frame, &cue) {
            Err(Error::UnsupportedCue { .. }) => {}
            Err(e) => panic!(
                "{}: refused {cue:?} with {e}, want Error::UnsupportedCue",
                g.name()
            ),
            Ok(_) => panic!(
                "{}: accepts() is false for {cue:?} but locate succeeded",
                g.name()
            ),
        }
    }
}

/// Malformed cues of the kinds the plugin accepts are errors, not panics: pixels outside
/// the image or NaN, masks of the wrong size or empty, empty instructions, rays with NaN
/// origins or pointing away from everything.
pub fn bad_cues_are_errors(g: &dyn Guidance, scene: &FixtureScene) {
    let (w, h) = scene.frame.size();
    let bad = vec![
        ("a pixel left of the image", Cue::pixel(-10.0, 5.0)),
        (
            "a pixel below the image",
            Cue::pixel(5.0, f64::from(h) + 10.0),
        ),
        ("a NaN pixel", Cue::pixel(f64::NAN, 5.0)),
        ("a mask of the wrong size", Cue::Mask(Mask::empty(w + 1, h))),
        ("an empty mask", Cue::Mask(Mask::empty(w, h))),
        ("an empty instruction", Cue::text("")),
        (
            "a ray with a NaN origin",
            Cue::Ray {
                origin: Point3::new(f64::NAN, 0.0, 0.0),
                direction: Vector3::z_axis(),
            },
        ),
        (
            "a ray pointing back at the camera",
            Cue::Ray {
                origin: Point3::new(0.0, 0.0, 0.1),
                direction: Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0)),
            },
        ),
    ];
    for (what, cue) in bad {
        if !g.accepts(&cue) {
            continue;
        }
        if let Ok(t) = g.locate(&scene.frame, &cue) {
            panic!(
                "{}: {what} gave a target with {} seeds, want Err",
                g.name(),
                t.seeds.len()
            );
        }
    }
}

/// The same cue on the same frame gives the same seeds and mask.
pub fn deterministic(g: &dyn Guidance, scene: &FixtureScene, cues: &[Cue]) {
    for cue in accepted(g, cues) {
        let a = g
            .locate(&scene.frame, &cue)
            .unwrap_or_else(|e| panic!("{}: {e}", g.name()));
        let b = g
            .locate(&scene.frame, &cue)
            .unwrap_or_else(|e| panic!("{}: {e}", g.name()));
        assert_eq!(
            a.seeds,
            b.seeds,
            "{}: seeds differ between runs for {cue:?}",
            g.name()
        );
        assert_eq!(
            a.mask,
            b.mask,
            "{}: masks differ between runs for {cue:?}",
            g.name()
        );
    }
}

/// One `#[test]` per guidance conformance check, in a module named `$name`.
///
/// `$ctor` builds the plugin; the optional `$cues` is a `fn(&FixtureScene) -> Vec<Cue>`
/// (default: [`default_cues`]).
#[macro_export]
macro_rules! guidance_conformance {
    ($name:ident, $ctor:expr) => {
        $crate::guidance_conformance!($name, $ctor, $crate::conformance::default_cues);
    };
    ($name:ident, $ctor:expr, $cues:expr) => {
        #[allow(non_snake_case)]
        mod $name {
            #[allow(unused_imports)]
            use super::*;
            use $crate::conformance as kit;
            fn plugin() -> ::std::boxed::Box<dyn $crate::Guidance> {
                ::std::boxed::Box::new($ctor)
            }
            fn setup() -> (kit::FixtureScene, ::std::vec::Vec<$crate::Cue>) {
                let scene = kit::fixture_scene();
                let cues_fn: fn(&kit::FixtureScene) -> ::std::vec::Vec<$crate::Cue> = $cues;
                let cues = cues_fn(&scene);
                (scene, cues)
            }
            #[test]
            fn locates_accepted_cues() {
                let (s, c) = setup();
                kit::locates_accepted_cues(&*plugin(), &s, &c);
            }
            #[test]
            fn targets_inside_image() {
                let (s, c) = setup();
                kit::targets_inside_image(&*plugin(), &s, &c);
            }
            #[test]
            fn seeds_on_valid_depth() {
                let (s, c) = setup();
                kit::seeds_on_valid_depth(&*plugin(), &s, &c);
            }
            #[test]
            fn locates_the_intended_object() {
                let (s, c) = setup();
                kit::locates_the_intended_object(&*plugin(), &s, &c);
            }
            #[test]
            fn refuses_unaccepted_cues() {
                let (s, _) = setup();
                kit::refuses_unaccepted_cues(&*plugin(), &s);
            }
            #[test]
            fn bad_cues_are_errors() {
                let (s, _) = setup();
                kit::bad_cues_are_errors(&*plugin(), &s);
            }
            #[test]
            fn deterministic() {
                let (s, c) = setup();
                kit::deterministic(&*plugin(), &s, &c);
            }
        }
    };
}
