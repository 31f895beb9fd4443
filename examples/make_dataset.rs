//! Generates a synthetic dataset in the GraspNet-1Billion layout: DART-settled clutter,
//! rendered RGB-D views with sensor noise, instance labels, grasp labels per model and
//! collision labels per scene. graspnetAPI loads the result; `tog::core::io::graspnet`
//! reads it (and the real GraspNet-1Billion).
//!
//! ```sh
//! cargo run --release --example make_dataset -- --out out/dataset --scenes-per-split 2 --views 4 --seed 3
//! cargo run --release --example make_dataset -- --out out/dataset --splits test_novel --shard 0/4
//! ```
//!
//! Scene ids follow GraspNet (train 0–99, test_seen 100–129, test_similar 130–159,
//! test_novel 160–189): the first `--scenes-per-split` ids of each split asked for.
//! `--shard i/n` writes every n-th of those scenes starting at the i-th; shards of the
//! same seed write identical bytes for shared files (models, labels), so they can run as
//! an array job into one root. `--first-scene A` skips the ids below A, so a later run
//! adds scenes to a root (`--scenes-per-split 100 --first-scene 60` writes train scenes
//! 60-99); with `--reuse-labels` it reads the grasp labels of the models already there
//! instead of annotating them again (each process otherwise annotates every model it
//! meets once, ~35 s a model here). At the end it prints the throughput (frames/s rendered,
//! objects/min annotated, scenes/min end to end), the size per scene and the peak RSS,
//! and with `--json` a JSON line of the same.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use tog::core::io::graspnet::{GraspNetDataset, SceneSplit, choose_targets};
use tog::sim::dataset::{dir_size, scene_seed};
use tog::sim::{AnnotationParams, DatasetParams, DatasetWriter, SceneReport};

mod common;

#[derive(Parser, Debug)]
#[command(about = "Write synthetic scenes in the GraspNet-1Billion layout")]
struct Args {
    /// Dataset root.
    #[arg(long)]
    out: PathBuf,
    /// Scenes per split (the first ids of each split's range; at most the range).
    #[arg(long, default_value_t = 2)]
    scenes_per_split: u32,
    /// Comma-separated splits: train, test_seen, test_similar, test_novel.
    #[arg(long, default_value = "train,test_seen,test_similar,test_novel")]
    splits: String,
    /// Views per scene.
    #[arg(long, default_value_t = 16)]
    views: usize,
    /// Dataset seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// `i/n`: write only every n-th scene, starting at the i-th.
    #[arg(long, value_parser = common::parse_shard, default_value = "0/1")]
    shard: (u32, u32),
    /// Render at 640×360 instead of 1280×720.
    #[arg(long)]
    small: bool,
    /// Spacing of grasp points on each model, metres.
    #[arg(long, default_value_t = AnnotationParams::default().point_spacing)]
    point_spacing: f64,
    /// Do not write empty `object_id_list.txt` stubs for the split's other scenes
    /// (graspnetAPI's `GraspNet(root, split=...)` opens every scene of the split).
    #[arg(long)]
    no_split_stubs: bool,
    /// Only scenes with this id or above (with `--scenes-per-split`, a window of each
    /// split: `--scenes-per-split 100 --first-scene 60` adds train scenes 60-99).
    #[arg(long, default_value_t = 0)]
    first_scene: u32,
    /// Read the grasp labels of models already under `--out` instead of annotating them
    /// again (only for a root written with the same `--point-spacing`).
    #[arg(long)]
    reuse_labels: bool,
    /// Print a JSON summary as the last line.
    #[arg(long)]
    json: bool,
    /// Only rewrite `targets.json` of the scenes already written (same `--seed`), e.g.
    /// after a change of the target rule; nothing else is touched.
    #[arg(long)]
    retarget: bool,
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    let splits: Vec<SceneSplit> = args
        .splits
        .split(',')
        .map(|s| s.trim().parse::<SceneSplit>())
        .collect::<Result<_, _>>()?;
    if splits.is_empty() {
        bail!("--splits names no split");
    }
    let mut params = DatasetParams {
        views: args.views,
        ..DatasetParams::default()
    };
    params.annotation.point_spacing = args.point_spacing;
    if args.small {
        params.intrinsics = params.intrinsics.scaled(640, 360)?;
    }
    let window: Vec<u32> = splits
        .iter()
        .flat_map(|s| {
            let r = s.scene_ids();
            r.clone()
                .take(args.scenes_per_split.min(r.len() as u32) as usize)
        })
        .filter(|&id| id >= args.first_scene)
        .collect();
    if window.is_empty() {
        bail!(
            "no scene to write: the first {} scenes of {} have no id >= --first-scene {}",
            args.scenes_per_split,
            args.splits,
            args.first_scene
        );
    }
    let scene_ids: Vec<u32> = window
        .into_iter()
        .enumerate()
        .filter(|(k, _)| *k as u32 % args.shard.1 == args.shard.0)
        .map(|(_, id)| id)
        .collect();
    if args.retarget {
        let dataset = GraspNetDataset::open(&args.out)?;
        let present = dataset.scene_ids()?;
        let mut n = 0;
        for &id in scene_ids.iter().filter(|id| present.contains(id)) {
            let scene = dataset.scene(id, &params.camera)?;
            scene.write_targets(&choose_targets(&scene, scene_seed(args.seed, id))?)?;
            n += 1;
        }
        println!(
            "rewrote targets.json of {n} scenes in {}",
            args.out.display()
        );
        return Ok(());
    }
    let (width, height) = (params.intrinsics.width, params.intrinsics.height);
    let writer = DatasetWriter::new(&args.out, args.seed, params)
        .with_context(|| format!("cannot write into {}", args.out.display()))?
        .reuse_existing_labels(args.reuse_labels);
    if !args.no_split_stubs {
        for s in &splits {
            writer.write_split_stubs(*s)?;
        }
    }

