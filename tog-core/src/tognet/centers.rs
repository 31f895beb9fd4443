//! Region centres of the region-focal dataset (the paper's "Gaussian-based strategy"):
//! the 6-DoF labels' grasp points are projected into the image, each becomes a Gaussian
//! kernel, a second Gaussian blur turns them into a heatmap of graspable area, and
//! centres are taken from it on a grid (the strongest pixel of every cell above a
//! threshold), then lifted to 3D with the depth image.
//!
//! Sampling from the blurred heatmap instead of the labels themselves puts some centres
//! between and beside labels, so the network sees the imprecise centres guidance gives
//! it at inference, and a few regions with no grasp.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::frame::RgbdFrame;
use crate::grasp::GraspSet;

/// Parameters of the heatmap and the grid sampling.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CenterParams {
    /// σ of the kernel put at each projected grasp point, pixels.
    pub kernel_sigma: f64,
    /// σ of the blur over the whole map, pixels.
    pub blur_sigma: f64,
    /// Side of a grid cell, pixels.
    pub grid: u32,
    /// Cells whose strongest pixel is below this share of the map's maximum give no
    /// centre.
    pub threshold: f64,
}

impl Default for CenterParams {
    fn default() -> Self {
        Self {
            kernel_sigma: 2.0,
            blur_sigma: 4.0,
            grid: 16,
            threshold: 0.1,
        }
    }
}

/// The largest `kernel_sigma` and `blur_sigma` of [`CenterParams`], pixels.
pub const MAX_SIGMA: f64 = 1000.0;

impl CenterParams {
    fn validate(&self) -> Result<()> {
        // the kernels span 3 σ each side: beyond MAX_SIGMA pixels they cover any image
        let ok = self.kernel_sigma > 0.0
            && self.kernel_sigma <= MAX_SIGMA
            && self.blur_sigma >= 0.0
            && self.blur_sigma <= MAX_SIGMA
            && self.grid > 0
            && (0.0..=1.0).contains(&self.threshold);
        if !ok {
            return Err(Error::invalid_argument(
                "center params",
                format!(
                    "need kernel_sigma in (0, {MAX_SIGMA}] px, blur_sigma in [0, {MAX_SIGMA}] px, \
                     grid > 0 and threshold in [0, 1], got {self:?}"
                ),
            ));
        }
        Ok(())
    }
}

/// A `width × height` map, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Heatmap {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Values in `[0, 1]` (1 at the strongest pixel, all 0 without labels).
    pub data: Vec<f32>,
}

impl Heatmap {
    /// The value at `(u, v)`.
    pub fn get(&self, u: u32, v: u32) -> f32 {
        self.data[v as usize * self.width as usize + u as usize]
    }
}

fn gaussian_kernel(sigma: f64) -> Vec<f64> {
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.into_iter().map(|v| v / s).collect()
}

/// One pass of a 1-D kernel along rows (`step` 1) or columns (`step` = width) of a
/// `w × h` map, edges clamped.
fn convolve(src: &[f64], dst: &mut [f64], w: usize, h: usize, k: &[f64], along_x: bool) {
    let r = (k.len() / 2) as i64;
    let (len, step) = if along_x { (w, 1) } else { (h, w) };
    for y in 0..h {
        for x in 0..w {
            let pos = if along_x { x } else { y } as i64;
            let base = y * w + x - pos as usize * step;
            dst[y * w + x] = k
                .iter()
                .enumerate()
                .map(|(j, kv)| {
                    let q = (pos + j as i64 - r).clamp(0, len as i64 - 1) as usize;
                    kv * src[base + q * step]
                })
                .sum();
        }
    }
}

/// Separable Gaussian blur with edges clamped.
fn blur(data: &mut [f64], w: usize, h: usize, sigma: f64) {
    if sigma <= 0.0 {
        return;
    }
    let k = gaussian_kernel(sigma);
    let mut tmp = vec![0.0; data.len()];
    convolve(data, &mut tmp, w, h, &k, true);
    convolve(&tmp, data, w, h, &k, false);
}

/// The graspable-area heatmap of `labels` (camera frame) in `frame`'s image: a Gaussian
/// of `kernel_sigma` at each grasp point's projection (the maximum where they overlap),
/// blurred with `blur_sigma`, scaled to a maximum of 1.
pub fn graspable_heatmap(
    frame: &RgbdFrame,
    labels: &GraspSet,
    params: &CenterParams,
) -> Result<Heatmap> {
    params.validate()?;
    let (w, h) = frame.size();
    let (wu, hu) = (w as usize, h as usize);
    let mut map = vec![0.0f64; wu * hu];
    let k = frame.intrinsics();
    let r = (3.0 * params.kernel_sigma).ceil() as i64;
    let two_s2 = 2.0 * params.kernel_sigma * params.kernel_sigma;
    for g in labels.iter() {
        let Some(px) = k.project(&Point3::from(g.translation)) else {
            continue;
        };
        let (cu, cv) = (px.x.round() as i64, px.y.round() as i64);
        for dv in -r..=r {
            for du in -r..=r {
                let (u, v) = (cu + du, cv + dv);
                if u < 0 || v < 0 || u >= i64::from(w) || v >= i64::from(h) {
                    continue;
                }
                let (fu, fv) = (u as f64 - px.x, v as f64 - px.y);
                let val = (-(fu * fu + fv * fv) / two_s2).exp();
                let cell = &mut map[v as usize * wu + u as usize];
                *cell = cell.max(val);
            }
        }
    }
    blur(&mut map, wu, hu, params.blur_sigma);
    let max = map.iter().copied().fold(0.0, f64::max);
    let data = map
        .into_iter()
        .map(|v| if max > 0.0 { (v / max) as f32 } else { 0.0 })
        .collect();
    Ok(Heatmap {
        width: w,
        height: h,
        data,
    })
}

