//! A depth-camera sensor model on top of the noise-free renderer, and camera views on a
//! cap above the table.
//!
//! Depth, in this order:
//! 1. **drop-out at depth edges**: a pixel whose 3 × 3 neighbourhood spans a jump larger
//!    than `edge_jump` (or touches a pixel without depth) is lost with probability
//!    `edge_dropout` — structured-light and stereo sensors lose exactly these;
//! 2. **holes**: `holes_per_megapixel` random discs of radius 1–`max_hole_radius` px lose
//!    their depth;
//! 3. **axial noise** growing with the square of the distance, `σ(z) = σ₀ + k (z − z₀)²`
//!    (Nguyen et al.'s Kinect model, σ₀ = 1.2 mm, k = 1.9 mm/m², z₀ = 0.4 m by default);
//! 4. **quantisation** to `quantum` (1 mm, as the uint16 millimetre PNGs store it).
//!
//! Colour gets zero-mean Gaussian noise per channel (`color_sigma`, in 8-bit units).
//! Labels are not changed: they say which object each pixel shows, with or without depth.

use nalgebra::{Isometry3, Point3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tog_core::{DepthImage, Result, RgbImage, RgbdFrame};

/// Parameters of the sensor model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorModel {
    /// Axial noise at `noise_z0`, metres.
    pub noise_sigma0: f64,
    /// Growth of the axial noise with `(z − z0)²`, metres per square metre.
    pub noise_quadratic: f64,
    /// Depth at which the noise is smallest, metres.
    pub noise_z0: f64,
    /// Depth jump that makes a pixel an edge pixel, metres.
    pub edge_jump: f64,
    /// Probability that an edge pixel loses its depth.
    pub edge_dropout: f64,
    /// Random holes per million pixels.
    pub holes_per_megapixel: f64,
    /// Largest hole radius, pixels.
    pub max_hole_radius: u32,
    /// Depth resolution, metres.
    pub quantum: f64,
    /// Colour noise standard deviation, 8-bit units.
    pub color_sigma: f64,
}

impl Default for SensorModel {
    fn default() -> Self {
        Self {
            noise_sigma0: 0.0012,
            noise_quadratic: 0.0019,
            noise_z0: 0.4,
            edge_jump: 0.01,
            edge_dropout: 0.5,
            holes_per_megapixel: 60.0,
            max_hole_radius: 3,
            quantum: 0.001,
            color_sigma: 3.0,
        }
    }
}

impl SensorModel {
    /// A model that changes nothing (exact depth and colour).
    pub fn ideal() -> Self {
        Self {
            noise_sigma0: 0.0,
            noise_quadratic: 0.0,
            edge_dropout: 0.0,
            holes_per_megapixel: 0.0,
            quantum: 0.0,
            color_sigma: 0.0,
            ..Self::default()
        }
    }

    /// Axial noise standard deviation at depth `z`, metres.
    pub fn sigma(&self, z: f64) -> f64 {
        self.noise_sigma0 + self.noise_quadratic * (z - self.noise_z0).powi(2)
    }

    /// The frame as this sensor would see it; deterministic for a given seed.
    pub fn apply(&self, frame: &RgbdFrame, seed: u64) -> Result<RgbdFrame> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5e45_0a11_0000_0000);
        let (w, h) = frame.size();
        let src = frame.depth();
        let mut depth = src.as_slice().to_vec();
        // 1. edges
        if self.edge_dropout > 0.0 {
            for v in 0..h {
                for u in 0..w {
                    let Some(z) = src.get(u, v) else { continue };
                    let mut edge = false;
                    'nb: for dv in -1i64..=1 {
                        for du in -1i64..=1 {
                            let (nu, nv) = (i64::from(u) + du, i64::from(v) + dv);
                            if nu < 0 || nv < 0 || nu >= i64::from(w) || nv >= i64::from(h) {
                                continue;
                            }
                            match src.get(nu as u32, nv as u32) {
                                Some(zn) if f64::from((zn - z).abs()) <= self.edge_jump => {}
                                _ => {
                                    edge = true;
                                    break 'nb;
                                }
                            }
                        }
                    }
                    if edge && rng.random_bool(self.edge_dropout.clamp(0.0, 1.0)) {
                        depth[v as usize * w as usize + u as usize] = 0.0;
                    }
                }
            }
        }
        // 2. holes
        let n_holes =
            (self.holes_per_megapixel * f64::from(w) * f64::from(h) / 1e6).round() as usize;
        for _ in 0..n_holes {
            let (cu, cv) = (rng.random_range(0..w) as i64, rng.random_range(0..h) as i64);
            let r = i64::from(rng.random_range(1..=self.max_hole_radius.max(1)));
            for v in (cv - r).max(0)..=(cv + r).min(i64::from(h) - 1) {
                for u in (cu - r).max(0)..=(cu + r).min(i64::from(w) - 1) {
                    if (u - cu).pow(2) + (v - cv).pow(2) <= r * r {
                        depth[v as usize * w as usize + u as usize] = 0.0;
                    }
                }
            }
        }
        // 3. axial noise, 4. quantisation
        for d in &mut depth {
            if *d <= 0.0 {
                continue;
            }
            let z = f64::from(*d);
            let sigma = self.sigma(z);
            let mut noisy = if sigma > 0.0 {
                z + sigma * standard_normal(&mut rng)
            } else {
                z
            };
            if self.quantum > 0.0 {
                noisy = (noisy / self.quantum).round() * self.quantum;
            }
            *d = noisy.max(0.0) as f32;
        }
        let mut rgb = frame.rgb().as_bytes().to_vec();
        if self.color_sigma > 0.0 {
            for c in &mut rgb {
                let x = f64::from(*c) + self.color_sigma * standard_normal(&mut rng);
                *c = x.round().clamp(0.0, 255.0) as u8;
            }
        }
        let mut out = RgbdFrame::new(
            RgbImage::new(w, h, rgb)?,
            DepthImage::from_metres_lossy(w, h, depth)?,
            *frame.intrinsics(),
        )?;
        if let Some(t) = frame.camera_to_base() {
            out = out.with_camera_to_base(*t);
        }
        Ok(out)
    }
}

