//! Trains TOGNet on region shards written by `make_tognet_data`.
//!
//! ```sh
//! cargo run --release --example train_tognet -- \
//!     --data regions/ --out tognet.safetensors --minutes 30 \
//!     --val-data /path/to/graspnet --val-scenes 28,29
//! ```
//!
//! - AdamW with a cosine learning-rate schedule over the budget (`--minutes`, `--steps`,
//!   or `--epochs` when neither is given), seeded;
//! - the (γ, β) anchors are refined from the training labels first and stored with the
//!   weights;
//! - every epoch: a resumable checkpoint in `<out>.ckpt/` (`--resume` continues from it),
//!   the weights exported to `<out>`, the target-oriented AP on the held-out scenes, and
//!   the loss curves as `<out>.loss.csv` and `<out>.loss.png`;
//! - `--data A B ...` trains on the shards of several folders together (e.g. the region
//!   shards of two make_dataset seeds); the `--val-scenes` ids are left out of each;
//! - `--label-ties first|deepest` picks which of a cell's equally scored labels its
//!   position target takes (tog-core's README);
//! - `--shards-in-memory N` trains on sets larger than memory: `N` shards at a time,
//!   the next `N` read meanwhile (`tog_core::tognet::stream`).

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Parser;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tog::core::burn::module::Module;
use tog::core::burn::optim::{AdamWConfig, GradientsParams};
use tog::core::io::graspnet::{GraspNetDataset, choose_targets};
use tog::core::tognet::augment::PatchSymmetry;
use tog::core::tognet::dataset::{
    HeadTargets, LabelTies, PatchChannels, RegionLabel, TrainingPatches,
};
use tog::core::tognet::stream::ShardStream;
use tog::core::tognet::train::{
    LOSS_TERMS, LossWeights, load_checkpoint, losses, make_augmented_batch, make_batch,
    save_checkpoint,
};
use tog::core::tognet::{
    OrientationAnchors, StemKind, TogNet, TogNetConfig, TogNetDetector, TogNetDetectorConfig,
    TogNetModel, device_from_name,
};
use tog::core::{GraspDetector, Target};
use tog::sim::eval::{ApAccumulator, EvalParams, EvalView, ModelCache};
use tog::sim::{eval_target, precision_table};

mod common;

