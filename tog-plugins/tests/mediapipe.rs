//! MediaPipe Hands in Rust (tract) against the reference outputs of
//! `scripts/mediapipe/reference.py` (TFLite interpreter and onnxruntime on the same
//! inputs), plus the error paths. Run with
//! `cargo test -p tog-plugins --release --test mediapipe -- --nocapture` to see the
//! measured differences and a rough inference timing.

use std::path::{Path, PathBuf};
use std::sync::{Arc, LazyLock};
use std::time::Instant;

use nalgebra::Point2;
use serde_json::Value;
use tog_core::{Error, RgbImage};
use tog_plugins::hands::{
    self, FixedLandmarks, Hand, HandLandmarker, MediaPipeConfig, MediaPipeHands, MediaPipeVariant,
    NUM_LANDMARKS,
};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/mediapipe")
        .join(name)
}

fn model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/mediapipe")
}

fn load_rgb(name: &str) -> RgbImage {
    let img = image::open(data(name))
        .expect("test image decodes")
        .to_rgb8();
    let (w, h) = img.dimensions();
    RgbImage::new(w, h, img.into_raw()).expect("valid rgb")
}

static REFERENCE: LazyLock<Value> = LazyLock::new(|| {
    let text = std::fs::read_to_string(data("reference.json")).expect("reference.json");
    serde_json::from_str(&text).expect("reference.json parses")
});

/// The lite models, loaded once for the whole test binary (explicit folder, so that a
/// `TOG_MEDIAPIPE_DIR` in the environment does not change what is tested).
static LITE: LazyLock<MediaPipeHands> = LazyLock::new(|| {
    MediaPipeHands::new(MediaPipeConfig {
        model_dir: Some(model_dir()),
        ..MediaPipeConfig::default()
    })
    .expect("the committed lite models load")
});

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .flat_map(|x| match x {
            Value::Array(_) => f64s(x),
            _ => vec![x.as_f64().expect("number")],
        })
        .collect()
}

fn num(v: &Value) -> f64 {
    v.as_f64().expect("number")
}

