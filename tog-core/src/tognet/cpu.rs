//! TOGNet's inference forward pass on the CPU, without burn's graph: the same function as
//! [`super::TogNetModel::forward`] (a test checks the two agree), built once from the
//! trained modules.
//!
//! Why it exists: TOGNet's convolutions are small (16–128 channels on 16 × 16 down to
//! 2 × 2 maps) and burn's CPU convolution runs one im2col tile and one `gemm` per batch
//! element, so at batch 16 every product has only a handful of columns and the per-call
//! set-up dominates (about 5 GMAC/s). Here
//! - every BatchNorm is folded into the convolution before it (`w·γ/√(σ²+ε)`, bias
//!   `β − μ·γ/√(σ²+ε)`), so inference has no normalisation pass;
//! - activations are pixel-major, `[B·H·W, C]` (NHWC), so a convolution is one im2col
//!   and one matrix product with all `B·H·W` output positions of the batch as rows, and
//!   im2col copies, for every output pixel and kernel row, the kernel's whole run of
//!   input pixels as one contiguous slice (`k·C` values), whatever the stride;
//! - the products are faer's (`faer::linalg::matmul`, its own AVX2/AVX-512 kernels
//!   chosen at run time), on one thread: the batch is split across threads instead;
//! - the output starts as the bias (plus the residual) and the product is added to it,
//!   so there is no separate bias pass, and ReLU is one pass over the result;
//! - the stem's pointwise convolutions are computed per pixel straight into their
//!   concatenated layout;
//! - the im2col matrices and activations are buffers kept from earlier passes
//!   ([`ScratchPool`]), not fresh allocations.
//!
//! Training stays in burn (autodiff); this path is chosen by [`super::TogNet::infer`]
//! when the network lives on burn's CPU device.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// A convolution with its BatchNorm folded in: `y = im2col(x) · W + b`.
#[derive(Clone, Debug)]
pub(super) struct FoldedConv {
    /// `[k·k·C, O]`, row-major: row `(ky·k + kx)·C + c` holds the weights of input
    /// channel `c` at kernel tap `(ky, kx)` for every output channel (the order of a
    /// pixel-major im2col row).
    w: Vec<f32>,
    /// `[O]`.
    b: Vec<f32>,
    out_ch: usize,
    in_ch: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

/// A linear layer: `y = x · W + b` with `W` `[in, out]` row-major (burn's layout).
#[derive(Clone, Debug)]
pub(super) struct Dense {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub d_in: usize,
    pub d_out: usize,
}

/// A BasicBlock with folded convolutions.
#[derive(Clone, Debug)]
pub(super) struct FoldedBlock {
    pub conv1: FoldedConv,
    pub conv2: FoldedConv,
    pub downsample: Option<FoldedConv>,
}

/// The whole network, folded (see the [module docs](self)).
#[derive(Clone, Debug)]
pub(crate) struct CpuTogNet {
    /// The stem's branches (RGB, Z, XY) as one pointwise convolution over all patch
    /// channels ([`FoldedConv::pointwise_concat`]).
    pub(super) stem: FoldedConv,
    pub(super) fuse: FoldedConv,
    pub(super) blocks: Vec<FoldedBlock>,
    pub(super) coarse: Dense,
    pub(super) angle: Dense,
    pub(super) theta_bins: usize,
    pub(super) orientation: FineHead,
    pub(super) position: FineHead,
    /// Buffers of earlier passes ([`Scratch`]), one set per pass that ran at once.
    pub(super) scratch: ScratchPool,
}

/// The spare buffers of one forward pass: the im2col matrices and activations, a few
/// MB each at batch 16, are taken from here and given back, so a pass after the first
/// allocates nothing large. Fresh allocations of that size come from `mmap` and cost a
/// page fault per 4 KiB on first touch; in a detection that was ~4-9 ms per target
/// (bench_ap, seen split, default glibc against its mmap threshold raised).
#[derive(Debug, Default)]
pub(super) struct Scratch(Vec<Vec<f32>>);

impl Scratch {
    /// An empty buffer with room for `len` values: the smallest spare that holds them,
    /// else the largest spare grown.
    fn take(&mut self, len: usize) -> Vec<f32> {
        let fit = (0..self.0.len())
            .filter(|&i| self.0[i].capacity() >= len)
            .min_by_key(|&i| self.0[i].capacity())
            .or_else(|| (0..self.0.len()).max_by_key(|&i| self.0[i].capacity()));
        let mut v = fit.map(|i| self.0.swap_remove(i)).unwrap_or_default();
        v.clear();
        v.reserve(len);
        v
    }

