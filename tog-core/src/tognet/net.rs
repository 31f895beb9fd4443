//! The TOGNet network in burn (the paper's Fig. "Detailed structure of TOGNet").
//!
//! - **Multimodal de-differentiation stem**: one 1 × 1 convolution + BatchNorm per
//!   modality (RGB, Z, XY), concatenated, ReLU; then one fusing convolution + BN + ReLU
//!   to the body width. [`StemKind::Rngnet`] fuses with a 5 × 5 convolution at full
//!   resolution and the body runs at 32/16/8/4 px (RNGNet's layout, ~0.5 GFLOP a patch
//!   at width 32); [`StemKind::Fast`] fuses with a 4 × 4 convolution of stride 4
//!   (patchify) and the body runs at 16/8/4/2 px (~0.04 GFLOP at width 16), because
//!   burn's CPU convolutions are least efficient on few channels at high resolution.
//! - **ResNet-18 body**: BasicBlock × [2, 2, 2, 2] at widths `w, 2w, 4w, 8w`, global
//!   average pool.
//! - **Grasp predictor**, coarse to fine: an MLP gives the region feature `h` and the
//!   **Angle head** (6 θ-bin logits + 6 residuals); `h` is concatenated with an embedding
//!   of a θ bin and fed to the **Orientation head** (49 (γ, β) anchor logits,
//!   multi-label) and the **Position head** (per anchor `Δt / 2 cm` and `ln(w / 6 cm)`).
//!   The fine heads run for all six bins at once, so the output holds a grasp for every
//!   (θ bin, anchor) cell.
//!
//! Parameter names are what the same modules would be called in PyTorch
//! (`stem.rgb.conv.weight`, `layer2.0.downsample.1.running_var`, `orientation.fc2.bias`);
//! see [`super::weights`] for the checkpoint format.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::{Device, Tensor, TensorData};
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use super::cpu::{CpuTogNet, Dense, FineHead, FoldedBlock, FoldedConv, ScratchPool};
use super::dataset::NUM_ANCHORS;
use super::representation::{MAX_OFFSET, OrientationAnchors, THETA_BINS};
use crate::error::{Error, Result};
use crate::patch::{PATCH_CHANNELS, PatchParams};

/// How the stem brings the patch to the body.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StemKind {
    /// 5 × 5 fusing convolution at full resolution, body stages at strides 2, 2, 2, 2
    /// (RNGNet's layout).
    Rngnet,
    /// 4 × 4 fusing convolution of stride 4, body stages at strides 1, 2, 2, 2 (the CPU
    /// default).
    Fast,
}

/// The largest `width` and `modality_width` [`TogNetConfig::validate`] accepts.
pub const MAX_WIDTH: usize = 256;
/// The largest `hidden` and `theta_embed` [`TogNetConfig::validate`] accepts.
pub const MAX_HIDDEN: usize = 8192;
/// The largest patch side [`TogNetConfig::validate`] accepts, pixels.
pub const MAX_PATCH: usize = 512;

/// The architecture and everything stored with the weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TogNetConfig {
    /// Body width `w` (stages `w, 2w, 4w, 8w`).
    pub width: usize,
    /// Output channels of each modality's 1 × 1 convolution.
    pub modality_width: usize,
    /// The stem layout.
    pub stem: StemKind,
    /// Use the RGB modality (the paper's "w/o RGB" ablation turns it off).
    pub use_rgb: bool,
    /// Use the XY modality (the paper's "w/o XY" ablation turns it off).
    pub use_xy: bool,
    /// Width of the region feature and of the heads' hidden layers.
    pub hidden: usize,
    /// Width of the θ-bin embedding fed to the fine heads.
    pub theta_embed: usize,
    /// The (γ, β) anchors the Orientation head's logits refer to.
    pub anchors: OrientationAnchors,
    /// The patch geometry the network was trained on.
    pub patch: PatchParams,
    /// Largest grasp offset from the region centre per axis, metres: the region-focal
    /// radius r of the training data (2 cm in the paper; its Table 2 ablation is 4 cm).
    /// The offsets are regressed as `Δt / max_offset`.
    #[serde(default = "default_max_offset")]
    pub max_offset: f64,
}

fn default_max_offset() -> f64 {
    MAX_OFFSET
}