fn max_abs_diff(a: impl IntoIterator<Item = f64>, b: impl IntoIterator<Item = f64>) -> f64 {
    let (a, b): (Vec<f64>, Vec<f64>) = (a.into_iter().collect(), b.into_iter().collect());
    assert_eq!(a.len(), b.len(), "compared sequences differ in length");
    a.iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn ms_per_call(n: usize, mut f: impl FnMut()) -> f64 {
    f(); // warm-up
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    t.elapsed().as_secs_f64() * 1e3 / n as f64
}

#[test]
fn landmark_model_reproduces_tflite() {
    let r = &REFERENCE["hand_landmark_lite"];
    let crop = load_rgb("landmark_input.png");
    let t = LITE.run_landmark_model(&crop).expect("runs");
    let tfl = &r["tflite"];

    let lm = max_abs_diff(
        t.landmarks.iter().flatten().map(|&v| f64::from(v)),
        f64s(&tfl["landmarks"]),
    );
    let presence = (f64::from(t.presence) - num(&tfl["presence"])).abs();
    let handedness = (f64::from(t.handedness) - num(&tfl["handedness"])).abs();
    let world = max_abs_diff(
        t.world.iter().flatten().map(|&v| f64::from(v)),
        f64s(&tfl["world_landmarks"]),
    );
    let ms = ms_per_call(5, || {
        LITE.run_landmark_model(&crop).expect("runs");
    });
    println!(
        "landmark model vs tflite: landmarks {lm:.2e} px, presence {presence:.2e}, \
         handedness {handedness:.2e}, world {world:.2e} m; {ms:.1} ms per call"
    );
    assert!(lm < 1e-2, "landmarks differ by {lm} px");
    assert!(presence < 1e-3, "presence differs by {presence}");
    assert!(handedness < 1e-3, "handedness differs by {handedness}");
    assert!(world < 1e-4, "world landmarks differ by {world} m");
}

#[test]
fn palm_model_reproduces_tflite_top5() {
    let r = &REFERENCE["palm_detection_lite"];
    let input = load_rgb("palm_input.png");
    let t = LITE.run_palm_model(&input).expect("runs");
    assert_eq!(t.regressors.len(), 2016);
    assert_eq!(t.logits.len(), 2016);

    let (mut raw_diff, mut logit_diff) = (0.0f64, 0.0f64);
    for e in r["tflite_top5"].as_array().expect("top5") {
        let a = e["anchor"].as_u64().expect("anchor") as usize;
        raw_diff = raw_diff.max(max_abs_diff(
            t.regressors[a].iter().map(|&v| f64::from(v)),
            f64s(&e["raw"]),
        ));
        logit_diff = logit_diff.max((f64::from(t.logits[a]) - num(&e["logit"])).abs());
    }
    // our own best anchor is the reference's
    let best = (0..t.logits.len())
        .max_by(|&a, &b| t.logits[a].total_cmp(&t.logits[b]))
        .expect("non-empty");
    let ms = ms_per_call(5, || {
        LITE.run_palm_model(&input).expect("runs");
    });
    println!(
        "palm model vs tflite (top 5 anchors): regressors {raw_diff:.2e} (px of 192), \
         logits {logit_diff:.2e}; best anchor {best}; {ms:.1} ms per call"
    );
    assert!(raw_diff < 1e-2, "regressors differ by {raw_diff}");
    assert!(logit_diff < 1e-3, "logits differ by {logit_diff}");
    assert_eq!(
        best as u64,
        r["tflite_top5"][0]["anchor"].as_u64().expect("anchor")
    );
}

/// Our pixel convention (integer = pixel centre) is the reference's minus 0.5.
const TO_OURS: f64 = -0.5;

#[test]
fn pipeline_reproduces_the_reference_on_the_scene() {
    let r = &REFERENCE["pipeline"];
    let scene = load_rgb("hand_scene.png");

    let palms = LITE.detect_palms(&scene).expect("runs");
    assert_eq!(
        palms.len() as u64,
        r["num_detections_after_nms"].as_u64().expect("count")
    );
    let palm = &palms[0];
    let rp = &r["palm"];
    assert_eq!(palm.anchor as u64, rp["anchor"].as_u64().expect("anchor"));
    let palm_score = (palm.score - num(&rp["score"])).abs();
    let bp = &rp["box_px"];
    let box_diff = max_abs_diff(
        [palm.center.x, palm.center.y, palm.size.x, palm.size.y],
        [
            num(&bp["cx"]) + TO_OURS,
            num(&bp["cy"]) + TO_OURS,
            num(&bp["w"]),
            num(&bp["h"]),
        ],
    );
    let kp_diff = max_abs_diff(
        palm.keypoints.iter().flat_map(|p| [p.x, p.y]),
        f64s(&rp["keypoints_px"]).into_iter().map(|v| v + TO_OURS),
    );

    let t = Instant::now();
    let found = LITE.landmarks(&scene).expect("runs");
    let ms = t.elapsed().as_secs_f64() * 1e3;
    assert_eq!(found.len(), 1, "one hand in the scene");
    let hand = &found[0];

    let roi = &r["roi"];
    let roi_centre = max_abs_diff(
        [hand.roi.center.x, hand.roi.center.y],
        [num(&roi["cx"]) + TO_OURS, num(&roi["cy"]) + TO_OURS],
    );
    let roi_side = (hand.roi.size - num(&roi["side"])).abs();
    let roi_rot = (hand.roi.rotation - num(&roi["rotation_rad"])).abs();

    let want = f64s(&r["landmarks_image_px"]);
    let lm = max_abs_diff(
        hand.landmarks.iter().flat_map(|p| [p.x, p.y]),
        want.chunks(3)
            .flat_map(|c| [c[0] + TO_OURS, c[1] + TO_OURS]),
    );
    let depth = max_abs_diff(hand.depth_rel, want.chunks(3).map(|c| c[2]));
    let world = max_abs_diff(
        hand.world.iter().flat_map(|p| [p.x, p.y, p.z]),
        f64s(&r["world_landmarks_rotated"]),
    );
    let presence = (hand.presence - num(&r["presence"])).abs();
    let handedness = (hand.right_handed - num(&r["handedness"])).abs();
    println!(
        "pipeline vs reference.py (onnxruntime): landmarks {lm:.2e} px, depth {depth:.2e} px, \
         world {world:.2e} m, palm score {palm_score:.2e}, palm box {box_diff:.2e} px, \
         palm keypoints {kp_diff:.2e} px, roi centre {roi_centre:.2e} px, side {roi_side:.2e} px, \
         rotation {roi_rot:.2e} rad, presence {presence:.2e}, handedness {handedness:.2e}; \
         whole pipeline {ms:.1} ms (first call)"
    );
    assert!(lm < 0.5, "landmarks differ by {lm} px");
    assert!(depth < 0.5, "relative depths differ by {depth} px");
    assert!(world < 1e-3, "world landmarks differ by {world} m");
    assert!(palm_score < 1e-3, "palm score differs by {palm_score}");
    assert!(box_diff < 0.1, "palm box differs by {box_diff} px");
    assert!(kp_diff < 0.1, "palm keypoints differ by {kp_diff} px");
    assert!(roi_centre < 0.1 && roi_side < 0.1, "roi differs");
    assert!(roi_rot < 1e-3, "roi rotation differs by {roi_rot} rad");
    assert!(presence < 1e-3, "presence differs by {presence}");
    assert!(handedness < 1e-3, "handedness differs by {handedness}");
    assert!(hand.right_handed > 0.5, "the drawn hand is a right hand");
    assert!((hand.palm_score - palm.score).abs() < 1e-12);

    // What the pointing plugin relies on: the index finger points up and to the right.
    let [mcp, .., tip] = hand.index_finger();
    let d = (tip - mcp).normalize();
    assert!(d.x > 0.1 && d.y < -0.7, "index direction {d:?}");
}

#[test]
fn several_threads_get_the_same_hands() {
    let scene = Arc::new(load_rgb("hand_scene.png"));
    let one = LITE.landmarks(&scene).expect("runs");
    let shared: &MediaPipeHands = &LITE;
    std::thread::scope(|s| {
        let runs: Vec<_> = (0..2)
            .map(|_| s.spawn(|| shared.landmarks(&scene).expect("runs")))
            .collect();
        for r in runs {
            assert_eq!(r.join().expect("thread"), one);
        }
    });
}

/// Deterministic noise (xorshift), seeded.
fn noise(w: u32, h: u32, seed: u64) -> RgbImage {
    let mut s = seed | 1;
    let data = (0..3 * w as usize * h as usize)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 56) as u8
        })
        .collect();
    RgbImage::new(w, h, data).expect("valid")
}

