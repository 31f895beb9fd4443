//! Settled clutter of every split is physically plausible: at rest, no object sunk into another or into
//! the table by more than 2 mm, every object resting on the table or on another object.
//! Needs DART (dartpy in a venv, see `scripts/setup-python.sh`); skips without it unless
//! `TOG_REQUIRE_DART=1`.

use tog_sim::{
    ClutterParams, Split, TabletopScene, dart_or_skip, generate_settled, resting_report,
};

const TOLERANCE: f64 = 0.002;

fn check(scene: &TabletopScene) {
    let r = resting_report(scene).expect("valid scene");
    for (i, o) in scene.objects.iter().enumerate() {
        let (depth, with) = r.penetration[i];
        assert!(
            depth <= TOLERANCE,
            "seed {}: object {i} ({}) sinks {:.1} mm into {}",
            scene.seed,
            o.category,
            depth * 1e3,
            with.map_or("the table".to_string(), |j| format!(
                "object {j} ({})",
                scene.objects[usize::from(j)].category
            ))
        );
        assert!(
            r.support_gap[i] <= TOLERANCE,
            "seed {}: object {i} ({}) floats {:.1} mm above everything",
            scene.seed,
            o.category,
            r.support_gap[i] * 1e3
        );
    }
}

#[test]
fn dropped_clutter_settles_into_a_plausible_pile() {
    if !dart_or_skip("dropped_clutter_settles_into_a_plausible_pile") {
        return;
    }
    // TOG_PHYSICS_SEEDS=100 checks more scenes (default 4 per split, ~10 s)
    let seeds: u64 = std::env::var("TOG_PHYSICS_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    for (split, seed) in Split::ALL
        .into_iter()
        .flat_map(|s| (0..seeds).map(move |k| (s, k)))
    {
        let params = ClutterParams {
            split,
            ..ClutterParams::default()
        };
        let (scene, report) = generate_settled(seed, &params).expect("settles");
        assert!(
            report.at_rest,
            "seed {seed}: still moving after {} s: {report:?}, objects {:?}",
            report.time,
            scene
                .objects
                .iter()
                .map(|o| &o.category)
                .collect::<Vec<_>>()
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