    fn give(&mut self, v: Vec<f32>) {
        self.0.push(v);
    }
}

/// The [`Scratch`] sets of the passes that ran, for the next ones. A clone of the net
/// starts with none.
#[derive(Debug, Default)]
pub(super) struct ScratchPool(std::sync::Mutex<Vec<Scratch>>);

impl ScratchPool {
    fn take(&self) -> Scratch {
        self.0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .pop()
            .unwrap_or_default()
    }

    /// Keeps `scratch` for a later pass, unless its buffers hold more than
    /// [`Self::MAX_KEPT`] values (a pass over a batch far larger than a detection's):
    /// those are freed rather than held for the net's lifetime.
    fn give(&self, scratch: Scratch) {
        if scratch.0.iter().map(Vec::capacity).sum::<usize>() > Self::MAX_KEPT {
            return;
        }
        self.0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .push(scratch);
    }

    /// 64 Mi values (256 MiB) per set: room for the full-resolution `rngnet` stem's
    /// 5 × 5 im2col over 64 × 64 maps at a detection's batch; the shipped fast stem
    /// needs far less.
    const MAX_KEPT: usize = 64 << 20;
}

impl Clone for ScratchPool {
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// A fine-stage head, `fc2(relu(fc1([h, e_t])))` for every patch feature `h` and θ bin
/// `t`, with `fc1` split by its input: `fc1([h, e_t]) = W_h·h + (W_e·e_t + b)`. The bin
/// half does not depend on the patch, so it is computed once here, and the patch half
/// once per patch instead of once per (patch, bin).
#[derive(Clone, Debug)]
pub(super) struct FineHead {
    /// `W_h` (`fc1`'s rows for `h`), no bias.
    from_h: Dense,
    /// `[T, d_out]`: `W_e·e_t + b` per bin.
    from_bin: Vec<f32>,
    fc2: Dense,
}

/// Raw outputs of `B` patches, row-major: θ logits `[B, T]`, θ residuals `[B, T]`, anchor
/// logits `[B, T·A]`, anchor regressions `[B, T·A·4]`.
pub(crate) struct CpuOutputs {
    pub theta_logits: Vec<f32>,
    pub theta_residual: Vec<f32>,
    pub anchor_logits: Vec<f32>,
    pub anchor_reg: Vec<f32>,
}

/// Pixel-major activations `[B, H, W, C]`.
struct Act {
    data: Vec<f32>,
    c: usize,
    b: usize,
    h: usize,
    w: usize,
}

/// `out += a · b` for row-major `a` `[m, k]`, `b` `[k, n]`, `out` `[m, n]`, by faer on
/// this thread.
fn matmul_add(m: usize, n: usize, k: usize, a: &[f32], b: &[f32], out: &mut [f32]) {
    assert!(
        a.len() == m * k && b.len() == k * n && out.len() == m * n,
        "matmul operands match their shapes (an internal invariant of the folded net)"
    );
    matmul(
        MatMut::from_row_major_slice_mut(out, m, n),
        Accum::Add,
        MatRef::from_row_major_slice(a, m, k),
        MatRef::from_row_major_slice(b, k, n),
        1.0,
        Par::Seq,
    );
}

/// Appends `rows` copies of `bias` to `out`: the start of an output the product is
/// added to.
fn push_bias_rows(bias: &[f32], rows: usize, out: &mut Vec<f32>) {
    for _ in 0..rows {
        out.extend_from_slice(bias);
    }
}

fn relu_in_place(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = x.max(0.0));
}

impl FoldedConv {
    /// From PyTorch's weight layout `[O, C, k, k]` (row-major) and the bias `[O]`.
    pub(super) fn new(
        w: &[f32],
        b: Vec<f32>,
        (out_ch, in_ch, k): (usize, usize, usize),
        stride: usize,
        pad: usize,
    ) -> Self {
        assert!(
            w.len() == out_ch * in_ch * k * k && b.len() == out_ch,
            "a folded convolution's weight is [O, C, k, k] and its bias [O]"
        );
        let mut t = vec![0.0f32; w.len()];
        for o in 0..out_ch {
            for c in 0..in_ch {
                for ky in 0..k {
                    for kx in 0..k {
                        t[((ky * k + kx) * in_ch + c) * out_ch + o] =
                            w[((o * in_ch + c) * k + ky) * k + kx];
                    }
                }
            }
        }
        Self {
            w: t,
            b,
            out_ch,
            in_ch,
            k,
            stride,
            pad,
        }
    }