#[test]
fn no_hand_is_an_empty_result() {
    for img in [
        RgbImage::filled(640, 480, [92, 108, 134]).expect("valid"),
        RgbImage::filled(320, 320, [0, 0, 0]).expect("valid"),
        noise(640, 480, 7),
    ] {
        let palms = LITE.detect_palms(&img).expect("runs").len();
        let hands = LITE.landmarks(&img).expect("runs");
        println!(
            "handless {}x{}: {palms} palm(s), {} hand(s)",
            img.width(),
            img.height(),
            hands.len()
        );
        assert!(
            hands.is_empty(),
            "found {} hands in a handless image",
            hands.len()
        );
    }
}

#[test]
fn the_presence_threshold_and_max_hands_apply() {
    let scene = load_rgb("hand_scene.png");
    let strict = MediaPipeHands::new(MediaPipeConfig {
        model_dir: Some(model_dir()),
        // the drawn hand's presence is 0.952
        min_presence: 0.99,
        ..MediaPipeConfig::default()
    })
    .expect("loads");
    assert!(strict.landmarks(&scene).expect("runs").is_empty());
    // with every palm candidate kept and one hand allowed, still exactly one comes back
    let loose = MediaPipeHands::new(MediaPipeConfig {
        model_dir: Some(model_dir()),
        min_palm_score: 0.0,
        min_presence: 0.0,
        max_hands: 1,
        ..MediaPipeConfig::default()
    })
    .expect("loads");
    assert!(loose.detect_palms(&scene).expect("runs").len() > 1);
    assert_eq!(loose.landmarks(&scene).expect("runs").len(), 1);
}

