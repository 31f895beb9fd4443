//! Training pieces a training loop needs (the `train_tognet` example is one such loop):
//! anchors refined from the training labels, batches of patches with their
//! [`HeadTargets`], and the paper's loss
//! `L = L_angle_cls + L_angle_reg + L_orientation + L_offset + L_width`:
//!
//! - `L_angle_cls`: cross-entropy of the θ-bin logits against the labels' quality-weighted
//!   bin distribution (regions with labels);
//! - `L_angle_reg`: smooth-L1 of the residual of every bin holding labels;
//! - `L_orientation`: focal loss (quality-focal form, γ = 2, soft targets) over all
//!   (bin, anchor) cells, normalised by the number of labelled cells;
//! - `L_offset`, `L_width`: smooth-L1 of `Δt / 2 cm` and `ln(w / 6 cm)` on labelled cells.

use std::path::Path;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::prelude::{Device, Tensor, TensorData};
use burn::tensor::activation::{log_sigmoid, log_softmax, sigmoid};

use super::augment::PatchSymmetry;
use super::dataset::{HeadTargets, LabelTies, NUM_ANCHORS, PatchSource, RegionLabel};
use super::net::{TogNetModel, TogNetOutput};
use super::representation::{OrientationAnchors, THETA_BINS};
use crate::error::{Error, Result};
use crate::patch::PATCH_CHANNELS;

/// Weights of the loss terms (all 1 in the paper).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LossWeights {
    /// θ-bin cross-entropy.
    pub angle_cls: f32,
    /// θ residual.
    pub angle_reg: f32,
    /// Anchor focal loss.
    pub orientation: f32,
    /// Position offset.
    pub offset: f32,
    /// Width.
    pub width: f32,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            angle_cls: 1.0,
            angle_reg: 1.0,
            orientation: 1.0,
            offset: 1.0,
            width: 1.0,
        }
    }
}

/// The anchors refined to the (γ, β) of `labels` by `steps` Lloyd iterations from the
/// default `k·π/7` grid (HGGD's anchor learning, run once on the whole training set).
pub fn refine_anchors<'a>(
    labels: impl IntoIterator<Item = &'a RegionLabel>,
    steps: usize,
) -> OrientationAnchors {
    let samples: Vec<(f64, f64)> = labels
        .into_iter()
        .map(|l| (l.grasp.gamma, l.grasp.beta))
        .collect();
    let mut anchors = OrientationAnchors::default();
    anchors.refine(&samples, steps);
    anchors
}

/// Saves a training state into `dir` (created if missing): the model's record as
/// `model.bpk` and the optimiser's (AdamW's moments, keyed by parameter id) as `optim`,
/// burn's own formats; the counterpart of [`load_checkpoint`].
///
/// Batch norm's running statistics are synced first (`valid()`): training updates them
/// per thread, and a record taken without the sync holds their values of the last sync,
/// so a resumed run would restart them from a stale state.
pub fn save_checkpoint(model: &TogNetModel, optim: &ModuleOptimizer, dir: &Path) -> Result<()> {
    let _ = model.valid();
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let bad = |what: &str, e: &dyn std::fmt::Debug| Error::Checkpoint {
        origin: dir.display().to_string(),
        reason: format!("cannot save the {what}: {e:?}"),
    };
    model
        .clone()
        .save_file(dir.join("model"))
        .map_err(|e| bad("model", &e))?;
    optim
        .save(dir.join("optim"))
        .map_err(|e| bad("optimiser", &e))
}