    /// The stem's pointwise `branches` (each reading its own patch channels, in the
    /// order listed) as one pointwise convolution over all `channels` patch channels,
    /// whose outputs are the branches' side by side (their concatenation); a channel a
    /// branch does not read has weight 0 in that branch's outputs.
    pub(super) fn pointwise_concat(branches: &[(Vec<usize>, FoldedConv)], channels: usize) -> Self {
        let out_ch: usize = branches.iter().map(|(_, c)| c.out_ch).sum();
        let mut w = vec![0.0f32; channels * out_ch];
        let mut b = Vec::with_capacity(out_ch);
        for (chans, conv) in branches {
            assert!(
                conv.k == 1 && conv.stride == 1 && conv.pad == 0 && conv.in_ch == chans.len(),
                "a stem branch is a pointwise convolution of its own channels"
            );
            let o0 = b.len();
            for (ci, &ch) in chans.iter().enumerate() {
                w[ch * out_ch + o0..][..conv.out_ch]
                    .copy_from_slice(&conv.w[ci * conv.out_ch..][..conv.out_ch]);
            }
            b.extend_from_slice(&conv.b);
        }
        Self {
            w,
            b,
            out_ch,
            in_ch: channels,
            k: 1,
            stride: 1,
            pad: 0,
        }
    }

    fn out_size(&self, h: usize) -> usize {
        (h + 2 * self.pad - self.k) / self.stride + 1
    }

    /// The convolution of `x`, plus `residual` when given, then ReLU when `relu`; its
    /// buffers come from `scratch`.
    fn forward(&self, x: &Act, residual: Option<&Act>, relu: bool, scratch: &mut Scratch) -> Act {
        debug_assert_eq!(x.c, self.in_ch);
        let (ho, wo) = (self.out_size(x.h), self.out_size(x.w));
        let n = x.b * ho * wo;
        let kk = self.in_ch * self.k * self.k;
        let mut im2col = None;
        let cols: &[f32] = if self.k == 1 && self.stride == 1 && self.pad == 0 {
            &x.data
        } else {
            im2col.insert(self.im2col(x, ho, wo, scratch.take(n * kk)))
        };
        let mut out = scratch.take(n * self.out_ch);
        match residual {
            Some(r) => {
                debug_assert_eq!(r.data.len(), n * self.out_ch);
                for row in r.data.chunks_exact(self.out_ch) {
                    out.extend(row.iter().zip(&self.b).map(|(s, b)| s + b));
                }
            }
            None => push_bias_rows(&self.b, n, &mut out),
        }
        matmul_add(n, self.out_ch, kk, cols, &self.w, &mut out);
        if let Some(cols) = im2col {
            scratch.give(cols);
        }
        if relu {
            relu_in_place(&mut out);
        }
        Act {
            data: out,
            c: self.out_ch,
            b: x.b,
            h: ho,
            w: wo,
        }
    }