#[test]
fn odd_image_shapes_do_not_panic() {
    for (w, h) in [(1, 1), (2, 1), (1, 3000), (3000, 1), (5, 700), (192, 192)] {
        let hands = LITE
            .landmarks(&noise(w, h, 11))
            .expect("any image size runs");
        for hand in hands {
            assert!(
                hand.landmarks
                    .iter()
                    .all(|p| p.x.is_finite() && p.y.is_finite())
            );
        }
    }
    // the model-only entry points want their exact input size
    let small = noise(10, 10, 3);
    assert!(matches!(
        LITE.run_palm_model(&small),
        Err(Error::SizeMismatch {
            expected: (192, 192),
            got: (10, 10),
            ..
        })
    ));
    assert!(matches!(
        LITE.run_landmark_model(&small),
        Err(Error::SizeMismatch {
            expected: (224, 224),
            ..
        })
    ));
}

#[test]
fn a_missing_model_dir_is_an_io_error_naming_the_file() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("no-such-folder");
    let err = MediaPipeHands::new(MediaPipeConfig {
        model_dir: Some(dir.clone()),
        ..MediaPipeConfig::default()
    })
    .expect_err("no models there");
    let msg = err.to_string();
    match &err {
        Error::Io { path, .. } => assert!(path.starts_with(&dir), "{msg}"),
        other => panic!("expected Error::Io, got {other:?}"),
    }
    assert!(msg.contains("palm_detection_lite.onnx"), "{msg}");
    assert!(
        msg.contains("convert.py") && msg.contains("TOG_MEDIAPIPE_DIR"),
        "{msg}"
    );
}

fn expect_format_error(dir: &Path, file: &str, what: &str) {
    let err = MediaPipeHands::new(MediaPipeConfig {
        model_dir: Some(dir.to_path_buf()),
        ..MediaPipeConfig::default()
    })
    .expect_err(what);
    match &err {
        Error::Format { path, .. } => assert_eq!(path, &dir.join(file), "{err}"),
        other => panic!("{what}: expected Error::Format, got {other:?}"),
    }
    println!("{what}: {err}");
}

#[test]
fn a_corrupt_or_wrong_model_is_a_format_error() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let palm = "palm_detection_lite.onnx";
    let landmark = "hand_landmark_lite.onnx";
    let real_palm = std::fs::read(model_dir().join(palm)).expect("model");
    let real_landmark = std::fs::read(model_dir().join(landmark)).expect("model");

    // garbage bytes
    let garbage: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 24) as u8)
        .collect();
    std::fs::write(dir.join(palm), &garbage).expect("write");
    std::fs::write(dir.join(landmark), &real_landmark).expect("write");
    expect_format_error(dir, palm, "garbage palm model");

    // a truncated file
    std::fs::write(dir.join(palm), &real_palm[..real_palm.len() / 2]).expect("write");
    expect_format_error(dir, palm, "truncated palm model");

    // a valid ONNX file of the wrong model: input and output shapes are checked
    std::fs::write(dir.join(palm), &real_landmark).expect("write");
    expect_format_error(dir, palm, "landmark model as palm model");
    std::fs::write(dir.join(palm), &real_palm).expect("write");
    std::fs::write(dir.join(landmark), &real_palm).expect("write");
    expect_format_error(dir, landmark, "palm model as landmark model");

    // an empty file
    std::fs::write(dir.join(landmark), b"").expect("write");
    expect_format_error(dir, landmark, "empty landmark model");
}