#[derive(Parser, Debug)]
#[command(about = "Train TOGNet on region-focal shards")]
struct Args {
    /// Folder of `region_%04d.npz` shards; several folders (`--data A B`, e.g. the
    /// shards of two make_dataset seeds) are trained on together. The `--val-scenes`
    /// ids are left out of every folder.
    #[arg(long, num_args = 1.., required_unless_present = "replot")]
    data: Vec<PathBuf>,
    /// Where the trained weights go (safetensors).
    #[arg(long, required_unless_present = "replot")]
    out: Option<PathBuf>,
    /// Only draw the loss curves of an earlier run's `CSV` into `PNG`, e.g.
    /// `--replot docs/tognet_loss.csv docs/tognet_loss.png`.
    #[arg(long, num_args = 2, value_names = ["CSV", "PNG"], conflicts_with_all = ["data", "out"])]
    replot: Option<Vec<PathBuf>>,
    /// Time budget, minutes (the cosine schedule spans it).
    #[arg(long)]
    minutes: Option<f64>,
    /// Step budget (the cosine schedule spans it): unlike `--minutes` it does not depend
    /// on the machine's load, so runs that are compared (the ablations) get the same one.
    #[arg(long, conflicts_with = "minutes")]
    steps: Option<usize>,
    /// At most this many epochs (the schedule spans them when no time budget is given).
    #[arg(long, default_value_t = 1000)]
    epochs: usize,
    /// Batch size.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 2e-3)]
    lr: f64,
    /// AdamW weight decay.
    #[arg(long, default_value_t = 1e-4)]
    weight_decay: f32,
    /// Seed of the initialisation and the batch order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Body width `w`.
    #[arg(long, default_value_t = TogNetConfig::default().width)]
    width: usize,
    /// Stem layout: fast or rngnet.
    #[arg(long, default_value = "fast")]
    stem: String,
    /// Ablation: no RGB modality.
    #[arg(long)]
    no_rgb: bool,
    /// Ablation: no XY modality.
    #[arg(long)]
    no_xy: bool,
    /// Which of a cell's equally scored labels its position target takes: `first` (the
    /// shard's order, a grasp point's shallowest depth) or `deepest` (the grasp point
    /// farthest along its approach). Not in the paper.
    #[arg(long, default_value = "first")]
    label_ties: LabelTies,
    /// Transform each sample by one of the patch's exact symmetries
    /// (`tog_core::tognet::augment`), drawn per sample from the seed and the step: `none`,
    /// `mirror` (the identity or `x → −x`, which keep a level camera's up direction) or
    /// `all` (the eight quarter turns and mirrors). Not in the paper.
    #[arg(long, default_value = "none")]
    augment: Augment,
    /// Hold this many shards (scenes) in memory at a time instead of the whole set, for
    /// sets larger than memory (`tog_core::tognet::stream`): every epoch visits the shards
    /// in an order drawn from the seed, shuffles `N` of them together into batches and
    /// reads the next `N` meanwhile, so about `2 N` shards are held. 0, the default (or
    /// an `N` of at least the number of shards), holds the whole set and shuffles it as
    /// one, as the shipped weights were trained.
    #[arg(long, default_value_t = 0)]
    shards_in_memory: usize,
    /// Scenes held out of training (comma-separated ids); their shards are skipped.
    #[arg(long, value_delimiter = ',')]
    val_scenes: Vec<u32>,
    /// Dataset root of the held-out scenes, for the validation AP every epoch.
    #[arg(long)]
    val_data: Option<PathBuf>,
    /// Validation views per held-out scene at most.
    #[arg(long, default_value_t = 4)]
    val_views: usize,
    /// Continue from `<out>.ckpt/`.
    #[arg(long)]
    resume: bool,
    /// Where to train: flex (burn's CPU backend) or, built with `--features cuda`, cuda /
    /// cuda:N (NVRTC compiles the kernels at run time; no nvcc is needed to build).
    #[arg(long, default_value = "flex")]
    device: String,
    /// Print a JSON summary as the last line.
    #[arg(long)]
    json: bool,
}

impl Args {
    /// The numeric options' ranges, before any shard is read.
    fn check(&self) -> Result<()> {
        if self.batch == 0 || self.epochs == 0 || self.steps == Some(0) || self.val_views == 0 {
            bail!("--batch, --epochs, --steps and --val-views must be at least 1");
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            bail!(
                "--lr must be a positive learning rate (the default is 2e-3), got {}",
                self.lr
            );
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            bail!(
                "--weight-decay must be finite and >= 0, got {}",
                self.weight_decay
            );
        }
        if let Some(m) = self.minutes
            && !(m.is_finite() && m > 0.0)
        {
            bail!("--minutes must be a positive number of minutes, got {m}");
        }
        Ok(())
    }
}

/// `--augment`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
enum Augment {
    #[default]
    None,
    Mirror,
    All,
}

impl Augment {
    fn symmetries(self) -> Option<&'static [PatchSymmetry]> {
        match self {
            Self::None => None,
            Self::Mirror => Some(&PatchSymmetry::UPRIGHT),
            Self::All => Some(&PatchSymmetry::ALL),
        }
    }
}

