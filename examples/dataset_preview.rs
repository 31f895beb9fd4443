//! A contact sheet of a GraspNet-layout dataset: for the first scene of each split, view
//! 0's RGB next to its depth (colour-mapped, holes black) and label image, one row per
//! split. Reads through `tog::core::io::graspnet`, so it works on real GraspNet-1Billion
//! scenes too.
//!
//! ```sh
//! cargo run --release --example dataset_preview -- --root out/dataset --out out/dataset_preview.png
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Parser;
use tog::core::io::graspnet::{GraspNetDataset, SceneSplit};

#[derive(Parser, Debug)]
#[command(about = "RGB / depth / label contact sheet of a GraspNet-layout dataset")]
struct Args {
    /// Dataset root.
    #[arg(long)]
    root: PathBuf,
    /// Output PNG.
    #[arg(long, default_value = "out/dataset_preview.png")]
    out: PathBuf,
    /// Width of each tile, pixels.
    #[arg(long, default_value_t = 480)]
    tile: u32,
    /// View to show.
    #[arg(long, default_value_t = 0)]
    ann: usize,
}

/// A perceptually ordered ramp from near (yellow) to far (blue).
fn ramp(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        [253.0, 231.0, 37.0],
        [53.0, 183.0, 121.0],
        [49.0, 104.0, 142.0],
        [68.0, 1.0, 84.0],
    ];
    let x = t * 3.0;
    let i = (x.floor() as usize).min(2);
    let f = x - i as f32;
    let (a, b) = (stops[i], stops[i + 1]);
    [0, 1, 2].map(|c| (a[c] + (b[c] - a[c]) * f) as u8)
}

fn main() -> Result<()> {
    let args = Args::parse();
    let ds = GraspNetDataset::open(&args.root)?;
    let ids = ds.scene_ids()?;
    let mut rows = Vec::new();
    for split in SceneSplit::ALL {
        let Some(&id) = ids.iter().find(|&&i| split.scene_ids().contains(&i)) else {
            continue;
        };
        let scene = ds.scene(id, "realsense")?;
        let frame = scene
            .frame(args.ann)
            .with_context(|| format!("scene {id}"))?;
        let label = scene.label(args.ann)?;
        let (w, h) = frame.size();
        let rgb = image::RgbImage::from_raw(w, h, frame.rgb().as_bytes().to_vec())
            .context("rgb buffer")?;
        let valid: Vec<f32> = frame
            .depth()
            .as_slice()
            .iter()
            .copied()
            .filter(|&d| d > 0.0)
            .collect();
        let lo = valid.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = valid.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let depth = image::RgbImage::from_fn(w, h, |u, v| match frame.depth().get(u, v) {
            Some(d) => image::Rgb(ramp((d - lo) / (hi - lo).max(1e-6))),
            None => image::Rgb([0, 0, 0]),
        });
        let labels = image::RgbImage::from_fn(w, h, |u, v| {
            let l = label.get(u, v).unwrap_or(0);
            if l == 0 {
                image::Rgb([30, 30, 30])
            } else {
                let k = u32::from(l).wrapping_mul(2_654_435_761);
                image::Rgb([
                    (k >> 8) as u8 | 64,
                    (k >> 16) as u8 | 64,
                    (k >> 24) as u8 | 64,
                ])
            }
        });
        let th = args.tile * h / w;
        let resize = |img: &image::RgbImage| {
            image::imageops::resize(img, args.tile, th, image::imageops::FilterType::Triangle)
        };
        rows.push((
            split,
            id,
            [resize(&rgb), resize(&depth), resize(&labels)],
            lo,
            hi,
        ));
    }
    if rows.is_empty() {
        bail!("{} holds no scene with objects", args.root.display());
    }
    let th = rows[0].2[0].height();
    let mut sheet =
        image::RgbImage::from_pixel(3 * args.tile, th * rows.len() as u32, image::Rgb([0, 0, 0]));
    for (r, (split, id, tiles, lo, hi)) in rows.iter().enumerate() {
        for (c, t) in tiles.iter().enumerate() {
            image::imageops::replace(
                &mut sheet,
                t,
                i64::from(c as u32 * args.tile),
                i64::from(r as u32 * th),
            );
        }
        println!("row {r}: {split} scene {id}: rgb | depth {lo:.3}–{hi:.3} m | labels");
    }
    if let Some(dir) = args.out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    sheet
        .save(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!("wrote {}", args.out.display());
    Ok(())
}