#[test]
fn fixed_landmarks_return_their_keypoints() {
    let pts: [Point2<f64>; NUM_LANDMARKS] =
        std::array::from_fn(|i| Point2::new(100.0 + i as f64, 200.0 - 3.0 * i as f64));
    let fixed = FixedLandmarks::from_image_points(pts).expect("finite");
    let img = RgbImage::filled(4, 4, [0, 0, 0]).expect("valid");
    let got = fixed.landmarks(&img).expect("fixed");
    assert_eq!(got.len(), 1);
    assert_eq!(got[0].landmarks, pts);
    assert_eq!(got[0].landmarks[hands::INDEX_TIP], pts[8]);
    assert_eq!(got[0].index_finger(), [pts[5], pts[6], pts[7], pts[8]]);
    // the ROI covers the points
    let roi = got[0].roi;
    assert!(
        pts.iter()
            .all(|p| (p - roi.center).abs().max() <= roi.size / 2.0)
    );

    // through the blanket impls and as a trait object
    fn generic<L: HandLandmarker>(l: L, img: &RgbImage) -> Vec<Hand> {
        l.landmarks(img).expect("fixed")
    }
    let boxed: Box<dyn HandLandmarker> = Box::new(fixed.clone());
    let arc: Arc<dyn HandLandmarker> = Arc::new(fixed.clone());
    assert_eq!(generic(&boxed, &img), got);
    assert_eq!(generic(boxed, &img), got);
    assert_eq!(generic(arc, &img), got);
    assert_eq!(generic(&fixed, &img), got);
    assert!(().landmarks(&img).expect("no-op").is_empty());
    assert!(
        FixedLandmarks::default()
            .landmarks(&img)
            .expect("fixed")
            .is_empty()
    );

    let mut bad = pts;
    bad[3].x = f64::NAN;
    assert!(matches!(
        Hand::from_image_points(bad),
        Err(Error::InvalidArgument { .. })
    ));
}

#[test]
fn full_variant_finds_the_same_hand_when_its_files_exist() {
    let config = MediaPipeConfig {
        model_dir: Some(model_dir()),
        variant: MediaPipeVariant::Full,
        ..MediaPipeConfig::default()
    };
    if !config.palm_model_path().exists() || !config.landmark_model_path().exists() {
        println!("full models not converted (gitignored); skipped");
        return;
    }
    let full = MediaPipeHands::new(config).expect("full models load");
    let scene = load_rgb("hand_scene.png");
    let a = full.landmarks(&scene).expect("runs");
    let b = LITE.landmarks(&scene).expect("runs");
    assert_eq!(a.len(), 1);
    let dist: Vec<f64> = a[0]
        .landmarks
        .iter()
        .zip(&b[0].landmarks)
        .map(|(p, q)| (p - q).norm())
        .collect();
    let index = hands::INDEX_FINGER
        .iter()
        .map(|&i| dist[i])
        .fold(0.0, f64::max);
    let mut sorted = dist.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[NUM_LANDMARKS / 2];
    println!(
        "full vs lite on the scene: index finger {index:.1} px, median {median:.1} px, \
         per landmark {:?}",
        dist.iter().map(|d| d.round()).collect::<Vec<_>>()
    );
    // Two different networks: on this drawn hand they agree on the index finger and on
    // most joints to within half a finger width (the finger is about 20 px wide); the
    // wrist of a drawn forearm is ambiguous (21 px apart when measured), so no max bound.
    assert!(
        index < 10.0 && median < 10.0,
        "full and lite disagree: {dist:?}"
    );
}

#[test]
fn tiles_and_refinement_find_the_same_hand() {
    let scene = load_rgb("hand_scene.png");
    let plain = LITE.landmarks(&scene).expect("runs");
    let tabletop = MediaPipeHands::new(MediaPipeConfig {
        model_dir: Some(model_dir()),
        ..MediaPipeConfig::for_tabletop()
    })
    .expect("loads");
    let palms = tabletop.detect_palms(&scene).expect("runs");
    assert_eq!(palms.len(), 1, "the tiles' detections merge into one palm");
    let found = tabletop.landmarks(&scene).expect("runs");
    assert_eq!(found.len(), 1);
    let d = plain[0]
        .landmarks
        .iter()
        .zip(&found[0].landmarks)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    // the same hand: every landmark within 8 % of the hand region's side
    let side = plain[0].roi.size;
    assert!(
        d < 0.08 * side,
        "refined landmarks moved {d:.1} px (region {side:.0} px)"
    );
    assert!(found[0].presence > 0.8, "presence {}", found[0].presence);
    // the refinement region of a hand's own landmarks holds all of them
    let roi = tog_plugins::hands::roi_from_landmarks(&plain[0].landmarks);
    let (s, c) = roi.rotation.sin_cos();
    for p in &plain[0].landmarks {
        let q = p - roi.center;
        let (x, y) = (c * q.x + s * q.y, -s * q.x + c * q.y);
        assert!(
            x.abs() < roi.size / 2.0 && y.abs() < roi.size / 2.0,
            "{p} outside {roi:?}"
        );
    }
}