/// Loads a training state that [`save_checkpoint`] wrote into `model` (a freshly built
/// one of the same config: the parameter ids are restored from the record, so the
/// optimiser's state applies to them) and `optim` (a freshly built one of the same kind).
pub fn load_checkpoint(
    model: TogNetModel,
    optim: ModuleOptimizer,
    dir: &Path,
) -> Result<(TogNetModel, ModuleOptimizer)> {
    let bad = |what: &str, e: &dyn std::fmt::Debug| Error::Checkpoint {
        origin: dir.display().to_string(),
        reason: format!("cannot load the {what}: {e:?}"),
    };
    let model = model
        .try_load_file(dir.join("model"))
        .map_err(|e| bad("model", &e))?;
    let optim = optim
        .load(dir.join("optim"))
        .map_err(|e| bad("optimiser", &e))?;
    Ok((model, optim))
}

/// A training batch on a device.
#[derive(Debug, Clone)]
pub struct Batch {
    /// `[B, 6, S, S]` patches.
    pub patches: Tensor<4>,
    /// `[B, 6]`.
    pub theta_dist: Tensor<2>,
    /// `[B, 6]`.
    pub theta_residual: Tensor<2>,
    /// `[B, 6]`.
    pub theta_mask: Tensor<2>,
    /// `[B, 6, 49]`.
    pub anchor_soft: Tensor<3>,
    /// `[B, 6, 49, 4]`.
    pub anchor_reg: Tensor<4>,
    /// `[B, 6, 49]`.
    pub anchor_mask: Tensor<3>,
    /// Regions with at least one label.
    pub labelled: usize,
}

/// Assembles patches `idx` of `patches` (a
/// [`RegionShard`](super::dataset::RegionShard) or the leaner
/// [`TrainingPatches`](super::dataset::TrainingPatches)) and their `targets` into a batch
/// on `device`.
///
/// # Errors
/// [`Error::InvalidArgument`] when `targets` is not one per patch, or an index in `idx`
/// is past the patches.
pub fn make_batch<P: PatchSource + ?Sized>(
    patches: &P,
    targets: &[HeadTargets],
    idx: &[usize],
    device: &Device,
) -> Result<Batch> {
    if targets.len() != patches.num_patches() {
        return Err(Error::invalid_argument(
            "targets",
            format!(
                "one per patch is needed: {} patches, {} targets",
                patches.num_patches(),
                targets.len()
            ),
        ));
    }
    check_indices(patches, idx)?;
    let s = patches.patch_size();
    let mut x = Vec::with_capacity(idx.len() * PATCH_CHANNELS * s * s);
    for &i in idx {
        patches.extend_patch(i, &mut x);
    }
    Ok(assemble(s, x, idx.iter().map(|&i| &targets[i]), device))
}

/// Every index of `idx` below the number of patches.
fn check_indices<P: PatchSource + ?Sized>(patches: &P, idx: &[usize]) -> Result<()> {
    match idx.iter().find(|&&i| i >= patches.num_patches()) {
        Some(i) => Err(Error::invalid_argument(
            "idx",
            format!("patch {i} is past the {} patches", patches.num_patches()),
        )),
        None => Ok(()),
    }
}

/// Like [`make_batch`], with patch `idx[k]` and its labels transformed by
/// `symmetries[k]` ([`PatchSymmetry`]) and the targets encoded for `anchors` and
/// `max_offset` (as [`HeadTargets::encode_with`]).
///
/// # Errors
/// [`Error::InvalidArgument`] when `idx` and `symmetries` differ in length, or an index
/// in `idx` is past the patches.
pub fn make_augmented_batch<P: PatchSource + ?Sized>(
    patches: &P,
    idx: &[usize],
    symmetries: &[PatchSymmetry],
    anchors: &OrientationAnchors,
    max_offset: f64,
    ties: LabelTies,
    device: &Device,
) -> Result<Batch> {
    if idx.len() != symmetries.len() {
        return Err(Error::invalid_argument(
            "symmetries",
            format!(
                "one symmetry per patch is needed: {} patches, {} symmetries",
                idx.len(),
                symmetries.len()
            ),
        ));
    }
    check_indices(patches, idx)?;
    let s = patches.patch_size();
    let mut x = Vec::with_capacity(idx.len() * PATCH_CHANNELS * s * s);
    let (mut plain, mut turned) = (Vec::new(), Vec::new());
    let targets: Vec<HeadTargets> = idx
        .iter()
        .zip(symmetries)
        .map(|(&i, sym)| {
            plain.clear();
            patches.extend_patch(i, &mut plain);
            sym.apply_patch(&plain, s, &mut turned);
            x.extend_from_slice(&turned);
            let labels = sym.apply_labels(patches.labels_of(i));
            HeadTargets::encode_with(&labels, anchors, max_offset, ties)
        })
        .collect();
    Ok(assemble(s, x, targets.iter(), device))
}

