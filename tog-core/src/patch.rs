//! Region patches: the 64 × 64 × 6 crops TOGNet looks at.
//!
//! For a region centre `c` (camera frame), the patch covers a square metric window
//! (default 20 cm) at the centre's depth, sampled with nearest-neighbour lookup from the
//! full-resolution frame, as RNGNet's `grid_sample(mode="nearest")`. Channels, in order:
//! `R, G, B` in `[0, 1]` and `X, Y, Z` = `(p − c) / xyz_scale` (default 0.06 m, the
//! "normalised grasp space"). Pixels outside the image or without depth are invalid:
//! their XYZ channels are 0 and `valid` is false (RGB is still sampled inside the image).
//!
//! Layout of [`PatchBatch::data`]: `[K, 6, S, S]` (NCHW), row-major.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::frame::RgbdFrame;

/// Number of channels of a patch.
pub const PATCH_CHANNELS: usize = 6;

/// Geometry of a patch.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PatchParams {
    /// Side in pixels (`S`).
    pub size: usize,
    /// Side of the metric window at the centre's depth, metres.
    pub window: f64,
    /// Divisor of the centred XYZ channels, metres.
    pub xyz_scale: f64,
}

impl Default for PatchParams {
    fn default() -> Self {
        Self {
            size: 64,
            window: 0.20,
            xyz_scale: 0.06,
        }
    }
}

/// K patches cropped from one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchBatch {
    /// The parameters used.
    pub params: PatchParams,
    /// The region centres, camera frame, metres.
    pub centers: Vec<Point3<f64>>,
    /// `[K, 6, S, S]` values.
    pub data: Vec<f32>,
    /// `[K, S, S]`: whether the pixel had a depth reading.
    pub valid: Vec<bool>,
}

impl PatchBatch {
    /// Number of patches.
    pub fn len(&self) -> usize {
        self.centers.len()
    }
    /// True when there is no patch.
    pub fn is_empty(&self) -> bool {
        self.centers.is_empty()
    }
    /// Value of channel `c` at row `i`, column `j` of patch `k`.
    pub fn at(&self, k: usize, c: usize, i: usize, j: usize) -> f32 {
        let s = self.params.size;
        self.data[((k * PATCH_CHANNELS + c) * s + i) * s + j]
    }
    /// Whether row `i`, column `j` of patch `k` had depth.
    pub fn is_valid(&self, k: usize, i: usize, j: usize) -> bool {
        let s = self.params.size;
        self.valid[(k * s + i) * s + j]
    }
}