/// Where each batch's head targets come from, decided once per run.
enum BatchTargets {
    /// Every patch's, encoded at start-up.
    Fixed(Vec<HeadTargets>),
    /// Encoded per batch after each sample's symmetry, drawn from this set.
    Augmented(&'static [PatchSymmetry]),
}

/// What `<out>.ckpt/state.json` holds besides the model and optimiser.
#[derive(Serialize, Deserialize)]
struct State {
    config: TogNetConfig,
    step: usize,
    epoch: usize,
    elapsed_s: f64,
    samples: usize,
    seed: u64,
    /// Absent in checkpoints written before the option existed, which used `first`.
    #[serde(default)]
    label_ties: LabelTies,
    /// Absent in checkpoints written before the option existed, which did not augment.
    #[serde(default)]
    augment: Augment,
}

fn scene_of(path: &Path) -> Option<u32> {
    path.file_stem()?
        .to_str()?
        .strip_prefix("region_")?
        .parse()
        .ok()
}

/// The shard files of every folder in `dirs` (in that order, each sorted by name) outside
/// the `held_out` scene ids.
fn shard_paths(dirs: &[PathBuf], held_out: &BTreeSet<u32>) -> Result<Vec<PathBuf>> {
    let mut paths: Vec<PathBuf> = Vec::new();
    for dir in dirs {
        let mut here: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("cannot list {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| scene_of(p).is_some_and(|s| !held_out.contains(&s)))
            .filter(|p| p.extension().is_some_and(|e| e == "npz"))
            .collect();
        if here.is_empty() {
            bail!(
                "{} holds no region_%04d.npz shards outside the held-out scenes; write them with make_tognet_data",
                dir.display()
            );
        }
        here.sort();
        paths.append(&mut here);
    }
    Ok(paths)
}

/// The `channels` of the shards at `paths`, appended into one set.
fn load_shards(paths: &[PathBuf], channels: PatchChannels) -> Result<TrainingPatches> {
    let bar = common::progress(paths.len() as u64, "shards")?;
    let mut all = TrainingPatches::default();
    for p in paths {
        all.append(TrainingPatches::read(p, channels)?)
            .with_context(|| {
                format!("cannot train on {} with the shards before it", p.display())
            })?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(all)
}

/// Target-oriented AP (%) of `net` on the held-out scenes' targets.
fn validate(net: &TogNet, root: &Path, scenes: &[u32], views: usize) -> Result<f64> {
    let dataset = GraspNetDataset::open(root)?;
    let params = EvalParams::default();
    let mut cache = ModelCache::new(&dataset, &params);
    let detector = TogNetDetector::new(net.clone(), TogNetDetectorConfig::default())?;
    let mut acc = ApAccumulator::default();
    for &id in scenes {
        let scene = dataset.scene(id, "realsense")?;
        let targets = match scene.targets()? {
            Some(t) => t,
            None => choose_targets(&scene, 0)?,
        };
        for t in targets.iter().take(views) {
            let frame = scene.frame(t.ann)?;
            let mask = scene.label(t.ann)?.mask_of(u16::try_from(t.obj_id)?);
            let target = Target::new(mask, Vec::new());
            let grasps = detector.detect(&frame, &target)?;
            let view = EvalView::new(&scene, t.ann, &mut cache, &params)?;
            let r = eval_target(&view, &grasps, t.obj_id, &params)?;
            acc.add(&precision_table(
                std::slice::from_ref(&r),
                params.target_top_k,
            ));
        }
    }
    Ok(acc.summary().ap)
}

/// The (γ, β) of every label, which the anchors are refined from.
fn orientations(labels: &[Vec<RegionLabel>]) -> impl Iterator<Item = (f64, f64)> + '_ {
    labels
        .iter()
        .flatten()
        .map(|l| (l.grasp.gamma, l.grasp.beta))
}

/// Where the batches' patches come from, decided once per run.
enum Patches {
    /// The whole set in memory, one shuffle an epoch.
    Memory(TrainingPatches, BatchTargets),
    /// A few shards at a time (`--shards-in-memory`).
    Stream(ShardStream),
}

/// The head targets of `patches` for the run: encoded once on `threads` threads, freeing
/// the labels (~290 a patch, 64 bytes each), or per batch with `--augment`.
fn batch_targets(
    patches: &mut TrainingPatches,
    augment: Augment,
    config: &TogNetConfig,
    ties: LabelTies,
    threads: usize,
) -> BatchTargets {
    let Some(set) = augment.symmetries() else {
        let labels = std::mem::take(&mut patches.labels);
        let encode = |part: &[Vec<_>]| -> Vec<HeadTargets> {
            part.iter()
                .map(|l| HeadTargets::encode_with(l, &config.anchors, config.max_offset, ties))
                .collect()
        };
        let part = labels.len().div_ceil(threads.max(1)).max(1);
        let targets = std::thread::scope(|s| {
            let parts: Vec<_> = labels
                .chunks(part)
                .map(|c| s.spawn(move || encode(c)))
                .collect();
            parts
                .into_iter()
                .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
                .collect()
        });
        return BatchTargets::Fixed(targets);
    };
    BatchTargets::Augmented(set)
}

/// The schedule and the running figures of one run (the model and the optimiser stay
/// with the caller, which applies each step's gradients).
struct Trainer<'a> {
    args: &'a Args,
    config: &'a TogNetConfig,
    device: &'a tog::core::burn::prelude::Device,
    weights: LossWeights,
    csv: std::fs::File,
    step: usize,
    samples: usize,
    total_steps: usize,
    budget_s: Option<f64>,
    elapsed0: f64,
    start: Instant,
    /// This epoch's loss sums (total, then the terms), steps and start.
    sums: [f64; 6],
    count: usize,
    epoch_start: Instant,
}

impl Trainer<'_> {
    /// Seconds trained, over every sitting.
    fn elapsed(&self) -> f64 {
        self.elapsed0 + self.start.elapsed().as_secs_f64()
    }

