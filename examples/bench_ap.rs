//! The paper's Table 1 on a dataset in the GraspNet-1Billion layout: target-oriented AP
//! (one target per image, its ground-truth mask as the guidance) of a detector on the test
//! splits, with graspnetAPI's scene-level AP on the same grasps.
//!
//! ```text
//! cargo run --release --example bench_ap -- --data out/dataset --detector target-antipodal --split all
//! cargo run --release --example bench_ap -- --data out/dataset --detector oracle --split seen --dump out/dump --json
//! ```
//!
//! Detectors: `oracle` (ground-truth labels, μ ≤ 0.4), `random`, `target-antipodal` (the
//! analytic sampler on the target's points), `scene-antipodal` (the same sampler over
//! the whole scene, then filtered to the target mask), `contact-graspnet` (PyPI
//! `cgn-pytorch` 0.4.3 from its own venv, `scripts/setup-cgn.sh`, filtered to the mask).
//!
//! `--dump DIR` writes the grasps it scored as `DIR/scene_%04d/realsense/%04d.npy`
//! (graspnetAPI's dump layout; `scripts/graspnet/eval_check.py` scores them with
//! graspnetAPI itself). `--per-image FILE` writes one JSON line per image; `--shard i/n`
//! takes every n-th scene, so shards run as array jobs and their per-image lines
//! concatenate; `--overlays DIR` draws each image's evaluated target grasps (green:
//! closure at μ ≤ 0.4, yellow: at a higher μ, red: failed). With `--json` the last lines are one JSON object per split:
//! `{"detector","split","ap","ap_04","ap_08","scene_ap","images","ms_per_target"}`.
//!
//! `--split train --first-scene A --max-scenes N` scores training-split scenes held out
//! of training instead (a validation set, so that detector settings such as TOGNet's
//! `num_regions` / `per_region` in `--tognet-config` are chosen without looking at the
//! test scenes).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use tog::core::io::graspnet::{GraspNetDataset, SceneSplit, choose_targets};
use tog::core::io::{OverlayStyle, draw_grasps_colored, write_png};
use tog::core::tognet::{TogNetDetector, TogNetDetectorConfig, device_from_name};
use tog::core::{AntipodalConfig, AntipodalDetector, GraspDetector, GraspSet, Target};
use tog::sim::eval::{ApAccumulator, EvalParams, EvalView, ModelCache};
use tog::sim::{
    OracleDetector, RandomDetector, SceneMasked, eval_target, eval_view, precision_table,
};

mod common;

const CAMERA: &str = "realsense";
const DETECTORS: [&str; 6] = [
    "oracle",
    "random",
    "target-antipodal",
    "scene-antipodal",
    "contact-graspnet",
    "tognet",
];

#[derive(Parser, Debug)]
#[command(about = "Target-oriented AP (the paper's Table 1) of a grasp detector")]
struct Args {
    /// Dataset root (GraspNet-1Billion layout).
    #[arg(long)]
    data: PathBuf,
    /// oracle, random, target-antipodal, scene-antipodal, contact-graspnet or tognet.
    #[arg(long)]
    detector: String,
    /// TOGNet weights (safetensors); without it, the weights shipped with tog-core.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Where TOGNet runs: flex (burn's CPU backend) or, built with `--features cuda`,
    /// cuda / cuda:N.
    #[arg(long, default_value = "flex")]
    device: String,
    /// seen, similar, novel or all (the test splits), or train: held-out training-split
    /// scenes as a validation set, so settings are chosen without the test scenes.
    #[arg(long, default_value = "all")]
    split: String,
    /// Only scenes with this id or above (with `--max-scenes`, a window of a split).
    #[arg(long, default_value_t = 0)]
    first_scene: u32,
    /// TOGNet's detector settings as JSON, the fields of `TogNetDetectorConfig` to
    /// change, e.g. `'{"num_regions": 32, "per_region": 20}'` (as bench_pick's).
    #[arg(long, default_value = "{}")]
    tognet_config: String,
    /// Write the scored grasps in graspnetAPI's dump layout under this folder.
    #[arg(long)]
    dump: Option<PathBuf>,
    /// Write one JSON line per image to this file.
    #[arg(long)]
    per_image: Option<PathBuf>,
    /// Draw each image's evaluated target grasps into this folder
    /// (`scene_%04d_%04d.png`): green = force closure at μ ≤ 0.4, yellow = only at a
    /// higher μ, red = collision, empty or no closure; the target mask outlined.
    #[arg(long)]
    overlays: Option<PathBuf>,
    /// Use at most this many scenes per split (the first ids present).
    #[arg(long)]
    max_scenes: Option<usize>,
    /// Every n-th scene starting at the i-th.
    #[arg(long, value_parser = common::parse_shard, default_value = "0/1")]
    shard: (u32, u32),
    /// Seed of targets chosen for scenes without `targets.json`.
    #[arg(long, default_value_t = 0)]
    target_seed: u64,
    /// Print one JSON line per split.
    #[arg(long)]
    json: bool,
}