/// Crops one patch per centre. Centres must be finite and in front of the camera.
pub fn crop_patches(
    frame: &RgbdFrame,
    centers: &[Point3<f64>],
    params: &PatchParams,
) -> Result<PatchBatch> {
    if params.size == 0
        || !(params.window > 0.0 && params.window.is_finite())
        || !(params.xyz_scale.is_finite() && params.xyz_scale > 0.0)
    {
        return Err(Error::invalid_argument(
            "patch params",
            format!("size, window and xyz_scale must be > 0, got {params:?}"),
        ));
    }
    let k = frame.intrinsics();
    let s = params.size;
    let mut data = vec![0.0f32; centers.len() * PATCH_CHANNELS * s * s];
    let mut valid = vec![false; centers.len() * s * s];
    for (ci, c) in centers.iter().enumerate() {
        let uv = k.project(c).ok_or_else(|| {
            Error::invalid_argument(
                "centers",
                format!("region centre {c:?} is not a finite point in front of the camera"),
            )
        })?;
        let side_u = params.window * k.fx / c.z;
        let side_v = params.window * k.fy / c.z;
        // the sampled image columns, the same for every row of the patch
        let columns: Vec<Option<u32>> = (0..s)
            .map(|j| k.column(uv.x + ((j as f64 + 0.5) / s as f64 - 0.5) * side_u))
            .collect();
        for i in 0..s {
            let Some(pv) = k.row(uv.y + ((i as f64 + 0.5) / s as f64 - 0.5) * side_v) else {
                continue;
            };
            for (j, pu) in columns.iter().enumerate() {
                let Some(pu) = *pu else {
                    continue;
                };
                let rgb = frame.rgb().get(pu, pv).expect("pixel inside the frame");
                let at = |ch: usize| ((ci * PATCH_CHANNELS + ch) * s + i) * s + j;
                for ch in 0..3 {
                    data[at(ch)] = f32::from(rgb[ch]) / 255.0;
                }
                if let Some(p) = frame.point_at(pu, pv) {
                    let d = (p - c) / params.xyz_scale;
                    data[at(3)] = d.x as f32;
                    data[at(4)] = d.y as f32;
                    data[at(5)] = d.z as f32;
                    valid[(ci * s + i) * s + j] = true;
                }
            }
        }
    }
    Ok(PatchBatch {
        params: *params,
        centers: centers.to_vec(),
        data,
        valid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraIntrinsics;
    use crate::images::{DepthImage, RgbImage};

    /// A fronto-parallel plane at `z0` with a hole in a corner; colour encodes the column.
    fn plane(z0: f32) -> RgbdFrame {
        let k = CameraIntrinsics::d435_640x480();
        let mut d = vec![z0; 640 * 480];
        for v in 0..40 {
            for u in 0..40 {
                d[v * 640 + u] = 0.0;
            }
        }
        let rgb: Vec<u8> = (0..640 * 480)
            .flat_map(|i| [((i % 640) / 3) as u8, 128, 255])
            .collect();
        RgbdFrame::new(
            RgbImage::new(640, 480, rgb).expect("valid"),
            DepthImage::new(640, 480, d).expect("valid"),
            k,
        )
        .expect("valid")
    }

    #[test]
    fn a_plane_at_known_depth_gives_the_expected_xyz() {
        let z0 = 0.6;
        let f = plane(z0);
        let k = *f.intrinsics();
        let c = k.deproject(320.0, 240.0, f64::from(z0));
        let p = crop_patches(&f, &[c], &PatchParams::default()).expect("valid");
        let s = 64;
        // one patch pixel spans window / S = 3.125 mm; nearest sampling adds half a
        // camera pixel (z / fx / 2 ≈ 0.5 mm) of error.
        let tol = (0.6 / 615.0 / 2.0 + 1e-6) / 0.06;
        for i in 0..s {
            for j in 0..s {
                assert!(p.is_valid(0, i, j));
                assert!(
                    p.at(0, 5, i, j).abs() < 1e-6,
                    "Z must be 0 on a fronto-parallel plane"
                );
                let x = ((j as f64 + 0.5) / s as f64 - 0.5) * 0.20 / 0.06;
                let y = ((i as f64 + 0.5) / s as f64 - 0.5) * 0.20 / 0.06;
                assert!(
                    (f64::from(p.at(0, 3, i, j)) - x).abs() < tol,
                    "X at ({i},{j})"
                );
                assert!(
                    (f64::from(p.at(0, 4, i, j)) - y).abs() < tol,
                    "Y at ({i},{j})"
                );
                assert!((p.at(0, 1, i, j) - 128.0 / 255.0).abs() < 1e-6);
            }
        }
        // the window spans ±10 cm: first and last columns at ∓(0.1 − half a patch pixel)
        assert!((f64::from(p.at(0, 3, 0, 0)) + (0.1 - 0.2 / 128.0) / 0.06).abs() < tol);
    }

    #[test]
    fn the_window_is_metric_so_it_shrinks_with_depth() {
        let near = plane(0.4);
        let far = plane(0.8);
        let k = *near.intrinsics();
        let pn = crop_patches(
            &near,
            &[k.deproject(320.0, 240.0, 0.4)],
            &PatchParams::default(),
        )
        .expect("ok");
        let pf = crop_patches(
            &far,
            &[k.deproject(320.0, 240.0, 0.8)],
            &PatchParams::default(),
        )
        .expect("ok");
        // same metric extent regardless of depth
        assert!((pn.at(0, 3, 0, 63) - pf.at(0, 3, 0, 63)).abs() < 0.02);
        // but the far patch covers fewer image columns: the red channel (column / 3) spans less
        let span = |p: &PatchBatch| p.at(0, 0, 32, 63) - p.at(0, 0, 32, 0);
        assert!(span(&pf) < 0.6 * span(&pn));
    }

    #[test]
    fn invalid_depth_and_outside_pixels_are_masked() {
        let f = plane(0.6);
        let k = *f.intrinsics();
        // centre near the top-left corner: part of the window leaves the image, part
        // covers the depth hole
        let c = k.deproject(20.0, 20.0, 0.6);
        let p = crop_patches(&f, &[c], &PatchParams::default()).expect("valid");
        assert!(!p.is_valid(0, 0, 0));
        assert_eq!(p.at(0, 0, 0, 0), 0.0);
        assert_eq!(p.at(0, 5, 0, 0), 0.0);
        assert!(p.is_valid(0, 63, 63));
        assert!(crop_patches(&f, &[Point3::new(0.0, 0.0, -1.0)], &PatchParams::default()).is_err());
        assert!(
            crop_patches(
                &f,
                &[Point3::new(f64::NAN, 0.0, 1.0)],
                &PatchParams::default()
            )
            .is_err()
        );
    }
}