    /// `[B·Ho·Wo, k·k·C]`, zero outside the input, written into the empty buffer
    /// `cols`. In the pixel-major layout the `k` taps of one kernel row that fall inside
    /// the input are one contiguous run of input pixels, copied as one slice.
    fn im2col(&self, x: &Act, ho: usize, wo: usize, mut cols: Vec<f32>) -> Vec<f32> {
        let (k, s, p, c) = (self.k, self.stride, self.pad, x.c);
        debug_assert!(cols.is_empty());
        let zeros = |cols: &mut Vec<f32>, taps: usize| cols.resize(cols.len() + taps * c, 0.0);
        for b in 0..x.b {
            for yo in 0..ho {
                for xo in 0..wo {
                    // the taps kx whose input column xo·s + kx − p is inside [0, W)
                    let x0 = xo * s;
                    let lo = p.saturating_sub(x0).min(k);
                    let hi = (x.w + p).saturating_sub(x0).min(k);
                    for ky in 0..k {
                        let iy = (yo * s + ky).checked_sub(p).filter(|&iy| iy < x.h);
                        match iy {
                            Some(iy) if lo < hi => {
                                zeros(&mut cols, lo);
                                let start = ((b * x.h + iy) * x.w + x0 + lo - p) * c;
                                cols.extend_from_slice(&x.data[start..start + (hi - lo) * c]);
                                zeros(&mut cols, k - hi);
                            }
                            _ => zeros(&mut cols, k),
                        }
                    }
                }
            }
        }
        cols
    }
}

impl FineHead {
    /// From `fc1` (input `[h, e]`, `h` of `d_h` values) and `fc2`, with
    /// `bin_features` `[T, e]` the θ bins' embeddings `relu(theta_embed(one_hot(t)))`.
    pub(super) fn new(fc1: &Dense, fc2: Dense, bin_features: &[f32], d_h: usize) -> Self {
        let e = fc1.d_in - d_h;
        let d = fc1.d_out;
        assert!(
            e > 0 && bin_features.len().is_multiple_of(e) && fc2.d_in == d,
            "a fine head's fc1 reads [h, e] and its fc2 reads fc1's output"
        );
        let mut from_bin = Vec::with_capacity(bin_features.len() / e * d);
        for bin in bin_features.chunks_exact(e) {
            let mut row: Vec<f64> = fc1.b.iter().map(|&b| f64::from(b)).collect();
            for (j, &v) in bin.iter().enumerate() {
                let w = &fc1.w[(d_h + j) * d..][..d];
                row.iter_mut()
                    .zip(w)
                    .for_each(|(r, &w)| *r += f64::from(w) * f64::from(v));
            }
            from_bin.extend(row.iter().map(|&r| r as f32));
        }
        Self {
            from_h: Dense {
                w: fc1.w[..d_h * d].to_vec(),
                b: vec![0.0; d],
                d_in: d_h,
                d_out: d,
            },
            from_bin,
            fc2,
        }
    }

    /// `[B, d_h]` patch features → `[B·T, fc2.d_out]`, rows ordered (patch, bin).
    fn forward(&self, h: &[f32], b: usize) -> Vec<f32> {
        let hh = self.from_h.forward(h, b, false);
        let d = self.from_h.d_out;
        let bins = self.from_bin.len() / d;
        let mut hidden = Vec::with_capacity(b * bins * d);
        for patch in hh.chunks_exact(d) {
            for bin in self.from_bin.chunks_exact(d) {
                hidden.extend(patch.iter().zip(bin).map(|(x, y)| (x + y).max(0.0)));
            }
        }
        self.fc2.forward(&hidden, b * bins, false)
    }
}

impl Dense {
    /// `[rows, d_in]` → `[rows, d_out]`, then ReLU when `relu`.
    fn forward(&self, x: &[f32], rows: usize, relu: bool) -> Vec<f32> {
        let mut out = Vec::with_capacity(rows * self.d_out);
        push_bias_rows(&self.b, rows, &mut out);
        matmul_add(rows, self.d_out, self.d_in, x, &self.w, &mut out);
        if relu {
            relu_in_place(&mut out);
        }
        out
    }
}

impl CpuTogNet {
    /// [`Self::forward`] with the batch split into up to `threads` parts that run at
    /// once (scoped threads; this one runs the first part). Patches are independent,
    /// so the outputs are those of one pass.
    pub(crate) fn forward_threaded(
        &self,
        patches: &[f32],
        b: usize,
        channels: usize,
        s: usize,
        threads: usize,
    ) -> CpuOutputs {
        let threads = threads.clamp(1, b.max(1));
        if threads == 1 {
            return self.forward(patches, b, channels, s);
        }
        let per = b.div_ceil(threads);
        let stride = channels * s * s;
        let mut chunks = patches.chunks(per * stride);
        let head = chunks.next().unwrap_or_default();
        let parts: Vec<CpuOutputs> = std::thread::scope(|scope| {
            let rest: Vec<_> = chunks
                .map(|chunk| {
                    scope.spawn(move || self.forward(chunk, chunk.len() / stride, channels, s))
                })
                .collect();
            let mut parts = vec![self.forward(head, head.len() / stride, channels, s)];
            for handle in rest {
                match handle.join() {
                    Ok(part) => parts.push(part),
                    Err(panic) => std::panic::resume_unwind(panic),
                }
            }
            parts
        });
        let mut out = CpuOutputs {
            theta_logits: Vec::new(),
            theta_residual: Vec::new(),
            anchor_logits: Vec::new(),
            anchor_reg: Vec::new(),
        };
        for part in parts {
            out.theta_logits.extend(part.theta_logits);
            out.theta_residual.extend(part.theta_residual);
            out.anchor_logits.extend(part.anchor_logits);
            out.anchor_reg.extend(part.anchor_reg);
        }
        out
    }

