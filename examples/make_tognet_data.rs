//! Writes TOGNet's region-focal training data from scenes in the GraspNet-1Billion layout
//! (the data engine's or the real dataset): per scene one `region_%04d.npz` shard of
//! 64 × 64 × 6 patches and their labels within 2 cm (`tog_core::tognet::dataset`).
//!
//! ```sh
//! cargo run --release --example make_tognet_data -- \
//!     --data /path/to/graspnet --out /path/to/regions --split train --shard 0/2
//! ```
//!
//! Deterministic by `--seed`: the same scenes, seed and parameters give the same shards on
//! every machine, whatever the sharding.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use tog::core::io::graspnet::{GraspNetDataset, SceneSplit};
use tog::core::tognet::dataset::{RegionParams, RegionShard, region_view};

mod common;

const CAMERA: &str = "realsense";

#[derive(Parser, Debug)]
#[command(about = "Region-focal patches and labels for training TOGNet")]
struct Args {
    /// Dataset root (GraspNet-1Billion layout).
    #[arg(long)]
    data: PathBuf,
    /// Output folder for the shards.
    #[arg(long)]
    out: PathBuf,
    /// train, test_seen, test_similar or test_novel.
    #[arg(long, default_value = "train")]
    split: String,
    /// Use at most this many scenes (the first ids present).
    #[arg(long)]
    max_scenes: Option<usize>,
    /// Use at most this many views per scene (the first ones).
    #[arg(long)]
    max_views: Option<usize>,
    /// `i/n`: write only every n-th scene, starting at the i-th.
    #[arg(long, value_parser = common::parse_shard, default_value = "0/1")]
    shard: (u32, u32),
    /// Seed of the region subsets.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Labels kept within this distance of a region centre, metres (the paper's r).
    #[arg(long, default_value_t = RegionParams::default().radius)]
    radius: f64,
    /// Regions per view at most.
    #[arg(long, default_value_t = RegionParams::default().max_per_view)]
    max_per_view: usize,
    /// Labels with a friction coefficient above this are not used.
    #[arg(long, default_value_t = 0.8)]
    max_friction: f64,
    /// Keep at most this many labels per region (the best-scored ones).
    #[arg(long, default_value_t = 512)]
    max_labels: usize,
    /// Skip scenes whose shard already exists.
    #[arg(long)]
    resume: bool,
    /// Print a JSON summary as the last line.
    #[arg(long)]
    json: bool,
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    let split = match args.split.as_str() {
        "train" => SceneSplit::Train,
        "test_seen" => SceneSplit::TestSeen,
        "test_similar" => SceneSplit::TestSimilar,
        "test_novel" => SceneSplit::TestNovel,
        other => {
            bail!("--split must be train, test_seen, test_similar or test_novel, got `{other}`")
        }
    };
    let params = RegionParams {
        radius: args.radius,
        max_per_view: args.max_per_view,
        ..RegionParams::default()
    };
    let dataset = GraspNetDataset::open(&args.data)
        .with_context(|| format!("cannot open the dataset {}", args.data.display()))?;
    let ids: Vec<u32> = dataset
        .scene_ids()?
        .into_iter()
        .filter(|id| split.scene_ids().contains(id))
        .take(args.max_scenes.unwrap_or(usize::MAX))
        .enumerate()
        .filter(|(k, _)| *k as u32 % args.shard.1 == args.shard.0)
        .map(|(_, id)| id)
        .collect();
    if ids.is_empty() {
        bail!(
            "{} has no {} scenes in shard {}/{}; write some with make_dataset --splits {}",
            args.data.display(),
            split.as_str(),
            args.shard.0,
            args.shard.1,
            split.as_str()
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;

    let bar = common::progress(ids.len() as u64, "scenes")?;
    let start = Instant::now();
    let (mut patches, mut labelled, mut label_rows, mut views) = (0usize, 0usize, 0usize, 0usize);
    let mut patch_s = 0.0;
    let mut labels = BTreeMap::new();
    for &scene_id in &ids {
        let path = args.out.join(format!("region_{scene_id:04}.npz"));
        if args.resume && path.exists() {
            bar.inc(1);
            continue;
        }
        let scene = dataset.scene(scene_id, CAMERA)?;
        labels.retain(|id, _| scene.object_ids.contains(id));
        for &id in &scene.object_ids {
            if let std::collections::btree_map::Entry::Vacant(e) = labels.entry(id) {
                e.insert(dataset.grasp_labels(id)?);
            }
        }
        let collisions = dataset.collision_labels(scene_id)?;
        let mut shard = RegionShard::new(params);
        let n_views = scene.num_views().min(args.max_views.unwrap_or(usize::MAX));
        for ann in 0..n_views {
            bar.set_message(format!("scene {scene_id:04} view {ann}"));
            let frame = scene.frame(ann)?;
            let grasps = scene.grasps(ann, &labels, &collisions, args.max_friction)?;
            let t = Instant::now();
            let seed = args.seed ^ (u64::from(scene_id) << 20) ^ ann as u64;
            let mut regions = region_view(&frame, &grasps, &params, seed)?;
            for l in &mut regions.labels {
                // best first, ties in label order (the sort is stable)
                l.sort_by(|a, b| b.score.total_cmp(&a.score));
                l.truncate(args.max_labels);
            }
            patch_s += t.elapsed().as_secs_f64();
            patches += regions.patches.len();
            labelled += regions.labels.iter().filter(|l| !l.is_empty()).count();
            label_rows += regions.labels.iter().map(Vec::len).sum::<usize>();
            views += 1;
            tracing::debug!(scene_id, ann, patches = regions.patches.len(), "view done");
            shard.push_view(scene_id, ann as u32, regions)?;
        }
        let tmp = path.with_extension("npz.tmp");
        shard.write(&tmp)?;
        std::fs::rename(&tmp, &path)
            .with_context(|| format!("cannot move the shard to {}", path.display()))?;
        tracing::info!(scene_id, patches = shard.len(), "shard written");
        bar.inc(1);
    }
    bar.finish_and_clear();
    let wall = start.elapsed().as_secs_f64();
    let summary = serde_json::json!({
        "scenes": ids.len(),
        "views": views,
        "patches": patches,
        "labelled_patches": labelled,
        "label_rows": label_rows,
        "wall_s": wall,
        "patches_per_s": patches as f64 / wall.max(1e-9),
        "patches_per_s_cropping": patches as f64 / patch_s.max(1e-9),
        "peak_rss_mib": common::peak_rss_mib(),
    });
    eprintln!(
        "{patches} patches ({labelled} with labels, {label_rows} label rows) from {views} views in {wall:.1} s: {:.1} patches/s overall, {:.1} patches/s for heatmap + crop + labels",
        patches as f64 / wall.max(1e-9),
        patches as f64 / patch_s.max(1e-9)
    );
    if args.json {
        println!("{summary}");
    }
    Ok(())
}
