//! Settled clutter is physically plausible: at rest, no object sunk into another or into
//! the table by more than 2 mm, every object resting on the table or on another object.
//! Needs DART (dartpy in a venv, see `scripts/setup-python.sh`); skips without it unless
//! `TOG_REQUIRE_DART=1`.

use parry3d_f64::query::{contact, distance};
use tog_core::geometry::to_parry_pose;
use tog_sim::{ClutterParams, TabletopScene, dart_or_skip, generate_settled};

const TOLERANCE: f64 = 0.002;

/// Signed distance between two posed shapes: negative is penetration depth.
fn signed_distance(
    a: &(parry3d_f64::shape::SharedShape, nalgebra::Isometry3<f64>),
    b: &(parry3d_f64::shape::SharedShape, nalgebra::Isometry3<f64>),
) -> f64 {
    let (pa, pb) = (to_parry_pose(&a.1), to_parry_pose(&b.1));
    let d = distance(&pa, a.0.as_ref(), &pb, b.0.as_ref())
        .expect("supported pair")
        .distance;
    if d > 0.0 {
        return d;
    }
    contact(&pa, a.0.as_ref(), &pb, b.0.as_ref(), 0.0)
        .expect("supported pair")
        .map_or(0.0, |c| c.dist.min(0.0))
}

fn check(scene: &TabletopScene) {
    let (table, table_pose) = scene.table();
    let table: (parry3d_f64::shape::SharedShape, _) =
        (parry3d_f64::shape::SharedShape::new(table), table_pose);
    let shapes: Vec<_> = scene.objects.iter().map(|o| o.shape_and_pose()).collect();
    for (i, s) in shapes.iter().enumerate() {
        let to_table = signed_distance(s, &table);
        assert!(
            to_table >= -TOLERANCE,
            "seed {}: object {i} sinks {:.1} mm into the table",
            scene.seed,
            -to_table * 1e3
        );
        let mut support = to_table;
        for (j, t) in shapes.iter().enumerate() {
            if i == j {
                continue;
            }
            let d = signed_distance(s, t);
            assert!(
                d >= -TOLERANCE,
                "seed {}: objects {i} and {j} interpenetrate by {:.1} mm",
                scene.seed,
                -d * 1e3
            );
            support = support.min(d);
        }
        assert!(
            support <= TOLERANCE,
            "seed {}: object {i} floats {:.1} mm above everything",
            scene.seed,
            support * 1e3
        );
    }
}

#[test]
fn dropped_clutter_settles_into_a_plausible_pile() {
    if !dart_or_skip("dropped_clutter_settles_into_a_plausible_pile") {
        return;
    }
    for seed in 0..12 {
        let (scene, report) = generate_settled(seed, &ClutterParams::default()).expect("settles");
        assert!(
            report.at_rest,
            "seed {seed}: still moving after {} s: {report:?}",
            report.time
        );
        assert!(
            (4..=8).contains(&scene.objects.len()),
            "seed {seed}: {} objects",
            scene.objects.len()
        );
        check(&scene);
    }
}

#[test]
fn settling_is_deterministic() {
    if !dart_or_skip("settling_is_deterministic") {
        return;
    }
    let a = generate_settled(11, &ClutterParams::default()).expect("settles");
    let b = generate_settled(11, &ClutterParams::default()).expect("settles");
    assert_eq!(a, b);
}