    /// The forward pass of `b` patches `[B, channels, S, S]` (row-major, channels R, G, B,
    /// X, Y, Z).
    pub(crate) fn forward(
        &self,
        patches: &[f32],
        b: usize,
        channels: usize,
        s: usize,
    ) -> CpuOutputs {
        let plane = s * s;
        assert_eq!(
            patches.len(),
            b * channels * plane,
            "the patch batch holds [B, C, S, S] values (checked by TogNet::infer)"
        );
        assert_eq!(
            channels, self.stem.in_ch,
            "the stem reads every patch channel"
        );
        let mut scratch = self.scratch.take();
        // the patches pixel-major, [B·S·S, channels], then the stem's branches at once
        let mut x = scratch.take(patches.len());
        for patch in patches.chunks_exact(channels * plane) {
            for px in 0..plane {
                x.extend((0..channels).map(|ch| patch[ch * plane + px]));
            }
        }
        let x = Act {
            data: x,
            c: channels,
            b,
            h: s,
            w: s,
        };
        let modalities = self.stem.forward(&x, None, true, &mut scratch);
        scratch.give(x.data);
        let mut f = self.fuse.forward(&modalities, None, true, &mut scratch);
        scratch.give(modalities.data);
        for block in &self.blocks {
            let y = block.conv1.forward(&f, None, true, &mut scratch);
            let skip = block
                .downsample
                .as_ref()
                .map(|d| d.forward(&f, None, false, &mut scratch));
            let next =
                block
                    .conv2
                    .forward(&y, Some(skip.as_ref().unwrap_or(&f)), true, &mut scratch);
            scratch.give(y.data);
            if let Some(skip) = skip {
                scratch.give(skip.data);
            }
            scratch.give(std::mem::replace(&mut f, next).data);
        }
        // global average pool → [B, C]
        let hw = f.h * f.w;
        let mut pooled = vec![0.0f32; b * f.c];
        for (acc, patch) in pooled
            .chunks_exact_mut(f.c)
            .zip(f.data.chunks_exact(hw * f.c))
        {
            for px in patch.chunks_exact(f.c) {
                acc.iter_mut().zip(px).for_each(|(a, v)| *a += v);
            }
            acc.iter_mut().for_each(|a| *a /= hw as f32);
        }
        scratch.give(f.data);
        self.scratch.give(scratch);
        let h = self.coarse.forward(&pooled, b, true);
        let angle = self.angle.forward(&h, b, false);
        let t = self.theta_bins;
        let mut theta_logits = Vec::with_capacity(b * t);
        let mut theta_residual = Vec::with_capacity(b * t);
        for row in angle.chunks(2 * t) {
            theta_logits.extend_from_slice(&row[..t]);
            theta_residual.extend_from_slice(&row[t..]);
        }
        // fine stage: both heads for every (patch, θ bin)
        let anchor_logits = self.orientation.forward(&h, b);
        let anchor_reg = self.position.forward(&h, b);
        CpuOutputs {
            theta_logits,
            theta_residual,
            anchor_logits,
            anchor_reg,
        }
    }
}
