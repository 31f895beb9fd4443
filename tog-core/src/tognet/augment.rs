//! Exact training augmentation: the eight symmetries of a square patch (quarter turns
//! about the region centre, with or without a mirror).
//!
//! A patch samples a metric square window at the centre's depth on a pixel grid that is
//! symmetric about the centre ([`crate::patch`]). Rolling the camera by a quarter turn
//! about its optical axis turns every point `p` into `Rz(90°)·p` and the image by 90°
//! about the principal point, so the patch of the same region in the rolled view is the
//! original patch turned by 90° with its XY channels turned too, and every label turns
//! with the camera. Mirroring the world in the camera's x-z plane (`y → −y`) flips the
//! patch's rows and negates Y; a parallel-jaw grasp mirrored is again a grasp (its
//! height axis is negated to keep the frame right-handed; the fingers are symmetric in
//! it). Neither needs resampling, so a transformed sample is one the renderer could have
//! produced, up to the lighting direction, which turns with the camera.
//!
//! [`PatchSymmetry::ALL`] lists the eight; [`PatchSymmetry::apply_patch`] and
//! [`PatchSymmetry::apply_label`] transform one sample. `train_tognet --augment` draws
//! one per sample and step.
//!
//! Exact is not the same as useful: cameras that look at a table are rarely rolled. The
//! data engine's and the benchmark's cameras keep their x axis horizontal (`look_at`),
//! so the table's normal, and with it gravity and the side objects are grasped from,
//! lies in the camera's y-z plane in every view. Only the identity and the mirror
//! `x → −x` ([`PatchSymmetry::MIRROR_X`]) keep it there; a quarter turn or the mirror
//! `y → −y` shows the network tables it never sees at test time.
//! [`PatchSymmetry::UPRIGHT`] is that pair.

use nalgebra::{Matrix3, Point3};

use super::dataset::RegionLabel;
use super::representation::{encode, rotation_of};
use crate::grasp::Grasp;
use crate::patch::PATCH_CHANNELS;

/// One of the eight symmetries of the square patch: `mirror` (`y → −y`) first, then
/// `quarter_turns` turns by +90° about the camera's z axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct PatchSymmetry {
    /// Turns by +90° about the camera z axis, `0..4`.
    pub quarter_turns: u8,
    /// Mirror `y → −y` before turning.
    pub mirror: bool,
}

impl PatchSymmetry {
    /// The identity.
    pub const IDENTITY: Self = Self {
        quarter_turns: 0,
        mirror: false,
    };

    /// All eight symmetries; index 0 is the identity.
    pub const ALL: [Self; 8] = [
        Self::new(0, false),
        Self::new(1, false),
        Self::new(2, false),
        Self::new(3, false),
        Self::new(0, true),
        Self::new(1, true),
        Self::new(2, true),
        Self::new(3, true),
    ];

    /// The mirror `x → −x` (the `y → −y` mirror turned by 180°): the one symmetry besides
    /// the identity that keeps a level camera's up direction.
    pub const MIRROR_X: Self = Self::new(2, true);

    /// The symmetries that keep the camera's y-z plane (see the [module docs](self)):
    /// the identity and [`Self::MIRROR_X`].
    pub const UPRIGHT: [Self; 2] = [Self::IDENTITY, Self::MIRROR_X];

    /// `mirror` then `quarter_turns` (taken modulo 4) quarter turns.
    pub const fn new(quarter_turns: u8, mirror: bool) -> Self {
        Self {
            quarter_turns: quarter_turns % 4,
            mirror,
        }
    }