    /// The learning rate and `model`'s gradients for one step on the patches `idx` of
    /// `patches`; `None` once the budget is spent (nothing is done then).
    fn step(
        &mut self,
        model: &TogNetModel,
        epoch: usize,
        patches: &TrainingPatches,
        targets: &BatchTargets,
        idx: &[usize],
        bar: &indicatif::ProgressBar,
    ) -> Result<Option<(f64, GradientsParams)>> {
        let args = self.args;
        let progress = match self.budget_s {
            Some(t) => self.elapsed() / t,
            None => self.step as f64 / self.total_steps.max(1) as f64,
        };
        if progress >= 1.0 {
            return Ok(None);
        }
        let lr = 1e-6 + 0.5 * (args.lr - 1e-6) * (1.0 + (std::f64::consts::PI * progress).cos());
        let batch = match targets {
            BatchTargets::Augmented(set) => {
                // the same draws whether or not the run was resumed
                let mut srng = ChaCha8Rng::seed_from_u64(
                    args.seed ^ (self.step as u64).wrapping_mul(0xa24b_aed4_963e_e407),
                );
                let syms: Vec<PatchSymmetry> = idx
                    .iter()
                    .map(|_| set[srng.random_range(0..set.len())])
                    .collect();
                make_augmented_batch(
                    patches,
                    idx,
                    &syms,
                    &self.config.anchors,
                    self.config.max_offset,
                    args.label_ties,
                    self.device,
                )?
            }
            BatchTargets::Fixed(targets) => make_batch(patches, targets, idx, self.device)?,
        };
        let out = model.forward(batch.patches.clone());
        let l = losses(&out, &batch, &self.weights);
        let total: f32 = l.total.clone().into_scalar();
        if !total.is_finite() {
            bail!("the loss became {total} at step {}; lower --lr", self.step);
        }
        let terms: Vec<f32> = l.terms.iter().map(|t| t.clone().into_scalar()).collect();
        let grads = GradientsParams::from_grads(l.total.backward(), model);
        self.step += 1;
        self.samples += args.batch;
        self.count += 1;
        self.sums[0] += f64::from(total);
        for (s, t) in self.sums[1..].iter_mut().zip(&terms) {
            *s += f64::from(*t);
        }
        let rate = self.rate();
        if self.step.is_multiple_of(10) {
            writeln!(
                self.csv,
                "{},{epoch},{lr:.3e},{rate:.1},{total:.5},{},",
                self.step,
                terms
                    .iter()
                    .map(|t| format!("{t:.5}"))
                    .collect::<Vec<_>>()
                    .join(",")
            )?;
        }
        bar.set_message(format!(
            "epoch {epoch} loss {:.3} lr {lr:.1e} {rate:.1} samples/s",
            self.sums[0] / self.count as f64
        ));
        bar.inc(1);
        Ok(Some((lr, grads)))
    }

    /// Samples a second this epoch.
    fn rate(&self) -> f64 {
        (self.count * self.args.batch) as f64 / self.epoch_start.elapsed().as_secs_f64().max(1e-9)
    }
}