/// A batch of the patch values `x` (`[B, 6, S, S]`) and their `targets`.
fn assemble<'a>(
    s: usize,
    x: Vec<f32>,
    targets: impl ExactSizeIterator<Item = &'a HeadTargets>,
    device: &Device,
) -> Batch {
    let b = targets.len();
    let (mut td, mut tr, mut tm) = (Vec::new(), Vec::new(), Vec::new());
    let (mut soft, mut reg, mut mask) = (Vec::new(), Vec::new(), Vec::new());
    let mut labelled = 0;
    for t in targets {
        td.extend_from_slice(&t.theta_dist);
        tr.extend_from_slice(&t.theta_residual);
        tm.extend_from_slice(&t.theta_mask);
        soft.extend_from_slice(&t.anchor_soft);
        reg.extend_from_slice(&t.anchor_reg);
        mask.extend_from_slice(&t.anchor_mask);
        labelled += usize::from(t.theta_mask.iter().any(|&m| m > 0.0));
    }
    let t2 = |v: Vec<f32>| Tensor::<2>::from_data(TensorData::new(v, [b, THETA_BINS]), device);
    let t3 = |v: Vec<f32>| {
        Tensor::<3>::from_data(TensorData::new(v, [b, THETA_BINS, NUM_ANCHORS]), device)
    };
    Batch {
        patches: Tensor::from_data(TensorData::new(x, [b, PATCH_CHANNELS, s, s]), device),
        theta_dist: t2(td),
        theta_residual: t2(tr),
        theta_mask: t2(tm),
        anchor_soft: t3(soft),
        anchor_reg: Tensor::from_data(
            TensorData::new(reg, [b, THETA_BINS, NUM_ANCHORS, 4]),
            device,
        ),
        anchor_mask: t3(mask),
        labelled,
    }
}

/// The loss and its terms.
#[derive(Debug, Clone)]
pub struct Losses {
    /// Weighted sum (backpropagate this).
    pub total: Tensor<1>,
    /// `[angle_cls, angle_reg, orientation, offset, width]`, unweighted.
    pub terms: [Tensor<1>; 5],
}

/// Names of [`Losses::terms`].
pub const LOSS_TERMS: [&str; 5] = ["angle_cls", "angle_reg", "orientation", "offset", "width"];

fn smooth_l1<const D: usize>(d: Tensor<D>) -> Tensor<D> {
    // beta = 1: 0.5 d² for |d| < 1, |d| − 0.5 otherwise
    let a = d.abs();
    let quad = a.clone().clamp_max(1.0);
    quad.clone() * quad.clone() * 0.5 + (a - quad)
}