impl Default for TogNetConfig {
    fn default() -> Self {
        Self {
            width: 16,
            modality_width: 8,
            stem: StemKind::Fast,
            use_rgb: true,
            use_xy: true,
            hidden: 256,
            theta_embed: 32,
            anchors: OrientationAnchors::default(),
            patch: PatchParams::default(),
            max_offset: MAX_OFFSET,
        }
    }
}

impl StemKind {
    /// Fusing kernel, its stride and padding, and the four stages' strides.
    pub fn geometry(self) -> (usize, usize, usize, [usize; 4]) {
        match self {
            StemKind::Rngnet => (5, 1, 2, [2, 2, 2, 2]),
            StemKind::Fast => (4, 4, 0, [1, 2, 2, 2]),
        }
    }
}

impl TogNetConfig {
    /// Checks the sizes.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0
            || self.modality_width == 0
            || self.hidden == 0
            || self.theta_embed == 0
            || self.patch.size < 16
        {
            return Err(Error::invalid_argument(
                "tognet config",
                format!(
                    "width, modality_width, hidden and theta_embed must be > 0 and the patch at least 16 px, got {self:?}"
                ),
            ));
        }
        // a checkpoint's metadata is read before any tensor: a corrupt one must not
        // build a network of terabytes
        if self.width > MAX_WIDTH
            || self.modality_width > MAX_WIDTH
            || self.hidden > MAX_HIDDEN
            || self.theta_embed > MAX_HIDDEN
            || self.patch.size > MAX_PATCH
        {
            return Err(Error::invalid_argument(
                "tognet config",
                format!(
                    "width and modality_width must be at most {MAX_WIDTH}, hidden and theta_embed \
                     at most {MAX_HIDDEN} and the patch at most {MAX_PATCH} px (the defaults: \
                     16, 8, 256, 32 and 64 px), got {self:?}"
                ),
            ));
        }
        if !(self.max_offset > 0.0 && self.max_offset.is_finite()) {
            return Err(Error::invalid_argument(
                "tognet config",
                format!(
                    "max_offset must be a positive number of metres (the region radius, 0.02 in the paper), got {}",
                    self.max_offset
                ),
            ));
        }
        Ok(())
    }

    /// Multiply-accumulates of one forward pass of one patch (convolutions and linear
    /// layers; BN, ReLU and pooling not counted).
    pub fn macs_per_patch(&self) -> u64 {
        let s = self.patch.size as u64;
        let w = self.width as u64;
        let m = self.modality_width as u64;
        let branches = 1 + u64::from(self.use_rgb) + u64::from(self.use_xy);
        let in_ch = 1 + 3 * u64::from(self.use_rgb) + 2 * u64::from(self.use_xy);
        let mut macs = s * s * in_ch * m;
        let (k, stride, _, strides) = self.stem.geometry();
        let (k, stride, strides) = (k as u64, stride as u64, strides.map(|v| v as u64));
        let mut r = s / stride;
        macs += r * r * branches * m * w * k * k;
        let mut c = w;
        for (i, st) in strides.iter().enumerate() {
            let out = w << i;
            r /= st;
            macs += r * r * 9 * (c * out + 3 * out * out);
            if *st != 1 || c != out {
                macs += r * r * c * out;
            }
            c = out;
        }
        let h = self.hidden as u64;
        let e = self.theta_embed as u64;
        let cells = THETA_BINS as u64;
        macs += c * h + h * 12 + cells * e;
        macs += cells * 2 * (h + e) * h + cells * h * NUM_ANCHORS as u64 * 5;
        macs
    }
}

/// Convolution (no bias) + BatchNorm.
#[derive(Module, Debug)]
pub struct ConvBn {
    conv: Conv2d,
    bn: BatchNorm,
}

impl ConvBn {
    fn new(i: usize, o: usize, k: usize, stride: usize, device: &Device) -> Self {
        Self::with_padding(i, o, k, stride, k / 2, device)
    }

