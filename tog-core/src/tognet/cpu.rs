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
//! - activations are channel-major, `[C, B·H·W]`, so a convolution is one im2col and
//!   one matrix product with all `B·H·W` output positions of the batch as columns, and the
//!   concatenation of the stem's modalities is an append (the products go through
//!   nalgebra to `matrixmultiply`);
//! - bias, residual and ReLU are applied in the same pass over the output.
//!
//! Training stays in burn (autodiff); this path is chosen by [`super::TogNet::infer`]
//! when the network lives on burn's CPU device.

use nalgebra::{DMatrixView, DMatrixViewMut};

/// A convolution with its BatchNorm folded in: `y = W · im2col(x) + b`.
#[derive(Clone, Debug)]
pub(super) struct FoldedConv {
    /// `[O, C·k·k]`, row-major, columns ordered `(c, ky, kx)` as PyTorch's weight.
    pub w: Vec<f32>,
    /// `[O]`.
    pub b: Vec<f32>,
    pub out_ch: usize,
    pub in_ch: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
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
    /// Stem branches in concatenation order (RGB, Z, XY), each with its patch channels.
    pub(super) branches: Vec<(Vec<usize>, FoldedConv)>,
    pub(super) fuse: FoldedConv,
    pub(super) blocks: Vec<FoldedBlock>,
    pub(super) coarse: Dense,
    pub(super) angle: Dense,
    /// `[THETA_BINS, e]`: `relu(theta_embed(one_hot(bin)))`, the same for every patch.
    pub(super) theta_features: Vec<f32>,
    pub(super) theta_bins: usize,
    pub(super) orientation: [Dense; 2],
    pub(super) position: [Dense; 2],
}

/// Raw outputs of `B` patches, row-major: θ logits `[B, T]`, θ residuals `[B, T]`, anchor
/// logits `[B, T·A]`, anchor regressions `[B, T·A·4]`.
pub(crate) struct CpuOutputs {
    pub theta_logits: Vec<f32>,
    pub theta_residual: Vec<f32>,
    pub anchor_logits: Vec<f32>,
    pub anchor_reg: Vec<f32>,
}

/// Channel-major activations `[C, B, H, W]`.
struct Act {
    data: Vec<f32>,
    c: usize,
    b: usize,
    h: usize,
    w: usize,
}

/// `out = a · b` for row-major `a` `[m, k]`, `b` `[k, n]`, `out` `[m, n]`, through
/// nalgebra's `gemm` (which hands dynamic f32 products to `matrixmultiply`). A row-major
/// matrix is the column-major view of its transpose, so this computes
/// `outᵀ = bᵀ · aᵀ` on column-major views of the same buffers.
fn matmul(m: usize, n: usize, k: usize, a: &[f32], b: &[f32], out: &mut [f32]) {
    assert!(
        a.len() == m * k && b.len() == k * n && out.len() == m * n,
        "matmul operands match their shapes (an internal invariant of the folded net)"
    );
    let at = DMatrixView::from_slice(a, k, m);
    let bt = DMatrixView::from_slice(b, n, k);
    let mut ot = DMatrixViewMut::from_slice(out, n, m);
    ot.gemm(1.0, &bt, &at, 0.0);
}

impl FoldedConv {
    fn out_size(&self, h: usize) -> usize {
        (h + 2 * self.pad - self.k) / self.stride + 1
    }