    /// The map of camera-frame points, `L = Rz(k·90°) · M` with `M = diag(1, −1, 1)` when
    /// mirrored; its entries are 0 and ±1, so applying it is exact in floating point.
    pub fn matrix(&self) -> Matrix3<f64> {
        let m = if self.mirror {
            Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, -1.0, 1.0))
        } else {
            Matrix3::identity()
        };
        let turn = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        (0..self.quarter_turns).fold(m, |acc, _| turn * acc)
    }

    /// The symmetry of a `[6, S, S]` patch (channels `R, G, B, X, Y, Z`, row `i` along the
    /// camera's y, column `j` along x), written into `out` (cleared first). Invalid pixels
    /// (XYZ all 0) stay invalid.
    ///
    /// # Panics
    /// Never for a patch of `6·size²` values; a shorter one is an internal error and
    /// panics on indexing.
    pub fn apply_patch(&self, patch: &[f32], size: usize, out: &mut Vec<f32>) {
        let s = size;
        out.clear();
        out.resize(PATCH_CHANNELS * s * s, 0.0);
        let l = self.matrix();
        // source offset = Lᵀ · destination offset, in doubled pixel units (odd integers
        // for an even S) so the centre needs no half-pixel
        let lt = l.transpose();
        let (a00, a01, a10, a11) = (
            lt[(0, 0)] as i64,
            lt[(0, 1)] as i64,
            lt[(1, 0)] as i64,
            lt[(1, 1)] as i64,
        );
        let last = s as i64 - 1;
        let plane = s * s;
        for i in 0..s {
            let dv = 2 * i as i64 - last;
            for j in 0..s {
                let du = 2 * j as i64 - last;
                let su = a00 * du + a01 * dv;
                let sv = a10 * du + a11 * dv;
                let (sj, si) = (((su + last) / 2) as usize, ((sv + last) / 2) as usize);
                let (src, dst) = (si * s + sj, i * s + j);
                for c in 0..3 {
                    out[c * plane + dst] = patch[c * plane + src];
                }
                let (x, y) = (patch[3 * plane + src], patch[4 * plane + src]);
                // L's XY block has one ±1 per row: exact
                out[3 * plane + dst] = (l[(0, 0)] as f32) * x + (l[(0, 1)] as f32) * y;
                out[4 * plane + dst] = (l[(1, 0)] as f32) * x + (l[(1, 1)] as f32) * y;
                out[5 * plane + dst] = patch[5 * plane + src];
            }
        }
    }

    /// The label of the transformed patch: grasp point `L·Δt`, approach `L·a`, closing
    /// `L·c`, height their cross product, re-encoded in the representation's range
    /// ([`encode`]). `None` only for a label without a representation (approach towards
    /// the camera), which [`super::dataset::region_labels`] never keeps.
    pub fn apply_label(&self, label: &RegionLabel) -> Option<RegionLabel> {
        let g = &label.grasp;
        let l = self.matrix();
        let r = rotation_of(g.theta, g.beta, g.gamma);
        let approach = l * r.column(0);
        let closing = l * r.column(1);
        let height = approach.cross(&closing);
        let grasp = Grasp {
            score: label.score,
            width: g.width,
            height: Grasp::DEFAULT_HEIGHT,
            depth: super::dataset::GRASP_DEPTH,
            rotation: Matrix3::from_columns(&[approach, closing, height]),
            translation: l * g.offset,
            object_id: -1,
        };
        // L only permutes and negates the offset's x and y, so the bound cannot be
        // crossed; infinity keeps rounding in `encode` out of it
        let local = encode(&grasp, &Point3::origin(), f64::INFINITY)?;
        Some(RegionLabel {
            grasp: local,
            score: label.score,
        })
    }

    /// Every label of a region transformed ([`Self::apply_label`]).
    pub fn apply_labels(&self, labels: &[RegionLabel]) -> Vec<RegionLabel> {
        labels.iter().filter_map(|l| self.apply_label(l)).collect()
    }
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;
    use nalgebra::Vector3;

    use super::*;
    use crate::camera::CameraIntrinsics;
    use crate::frame::RgbdFrame;
    use crate::images::{DepthImage, RgbImage};
    use crate::patch::{PatchParams, crop_patches};
    use crate::tognet::representation::{MAX_OFFSET, decode};

    fn label(offset: Vector3<f64>, theta: f64, beta: f64, gamma: f64) -> RegionLabel {
        crate::tognet::dataset::tests::label(offset, theta, beta, gamma, 0.7)
    }

    /// A patch whose pixels encode their own position: R = column, G = row, XY the
    /// pixel's metric offset from the centre (a fronto-parallel plane), Z a ramp along x.
    fn plane_patch(s: usize) -> Vec<f32> {
        let mut p = vec![0.0f32; PATCH_CHANNELS * s * s];
        let plane = s * s;
        let half = (s as f32 - 1.0) / 2.0;
        for i in 0..s {
            for j in 0..s {
                let (x, y) = (j as f32 - half, i as f32 - half);
                let at = i * s + j;
                p[at] = j as f32;
                p[plane + at] = i as f32;
                p[2 * plane + at] = 0.5;
                p[3 * plane + at] = x / 10.0;
                p[4 * plane + at] = y / 10.0;
                p[5 * plane + at] = 0.01 * x;
            }
        }
        p
    }

    #[test]
    fn a_plane_stays_the_same_plane_with_its_positions_consistent() {
        let s = 8;
        let p = plane_patch(s);
        let plane = s * s;
        let half = (s as f64 - 1.0) / 2.0;
        let mut out = Vec::new();
        for sym in PatchSymmetry::ALL {
            sym.apply_patch(&p, s, &mut out);
            let l = sym.matrix();
            for i in 0..s {
                for j in 0..s {
                    let at = i * s + j;
                    // the XY channels still equal the pixel's own offset from the centre
                    assert_relative_eq!(
                        f64::from(out[3 * plane + at]),
                        (j as f64 - half) / 10.0,
                        epsilon = 1e-6
                    );
                    assert_relative_eq!(
                        f64::from(out[4 * plane + at]),
                        (i as f64 - half) / 10.0,
                        epsilon = 1e-6
                    );
                    // the pixel came from where Lᵀ sends it, with its colour and Z
                    let src = l.transpose() * Vector3::new(j as f64 - half, i as f64 - half, 0.0);
                    let (sj, si) = (src.x + half, src.y + half);
                    assert_relative_eq!(f64::from(out[at]), sj, epsilon = 1e-6);
                    assert_relative_eq!(f64::from(out[plane + at]), si, epsilon = 1e-6);
                    assert_relative_eq!(
                        f64::from(out[5 * plane + at]),
                        0.01 * (sj - half),
                        epsilon = 1e-6
                    );
                }
            }
        }
    }

    /// A bumpy, textured surface with a hole, as seen by a `w × h` camera, and the same
    /// world seen by that camera after `sym` (a quarter turn about its optical axis, or
    /// the world mirrored in its x-z plane): pixel `(u, v)` moves to where `L` sends it.
    fn frame_and_transformed(w: u32, h: u32, sym: PatchSymmetry) -> (RgbdFrame, RgbdFrame) {
        let (cx, cy) = (93.3, 71.8);
        let k = CameraIntrinsics::new(150.0, 150.0, cx, cy, w, h).expect("valid");
        let mut rgb = Vec::new();
        let mut depth = Vec::new();
        for v in 0..h {
            for u in 0..w {
                let (x, y) = (f64::from(u), f64::from(v));
                let hole = (40..52).contains(&u) && (30..44).contains(&v);
                let z = 0.6 + 0.04 * (x / 17.0).sin() * (y / 11.0).cos() + 0.0003 * x;
                depth.push(if hole { 0.0 } else { z as f32 });
                rgb.extend([
                    (u * 7 % 256) as u8,
                    (v * 13 % 256) as u8,
                    ((u + v) % 256) as u8,
                ]);
            }
        }
        let frame = RgbdFrame::new(
            RgbImage::new(w, h, rgb.clone()).expect("valid"),
            DepthImage::new(w, h, depth.clone()).expect("valid"),
            k,
        )
        .expect("valid");
        // the transformed camera, and where pixel (u, v) goes in it
        let turned = match (sym.quarter_turns, sym.mirror) {
            (1, false) => true,
            (0, true) => false,
            _ => unreachable!("the test builds the two generators only"),
        };
        let (w2, h2, k2) = if turned {
            // (x, y) → (−y, x): u' − cx' = −(v − cy), v' − cy' = u − cx
            let k2 = CameraIntrinsics::new(150.0, 150.0, f64::from(h - 1) - cy, cx, h, w);
            (h, w, k2.expect("valid"))
        } else {
            // (x, y) → (x, −y): v' − cy' = −(v − cy)
            let k2 = CameraIntrinsics::new(150.0, 150.0, cx, f64::from(h - 1) - cy, w, h);
            (w, h, k2.expect("valid"))
        };
        let to = |u: u32, v: u32| {
            if turned {
                (h - 1 - v, u)
            } else {
                (u, h - 1 - v)
            }
        };
        let mut rgb2 = vec![0u8; rgb.len()];
        let mut depth2 = vec![0f32; depth.len()];
        for v in 0..h {
            for u in 0..w {
                let (u2, v2) = to(u, v);
                let (src, dst) = ((v * w + u) as usize, (v2 * w2 + u2) as usize);
                rgb2[3 * dst..3 * dst + 3].copy_from_slice(&rgb[3 * src..3 * src + 3]);
                depth2[dst] = depth[src];
            }
        }
        let moved = RgbdFrame::new(
            RgbImage::new(w2, h2, rgb2).expect("valid"),
            DepthImage::new(w2, h2, depth2).expect("valid"),
            k2,
        )
        .expect("valid");
        (frame, moved)
    }

    #[test]
    fn a_transformed_patch_is_the_patch_the_transformed_camera_sees() {
        let params = PatchParams {
            size: 32,
            window: 0.2,
            xyz_scale: 0.06,
        };
        let plane = 32 * 32;
        for sym in [PatchSymmetry::new(1, false), PatchSymmetry::new(0, true)] {
            let (frame, moved) = frame_and_transformed(180, 140, sym);
            let l = sym.matrix();
            let mut invalid = 0;
            // inside, over the hole, over the image's corner
            for c in [
                Point3::new(0.013, -0.021, 0.61),
                Point3::new(-0.189, -0.139, 0.6),
                Point3::new(-0.35, 0.23, 0.6),
            ] {
                let seen = crop_patches(&frame, &[c], &params).expect("valid");
                let c2 = Point3::from(l * c.coords);
                let expected = crop_patches(&moved, &[c2], &params).expect("valid");
                let mut got = Vec::new();
                sym.apply_patch(&seen.data, 32, &mut got);
                for at in 0..plane {
                    for ch in 0..PATCH_CHANNELS {
                        let (a, b) = (got[ch * plane + at], expected.data[ch * plane + at]);
                        assert!(
                            (a - b).abs() < 1e-5,
                            "{sym:?} channel {ch} pixel {at}: {a} vs {b}"
                        );
                    }
                    invalid += usize::from(!expected.valid[at]);
                }
            }
            // the hole and the image border were in some patches, and stayed invalid
            assert!(invalid > 100, "{sym:?}: {invalid} invalid pixels");
        }
    }

    #[test]
    fn the_eight_form_the_square_group() {
        let p = plane_patch(6);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        // four quarter turns, and a mirror twice, give the patch back
        let turn = PatchSymmetry::new(1, false);
        let mut cur = p.clone();
        for _ in 0..4 {
            turn.apply_patch(&cur, 6, &mut a);
            cur = a.clone();
        }
        assert_eq!(cur, p);
        let mirror = PatchSymmetry::new(0, true);
        mirror.apply_patch(&p, 6, &mut a);
        assert_ne!(a, p);
        mirror.apply_patch(&a, 6, &mut b);
        assert_eq!(b, p);
        // all eight matrices differ, and are orthogonal with det ±1
        let ms: Vec<Matrix3<f64>> = PatchSymmetry::ALL.iter().map(|s| s.matrix()).collect();
        for (k, m) in ms.iter().enumerate() {
            assert_relative_eq!(m * m.transpose(), Matrix3::identity());
            assert_relative_eq!(m.determinant().abs(), 1.0);
            assert!(ms[..k].iter().all(|o| o != m));
        }
        assert_eq!(PatchSymmetry::ALL[0], PatchSymmetry::IDENTITY);
        assert_eq!(
            PatchSymmetry::MIRROR_X.matrix(),
            Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0))
        );
    }

    #[test]
    fn a_label_moves_with_the_patch() {
        let center = Point3::origin();
        let samples = [
            label(Vector3::new(0.012, -0.004, 0.003), 0.3, 0.2, -0.4),
            label(Vector3::new(-0.019, 0.015, -0.01), -1.4, -0.9, 0.7),
            label(Vector3::new(0.0, 0.02, 0.0), 1.5, 0.0, 0.0),
        ];
        for sym in PatchSymmetry::ALL {
            let l = sym.matrix();
            for s in &samples {
                let t = sym.apply_label(s).expect("a representable label");
                let g = &t.grasp;
                assert!(
                    (-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2).contains(&g.theta)
                );
                assert!(g.offset.iter().all(|v| v.abs() <= MAX_OFFSET));
                assert_eq!(t.score, s.score);
                let before = decode(&s.grasp, &center, 0.02, 1.0, MAX_OFFSET).expect("|γ| < 60°");
                let after = decode(g, &center, 0.02, 1.0, MAX_OFFSET).expect("|γ| < 60°");
                assert_relative_eq!(after.translation, l * before.translation, epsilon = 1e-12);
                // the approach and the closing line turn with L (the closing direction up
                // to the 180° turn that leaves a parallel-jaw grasp unchanged)
                let (ra, rb) = (after.rotation, before.rotation);
                assert_relative_eq!(ra.column(0).into_owned(), l * rb.column(0), epsilon = 1e-9);
                let c = l * rb.column(1);
                assert_relative_eq!(ra.column(1).dot(&c).abs(), 1.0, epsilon = 1e-9);
                assert_relative_eq!(ra.determinant(), 1.0, epsilon = 1e-9);
            }
        }
        // a quarter turn takes a closing line along x to one along y
        let along_x = label(Vector3::new(0.01, 0.0, 0.0), 0.0, 0.0, 0.0);
        let t = PatchSymmetry::new(1, false)
            .apply_label(&along_x)
            .expect("representable");
        assert_relative_eq!(
            t.grasp.theta.abs(),
            std::f64::consts::FRAC_PI_2,
            epsilon = 1e-9
        );
        assert_relative_eq!(
            t.grasp.offset,
            Vector3::new(0.0, 0.01, 0.0),
            epsilon = 1e-12
        );
    }
}