    fn with_padding(
        i: usize,
        o: usize,
        k: usize,
        stride: usize,
        p: usize,
        device: &Device,
    ) -> Self {
        Self {
            conv: Conv2dConfig::new([i, o], [k, k])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                .with_bias(false)
                .init(device),
            bn: BatchNormConfig::new(o).init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.bn.forward(self.conv.forward(x))
    }

    /// The same as [`ConvBn::forward`] for a 1 × 1 convolution, as one matrix product per
    /// batch (burn's CPU convolution is slow on few channels at full resolution).
    fn forward_pointwise(&self, x: Tensor<4>) -> Tensor<4> {
        let [b, i, h, w] = x.dims();
        let [o, ..] = self.conv.weight.val().dims();
        let weight: Tensor<3> = self.conv.weight.val().reshape([1, o, i]).expand([b, o, i]);
        let y = weight.matmul(x.reshape([b, i, h * w]));
        self.bn.forward(y).reshape([b, o, h, w])
    }

    /// The same as [`ConvBn::forward`] for a k × k convolution of stride k without padding
    /// (patchify), as one matrix product.
    fn forward_patchify(&self, x: Tensor<4>) -> Tensor<4> {
        let [b, c, h, w] = x.dims();
        let [o, _, k, _] = self.conv.weight.val().dims();
        let (gh, gw) = (h / k, w / k);
        let x: Tensor<6> = x.reshape([b, c, gh, k, gw, k]);
        let cols: Tensor<2> = x
            .permute([0, 2, 4, 1, 3, 5])
            .reshape([b * gh * gw, c * k * k]);
        let weight: Tensor<2> = self.conv.weight.val().reshape([o, c * k * k]).transpose();
        let y: Tensor<4> = cols
            .matmul(weight)
            .reshape([b, gh * gw, o])
            .swap_dims(1, 2)
            .reshape([b, o, gh, gw]);
        self.bn.forward(y)
    }
}

/// ResNet's BasicBlock.
#[derive(Module, Debug)]
pub struct BasicBlock {
    conv1: Conv2d,
    bn1: BatchNorm,
    conv2: Conv2d,
    bn2: BatchNorm,
    downsample: Option<ConvBn>,
}

impl BasicBlock {
    fn new(i: usize, o: usize, stride: usize, device: &Device) -> Self {
        let c = ConvBn::new(i, o, 3, stride, device);
        let c2 = ConvBn::new(o, o, 3, 1, device);
        Self {
            conv1: c.conv,
            bn1: c.bn,
            conv2: c2.conv,
            bn2: c2.bn,
            downsample: (stride != 1 || i != o).then(|| ConvBn::new(i, o, 1, stride, device)),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = relu(self.bn1.forward(self.conv1.forward(x.clone())));
        let y = self.bn2.forward(self.conv2.forward(y));
        let skip = match &self.downsample {
            Some(d) => d.forward(x),
            None => x,
        };
        relu(y + skip)
    }
}

/// The de-differentiation stem.
#[derive(Module, Debug)]
pub struct Stem {
    rgb: Option<ConvBn>,
    depth: ConvBn,
    xy: Option<ConvBn>,
    fuse: ConvBn,
}

/// Two linear layers with a ReLU between.
#[derive(Module, Debug)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
}

impl Mlp {
    fn new(i: usize, h: usize, o: usize, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(i, h).init(device),
            fc2: LinearConfig::new(h, o).init(device),
        }
    }

    fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.fc2.forward(relu(self.fc1.forward(x)))
    }
}

/// Raw outputs for a batch of `B` patches.
#[derive(Debug, Clone)]
pub struct TogNetOutput {
    /// `[B, 6]` θ-bin logits.
    pub theta_logits: Tensor<2>,
    /// `[B, 6]` θ residuals, bin widths (trained towards `[−0.5, 0.5)`).
    pub theta_residual: Tensor<2>,
    /// `[B, 6, 49]` anchor logits per θ bin.
    pub anchor_logits: Tensor<3>,
    /// `[B, 6, 49, 4]` per cell `Δx, Δy, Δz` ÷ 2 cm and `ln(w / 6 cm)`.
    pub anchor_reg: Tensor<4>,
}

/// The network.
#[derive(Module, Debug)]
pub struct TogNetModel {
    #[module(skip)]
    stem_kind: StemKind,
    stem: Stem,
    layer1: Vec<BasicBlock>,
    layer2: Vec<BasicBlock>,
    layer3: Vec<BasicBlock>,
    layer4: Vec<BasicBlock>,
    coarse: Linear,
    angle: Linear,
    theta_embed: Linear,
    orientation: Mlp,
    position: Mlp,
}