    /// The convolution of `x`, plus `residual` when given, then ReLU when `relu`.
    fn forward(&self, x: &Act, residual: Option<&Act>, relu: bool) -> Act {
        debug_assert_eq!(x.c, self.in_ch);
        let (ho, wo) = (self.out_size(x.h), self.out_size(x.w));
        let n = x.b * ho * wo;
        let kk = self.in_ch * self.k * self.k;
        let im2col;
        let cols: &[f32] = if self.k == 1 && self.stride == 1 && self.pad == 0 {
            &x.data
        } else {
            im2col = self.im2col(x, ho, wo);
            &im2col
        };
        let mut out = vec![0.0f32; self.out_ch * n];
        matmul(self.out_ch, n, kk, &self.w, cols, &mut out);
        let res = residual.map(|r| {
            debug_assert_eq!(r.data.len(), out.len());
            &r.data
        });
        for (o, row) in out.chunks_mut(n).enumerate() {
            let bias = self.b[o];
            match res {
                Some(r) => {
                    for (v, s) in row.iter_mut().zip(&r[o * n..(o + 1) * n]) {
                        *v += bias + s;
                    }
                }
                None => row.iter_mut().for_each(|v| *v += bias),
            }
            if relu {
                row.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        Act {
            data: out,
            c: self.out_ch,
            b: x.b,
            h: ho,
            w: wo,
        }
    }

    /// `[C·k·k, B·Ho·Wo]`, zero outside the input.
    fn im2col(&self, x: &Act, ho: usize, wo: usize) -> Vec<f32> {
        let (k, s, p) = (self.k, self.stride, self.pad);
        let n = x.b * ho * wo;
        let mut cols = vec![0.0f32; self.in_ch * k * k * n];
        for c in 0..x.c {
            for ky in 0..k {
                for kx in 0..k {
                    let row = ((c * k + ky) * k + kx) * n;
                    // the output columns xo whose input column xo·s + kx − p is inside
                    let first = p.saturating_sub(kx).div_ceil(s);
                    let last = if x.w + p > kx {
                        ((x.w + p - kx - 1) / s + 1).min(wo)
                    } else {
                        0
                    };
                    if first >= last {
                        continue;
                    }
                    let ix0 = first * s + kx - p;
                    for b in 0..x.b {
                        let plane = &x.data[(c * x.b + b) * x.h * x.w..][..x.h * x.w];
                        for y in 0..ho {
                            let iy = (y * s + ky) as isize - p as isize;
                            if iy < 0 || iy >= x.h as isize {
                                continue;
                            }
                            let src = &plane[iy as usize * x.w..][..x.w];
                            let dst = &mut cols[row + (b * ho + y) * wo..][first..last];
                            if s == 1 {
                                dst.copy_from_slice(&src[ix0..ix0 + dst.len()]);
                            } else {
                                for (d, v) in dst.iter_mut().zip(src[ix0..].iter().step_by(s)) {
                                    *d = *v;
                                }
                            }
                        }
                    }
                }
            }
        }
        cols
    }
}

impl Dense {
    /// `[rows, d_in]` → `[rows, d_out]`, then ReLU when `relu`.
    fn forward(&self, x: &[f32], rows: usize, relu: bool) -> Vec<f32> {
        let mut out = vec![0.0f32; rows * self.d_out];
        matmul(rows, self.d_out, self.d_in, x, &self.w, &mut out);
        for row in out.chunks_mut(self.d_out) {
            for (v, b) in row.iter_mut().zip(&self.b) {
                *v += b;
                if relu {
                    *v = v.max(0.0);
                }
            }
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
        // stem: one pointwise convolution per modality, concatenated along channels
        let mut data = Vec::new();
        let mut c_total = 0;
        for (chans, conv) in &self.branches {
            let mut x = Vec::with_capacity(chans.len() * b * plane);
            for &ch in chans {
                for bi in 0..b {
                    x.extend_from_slice(&patches[(bi * channels + ch) * plane..][..plane]);
                }
            }
            let x = Act {
                data: x,
                c: chans.len(),
                b,
                h: s,
                w: s,
            };
            let y = conv.forward(&x, None, true);
            c_total += y.c;
            data.extend(y.data);
        }
        let modalities = Act {
            data,
            c: c_total,
            b,
            h: s,
            w: s,
        };
        let mut f = self.fuse.forward(&modalities, None, true);
        for block in &self.blocks {
            let y = block.conv1.forward(&f, None, true);
            let skip = block
                .downsample
                .as_ref()
                .map(|d| d.forward(&f, None, false));
            f = block
                .conv2
                .forward(&y, Some(skip.as_ref().unwrap_or(&f)), true);
        }
        // global average pool → [B, C]
        let hw = f.h * f.w;
        let mut pooled = vec![0.0f32; b * f.c];
        for c in 0..f.c {
            for bi in 0..b {
                let v = &f.data[(c * b + bi) * hw..][..hw];
                pooled[bi * f.c + c] = v.iter().sum::<f32>() / hw as f32;
            }
        }
        let h = self.coarse.forward(&pooled, b, true);
        let angle = self.angle.forward(&h, b, false);
        let t = self.theta_bins;
        let mut theta_logits = Vec::with_capacity(b * t);
        let mut theta_residual = Vec::with_capacity(b * t);
        for row in angle.chunks(2 * t) {
            theta_logits.extend_from_slice(&row[..t]);
            theta_residual.extend_from_slice(&row[t..]);
        }
        // fine stage: [h, e_bin] for every (patch, θ bin)
        let hd = self.coarse.d_out;
        let ed = self.theta_features.len() / t;
        let mut fine = Vec::with_capacity(b * t * (hd + ed));
        for bi in 0..b {
            for ti in 0..t {
                fine.extend_from_slice(&h[bi * hd..][..hd]);
                fine.extend_from_slice(&self.theta_features[ti * ed..][..ed]);
            }
        }
        let rows = b * t;
        let o = self.orientation[0].forward(&fine, rows, true);
        let anchor_logits = self.orientation[1].forward(&o, rows, false);
        let p = self.position[0].forward(&fine, rows, true);
        let anchor_reg = self.position[1].forward(&p, rows, false);
        CpuOutputs {
            theta_logits,
            theta_residual,
            anchor_logits,
            anchor_reg,
        }
    }
}