fn splits_of(name: &str) -> Result<Vec<SceneSplit>> {
    Ok(match name {
        "seen" => vec![SceneSplit::TestSeen],
        "similar" => vec![SceneSplit::TestSimilar],
        "novel" => vec![SceneSplit::TestNovel],
        "all" => vec![
            SceneSplit::TestSeen,
            SceneSplit::TestSimilar,
            SceneSplit::TestNovel,
        ],
        "train" => vec![SceneSplit::Train],
        other => bail!("--split must be seen, similar, novel, all or train, got `{other}`"),
    })
}

fn short(split: SceneSplit) -> &'static str {
    match split {
        SceneSplit::TestSeen => "seen",
        SceneSplit::TestSimilar => "similar",
        SceneSplit::TestNovel => "novel",
        SceneSplit::Train => "train",
    }
}

/// Results of one split.
#[derive(Default)]
struct SplitResult {
    target: ApAccumulator,
    scene: ApAccumulator,
    detect_s: f64,
}

/// The scene-level detectors built once (the per-view ones are made in the loop).
struct Detectors {
    target_antipodal: AntipodalDetector,
    scene_antipodal: SceneMasked<AntipodalDetector>,
    contact_graspnet: Option<SceneMasked<tog::sim::eval::cgn::ContactGraspNet>>,
    tognet: Option<TogNetDetector>,
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    if !DETECTORS.contains(&args.detector.as_str()) {
        bail!(
            "unknown detector `{}`; choose one of {}",
            args.detector,
            DETECTORS.join(", ")
        );
    }
    let splits = splits_of(&args.split)?;
    let dataset = GraspNetDataset::open(&args.data)
        .with_context(|| format!("cannot open the dataset {}", args.data.display()))?;
    let present = dataset.scene_ids()?;
    if args.max_scenes == Some(0) {
        bail!("--max-scenes is 0: evaluate at least one scene a split, or leave it out for all");
    }
    let mut work: Vec<(SceneSplit, u32)> = Vec::new();
    for &split in &splits {
        let ids: Vec<u32> = present
            .iter()
            .copied()
            .filter(|id| split.scene_ids().contains(id) && *id >= args.first_scene)
            .take(args.max_scenes.unwrap_or(usize::MAX))
            .collect();
        if ids.is_empty() {
            bail!(
                "{} has no {} scenes ({:?}); write some with make_dataset --splits {}",
                args.data.display(),
                split.as_str(),
                split.scene_ids(),
                split.as_str()
            );
        }
        work.extend(ids.into_iter().map(|id| (split, id)));
    }
    let work: Vec<(SceneSplit, u32)> = work
        .into_iter()
        .enumerate()
        .filter(|(k, _)| *k as u32 % args.shard.1 == args.shard.0)
        .map(|(_, w)| w)
        .collect();