/// Grid-based sampling: in every `grid × grid` cell the strongest pixel, when it reaches
/// `threshold` and has a depth reading, lifted to 3D (camera frame). Cells are visited
/// row by row, so the output is deterministic.
pub fn sample_centers(
    frame: &RgbdFrame,
    heatmap: &Heatmap,
    params: &CenterParams,
) -> Result<Vec<Point3<f64>>> {
    params.validate()?;
    if (heatmap.width, heatmap.height) != frame.size() {
        return Err(Error::SizeMismatch {
            what: "heatmap",
            expected: frame.size(),
            got: (heatmap.width, heatmap.height),
        });
    }
    let want = heatmap.width as usize * heatmap.height as usize;
    if heatmap.data.len() != want {
        return Err(Error::BufferLength {
            what: "heatmap",
            width: heatmap.width,
            height: heatmap.height,
            expected: want,
            got: heatmap.data.len(),
        });
    }
    let g = params.grid;
    let mut out = Vec::new();
    for v0 in (0..heatmap.height).step_by(g as usize) {
        for u0 in (0..heatmap.width).step_by(g as usize) {
            let mut best: Option<(f32, u32, u32)> = None;
            for v in v0..(v0 + g).min(heatmap.height) {
                for u in u0..(u0 + g).min(heatmap.width) {
                    let val = heatmap.get(u, v);
                    if best.is_none_or(|(b, _, _)| val > b) {
                        best = Some((val, u, v));
                    }
                }
            }
            if let Some((val, u, v)) = best
                && f64::from(val) >= params.threshold
                && val > 0.0
                && let Some(p) = frame.point_at(u, v)
            {
                out.push(p);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraIntrinsics;
    use crate::grasp::Grasp;
    use crate::images::{DepthImage, RgbImage};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    fn flat_frame() -> RgbdFrame {
        let k = CameraIntrinsics::new(200.0, 200.0, 80.0, 60.0, 160, 120).expect("k");
        let depth = DepthImage::new(160, 120, vec![0.5; 160 * 120]).expect("depth");
        RgbdFrame::new(
            RgbImage::filled(160, 120, [0, 0, 0]).expect("rgb"),
            depth,
            k,
        )
        .expect("frame")
    }

    fn label_at(p: Point3<f64>) -> Grasp {
        let pose = Isometry3::from_parts(Translation3::from(p.coords), UnitQuaternion::identity());
        Grasp::from_pose(&pose, 0.05, 0.02, 1.0)
    }

    #[test]
    fn heatmap_peaks_at_the_labels_and_centres_land_near_them() {
        let frame = flat_frame();
        let k = frame.intrinsics();
        // two labels, projecting to (100, 60) and (40, 90)
        let a = k.deproject(100.0, 60.0, 0.5);
        let b = k.deproject(40.0, 90.0, 0.5);
        let labels = GraspSet::from(vec![label_at(a), label_at(b)]);
        let params = CenterParams::default();
        let map = graspable_heatmap(&frame, &labels, &params).expect("map");
        let max = map.data.iter().copied().fold(0.0f32, f32::max);
        assert!((max - 1.0).abs() < 1e-6);
        assert!(map.get(100, 60) > 0.9 && map.get(40, 90) > 0.9);
        assert!(map.get(5, 5) < 1e-3, "far from labels");
        let centers = sample_centers(&frame, &map, &params).expect("centres");
        assert!(!centers.is_empty());
        // every centre lies within a few cm of a label, and each label got one nearby
        for c in &centers {
            let d = (c - a).norm().min((c - b).norm());
            assert!(d < 0.04, "centre {c:?} is {d} m from both labels");
        }
        for l in [a, b] {
            assert!(
                centers.iter().any(|c| (c - l).norm() < 0.01),
                "no centre near {l:?}"
            );
        }
        // deterministic
        assert_eq!(
            sample_centers(&frame, &map, &params).expect("again"),
            centers
        );
    }

    #[test]
    fn no_labels_no_centres_and_bad_params_are_errors() {
        let frame = flat_frame();
        let params = CenterParams::default();
        let map = graspable_heatmap(&frame, &GraspSet::new(), &params).expect("map");
        assert!(map.data.iter().all(|&v| v == 0.0));
        assert!(
            sample_centers(&frame, &map, &params)
                .expect("ok")
                .is_empty()
        );
        let bad = CenterParams {
            grid: 0,
            ..CenterParams::default()
        };
        assert!(matches!(
            graspable_heatmap(&frame, &GraspSet::new(), &bad),
            Err(Error::InvalidArgument { .. })
        ));
        let small = Heatmap {
            width: 2,
            height: 2,
            data: vec![0.0; 4],
        };
        assert!(matches!(
            sample_centers(&frame, &small, &params),
            Err(Error::SizeMismatch { .. })
        ));
        let (w, h) = frame.size();
        let short = Heatmap {
            width: w,
            height: h,
            data: vec![0.5; 10],
        };
        assert!(matches!(
            sample_centers(&frame, &short, &params),
            Err(Error::BufferLength { .. })
        ));
        for sigma in [f64::INFINITY, 1e12, f64::NAN] {
            for bad in [
                CenterParams {
                    blur_sigma: sigma,
                    ..CenterParams::default()
                },
                CenterParams {
                    kernel_sigma: sigma,
                    ..CenterParams::default()
                },
            ] {
                let err = graspable_heatmap(&frame, &GraspSet::new(), &bad).expect_err("sigma");
                assert!(err.to_string().contains("sigma"), "{err}");
            }
        }
    }
}
