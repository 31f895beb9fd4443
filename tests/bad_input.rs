//! Bad input gets a typed error that says what was wrong, never a panic.

use tog::core::io::{read_frame_folder, write_frame_folder};
use tog::core::{
    AntipodalConfig, AntipodalDetector, CameraIntrinsics, DepthImage, Error, GraspDetector,
    GraspSet, Mask, PlaneParams, RgbImage, RgbdFrame, Target,
};
use tog::guidance::SegmentParams;
use tog::guidance::{Cue, Guidance};
use tog::plugins::{ClickConfig, ClickGuidance, PointingConfig, PointingGuidance};
use tog::sim::{SceneParams, TabletopScene, ViewParams, render, sample_camera_pose};

fn scene_frame() -> RgbdFrame {
    let scene = TabletopScene::generate(1, &SceneParams::default()).expect("valid params");
    let k = CameraIntrinsics::d435_640x480()
        .scaled(320, 240)
        .expect("valid");
    render(
        &scene,
        &k,
        &sample_camera_pose(1, &ViewParams::default()).expect("valid view"),
    )
    .expect("renders")
    .frame
}

#[test]
fn click_outside_the_image() {
    let frame = scene_frame();
    for (u, v) in [(-1.0, 10.0), (10.0, 240.0), (400.0, 10.0), (f64::NAN, 3.0)] {
        match ClickGuidance::default().locate(&frame, &Cue::pixel(u, v)) {
            Err(e @ Error::PixelOutOfBounds { .. }) => {
                assert!(e.to_string().contains("outside the 320x240 image"))
            }
            other => panic!("click at ({u}, {v}): want PixelOutOfBounds, got {other:?}"),
        }
    }
}

#[test]
fn click_on_invalid_depth_everywhere_nearby() {
    let frame = scene_frame();
    // knock out depth in a 21 × 21 window around (100, 100)
    let (w, h) = frame.size();
    let mut depth = frame.depth().as_slice().to_vec();
    for v in 90..=110 {
        for u in 90..=110 {
            depth[v * w as usize + u] = 0.0;
        }
    }
    let holed = RgbdFrame::new(
        frame.rgb().clone(),
        DepthImage::new(w, h, depth).expect("valid"),
        *frame.intrinsics(),
    )
    .expect("valid");
    let err = ClickGuidance::default()
        .locate(&holed, &Cue::pixel(100.0, 100.0))
        .expect_err("no depth near the click");
    assert!(
        matches!(err, Error::NoValidDepth { radius: 4, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("no valid depth within 4 px"));
    // at the window's edge the nearest reading is found
    assert!(
        ClickGuidance::default()
            .locate(&holed, &Cue::pixel(108.0, 100.0))
            .is_ok()
    );
}

#[test]
fn bad_segment_and_plane_params_are_refused_when_a_plugin_is_built() {
    let no_radius = SegmentParams {
        max_radius: f64::NAN,
        ..SegmentParams::default()
    };
    let no_inliers = PlaneParams {
        threshold: -0.005,
        ..PlaneParams::default()
    };
    let errors = [
        ClickGuidance::new(ClickConfig {
            segment: no_radius,
            ..ClickConfig::default()
        })
        .expect_err("segment"),
        ClickGuidance::new(ClickConfig {
            plane: no_inliers,
            ..ClickConfig::default()
        })
        .expect_err("plane"),
        PointingGuidance::rays_only(PointingConfig {
            segment: no_radius,
            ..PointingConfig::default()
        })
        .expect_err("segment"),
        PointingGuidance::rays_only(PointingConfig {
            plane: no_inliers,
            ..PointingConfig::default()
        })
        .expect_err("plane"),
    ];
    for (err, field) in errors
        .iter()
        .zip(["max_radius", "threshold", "max_radius", "threshold"])
    {
        assert!(matches!(err, Error::Config { .. }), "{err:?}");
        assert!(err.to_string().contains(field), "{err}");
    }
    // A plane that is not fitted is not checked.
    assert!(
        ClickGuidance::new(ClickConfig {
            plane: no_inliers,
            exclude_support_plane: false,
            ..ClickConfig::default()
        })
        .is_ok()
    );
    let err = AntipodalDetector::new(AntipodalConfig {
        plane: no_inliers,
        ..AntipodalConfig::default()
    })
    .expect_err("plane");
    assert!(err.to_string().contains("threshold"), "{err}");
    // a spacing or a window out of any camera's scale (they ran out of memory before)
    for (config, field) in [
        (
            AntipodalConfig {
                contact_spacing: 1e-9,
                ..AntipodalConfig::default()
            },
            "contact_spacing",
        ),
        (
            AntipodalConfig {
                normal_window: 32768,
                ..AntipodalConfig::default()
            },
            "normal_window",
        ),
    ] {
        let err = AntipodalDetector::new(config).expect_err(field);
        assert!(err.to_string().contains(field), "{err}");
    }
}

#[test]
fn empty_target() {
    let frame = scene_frame();
    let (w, h) = frame.size();
    let err = AntipodalDetector::default()
        .detect(&frame, &Target::new(Mask::empty(w, h), vec![]))
        .expect_err("empty mask");
    assert!(matches!(err, Error::EmptyTarget { .. }), "{err}");
    assert!(err.to_string().contains("selects no pixel"));
}

#[test]
fn nan_depth() {
    let mut depth = vec![0.5f32; 64 * 48];
    depth[64 * 10 + 5] = f32::NAN;
    let err = DepthImage::new(64, 48, depth.clone()).expect_err("NaN depth");
    assert!(
        matches!(err, Error::InvalidDepth { u: 5, v: 10, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("from_metres_lossy"));
    // the lossy constructor marks it missing instead
    let lossy = DepthImage::from_metres_lossy(64, 48, depth).expect("lossy");
    assert_eq!(lossy.get(5, 10), None);
}

#[test]
fn mismatched_image_sizes() {
    let k = CameraIntrinsics::d435_640x480();
    let rgb = RgbImage::filled(640, 480, [0, 0, 0]).expect("valid");
    let depth = DepthImage::new(320, 240, vec![0.5; 320 * 240]).expect("valid");
    let err = RgbdFrame::new(rgb, depth, k).expect_err("sizes differ");
    assert!(
        matches!(err, Error::SizeMismatch { what: "depth", .. }),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains("depth is 320x240 but 640x480 was expected")
    );
    // a mask cue or target of the wrong size is refused too
    let frame = scene_frame();
    let err = AntipodalDetector::default()
        .detect(&frame, &Target::new(Mask::empty(10, 10), vec![]))
        .expect_err("mask size");
    assert!(
        matches!(
            err,
            Error::SizeMismatch {
                what: "target mask",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn unreadable_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    // a frame folder with nothing in it
    let err = read_frame_folder(dir.path()).expect_err("missing files");
    assert!(
        matches!(err, Error::Io { .. }) && err.to_string().contains("camera.json"),
        "{err}"
    );
    // a corrupt rgb.png
    write_frame_folder(dir.path(), &scene_frame(), None).expect("writes");
    std::fs::write(dir.path().join("rgb.png"), b"not a png").expect("writes");
    let err = read_frame_folder(dir.path()).expect_err("corrupt png");
    assert!(err.to_string().contains("rgb.png"), "{err}");
    // a grasp file that is not numpy
    let npy = dir.path().join("grasps.npy");
    std::fs::write(&npy, b"garbage").expect("writes");
    let err = GraspSet::read_npy(&npy).expect_err("corrupt npy");
    assert!(
        matches!(err, Error::Format { .. }) && err.to_string().contains("grasps.npy"),
        "{err}"
    );
}