/// A standard normal sample (Box–Muller; portable across machines, unlike platform libm
/// differences in fancier samplers).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Where views are taken from: a cap above the table looking at its centre.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CapParams {
    /// Distance from the camera to the look-at point, metres.
    pub distance: f64,
    /// Angles between the optical axis and the vertical covered by the cap, degrees.
    pub tilt_deg: (f64, f64),
}

impl Default for CapParams {
    fn default() -> Self {
        Self {
            distance: 0.65,
            tilt_deg: (15.0, 45.0),
        }
    }
}

/// `n` camera poses `T_table←camera` spread evenly over the cap (a golden-angle spiral
/// from the least to the most tilted), all looking at the table centre. View 0 is the
/// least tilted.
pub fn cap_views(n: usize, params: &CapParams) -> Vec<Isometry3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let t = if n > 1 {
                i as f64 / (n - 1) as f64
            } else {
                0.0
            };
            let (lo, hi) = (
                params.tilt_deg.0.to_radians(),
                params.tilt_deg.1.to_radians(),
            );
            // equal area on the cap: interpolate cos(tilt)
            let cos_tilt = lo.cos() + t * (hi.cos() - lo.cos());
            let tilt = cos_tilt.clamp(-1.0, 1.0).acos();
            let azimuth = i as f64 * golden;
            let eye = Point3::new(
                params.distance * tilt.sin() * azimuth.cos(),
                params.distance * tilt.sin() * azimuth.sin(),
                params.distance * tilt.cos(),
            );
            tog_core::geometry::look_at(&eye, &Point3::origin())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::render;
    use crate::scene::{SceneParams, TabletopScene, ViewParams, sample_camera_pose};
    use tog_core::CameraIntrinsics;

    fn frame() -> RgbdFrame {
        let scene = TabletopScene::generate(4, &SceneParams::default()).expect("valid");
        let k = CameraIntrinsics::graspnet_realsense()
            .scaled(320, 180)
            .expect("valid");
        render(
            &scene,
            &k,
            &sample_camera_pose(4, &ViewParams::default()).expect("valid view params"),
        )
        .expect("renders")
        .frame
    }

    #[test]
    fn noise_grows_with_depth_and_is_quantised() {
        let m = SensorModel::default();
        assert!((m.sigma(1.2) - 0.002416).abs() < 1e-9, "{}", m.sigma(1.2));
        assert!(m.sigma(2.0) > 2.0 * m.sigma(1.2) && m.sigma(0.8) > m.sigma(0.6));
        let f = frame();
        let noisy = SensorModel {
            edge_dropout: 0.0,
            holes_per_megapixel: 0.0,
            ..m
        }
        .apply(&f, 1)
        .expect("valid");
        let (mut n, mut sum2) = (0usize, 0.0);
        for (a, b) in noisy.depth().as_slice().iter().zip(f.depth().as_slice()) {
            if *b > 0.0 {
                let mm = f64::from(*a) * 1e3;
                assert!((mm - mm.round()).abs() < 1e-3, "quantised to 1 mm");
                sum2 += f64::from(a - b).powi(2);
                n += 1;
            }
        }
        let rms = (sum2 / n as f64).sqrt();
        // σ ≈ 1.3 mm at 0.6 m, plus the quantisation's 0.29 mm
        assert!((0.0008..0.003).contains(&rms), "rms {rms}");
    }

    #[test]
    fn edges_lose_depth_and_the_same_seed_gives_the_same_frame() {
        let f = frame();
        let m = SensorModel::default();
        let a = m.apply(&f, 7).expect("valid");
        let b = m.apply(&f, 7).expect("valid");
        assert_eq!(a.depth(), b.depth());
        assert_eq!(a.rgb(), b.rgb());
        assert!(a.depth().valid_count() < f.depth().valid_count());
        assert_eq!(
            SensorModel::ideal().apply(&f, 7).expect("valid").depth(),
            f.depth()
        );
    }

    #[test]
    fn cap_views_cover_the_cap_and_look_at_the_table() {
        let views = cap_views(16, &CapParams::default());
        assert_eq!(views.len(), 16);
        for v in &views {
            let axis = v.rotation * nalgebra::Vector3::z();
            let to_centre = (-v.translation.vector).normalize();
            assert!((axis - to_centre).norm() < 1e-9);
            let tilt = (-axis.z).acos().to_degrees();
            assert!((14.99..=45.01).contains(&tilt), "tilt {tilt}");
        }
        let first = (-(views[0].rotation * nalgebra::Vector3::z()).z)
            .acos()
            .to_degrees();
        assert!((first - 15.0).abs() < 1e-6);
    }
}