    let bar = common::progress(scene_ids.len() as u64, "scenes")?;
    let start = Instant::now();
    let mut reports: Vec<SceneReport> = Vec::with_capacity(scene_ids.len());
    for &id in &scene_ids {
        let report = writer
            .write_scene(id, &mut |stage| {
                bar.set_message(format!("scene {id:04}: {stage}"))
            })
            .with_context(|| format!("scene {id}"))?;
        bar.inc(1);
        reports.push(report);
    }
    bar.finish_and_clear();
    let total_s = start.elapsed().as_secs_f64();

    let frames: usize = reports.iter().map(|r| r.views).sum();
    let render_s: f64 = reports.iter().map(|r| r.render_s).sum();
    let annotated: usize = reports.iter().map(|r| r.models_annotated).sum();
    let annotate_s: f64 = reports.iter().map(|r| r.annotate_s).sum();
    let objects: usize = reports.iter().map(|r| r.objects).sum();
    let collision_s: f64 = reports.iter().map(|r| r.collision_s).sum();
    let settle_s: f64 = reports.iter().map(|r| r.settle_s).sum();
    let scene_bytes: u64 = reports.iter().map(|r| r.scene_bytes).sum();
    let model_bytes = dir_size(&args.out.join("models")) + dir_size(&args.out.join("grasp_label"));
    let n = reports.len().max(1) as f64;
    let frames_per_s = frames as f64 / render_s.max(1e-9);
    let objects_per_min = 60.0 * annotated as f64 / annotate_s.max(1e-9);
    let scenes_per_min = 60.0 * reports.len() as f64 / total_s.max(1e-9);
    let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
    println!(
        "wrote {} scenes ({} objects, {} views) into {} in {:.1} s",
        reports.len(),
        objects,
        frames,
        args.out.display(),
        total_s
    );
    println!(
        "  settle   {:7.1} s  ({:.2} s/scene)",
        settle_s,
        settle_s / n
    );
    println!(
        "  annotate {:7.1} s  {} models, {:.1} objects/min",
        annotate_s, annotated, objects_per_min
    );
    println!(
        "  collide  {:7.1} s  ({:.2} s/object in scene)",
        collision_s,
        collision_s / objects.max(1) as f64
    );
    println!(
        "  render   {:7.1} s  {:.2} frames/s ({}x{}, with sensor noise)",
        render_s, frames_per_s, width, height
    );
    println!("  end to end {scenes_per_min:.2} scenes/min");
    println!(
        "  size: {:.1} MiB per scene (images, meta, annotations, collision labels); models + grasp labels {:.1} MiB",
        mib(scene_bytes) / n,
        mib(model_bytes)
    );
    if let Some(rss) = common::peak_rss_mib() {
        println!("  peak RSS {rss:.0} MiB");
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "scenes": reports.len(),
                "objects": objects,
                "frames": frames,
                "seconds": total_s,
                "frames_per_s": frames_per_s,
                "objects_per_min": objects_per_min,
                "scenes_per_min": scenes_per_min,
                "mib_per_scene": mib(scene_bytes) / n,
                "model_mib": mib(model_bytes),
                "peak_rss_mib": common::peak_rss_mib(),
            })
        );
    }
    Ok(())
}
