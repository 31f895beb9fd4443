//! Render a tabletop scene with a skin-coloured hand pointing at one of its objects.
//!
//! A seeded scene is rendered by ray casting (640 × 480, D435-like intrinsics) with a
//! forearm and right hand whose straight index finger points at the top centre of the
//! target object from 15 cm away (`tog::sim::PointingHand::for_view`); the 21
//! ground-truth hand landmarks (MediaPipe's order) are projected into the image. This is
//! the input the pointing plugin sees, with the answer it should find.
//!
//! ```sh
//! cargo run --release --example render_hand -- --seed 3
//! cargo run --release --example render_hand -- --seed 3 --target 1 --overlay
//! ```
//!
//! Writes `out/render_hand/hand_scene.png` (RGB) and `hand_keypoints.json`:
//! `{"seed", "target_id", "target_point" (table frame, m), "width", "height",
//! "keypoints" ([u, v] pixels per landmark, integer = pixel centre, null behind the
//! camera), "keypoints_table" ([x, y, z] m)}`; with `--overlay` also
//! `hand_overlay.png`, the landmarks drawn on the image.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use tog::core::CameraIntrinsics;
use tog::core::io::write_png;
use tog::core::nalgebra::Point3;
use tog::sim::{
    HAND_LABEL, HandParams, PointingHand, SceneParams, TabletopScene, ViewParams, render,
    render_with_hand, sample_camera_pose,
};

/// Seeds tried per object for a hand placement that clears the other objects.
const PLACEMENT_TRIES: u64 = 4;
/// A placement with every landmark this far inside the image (fraction of its width) is
/// preferred.
const WHOLE_HAND_MARGIN: f64 = 0.06;

#[derive(Parser, Debug)]
#[command(about = "Render a scene with a hand pointing at an object")]
struct Args {
    /// Scene seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Object id to point at (default: the first one a hand can point at).
    #[arg(long)]
    target: Option<u16>,
    /// Also write `hand_overlay.png` with the ground-truth landmarks drawn.
    #[arg(long)]
    overlay: bool,
    /// Output folder.
    #[arg(long, default_value = "out/render_hand")]
    out: PathBuf,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let scene = TabletopScene::generate(args.seed, &SceneParams::default())?;
    let camera_pose = sample_camera_pose(args.seed, &ViewParams::default())?;
    let intrinsics = CameraIntrinsics::d435_640x480();
    let params = HandParams::default();

    let ids: Vec<u16> = match args.target {
        Some(id) if scene.object(id).is_none() => bail!(
            "scene {} has objects 0..{}, not {id}",
            args.seed,
            scene.objects.len()
        ),
        Some(id) => vec![id],
        None => scene.objects.iter().map(|o| o.id).collect(),
    };
    // every placement that clears the other objects, by object; the first that shows the
    // whole hand wins
    let placements: Vec<(u16, Point3<f64>, PointingHand)> = ids
        .iter()
        .filter_map(|&id| Some((id, scene.object(id)?.top_center().ok()?)))
        .flat_map(|(id, target)| {
            (0..PLACEMENT_TRIES).filter_map(move |s| {
                let hand = PointingHand::for_view(
                    target,
                    &camera_pose,
                    &intrinsics,
                    &params,
                    args.seed * PLACEMENT_TRIES + s,
                )?;
                Some((id, target, hand))
            })
        })
        .filter(|(_, _, h)| matches!(h.intersects_scene(&scene), Ok(false)))
        .collect();
    let margin = WHOLE_HAND_MARGIN * f64::from(intrinsics.width);
    let shows_whole_hand = |h: &PointingHand| {
        h.keypoints_in_image(&intrinsics, &camera_pose)
            .iter()
            .all(|k| {
                k.is_some_and(|q| {
                    q.x > margin
                        && q.y > margin
                        && q.x < f64::from(intrinsics.width) - margin
                        && q.y < f64::from(intrinsics.height) - margin
                })
            })
    };
    let best = placements
        .iter()
        .position(|(_, _, h)| shows_whole_hand(h))
        .unwrap_or(0);
    let (target_id, target, hand) = placements
        .into_iter()
        .nth(best)
        .context("no placement of the hand shows it and clears the objects; try another seed")?;

    let t0 = Instant::now();
    let rendered = render_with_hand(&scene, &intrinsics, &camera_pose, Some(&hand))?;
    let ms_hand = t0.elapsed().as_secs_f64() * 1e3;
    let t0 = Instant::now();
    render(&scene, &intrinsics, &camera_pose)?;
    let ms_plain = t0.elapsed().as_secs_f64() * 1e3;

    let keypoints = hand.keypoints_in_image(&intrinsics, &camera_pose);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    write_png(&args.out.join("hand_scene.png"), rendered.frame.rgb())?;
    let json = serde_json::json!({
        "seed": args.seed,
        "target_id": target_id,
        "target_point": [target.x, target.y, target.z],
        "width": intrinsics.width,
        "height": intrinsics.height,
        "keypoints": keypoints.iter().map(|k| k.map(|q| [q.x, q.y])).collect::<Vec<_>>(),
        "keypoints_table": hand.keypoints.iter().map(|k| [k.x, k.y, k.z]).collect::<Vec<_>>(),
    });
    let path = args.out.join("hand_keypoints.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("writing {}", path.display()))?;

    if args.overlay {
        let (w, h) = (intrinsics.width, intrinsics.height);
        let mut bytes = rendered.frame.rgb().as_bytes().to_vec();
        for (i, k) in keypoints.iter().enumerate() {
            let Some(q) = k else { continue };
            // index finger green, the rest blue
            let color = if (5..=8).contains(&i) {
                [0, 255, 0]
            } else {
                [0, 80, 255]
            };
            let (cu, cv) = (q.x.round() as i64, q.y.round() as i64);
            for (du, dv) in (-2..=2).flat_map(|du| (-2..=2).map(move |dv| (du, dv))) {
                let (u, v) = (cu + du, cv + dv);
                if u >= 0 && v >= 0 && u < i64::from(w) && v < i64::from(h) {
                    let j = 3 * (v as usize * w as usize + u as usize);
                    bytes[j..j + 3].copy_from_slice(&color);
                }
            }
        }
        write_png(
            &args.out.join("hand_overlay.png"),
            &tog::core::RgbImage::new(w, h, bytes)?,
        )?;
    }
    let hand_px = rendered
        .labels
        .as_slice()
        .iter()
        .filter(|&&l| l == HAND_LABEL)
        .count();
    println!(
        "seed {} target {target_id}: {hand_px} hand pixels, {} target pixels; \
         render {ms_hand:.1} ms with the hand, {ms_plain:.1} ms without; wrote {}",
        args.seed,
        rendered.labels.mask_of(target_id).count(),
        args.out.display()
    );
    Ok(())
}