impl TogNetModel {
    /// A freshly initialised network for `config` on `device` (training: an autodiff
    /// device).
    pub fn new(config: &TogNetConfig, device: &Device) -> Result<Self> {
        config.validate()?;
        let m = config.modality_width;
        let w = config.width;
        let branches = 1 + usize::from(config.use_rgb) + usize::from(config.use_xy);
        let (k, stride, pad, strides) = config.stem.geometry();
        let stem = Stem {
            rgb: config.use_rgb.then(|| ConvBn::new(3, m, 1, 1, device)),
            depth: ConvBn::new(1, m, 1, 1, device),
            xy: config.use_xy.then(|| ConvBn::new(2, m, 1, 1, device)),
            fuse: ConvBn::with_padding(branches * m, w, k, stride, pad, device),
        };
        let layer = |i: usize, o: usize, s: usize| {
            vec![
                BasicBlock::new(i, o, s, device),
                BasicBlock::new(o, o, 1, device),
            ]
        };
        let h = config.hidden;
        let e = config.theta_embed;
        Ok(Self {
            stem_kind: config.stem,
            stem,
            layer1: layer(w, w, strides[0]),
            layer2: layer(w, 2 * w, strides[1]),
            layer3: layer(2 * w, 4 * w, strides[2]),
            layer4: layer(4 * w, 8 * w, strides[3]),
            coarse: LinearConfig::new(8 * w, h).init(device),
            angle: LinearConfig::new(h, 2 * THETA_BINS).init(device),
            theta_embed: LinearConfig::new(THETA_BINS, e).init(device),
            orientation: Mlp::new(h + e, h, NUM_ANCHORS, device),
            position: Mlp::new(h + e, h, NUM_ANCHORS * 4, device),
        })
    }

    /// The forward pass of `[B, 6, S, S]` patches (channels R, G, B, X, Y, Z).
    pub fn forward(&self, x: Tensor<4>) -> TogNetOutput {
        let [b, c, _, _] = x.dims();
        debug_assert_eq!(c, PATCH_CHANNELS);
        let device = x.device();
        let mut parts = Vec::with_capacity(3);
        if let Some(rgb) = &self.stem.rgb {
            parts.push(rgb.forward_pointwise(x.clone().narrow(1, 0, 3)));
        }
        parts.push(self.stem.depth.forward_pointwise(x.clone().narrow(1, 5, 1)));
        if let Some(xy) = &self.stem.xy {
            parts.push(xy.forward_pointwise(x.narrow(1, 3, 2)));
        }
        let modalities = relu(Tensor::cat(parts, 1));
        let fused = match self.stem_kind {
            StemKind::Fast => self.stem.fuse.forward_patchify(modalities),
            StemKind::Rngnet => self.stem.fuse.forward(modalities),
        };
        let mut f = relu(fused);
        for block in self
            .layer1
            .iter()
            .chain(&self.layer2)
            .chain(&self.layer3)
            .chain(&self.layer4)
        {
            f = block.forward(f);
        }
        let [_, ch, _, _] = f.dims();
        let pooled: Tensor<2> = f.mean_dims(&[2, 3]).reshape([b, ch]);
        let h = relu(self.coarse.forward(pooled));
        let angle = self.angle.forward(h.clone());
        let theta_logits = angle.clone().narrow(1, 0, THETA_BINS);
        let theta_residual = angle.narrow(1, THETA_BINS, THETA_BINS);
        let eye = Tensor::<2>::from_data(
            TensorData::new(
                (0..THETA_BINS * THETA_BINS)
                    .map(|i| {
                        if i % (THETA_BINS + 1) == 0 {
                            1.0f32
                        } else {
                            0.0
                        }
                    })
                    .collect::<Vec<f32>>(),
                [THETA_BINS, THETA_BINS],
            ),
            &device,
        );
        let e = relu(self.theta_embed.forward(eye));
        let [_, hd] = h.dims();
        let [_, ed] = e.dims();
        let h3: Tensor<3> = h.unsqueeze_dim::<3>(1).expand([b, THETA_BINS, hd]);
        let e3: Tensor<3> = e.unsqueeze_dim::<3>(0).expand([b, THETA_BINS, ed]);
        let fine: Tensor<2> = Tensor::cat(vec![h3, e3], 2).reshape([b * THETA_BINS, hd + ed]);
        let anchor_logits =
            self.orientation
                .forward(fine.clone())
                .reshape([b, THETA_BINS, NUM_ANCHORS]);
        let anchor_reg = self
            .position
            .forward(fine)
            .reshape([b, THETA_BINS, NUM_ANCHORS, 4]);
        TogNetOutput {
            theta_logits,
            theta_residual,
            anchor_logits,
            anchor_reg,
        }
    }