fn main() -> Result<()> {
    common::init_tracing();
    let args = Args::parse();
    if let Some(paths) = &args.replot {
        return common::plot_loss_csv(&paths[0], &paths[1]);
    }
    let Some(out) = args.out.clone().filter(|_| !args.data.is_empty()) else {
        bail!("--data and --out are needed to train");
    };
    args.check()?;
    let ckpt = out.with_extension("ckpt");
    let csv_path = out.with_extension("loss.csv");
    let png_path = out.with_extension("loss.png");
    let held_out: BTreeSet<u32> = args.val_scenes.iter().copied().collect();

    let state: Option<State> = if args.resume {
        let text = std::fs::read_to_string(ckpt.join("state.json"))
            .with_context(|| format!("--resume: no checkpoint in {}", ckpt.display()))?;
        Some(serde_json::from_str(&text)?)
    } else {
        None
    };
    if let Some(s) = &state
        && s.label_ties != args.label_ties
    {
        bail!(
            "--resume: the checkpoint was trained with --label-ties {}, not {}",
            s.label_ties,
            args.label_ties
        );
    }
    if let Some(s) = &state
        && s.augment != args.augment
    {
        bail!(
            "--resume: the checkpoint was trained with --augment {}, not {}",
            format!("{:?}", s.augment).to_lowercase(),
            format!("{:?}", args.augment).to_lowercase()
        );
    }
    // only the channels the network reads are held in memory
    let channels = match &state {
        Some(s) => PatchChannels {
            rgb: s.config.use_rgb,
            xy: s.config.use_xy,
        },
        None => PatchChannels {
            rgb: !args.no_rgb,
            xy: !args.no_xy,
        },
    };
    let paths = shard_paths(&args.data, &held_out)?;
    let t = Instant::now();
    // the patches, the (γ, β) of every label (for the anchors) and the labelled patches
    let (mut patches, gamma_beta, labelled) =
        if args.shards_in_memory == 0 || args.shards_in_memory >= paths.len() {
            let all = load_shards(&paths, channels)?;
            let gb: Vec<(f64, f64)> = match &state {
                Some(_) => Vec::new(),
                None => orientations(&all.labels).collect(),
            };
            let labelled = all.labels.iter().filter(|l| !l.is_empty()).count();
            // the targets need the anchors, refined below from `gb`
            let none_yet = BatchTargets::Fixed(Vec::new());
            (Patches::Memory(all, none_yet), gb, labelled)
        } else {
            let bar = common::progress(paths.len() as u64, "shards scanned")?;
            let (mut gb, mut labelled) = (Vec::new(), 0);
            let stream = ShardStream::open(
                paths.clone(),
                channels,
                args.shards_in_memory,
                |_, labels| {
                    if state.is_none() {
                        gb.extend(orientations(labels));
                    }
                    labelled += labels.iter().filter(|l| !l.is_empty()).count();
                    bar.inc(1);
                },
            )?;
            bar.finish_and_clear();
            (Patches::Stream(stream), gb, labelled)
        };
    let (n, params) = match &patches {
        Patches::Memory(all, _) => (all.len(), all.params),
        Patches::Stream(stream) => (stream.len(), *stream.params()),
    };
    tracing::info!(
        patches = n,
        ?channels,
        s = t.elapsed().as_secs_f64(),
        shards_in_memory = args.shards_in_memory,
        "shards {}",
        if matches!(patches, Patches::Stream(_)) {
            "scanned"
        } else {
            "loaded"
        }
    );
    if n < args.batch {
        bail!("only {n} training patches for a batch of {}", args.batch);
    }
    let config = match &state {
        Some(s) => s.config.clone(),
        None => {
            let t = Instant::now();
            let mut anchors = OrientationAnchors::default();
            anchors.refine(&gamma_beta, 10);
            tracing::info!(?anchors, s = t.elapsed().as_secs_f64(), "anchors refined");
            TogNetConfig {
                width: args.width,
                stem: match args.stem.as_str() {
                    "fast" => StemKind::Fast,
                    "rngnet" => StemKind::Rngnet,
                    other => bail!("--stem must be fast or rngnet, got `{other}`"),
                },
                use_rgb: !args.no_rgb,
                use_xy: !args.no_xy,
                anchors,
                patch: params.patch,
                max_offset: params.radius,
                ..TogNetConfig::default()
            }
        }
    };
    drop(gamma_beta);
    let held = match &mut patches {
        Patches::Memory(all, targets) => {
            let t = Instant::now();
            let threads = std::thread::available_parallelism().map_or(1, usize::from);
            *targets = batch_targets(all, args.augment, &config, args.label_ties, threads);
            tracing::info!(s = t.elapsed().as_secs_f64(), "head targets encoded");
            format!(
                "{:.0} MiB of patch values",
                all.patch_bytes() as f64 / (1 << 20) as f64
            )
        }
        Patches::Stream(stream) => {
            let per_patch = channels.bytes_per_pixel() * params.patch.size * params.patch.size;
            let mut lens = stream.shard_lens().to_vec();
            lens.sort_unstable_by(|a, b| b.cmp(a));
            let most: usize = lens.iter().take(2 * args.shards_in_memory).sum();
            format!(
                "{} of {} shards at a time, at most {:.0} MiB of patch values with the group read \
                 meanwhile",
                args.shards_in_memory,
                stream.shard_lens().len(),
                (most * per_patch) as f64 / (1 << 20) as f64
            )
        }
    };
    eprintln!(
        "{n} training patches ({labelled} with labels) from {}, {held} ({} channels held); \
         {:.3} GMAC/patch",
        args.data
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(" + "),
        channels.count(),
        config.macs_per_patch() as f64 / 1e9
    );

    let device = device_from_name(&args.device)?.autodiff();
    device.seed(args.seed);
    let mut model = TogNetModel::new(&config, &device)?;
    let mut optim = AdamWConfig::new()
        .with_weight_decay(args.weight_decay)
        .with_epsilon(1e-8)
        .init();
    let (mut step, mut epoch0, mut elapsed0, mut samples) = (0, 0, 0.0, 0);
    if let Some(s) = &state {
        (model, optim) = load_checkpoint(model, optim, &ckpt)?;
        (step, epoch0, elapsed0, samples) = (s.step, s.epoch, s.elapsed_s, s.samples);
        eprintln!("resumed at epoch {epoch0}, step {step}");
    }
    eprintln!("{} parameters", model.num_params());
    let mut csv = std::fs::OpenOptions::new()
        .create(true)
        .append(args.resume)
        .write(true)
        .truncate(!args.resume)
        .open(&csv_path)
        .with_context(|| format!("cannot open {}", csv_path.display()))?;
    if !args.resume {
        writeln!(
            csv,
            "step,epoch,lr,samples_per_s,total,{},val_ap",
            LOSS_TERMS.join(",")
        )?;
    }
    let mut tr = Trainer {
        args: &args,
        config: &config,
        device: &device,
        weights: LossWeights::default(),
        csv,
        step,
        samples,
        total_steps: args.steps.unwrap_or(args.epochs * (n / args.batch)),
        budget_s: args.minutes.map(|m| m * 60.0),
        elapsed0,
        start: Instant::now(),
        sums: [0.0; 6],
        count: 0,
        epoch_start: Instant::now(),
    };
    let mut order: Vec<usize> = (0..n).collect();
    let mut done = false;
    let mut last_val = f64::NAN;
    let mut epoch_rates = Vec::new();
    for epoch in epoch0..args.epochs {
        // the same permutation sequence whether or not the run was resumed
        let mut erng =
            ChaCha8Rng::seed_from_u64(args.seed ^ (epoch as u64).wrapping_mul(0x9e37_79b9));
        tr.sums = [0.0; 6];
        tr.count = 0;
        tr.epoch_start = Instant::now();
        match &patches {
            Patches::Memory(all, targets) => {
                order.shuffle(&mut erng);
                let bar = common::progress((n / args.batch) as u64, "batches")?;
                for idx in order.chunks_exact(args.batch) {
                    let Some((lr, grads)) = tr.step(&model, epoch, all, targets, idx, &bar)? else {
                        done = true;
                        break;
                    };
                    model = optim.step(lr, model, grads);
                }
                bar.finish_and_clear();
            }
            Patches::Stream(stream) => {
                let groups = stream.groups(&mut erng);
                let steps: usize = groups
                    .iter()
                    .map(|g| stream.group_len(g) / args.batch)
                    .sum();
                if steps == 0 {
                    bail!(
                        "--shards-in-memory {}: no group of shards holds a batch of {} patches; \
                         hold more shards or use a smaller --batch",
                        args.shards_in_memory,
                        args.batch
                    );
                }
                let bar = common::progress(steps as u64, "batches")?;
                // the next group is read, and its targets encoded, while one trains
                let (augment, cfg, ties) = (args.augment, config.clone(), args.label_ties);
                let groups = stream.prefetch_with(groups, move |mut group| {
                    // one thread: the others train
                    let targets = batch_targets(&mut group, augment, &cfg, ties, 1);
                    Ok((group, targets))
                });
                let mut wait = Instant::now();
                'groups: for prepared in groups {
                    let (group, targets) = prepared?;
                    tracing::debug!(
                        patches = group.len(),
                        waited_s = wait.elapsed().as_secs_f64(),
                        "group of shards ready"
                    );
                    let mut idx: Vec<usize> = (0..group.len()).collect();
                    idx.shuffle(&mut erng);
                    for idx in idx.chunks_exact(args.batch) {
                        let Some((lr, grads)) =
                            tr.step(&model, epoch, &group, &targets, idx, &bar)?
                        else {
                            done = true;
                            break 'groups;
                        };
                        model = optim.step(lr, model, grads);
                    }
                    wait = Instant::now();
                }
                bar.finish_and_clear();
            }
        }
        let rate = tr.rate();
        epoch_rates.push(rate);
        // checkpoint, export, validate
        save_checkpoint(&model, &optim, &ckpt)?;
        let st = State {
            config: config.clone(),
            step: tr.step,
            epoch: epoch + 1,
            elapsed_s: tr.elapsed(),
            samples: tr.samples,
            seed: args.seed,
            label_ties: args.label_ties,
            augment: args.augment,
        };
        std::fs::write(ckpt.join("state.json"), serde_json::to_string_pretty(&st)?)?;
        let net = TogNet::new(&model, config.clone());
        net.save(&out)?;
        if let (Some(root), false) = (&args.val_data, args.val_scenes.is_empty()) {
            let t = Instant::now();
            last_val = validate(&net, root, &args.val_scenes, args.val_views)?;
            tracing::info!(
                epoch,
                val_ap = last_val,
                s = t.elapsed().as_secs_f64(),
                "validation"
            );
            writeln!(tr.csv, "{},{epoch},,,,,,,,,{last_val:.3}", tr.step)?;
        }
        tr.csv.flush()?;
        common::plot_loss_csv(&csv_path, &png_path)?;
        eprintln!(
            "epoch {epoch}: loss {:.4} ({}), {rate:.1} samples/s, val AP {}",
            tr.sums[0] / tr.count.max(1) as f64,
            LOSS_TERMS
                .iter()
                .zip(&tr.sums[1..])
                .map(|(n, s)| format!("{n} {:.4}", s / tr.count.max(1) as f64))
                .collect::<Vec<_>>()
                .join(", "),
            if last_val.is_nan() {
                "- (no --val-data and --val-scenes)".to_string()
            } else {
                format!("{last_val:.2}")
            }
        );
        if done {
            break;
        }
    }
    let wall = tr.elapsed();
    let summary = serde_json::json!({
        "patches": n,
        "steps": tr.step,
        "samples": tr.samples,
        "wall_s": wall,
        "samples_per_s": epoch_rates,
        "val_ap": last_val,
        "label_ties": args.label_ties,
        "shards_in_memory": args.shards_in_memory,
        "out": out,
    });
    eprintln!(
        "trained {} steps ({} samples) in {wall:.0} s; weights in {}",
        tr.step,
        tr.samples,
        out.display()
    );
    if args.json {
        println!("{summary}");
    }
    Ok(())
}
