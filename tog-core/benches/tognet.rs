//! TOGNet latency on 2 CPU cores (burn's `flex` backend), release build:
//!
//! - `detect_per_target`: the whole `GraspDetector::detect` on a 1280 × 720 frame, 16
//!   region centres: patch cropping, one batched forward pass, decoding, the collision
//!   filter against the scene around the target and NMS;
//! - `forward_16_patches` / `forward_1_patch`: the network alone (the default CPU path:
//!   BatchNorm folded, im2col + one matrix product per layer), so the per-patch cost at
//!   batch 16 is `forward_16_patches / 16`;
//! - `forward_16_patches_burn`: the same forward pass through burn's graph (flex), the
//!   path training and GPUs use;
//! - `region_centres`: the 16 centres from the target mask (cloud + farthest points);
//! - `crop_16_patches`: the patch cropping alone.
//!
//! `cargo bench -p tog-core --bench tognet --features conformance`

use criterion::{Criterion, criterion_group, criterion_main};
use tog_core::conformance::fixture::fixture_scene_with;
use tog_core::tognet::TogNetDetector;
use tog_core::{CameraIntrinsics, GraspDetector, crop_patches};

fn tognet(c: &mut Criterion) {
    let scene = fixture_scene_with(CameraIntrinsics::graspnet_realsense());
    let detector = TogNetDetector::pretrained().expect("the embedded weights load");
    let net = detector.net();
    let target = &scene.target;
    let centres = detector
        .region_centres(&scene.frame, target)
        .expect("region centres");
    assert_eq!(
        centres.len(),
        16,
        "the fixture target gives 16 region centres"
    );
    let patches16 = crop_patches(&scene.frame, &centres, &net.config().patch).expect("crop");
    let patches1 = crop_patches(&scene.frame, &centres[..1], &net.config().patch).expect("crop");
    let grasps = detector.detect(&scene.frame, target).expect("detect");
    eprintln!(
        "fixture 1280x720: {} grasps, best score {:.3}; {:.4} GMAC per patch",
        grasps.len(),
        grasps.best().map_or(0.0, |g| g.score),
        net.config().macs_per_patch() as f64 / 1e9
    );

    let mut g = c.benchmark_group("tognet");
    g.sample_size(30);
    g.bench_function("detect_per_target", |b| {
        b.iter(|| detector.detect(&scene.frame, target).expect("detect"))
    });
    g.bench_function("forward_16_patches", |b| {
        b.iter(|| net.infer(&patches16).expect("infer"))
    });
    g.bench_function("forward_16_patches_burn", |b| {
        b.iter(|| net.infer_burn(&patches16).expect("infer"))
    });
    g.bench_function("region_centres", |b| {
        b.iter(|| {
            detector
                .region_centres(&scene.frame, target)
                .expect("centres")
        })
    });
    g.bench_function("forward_1_patch", |b| {
        b.iter(|| net.infer(&patches1).expect("infer"))
    });
    g.bench_function("crop_16_patches", |b| {
        b.iter(|| crop_patches(&scene.frame, &centres, &net.config().patch).expect("crop"))
    });
    g.finish();
}

criterion_group!(benches, tognet);
criterion_main!(benches);