    /// Number of learned parameters (BatchNorm running statistics included).
    pub fn parameter_count(&self) -> usize {
        self.num_params()
    }
}

fn host(t: Tensor<1>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .expect("a converted f32 tensor reads back as f32")
}

fn padding_of(conv: &Conv2d) -> usize {
    match conv.padding {
        PaddingConfig2d::Explicit(p, ..) => p,
        PaddingConfig2d::Valid => 0,
        PaddingConfig2d::Same => conv.kernel_size[0] / 2,
    }
}

/// `conv` followed by `bn` (inference statistics) as one biased convolution.
fn fold(conv: &Conv2d, bn: &BatchNorm) -> FoldedConv {
    let [o, c, k, _] = conv.weight.val().dims();
    let w = host(conv.weight.val().reshape([o * c * k * k]));
    let gamma = host(bn.gamma.val());
    let beta = host(bn.beta.val());
    let mean = host(bn.running_mean.value());
    let var = host(bn.running_var.value());
    let bias = conv.bias.as_ref().map(|b| host(b.val()));
    let row = c * k * k;
    let mut wf = vec![0.0f32; w.len()];
    let mut bf = vec![0.0f32; o];
    for i in 0..o {
        let scale = f64::from(gamma[i]) / (f64::from(var[i]) + bn.epsilon).sqrt();
        for j in 0..row {
            wf[i * row + j] = (f64::from(w[i * row + j]) * scale) as f32;
        }
        let b0 = bias.as_ref().map_or(0.0, |b| f64::from(b[i]));
        bf[i] = (f64::from(beta[i]) + (b0 - f64::from(mean[i])) * scale) as f32;
    }
    FoldedConv::new(&wf, bf, (o, c, k), conv.stride[0], padding_of(conv))
}

fn dense(l: &Linear) -> Dense {
    let [d_in, d_out] = l.weight.val().dims();
    Dense {
        w: host(l.weight.val().reshape([d_in * d_out])),
        b: l.bias
            .as_ref()
            .map_or_else(|| vec![0.0; d_out], |b| host(b.val())),
        d_in,
        d_out,
    }
}

impl TogNetModel {
    /// The network with its BatchNorms folded, for the CPU inference path
    /// ([`super::cpu`]).
    pub(crate) fn fold_for_cpu(&self) -> CpuTogNet {
        let mut branches = Vec::with_capacity(3);
        if let Some(rgb) = &self.stem.rgb {
            branches.push((vec![0, 1, 2], fold(&rgb.conv, &rgb.bn)));
        }
        branches.push((vec![5], fold(&self.stem.depth.conv, &self.stem.depth.bn)));
        if let Some(xy) = &self.stem.xy {
            branches.push((vec![3, 4], fold(&xy.conv, &xy.bn)));
        }
        let blocks = self
            .layer1
            .iter()
            .chain(&self.layer2)
            .chain(&self.layer3)
            .chain(&self.layer4)
            .map(|b| FoldedBlock {
                conv1: fold(&b.conv1, &b.bn1),
                conv2: fold(&b.conv2, &b.bn2),
                downsample: b.downsample.as_ref().map(|d| fold(&d.conv, &d.bn)),
            })
            .collect();
        let embed = dense(&self.theta_embed);
        let mut theta_features = Vec::with_capacity(THETA_BINS * embed.d_out);
        for t in 0..THETA_BINS {
            for j in 0..embed.d_out {
                theta_features.push((embed.w[t * embed.d_out + j] + embed.b[j]).max(0.0));
            }
        }
        let coarse = dense(&self.coarse);
        let head = |fc1: &Linear, fc2: &Linear| {
            FineHead::new(&dense(fc1), dense(fc2), &theta_features, coarse.d_out)
        };
        CpuTogNet {
            stem: FoldedConv::pointwise_concat(&branches, PATCH_CHANNELS),
            fuse: fold(&self.stem.fuse.conv, &self.stem.fuse.bn),
            blocks,
            angle: dense(&self.angle),
            theta_bins: THETA_BINS,
            orientation: head(&self.orientation.fc1, &self.orientation.fc2),
            position: head(&self.position.fc1, &self.position.fc2),
            coarse,
            scratch: ScratchPool::default(),
        }
    }
}