/// The paper's loss for `out` against `batch`.
pub fn losses(out: &TogNetOutput, batch: &Batch, w: &LossWeights) -> Losses {
    let labelled = batch.theta_mask.clone().max_dim(1).sum().clamp_min(1.0);
    let angle_cls =
        -(log_softmax(out.theta_logits.clone(), 1) * batch.theta_dist.clone()).sum() / labelled;
    let bins = batch.theta_mask.clone().sum().clamp_min(1.0);
    let angle_reg = (smooth_l1(out.theta_residual.clone() - batch.theta_residual.clone())
        * batch.theta_mask.clone())
    .sum()
        / bins;
    let x = out.anchor_logits.clone();
    let t = batch.anchor_soft.clone();
    let p = sigmoid(x.clone());
    let bce =
        -(t.clone() * log_sigmoid(x.clone()) + (t.clone().neg() + 1.0) * log_sigmoid(x.neg()));
    let modulate = (t - p).abs().powi_scalar(2);
    let cells = batch.anchor_mask.clone().sum().clamp_min(1.0);
    let orientation = (modulate * bce).sum() / cells.clone();
    let mask4: Tensor<4> = batch.anchor_mask.clone().unsqueeze_dim::<4>(3);
    let d = (out.anchor_reg.clone() - batch.anchor_reg.clone()) * mask4;
    let sl = smooth_l1(d);
    let offset = sl.clone().narrow(3, 0, 3).sum() / (cells.clone() * 3.0);
    let width = sl.narrow(3, 3, 1).sum() / cells;
    let total = angle_cls.clone() * w.angle_cls
        + angle_reg.clone() * w.angle_reg
        + orientation.clone() * w.orientation
        + offset.clone() * w.offset
        + width.clone() * w.width;
    Losses {
        total,
        terms: [angle_cls, angle_reg, orientation, offset, width],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::patch::PatchParams;
    use crate::tognet::dataset::{RegionParams, RegionShard};
    use crate::tognet::net::{StemKind, TogNetConfig};
    use crate::tognet::representation::LocalGrasp;
    use burn::optim::{AdamWConfig, GradientsParams};
    use nalgebra::{Point3, Vector3};

    fn tiny_config() -> TogNetConfig {
        TogNetConfig {
            width: 8,
            modality_width: 4,
            stem: StemKind::Fast,
            hidden: 32,
            theta_embed: 8,
            patch: PatchParams {
                size: 32,
                ..PatchParams::default()
            },
            ..TogNetConfig::default()
        }
    }

    /// Eight regions of two kinds: bright ones whose labels sit in θ bin 1 and dark ones
    /// in bin 4; and their head targets.
    fn toy_shard(config: &TogNetConfig) -> (RegionShard, Vec<HeadTargets>) {
        let mut shard = RegionShard::new(RegionParams {
            patch: config.patch,
            ..RegionParams::default()
        });
        let plane = 32 * 32;
        let anchors = OrientationAnchors::default();
        for i in 0..8 {
            let bright = i % 2 == 0;
            let v = if bright { 0.9 } else { 0.1 };
            shard.data.extend(std::iter::repeat_n(v, 3 * plane));
            shard.data.extend(std::iter::repeat_n(0.0, 3 * plane));
            shard.valid.extend(std::iter::repeat_n(true, plane));
            shard.centers.push(Point3::new(0.0, 0.0, 0.5));
            shard.source.push((0, i));
            let theta = if bright { -0.8 } else { 0.8 };
            shard.labels.push(vec![RegionLabel {
                grasp: LocalGrasp {
                    offset: Vector3::new(0.005, 0.0, 0.0),
                    theta,
                    beta: 0.0,
                    gamma: 0.0,
                    width: 0.05,
                },
                score: 1.0,
            }]);
        }
        let targets: Vec<HeadTargets> = shard
            .labels
            .iter()
            .map(|l| HeadTargets::encode(l, &anchors, crate::tognet::representation::MAX_OFFSET))
            .collect();
        (shard, targets)
    }

    #[test]
    fn batches_of_patches_that_are_not_there_are_typed_errors() {
        let config = tiny_config();
        let (shard, targets) = toy_shard(&config);
        let device = Device::flex();
        let n = shard.len();
        let msg = |r: Result<Batch>| r.map(|_| ()).expect_err("refused").to_string();
        let e = msg(make_batch(&shard, &targets, &[0, n], &device));
        assert!(
            e.contains(&format!("patch {n} is past the {n} patches")),
            "{e}"
        );
        let e = msg(make_batch(&shard, &targets[1..], &[0], &device));
        assert!(e.contains("one per patch"), "{e}");
        let max = crate::tognet::representation::MAX_OFFSET;
        let e = msg(make_augmented_batch(
            &shard,
            &[n + 3],
            &[PatchSymmetry::IDENTITY],
            &config.anchors,
            max,
            LabelTies::First,
            &device,
        ));
        assert!(e.contains("past the"), "{e}");
    }

    #[test]
    fn an_augmented_batch_is_the_batch_of_the_transformed_samples() {
        let config = tiny_config();
        let (shard, targets) = toy_shard(&config);
        let anchors = OrientationAnchors::default();
        let max = crate::tognet::representation::MAX_OFFSET;
        let idx: Vec<usize> = (0..8).collect();
        let device = Device::flex();
        let data = |b: &Batch| {
            (
                b.patches.clone().try_into_vec_as::<f32>().expect("f32"),
                b.theta_dist.clone().try_into_vec_as::<f32>().expect("f32"),
                b.anchor_reg.clone().try_into_vec_as::<f32>().expect("f32"),
            )
        };
        let augmented = |syms: &[PatchSymmetry]| {
            make_augmented_batch(&shard, &idx, syms, &anchors, max, LabelTies::First, &device)
        };
        let plain = make_batch(&shard, &targets, &idx, &device).expect("batch");
        let same = augmented(&[PatchSymmetry::IDENTITY; 8]).expect("one symmetry a patch");
        assert_eq!(data(&plain), data(&same));
        assert_eq!(plain.labelled, same.labelled);
        // a quarter turn moves the labels' θ bins (θ = ∓0.8 → ±0.77 rad) and offsets
        let turned = augmented(&[PatchSymmetry::new(1, false); 8]).expect("one symmetry a patch");
        let (_, dist, _) = data(&turned);
        let (_, plain_dist, _) = data(&plain);
        assert_ne!(dist, plain_dist);
        for (k, l) in shard.labels.iter().enumerate() {
            let t = PatchSymmetry::new(1, false).apply_labels(l);
            let (bin, _) = crate::tognet::representation::theta_to_bin(t[0].grasp.theta);
            assert_eq!(dist[k * THETA_BINS + bin], 1.0);
        }
        let err = augmented(&[PatchSymmetry::IDENTITY; 3]).expect_err("3 symmetries for 8 patches");
        assert!(err.to_string().contains("8 patches, 3 symmetries"), "{err}");
    }

    /// What `train_tognet` relies on when it holds only the channels the network reads:
    /// a network without RGB sees the same batches, plain and augmented, from a
    /// [`TrainingPatches`](crate::tognet::dataset::TrainingPatches) without RGB as from
    /// the `RegionShard` read from the same file, and gives the same loss to the bit.
    #[test]
    fn lean_patches_give_a_network_the_batches_of_the_shard() {
        use crate::tognet::dataset::{PatchChannels, TrainingPatches};
        let config = TogNetConfig {
            use_rgb: false,
            ..tiny_config()
        };
        let (mut shard, _) = toy_shard(&config);
        let plane = 32 * 32;
        // RGB bytes and XYZ values that differ per pixel, so a misplaced plane shows
        for (k, v) in shard.data.iter_mut().enumerate() {
            let (c, px) = ((k / plane) % PATCH_CHANNELS, k % plane);
            *v = if c < 3 {
                ((k * 7) % 256) as f32 / 255.0
            } else {
                ((px * (c + 3)) % 97) as f32 * 0.013 - 0.6
            };
        }
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join("region_0000.npz");
        shard.write(&path).expect("write");
        let shard = RegionShard::read(&path).expect("read");
        let lean = TrainingPatches::read(
            &path,
            PatchChannels {
                rgb: false,
                xy: true,
            },
        )
        .expect("read lean");
        let full = TrainingPatches::read(&path, PatchChannels::ALL).expect("read full");
        let anchors = OrientationAnchors::default();
        let max = crate::tognet::representation::MAX_OFFSET;
        let targets: Vec<HeadTargets> = shard
            .labels
            .iter()
            .map(|l| HeadTargets::encode(l, &anchors, max))
            .collect();
        let device = Device::flex();
        device.seed(3);
        let model = TogNetModel::new(&config, &device).expect("model").valid();
        let idx = [5, 0, 3, 3, 7, 2];
        let w = LossWeights::default();
        let values = |b: &Batch| b.patches.clone().try_into_vec_as::<f32>().expect("f32");
        let loss = |b: Batch| -> f32 {
            losses(&model.forward(b.patches.clone()), &b, &w)
                .total
                .into_scalar()
        };
        let syms: Vec<PatchSymmetry> = (0..idx.len())
            .map(|k| PatchSymmetry::new(k as u8 % 4, k % 2 == 1))
            .collect();
        let augmented = |p: &dyn PatchSource| {
            make_augmented_batch(p, &idx, &syms, &anchors, max, LabelTies::First, &device)
                .expect("batch")
        };
        for (name, of_shard, of_lean, of_full) in [
            (
                "plain",
                make_batch(&shard, &targets, &idx, &device).expect("batch"),
                make_batch(&lean, &targets, &idx, &device).expect("batch"),
                make_batch(&full, &targets, &idx, &device).expect("batch"),
            ),
            (
                "augmented",
                augmented(&shard),
                augmented(&lean),
                augmented(&full),
            ),
        ] {
            let (a, b) = (values(&of_shard), values(&of_lean));
            assert_eq!(values(&of_full), a, "{name}: every channel held");
            for (k, (x, y)) in a.iter().zip(&b).enumerate() {
                let c = (k / plane) % PATCH_CHANNELS;
                if c < 3 {
                    assert_eq!(*y, 0.0, "{name}: RGB not held reads 0");
                } else {
                    assert_eq!(x.to_bits(), y.to_bits(), "{name}: value {k}");
                }
            }
            assert!(
                a[..3 * plane].iter().any(|&v| v != 0.0),
                "{name}: RGB in the shard"
            );
            let (l_shard, l_lean) = (loss(of_shard), loss(of_lean));
            assert_eq!(
                l_shard.to_bits(),
                l_lean.to_bits(),
                "{name}: {l_shard} vs {l_lean}"
            );
        }
    }

    /// A few optimiser steps must lower the loss and separate the two kinds of region.
    #[test]
    fn a_few_steps_fit_a_toy_problem() {
        let config = tiny_config();
        let device = Device::flex().autodiff();
        device.seed(7);
        let mut model = TogNetModel::new(&config, &device).expect("model");
        let (shard, targets) = toy_shard(&config);
        let idx: Vec<usize> = (0..8).collect();
        let mut optim = AdamWConfig::new().init();
        let w = LossWeights::default();
        let mut first = None;
        let mut last = 0.0;
        // 150 steps, not 60: burn's seed is global, so tests running beside this one may
        // move its initialisation (a CI run failed here once), and at 60 steps 1 of 12 seeds (9) had not yet
        // separated the two regions (150: 12 of 12)
        for _ in 0..150 {
            let batch = make_batch(&shard, &targets, &idx, &device).expect("batch");
            let l = losses(&model.forward(batch.patches.clone()), &batch, &w);
            let v: f32 = l.total.clone().into_scalar();
            first.get_or_insert(v);
            last = v;
            let grads = GradientsParams::from_grads(l.total.backward(), &model);
            model = optim.step(3e-3, model, grads);
        }
        let first = first.expect("ran");
        assert!(last < 0.5 * first, "loss {first} -> {last}");
        let eval = model.valid();
        let batch = make_batch(&shard, &targets, &idx, &Device::flex()).expect("batch");
        let probs: Vec<f32> =
            burn::tensor::activation::softmax(eval.forward(batch.patches).theta_logits, 1)
                .try_into_vec_as::<f32>()
                .expect("read");
        let (b1, b4) = (1, 4);
        assert!(probs[b1] > probs[b4], "bright region: {:?}", &probs[..6]);
        assert!(
            probs[6 + b4] > probs[6 + b1],
            "dark region: {:?}",
            &probs[6..12]
        );
    }

    /// What `train_tognet --resume` relies on: a [`save_checkpoint`] after some steps,
    /// loaded with [`load_checkpoint`] into a fresh model and optimiser, continues exactly
    /// as the uninterrupted run; without the optimiser's state (its moments) it does not.
    /// (Without the running statistics' sync the resumed outputs differed by 0.028.)
    #[test]
    fn training_resumed_from_a_checkpoint_continues_as_if_uninterrupted() {
        let config = tiny_config();
        let (shard, targets) = toy_shard(&config);
        let idx: Vec<usize> = (0..8).collect();
        let w = LossWeights::default();
        let device = Device::flex().autodiff();
        let fresh = |seed: u64| {
            device.seed(seed);
            TogNetModel::new(&config, &device).expect("model")
        };
        type Optim = burn::optim::ModuleOptimizer;
        let steps = |mut model: TogNetModel, optim: &mut Optim, n: usize| {
            for _ in 0..n {
                let batch = make_batch(&shard, &targets, &idx, &device).expect("batch");
                let l = losses(&model.forward(batch.patches.clone()), &batch, &w);
                let grads = GradientsParams::from_grads(l.total.backward(), &model);
                model = optim.step(3e-3, model, grads);
            }
            model
        };
        let outputs = |model: &TogNetModel| -> Vec<f32> {
            let batch = make_batch(&shard, &targets, &idx, &Device::flex()).expect("batch");
            let out = model.valid().forward(batch.patches);
            let mut v: Vec<f32> = out.theta_logits.try_into_vec_as().expect("read");
            v.extend(out.anchor_logits.try_into_vec_as::<f32>().expect("read"));
            v
        };
        let new_optim = || AdamWConfig::new().with_weight_decay(1e-4).init();
        // both runs start from one saved initialisation: the device's seed is shared by
        // the tests running beside this one, so two seeded inits may differ
        let init_dir = tempfile::tempdir().expect("temp dir");
        save_checkpoint(&fresh(7), &new_optim(), init_dir.path()).expect("save the init");
        let start = || {
            load_checkpoint(fresh(0), new_optim(), init_dir.path())
                .expect("load the init")
                .0
        };

        let mut optim: Optim = new_optim();
        let straight = outputs(&steps(start(), &mut optim, 6));

        let dir = tempfile::tempdir().expect("temp dir");
        let mut optim: Optim = new_optim();
        let half = steps(start(), &mut optim, 3);
        save_checkpoint(&half, &optim, dir.path()).expect("save");
        // (clones share batch norm's running statistics: train a fresh load each time)
        let load = |optim: ModuleOptimizer| {
            load_checkpoint(fresh(99), optim, dir.path()).expect("load the checkpoint")
        };
        let (model, mut resumed_optim) = load(new_optim());
        let resumed = outputs(&steps(model, &mut resumed_optim, 3));
        let max_diff = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max)
        };
        assert_eq!(straight.len(), resumed.len());
        assert!(
            max_diff(&straight, &resumed) < 1e-5,
            "resumed run differs by {}",
            max_diff(&straight, &resumed)
        );
        // the optimiser's state matters: a fresh AdamW after the loaded model diverges
        let (model, _) = load(new_optim());
        let mut fresh_optim: Optim = new_optim();
        let restarted = outputs(&steps(model, &mut fresh_optim, 3));
        assert!(
            max_diff(&straight, &restarted) > 1e-4,
            "a fresh optimiser gave the same outputs, so the test cannot tell resumption apart"
        );
    }
}
