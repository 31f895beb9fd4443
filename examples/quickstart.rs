//! Quickstart: click on an object in a rendered tabletop scene and get grasps on it.
//!
//! A seeded scene of primitives is rendered by ray casting (640 × 480, D435-like
//! intrinsics); the click plugin turns a click into a target; the analytic antipodal
//! detector finds grasps on it. The grasps are checked against the scene's exact
//! geometry (on the target's surface? colliding?), drawn on the image and saved.
//!
//! ```sh
//! cargo run --release --example quickstart -- --seed 7 --json
//! cargo run --release --example quickstart -- --seed 7 --target 2
//! cargo run --release --example quickstart -- --seed 7 --click 320,240
//! ```
//!
//! Writes `out/quickstart/overlay.png` (and `overlay_zoom.png`, the target enlarged),
//! `grasps.npy` (graspnet `(N, 17)` float64, camera
//! frame) and `frame/` (`rgb.png`, `depth.png`, `camera.json`, `mask.png`: the target
//! the click plugin found). With `--json` the last line printed is
//! `{"detector", "seed", "target_id", "n_grasps", "on_target_fraction",
//! "collision_free_fraction", "ms_detect"}`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use tog::core::io::{OverlayStyle, draw_grasps, write_frame_folder, write_png};
use tog::core::{AntipodalDetector, CameraIntrinsics, GraspDetector};
use tog::guidance::{Cue, Guidance};
use tog::plugins::ClickGuidance;
use tog::sim::{
    SceneParams, TabletopScene, ViewParams, check_grasps, first_visible, render,
    sample_camera_pose, visible_center,
};

/// A grasp is on the target when its grasp point is this close to the target's surface.
const ON_TARGET_M: f64 = 0.01;
/// Objects with fewer visible pixels are not picked as the default target.
const MIN_VISIBLE_PX: usize = 400;

#[derive(Parser, Debug)]
#[command(about = "Click on an object in a rendered scene and detect grasps on it")]
struct Args {
    /// Scene seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Object id to click on (at its visible centre).
    #[arg(long, conflicts_with = "click")]
    target: Option<u16>,
    /// Pixel to click, `U,V`.
    #[arg(long, value_parser = parse_click)]
    click: Option<(f64, f64)>,
    /// Print a JSON summary as the last line.
    #[arg(long)]
    json: bool,
    /// Output folder.
    #[arg(long, default_value = "out/quickstart")]
    out: PathBuf,
}

/// The target's neighbourhood enlarged 3×, grasps drawn at that resolution.
fn zoom_on_target(
    rgb: &tog::core::RgbImage,
    intrinsics: &CameraIntrinsics,
    grasps: &tog::core::GraspSet,
    mask: &tog::core::Mask,
) -> Result<Option<tog::core::RgbImage>> {
    const FACTOR: u32 = 3;
    const SIDE: u32 = 200;
    let Some((cu, cv)) = mask.centroid() else {
        return Ok(None);
    };
    let u0 = (cu as u32)
        .saturating_sub(SIDE / 2)
        .min(intrinsics.width.saturating_sub(SIDE));
    let v0 = (cv as u32)
        .saturating_sub(SIDE / 2)
        .min(intrinsics.height.saturating_sub(SIDE));
    let outline = draw_grasps(
        rgb,
        intrinsics,
        &tog::core::GraspSet::new(),
        Some(mask),
        &OverlayStyle::default(),
    );
    let crop = outline.crop(u0, v0, SIDE, SIDE)?.upscaled(FACTOR)?;
    // pixel centres: old pixel u lands at FACTOR·u + (FACTOR − 1)/2 in the enlarged crop
    let k = intrinsics.cropped(u0, v0, crop.width() / FACTOR, crop.height() / FACTOR)?;
    let f = f64::from(FACTOR);
    let zoomed = CameraIntrinsics::new(
        k.fx * f,
        k.fy * f,
        k.cx * f + (f - 1.0) / 2.0,
        k.cy * f + (f - 1.0) / 2.0,
        crop.width(),
        crop.height(),
    )?;
    let style = OverlayStyle {
        thickness: 2,
        ..OverlayStyle::default()
    };
    Ok(Some(draw_grasps(&crop, &zoomed, grasps, None, &style)))
}