    let scene_config = AntipodalConfig {
        num_samples: 3000,
        max_grasps: 300,
        ..AntipodalConfig::default()
    };
    let detectors = Detectors {
        target_antipodal: AntipodalDetector::new(AntipodalConfig::default())?,
        scene_antipodal: SceneMasked::new(AntipodalDetector::new(scene_config)?),
        contact_graspnet: if args.detector == "contact-graspnet" {
            Some(SceneMasked::new(
                tog::sim::eval::cgn::ContactGraspNet::start()?,
            ))
        } else {
            None
        },
        tognet: if args.detector == "tognet" {
            let net = common::tognet_weights(args.weights.as_deref())?
                .to_device(device_from_name(&args.device)?);
            let config = common::with_changes(
                &TogNetDetectorConfig::default(),
                &args.tognet_config,
                "--tognet-config",
            )?;
            Some(TogNetDetector::new(net, config)?)
        } else {
            None
        },
    };
    let params = EvalParams::default();
    let mut cache = ModelCache::new(&dataset, &params);
    let mut per_image = match &args.per_image {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        )),
        None => None,
    };
    let mut results: BTreeMap<SceneSplit, SplitResult> = BTreeMap::new();
    let mut labels = BTreeMap::new();

    let bar = common::progress(work.len() as u64, "scenes")?;
    for &(split, scene_id) in &work {
        let scene = dataset.scene(scene_id, CAMERA)?;
        let targets = match scene.targets()? {
            Some(t) => t,
            None => choose_targets(&scene, args.target_seed)?,
        };
        let collisions = if args.detector == "oracle" {
            // grasp labels (~150 MB a model in memory) are kept while consecutive scenes
            // share the model, so memory stays bounded by one scene's models
            labels.retain(|id, _| scene.object_ids.contains(id));
            for &id in &scene.object_ids {
                if let std::collections::btree_map::Entry::Vacant(e) = labels.entry(id) {
                    e.insert(dataset.grasp_labels(id)?);
                }
            }
            dataset.collision_labels(scene_id)?
        } else {
            Vec::new()
        };
        for t in &targets {
            bar.set_message(format!("scene {scene_id:04} view {}", t.ann));
            let frame = scene.frame(t.ann)?;
            let label = scene.label(t.ann)?;
            let mask = label.mask_of(u16::try_from(t.obj_id)?);
            let target = Target::new(mask, Vec::new()).with_object_id(t.obj_id as i32);
            let view_seed = u64::from(scene_id) * 1000 + t.ann as u64;
            let start = Instant::now();
            let grasps: GraspSet = match args.detector.as_str() {
                "oracle" => OracleDetector::for_view(
                    &scene,
                    t.ann,
                    &labels,
                    &collisions,
                    0.4,
                    50,
                    view_seed,
                )?
                .detect(&frame, &target)?,
                "random" => RandomDetector {
                    seed: view_seed,
                    ..RandomDetector::default()
                }
                .detect(&frame, &target)?,
                "target-antipodal" => detectors.target_antipodal.detect(&frame, &target)?,
                "scene-antipodal" => detectors.scene_antipodal.detect(&frame, &target)?,
                "contact-graspnet" => detectors
                    .contact_graspnet
                    .as_ref()
                    .context("contact-graspnet did not start")?
                    .detect(&frame, &target)?,
                "tognet" => detectors
                    .tognet
                    .as_ref()
                    .context("tognet was not loaded")?
                    .detect(&frame, &target)?,
                other => bail!("unknown detector {other}"),
            };
            let detect_s = start.elapsed().as_secs_f64();
            if let Some(dir) = &args.dump {
                let path = dir
                    .join(format!("scene_{scene_id:04}"))
                    .join(CAMERA)
                    .join(format!("{:04}.npy", t.ann));
                std::fs::create_dir_all(path.parent().context("dump path")?)?;
                grasps.write_npy(&path)?;
            }
            let view = EvalView::new(&scene, t.ann, &mut cache, &params)?;
            let target_result = eval_target(&view, &grasps, t.obj_id, &params)?;
            let target_table =
                precision_table(std::slice::from_ref(&target_result), params.target_top_k);
            if let Some(dir) = &args.overlays {
                write_overlay(dir, scene_id, t.ann, &frame, &target, &target_result)?;
            }
            let scene_table =
                precision_table(&eval_view(&view, &grasps, &params)?, params.scene_top_k);
            let r = results.entry(split).or_default();
            r.target.add(&target_table);
            r.scene.add(&scene_table);
            r.detect_s += detect_s;
            if let Some(w) = per_image.as_mut() {
                // the evaluated target grasps (graspnetAPI's NMS, top 10) in force
                // closure at friction μ
                let closed = |mu: f64| {
                    target_result
                        .quality
                        .iter()
                        .filter(|&&q| q > 0.0 && q <= mu)
                        .count()
                };
                let mean = |t: &[[f64; 6]]| {
                    100.0 * t.iter().flatten().sum::<f64>() / (t.len() * 6).max(1) as f64
                };
                writeln!(
                    w,
                    "{}",
                    serde_json::json!({
                        "detector": args.detector,
                        "split": short(split),
                        "scene": scene_id,
                        "ann": t.ann,
                        "obj_id": t.obj_id,
                        "grasps": grasps.len(),
                        "evaluated": target_result.grasps.len(),
                        "closed_04": closed(0.4),
                        "closed_08": closed(0.8),
                        "target_ap": mean(&target_table),
                        "scene_ap": mean(&scene_table),
                        "ms": 1000.0 * detect_s,
                    })
                )?;
            }
            tracing::debug!(scene_id, ann = t.ann, n = grasps.len(), "scored");
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if let Some(mut w) = per_image {
        w.flush()?;
    }

    // the paper's Table 1 layout
    println!(
        "target-oriented AP (%) of `{}` on {} ({} scenes, {CAMERA})",
        args.detector,
        args.data.display(),
        work.len()
    );
    let cols: Vec<SceneSplit> = results.keys().copied().collect();
    let mut head = format!("{:<18}", "");
    let mut sub = format!("{:<18}", "detector");
    for s in &cols {
        head.push_str(&format!("| {:^22}", short(*s)));
        sub.push_str(&format!("| {:>6} {:>7} {:>7}", "AP", "AP0.8", "AP0.4"));
    }
    if cols.len() > 1 {
        head.push_str(&format!("| {:^22}", "mean"));
        sub.push_str(&format!("| {:>6} {:>7} {:>7}", "AP", "AP0.8", "AP0.4"));
    }
    println!("{head}\n{sub}");
    let mut row = format!("{:<18}", args.detector);
    let mut means = [0.0f64; 3];
    for s in &cols {
        let t = results[s].target.summary();
        row.push_str(&format!(
            "| {:>6.2} {:>7.2} {:>7.2}",
            t.ap, t.ap_08, t.ap_04
        ));
        means[0] += t.ap / cols.len() as f64;
        means[1] += t.ap_08 / cols.len() as f64;
        means[2] += t.ap_04 / cols.len() as f64;
    }
    if cols.len() > 1 {
        row.push_str(&format!(
            "| {:>6.2} {:>7.2} {:>7.2}",
            means[0], means[1], means[2]
        ));
    }
    println!("{row}");
    for s in &cols {
        let r = &results[s];
        let sc = r.scene.summary();
        println!(
            "  {:<8} scene-level AP (graspnetAPI, top 50) {:>6.2}   images {:>4}   {:>8.1} ms/target",
            short(*s),
            sc.ap,
            sc.images,
            1000.0 * r.detect_s / sc.images.max(1) as f64
        );
    }
    if let Some(rss) = common::peak_rss_mib() {
        println!("  peak RSS {rss:.0} MiB");
    }
    if args.json {
        let mut all = SplitResult::default();
        for s in &cols {
            let r = &results[s];
            all.target.merge(&r.target);
            all.scene.merge(&r.scene);
            all.detect_s += r.detect_s;
            print_json(&args.detector, short(*s), r);
        }
        if cols.len() > 1 {
            // the mean row: AP averaged over splits, as Table 1's "Mean" column
            let split_mean = |f: &dyn Fn(&SplitResult) -> f64| {
                cols.iter().map(|s| f(&results[s])).sum::<f64>() / cols.len() as f64
            };
            let images = all.target.summary().images;
            println!(
                "{}",
                serde_json::json!({
                    "detector": args.detector,
                    "split": "mean",
                    "ap": split_mean(&|r| r.target.summary().ap),
                    "ap_04": split_mean(&|r| r.target.summary().ap_04),
                    "ap_08": split_mean(&|r| r.target.summary().ap_08),
                    "scene_ap": split_mean(&|r| r.scene.summary().ap),
                    "images": images,
                    "ms_per_target": 1000.0 * all.detect_s / images.max(1) as f64,
                })
            );
        }
    }
    Ok(())
}

/// The evaluated target grasps over the RGB image, coloured by outcome.
fn write_overlay(
    dir: &std::path::Path,
    scene_id: u32,
    ann: usize,
    frame: &tog::core::RgbdFrame,
    target: &Target,
    result: &tog::sim::eval::ObjectResult,
) -> Result<()> {
    std::fs::create_dir_all(dir)?;
    let colors: Vec<[u8; 3]> = result
        .quality
        .iter()
        .map(|&q| match q {
            q if q > 0.0 && q <= 0.4 => [0, 220, 0],
            q if q > 0.0 => [255, 210, 0],
            _ => [230, 0, 0],
        })
        .collect();
    let grasps: GraspSet = result.grasps.clone().into();
    let img = draw_grasps_colored(
        frame.rgb(),
        frame.intrinsics(),
        &grasps,
        &colors,
        Some(&target.mask),
        &OverlayStyle::default(),
    );
    write_png(&dir.join(format!("scene_{scene_id:04}_{ann:04}.png")), &img)?;
    Ok(())
}

fn print_json(detector: &str, split: &str, r: &SplitResult) {
    let t = r.target.summary();
    println!(
        "{}",
        serde_json::json!({
            "detector": detector,
            "split": split,
            "ap": t.ap,
            "ap_04": t.ap_04,
            "ap_08": t.ap_08,
            "scene_ap": r.scene.summary().ap,
            "images": t.images,
            "ms_per_target": 1000.0 * r.detect_s / t.images.max(1) as f64,
        })
    );
}