fn parse_click(s: &str) -> Result<(f64, f64), String> {
    let (u, v) = s.split_once(',').ok_or("expected U,V")?;
    let u = u.trim().parse::<f64>().map_err(|e| format!("U: {e}"))?;
    let v = v.trim().parse::<f64>().map_err(|e| format!("V: {e}"))?;
    Ok((u, v))
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();

    let scene = TabletopScene::generate(args.seed, &SceneParams::default())?;
    let camera_pose = sample_camera_pose(args.seed, &ViewParams::default())?;
    let intrinsics = CameraIntrinsics::d435_640x480();
    let rendered = render(&scene, &intrinsics, &camera_pose)?;
    let frame = &rendered.frame;

    // Where to click, and which object that is.
    let (click, target_id) = match (args.click, args.target) {
        (Some((u, v)), _) => {
            let (pu, pv) = intrinsics.checked_pixel(u, v)?;
            let label = rendered.labels.get(pu, pv).unwrap_or(0);
            ((u, v), label.checked_sub(1))
        }
        (None, Some(id)) => {
            if scene.object(id).is_none() {
                bail!(
                    "scene {} has objects 0..{}, not {id}",
                    args.seed,
                    scene.objects.len()
                );
            }
            let ((u, v), n) = visible_center(&rendered.labels, id)
                .with_context(|| format!("object {id} is not visible from this camera"))?;
            if n < 50 {
                bail!("object {id} shows only {n} pixels; pick another --target");
            }
            ((f64::from(u), f64::from(v)), Some(id))
        }
        (None, None) => {
            let (id, (u, v)) = first_visible(&scene, &rendered.labels, MIN_VISIBLE_PX)
                .context("no object shows enough pixels to click on")?;
            ((f64::from(u), f64::from(v)), Some(id))
        }
    };

    let guidance = ClickGuidance::default();
    let target = guidance.locate(frame, &Cue::pixel(click.0, click.1))?;
    let detector = AntipodalDetector::default();
    let t0 = Instant::now();
    let grasps = detector.detect(frame, &target)?;
    let ms_detect = t0.elapsed().as_secs_f64() * 1e3;

    let gripper = detector.config().collision.gripper;
    // an id no object has when the click was on the table: collisions are still checked
    let checks = check_grasps(
        &scene,
        &camera_pose,
        grasps.as_slice(),
        target_id.unwrap_or(u16::MAX),
        &gripper,
    )?;
    let on_target = checks
        .iter()
        .filter(|c| c.distance_to_target <= ON_TARGET_M)
        .count();
    let free = checks.iter().filter(|c| c.collision_free()).count();
    let n = grasps.len();
    let frac = |k: usize| if n == 0 { 0.0 } else { k as f64 / n as f64 };

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let overlay = draw_grasps(
        frame.rgb(),
        &intrinsics,
        &grasps,
        Some(&target.mask),
        &OverlayStyle::default(),
    );
    write_png(&args.out.join("overlay.png"), &overlay)?;
    if let Some(zoom) = zoom_on_target(frame.rgb(), &intrinsics, &grasps, &target.mask)? {
        write_png(&args.out.join("overlay_zoom.png"), &zoom)?;
    }
    grasps.write_npy(args.out.join("grasps.npy"))?;
    write_frame_folder(&args.out.join("frame"), frame, Some(&target.mask))?;

    let object = target_id.and_then(|id| scene.object(id));
    println!(
        "scene {}: {} objects; clicked ({:.0}, {:.0}) on {}",
        args.seed,
        scene.objects.len(),
        click.0,
        click.1,
        object.map_or("the table".to_string(), |o| format!(
            "object {} ({} {})",
            o.id, o.color_name, o.category
        )),
    );
    println!(
        "{}: {n} grasps in {ms_detect:.1} ms; {:.0}% on the target, {:.0}% collision-free (exact geometry)",
        detector.name(),
        100.0 * frac(on_target),
        100.0 * frac(free)
    );
    if let Some(best) = grasps.best() {
        println!(
            "best: score {:.3}, width {:.1} mm, depth {:.1} mm, at ({:.3}, {:.3}, {:.3}) m",
            best.score,
            best.width * 1e3,
            best.depth * 1e3,
            best.translation.x,
            best.translation.y,
            best.translation.z
        );
    }
    println!(
        "wrote {}/{{overlay.png, grasps.npy, frame/}}",
        args.out.display()
    );
    if args.json {
        let summary = serde_json::json!({
            "detector": detector.name(),
            "seed": args.seed,
            "target_id": target_id,
            "n_grasps": n,
            "on_target_fraction": target_id.map(|_| frac(on_target)),
            "collision_free_fraction": frac(free),
            "ms_detect": (ms_detect * 100.0).round() / 100.0,
        });
        println!("{summary}");
    }
    Ok(())
}
