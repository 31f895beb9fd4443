//! TOGNet's region-focal grasp representation `(Δt, θ, β, γ, w)` (the paper's
//! Sec. "Region-focal Grasp Detection"), in the HGGD / RNGNet convention:
//!
//! - the **base frame** of a region looks along the camera's +z: approach `a = (0, 0, 1)`,
//!   closing direction `c = (cos θ, sin θ, 0)` in the image plane, height `a × c`, so
//!   `R_θ = [a, c, a × c]`;
//! - the grasp rotation is `R = R_θ · Rz(γ) · Ry(β)` (graspnet columns: approach,
//!   closing, height), with `θ ∈ [−π/2, π/2)` and `β, γ ∈ [−π/2, π/2]`. A parallel-jaw
//!   grasp is the same after turning 180° about its approach, so `θ ≡ θ + π` (with
//!   `γ → −γ`); encoding picks the representative with `θ` in range;
//! - the grasp point is the region centre plus `Δt`, each axis in `[−2 cm, 2 cm]`.
//!
//! Only approaches with a non-negative camera-z component (into the scene) have a
//! representation; [`encode`] returns `None` for the others. [`decode`] drops grasps
//! with `|γ| ≥ 60°` (nearly sideways to the image plane, as RNGNet does).
//!
//! The heads' targets: θ as one of [`THETA_BINS`] bins plus a residual in bin widths
//! ([`theta_to_bin`], [`bin_to_theta`]); (γ, β) as one of 7 × 7 anchors
//! ([`OrientationAnchors`], index `γ + 7 β`), initialised at `k·π/7` (0, ±25.7°, ±51.4°,
//! ±77.1°) and refined to the labels' distribution by Lloyd steps.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::grasp::Grasp;

/// Bins of the in-plane angle θ over `[−π/2, π/2)`.
pub const THETA_BINS: usize = 6;
/// Anchors per orientation angle (γ and β).
pub const ANCHORS_PER_AXIS: usize = 7;
/// Default largest position offset from the region centre per axis, metres: the
/// paper's region-focal radius r = 2 cm. A model trained on another radius stores its
/// own in [`super::TogNetConfig::max_offset`].
pub const MAX_OFFSET: f64 = 0.02;
/// Decoded grasps with `|γ|` at or above this are dropped, radians (60°).
pub const MAX_GAMMA: f64 = PI / 3.0;

/// One grasp relative to a region centre.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocalGrasp {
    /// Grasp point minus region centre, camera axes, metres (each within the region's
    /// largest offset, [`MAX_OFFSET`] by default).
    pub offset: Vector3<f64>,
    /// In-plane angle of the closing direction, radians in `[−π/2, π/2)`.
    pub theta: f64,
    /// Rotation about the closing axis (tilts the approach), radians.
    pub beta: f64,
    /// Rotation about the height axis (tilts the closing direction out of the image
    /// plane), radians.
    pub gamma: f64,
    /// Opening width, metres.
    pub width: f64,
}

/// `R_θ`: the base frame of in-plane angle θ.
pub fn base_frame(theta: f64) -> Matrix3<f64> {
    let (s, c) = theta.sin_cos();
    Matrix3::new(0.0, c, -s, 0.0, s, c, 1.0, 0.0, 0.0)
}

/// `R_θ · Rz(γ) · Ry(β)`.
pub fn rotation_of(theta: f64, beta: f64, gamma: f64) -> Matrix3<f64> {
    base_frame(theta)
        * Rotation3::from_axis_angle(&Vector3::z_axis(), gamma).matrix()
        * Rotation3::from_axis_angle(&Vector3::y_axis(), beta).matrix()
}

/// Wraps an angle into `[−π/2, π/2)`.
fn wrap_half(theta: f64) -> f64 {
    let t = (theta + FRAC_PI_2).rem_euclid(PI) - FRAC_PI_2;
    // rem_euclid can return PI itself for values a hair below a multiple of PI
    if t >= FRAC_PI_2 { t - PI } else { t }
}

/// The representation of `grasp` relative to `center` (camera frame), or `None` when
/// the approach points towards the camera or the grasp point is more than `max_offset`
/// (metres, [`MAX_OFFSET`] in the paper) from the centre along an axis.
pub fn encode(grasp: &Grasp, center: &Point3<f64>, max_offset: f64) -> Option<LocalGrasp> {
    let offset = grasp.translation - center.coords;
    if offset.iter().any(|v| v.abs() > max_offset) {
        return None;
    }
    let r = grasp.rotation;
    if r[(2, 0)] < 0.0 {
        return None;
    }
    let closing = r.column(1).into_owned();
    let gamma0 = (-closing.z).clamp(-1.0, 1.0).asin();
    let theta0 = closing.y.atan2(closing.x);
    // θ ≡ θ + π with γ → −γ (the grasp turned 180° about its approach)
    let (theta, gamma, rot) = if (-FRAC_PI_2..FRAC_PI_2).contains(&theta0) {
        (theta0, gamma0, r)
    } else {
        let flip = Rotation3::from_axis_angle(&Vector3::x_axis(), PI);
        (wrap_half(theta0 + PI), -gamma0, r * flip.matrix())
    };
    // approach in the base frame: (cos γ cos β, sin γ cos β, −sin β)
    let v = base_frame(theta).transpose() * rot.column(0);
    let beta = (-v.z).atan2((v.x * v.x + v.y * v.y).sqrt());
    Some(LocalGrasp {
        offset,
        theta,
        beta,
        gamma,
        width: grasp.width,
    })
}

/// The camera-frame grasp of `local` at `center` with graspnet `depth`, the offset
/// clipped to ±`max_offset`; `None` when `|γ| ≥ 60°` or `max_offset` is not a
/// non-negative number.
pub fn decode(
    local: &LocalGrasp,
    center: &Point3<f64>,
    depth: f64,
    score: f64,
    max_offset: f64,
) -> Option<Grasp> {
    if local.gamma.abs() >= MAX_GAMMA || max_offset.is_nan() || max_offset < 0.0 {
        return None;
    }
    let offset = local.offset.map(|v| v.clamp(-max_offset, max_offset));
    Some(Grasp {
        score,
        width: local.width,
        height: Grasp::DEFAULT_HEIGHT,
        depth,
        rotation: rotation_of(wrap_half(local.theta), local.beta, local.gamma),
        translation: center.coords + offset,
        object_id: -1,
    })
}

/// θ → (bin, residual in bin widths from the bin's centre, in `[−0.5, 0.5)`).
pub fn theta_to_bin(theta: f64) -> (usize, f64) {
    let width = PI / THETA_BINS as f64;
    let u = (wrap_half(theta) + FRAC_PI_2) / width;
    let bin = (u.floor() as usize).min(THETA_BINS - 1);
    (bin, u - bin as f64 - 0.5)
}

/// (bin, residual) → θ, the inverse of [`theta_to_bin`].
pub fn bin_to_theta(bin: usize, residual: f64) -> f64 {
    let width = PI / THETA_BINS as f64;
    wrap_half(-FRAC_PI_2 + (bin as f64 + 0.5 + residual) * width)
}

/// The 7 × 7 (γ, β) anchors of the Orientation head.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OrientationAnchors {
    /// γ anchors, radians, ascending.
    pub gamma: [f64; ANCHORS_PER_AXIS],
    /// β anchors, radians, ascending.
    pub beta: [f64; ANCHORS_PER_AXIS],
}

impl Default for OrientationAnchors {
    /// `k·π/7` for k = −3..3 on both axes.
    fn default() -> Self {
        let a = std::array::from_fn(|i| (i as f64 - 3.0) * PI / ANCHORS_PER_AXIS as f64);
        Self { gamma: a, beta: a }
    }
}

fn nearest(anchors: &[f64; ANCHORS_PER_AXIS], v: f64) -> usize {
    let mut best = 0;
    for (i, a) in anchors.iter().enumerate() {
        if (a - v).abs() < (anchors[best] - v).abs() {
            best = i;
        }
    }
    best
}

impl OrientationAnchors {
    /// Index `γ + 7 β` of the anchor nearest to (γ, β), axis by axis.
    pub fn index_of(&self, gamma: f64, beta: f64) -> usize {
        nearest(&self.gamma, gamma) + ANCHORS_PER_AXIS * nearest(&self.beta, beta)
    }

    /// The (γ, β) of anchor `index` (`None` past 48).
    pub fn angles(&self, index: usize) -> Option<(f64, f64)> {
        (index < ANCHORS_PER_AXIS * ANCHORS_PER_AXIS).then(|| {
            (
                self.gamma[index % ANCHORS_PER_AXIS],
                self.beta[index / ANCHORS_PER_AXIS],
            )
        })
    }

    /// `steps` Lloyd iterations (1-D k-means per axis) on labelled (γ, β) pairs, as HGGD
    /// refines its anchors to the training labels; an anchor no label is nearest to
    /// stays where it is. Returns how far the anchors moved in the last step, radians.
    pub fn refine(&mut self, samples: &[(f64, f64)], steps: usize) -> f64 {
        let mut moved = 0.0;
        for _ in 0..steps {
            moved = 0.0;
            for axis in 0..2 {
                let anchors = if axis == 0 {
                    &mut self.gamma
                } else {
                    &mut self.beta
                };
                let mut sum = [0.0; ANCHORS_PER_AXIS];
                let mut count = [0usize; ANCHORS_PER_AXIS];
                for &(g, b) in samples {
                    let v = if axis == 0 { g } else { b };
                    if !v.is_finite() {
                        continue;
                    }
                    let i = nearest(anchors, v);
                    sum[i] += v;
                    count[i] += 1;
                }
                for i in 0..ANCHORS_PER_AXIS {
                    if count[i] > 0 {
                        let new = sum[i] / count[i] as f64;
                        moved = f64::max(moved, (new - anchors[i]).abs());
                        anchors[i] = new;
                    }
                }
                anchors.sort_by(f64::total_cmp);
            }
        }
        moved
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn grasp(rotation: Matrix3<f64>, t: Vector3<f64>) -> Grasp {
        Grasp {
            score: 1.0,
            width: 0.05,
            height: Grasp::DEFAULT_HEIGHT,
            depth: 0.02,
            rotation,
            translation: t,
            object_id: -1,
        }
    }

    /// The same grasp: equal up to the 180° turn about the approach.
    fn same_grasp(a: &Matrix3<f64>, b: &Matrix3<f64>) -> bool {
        let flip = Rotation3::from_axis_angle(&Vector3::x_axis(), PI);
        (a - b).amax() < 1e-9 || (a - b * flip.matrix()).amax() < 1e-9
    }

    proptest! {
        #[test]
        fn decode_then_encode_is_identity(
            theta in -FRAC_PI_2..FRAC_PI_2,
            beta in -1.5f64..1.5,
            gamma in -1.04f64..1.04,
            off in proptest::array::uniform3(-0.02f64..0.02),
        ) {
            let center = Point3::new(0.05, -0.02, 0.6);
            let local = LocalGrasp { offset: Vector3::from(off), theta, beta, gamma, width: 0.05 };
            let g = decode(&local, &center, 0.02, 0.5, MAX_OFFSET).expect("|γ| < 60°");
            prop_assert!((g.rotation.transpose() * g.rotation - Matrix3::identity()).amax() < 1e-12);
            prop_assert!((g.rotation.determinant() - 1.0).abs() < 1e-12);
            let back = encode(&g, &center, MAX_OFFSET).expect("approach into the scene");
            prop_assert!((back.theta - theta).abs() < 1e-9, "{back:?}");
            prop_assert!((back.beta - beta).abs() < 1e-9, "{back:?}");
            prop_assert!((back.gamma - gamma).abs() < 1e-9, "{back:?}");
            prop_assert!((back.offset - local.offset).amax() < 1e-12);
        }

        #[test]
        fn encode_then_decode_gives_the_same_grasp(
            axis in proptest::array::uniform3(-1.0f64..1.0),
            angle in 0.0f64..PI,
        ) {
            let r = Rotation3::from_scaled_axis(Vector3::from(axis).normalize() * angle);
            let r = r.matrix().into_owned();
            let center = Point3::new(0.0, 0.0, 0.5);
            let g = grasp(r, center.coords);
            match encode(&g, &center, MAX_OFFSET) {
                None => prop_assert!(r[(2, 0)] < 0.0),
                Some(l) => {
                    prop_assert!((-FRAC_PI_2..FRAC_PI_2).contains(&l.theta));
                    let rebuilt = rotation_of(l.theta, l.beta, l.gamma);
                    prop_assert!(same_grasp(&rebuilt, &r), "{l:?}");
                }
            }
        }

        #[test]
        fn theta_bins_round_trip(theta in -FRAC_PI_2..FRAC_PI_2) {
            let (bin, res) = theta_to_bin(theta);
            prop_assert!(bin < THETA_BINS);
            prop_assert!((-0.5..0.5).contains(&res));
            prop_assert!((bin_to_theta(bin, res) - theta).abs() < 1e-12);
        }
    }

    #[test]
    fn top_down_grasp_is_all_zeros() {
        // approach along camera z, closing along camera x
        let r = base_frame(0.0);
        assert_eq!(r.column(0).into_owned(), Vector3::z());
        let l = encode(
            &grasp(r, Vector3::new(0.0, 0.0, 0.5)),
            &Point3::new(0.0, 0.0, 0.5),
            MAX_OFFSET,
        )
        .expect("representable");
        assert!(l.theta.abs() < 1e-12 && l.beta.abs() < 1e-12 && l.gamma.abs() < 1e-12);
        // the flipped grasp (closing along −x) is the same grasp, θ stays in range
        let flipped = r * Rotation3::from_axis_angle(&Vector3::x_axis(), PI).matrix();
        let l2 = encode(
            &grasp(flipped, Vector3::zeros()),
            &Point3::origin(),
            MAX_OFFSET,
        )
        .expect("ok");
        assert!(l2.theta.abs() < 1e-12, "{l2:?}");
    }

    #[test]
    fn out_of_range_grasps_are_refused() {
        let c = Point3::new(0.0, 0.0, 0.5);
        // approach towards the camera
        let towards = rotation_of(0.0, PI, 0.0);
        assert!(encode(&grasp(towards, c.coords), &c, MAX_OFFSET).is_none());
        // 3 cm from the centre
        let far = grasp(base_frame(0.3), c.coords + Vector3::new(0.03, 0.0, 0.0));
        assert!(encode(&far, &c, MAX_OFFSET).is_none());
        // ... but inside a 4 cm region
        assert!(encode(&far, &c, 0.04).is_some());
        // |γ| ≥ 60° is dropped on decoding, offsets are clipped
        let mut l = LocalGrasp {
            offset: Vector3::new(0.05, 0.0, 0.0),
            theta: 0.0,
            beta: 0.0,
            gamma: 1.1,
            width: 0.04,
        };
        assert!(decode(&l, &c, 0.02, 1.0, MAX_OFFSET).is_none());
        l.gamma = 0.2;
        let g = decode(&l, &c, 0.02, 1.0, MAX_OFFSET).expect("kept");
        assert!((g.translation.x - 0.02).abs() < 1e-15);
        let g = decode(&l, &c, 0.02, 1.0, 0.04).expect("kept");
        assert!((g.translation.x - 0.04).abs() < 1e-15);
    }

    #[test]
    fn anchors_start_at_multiples_of_pi_over_7_and_refine_towards_labels() {
        let mut a = OrientationAnchors::default();
        assert!((a.gamma[6] - 3.0 * PI / 7.0).abs() < 1e-12);
        assert!((a.beta[4].to_degrees() - 25.714_285).abs() < 1e-5);
        assert_eq!(a.index_of(0.0, 0.0), 3 + 7 * 3);
        assert_eq!(a.angles(3 + 7 * 3), Some((0.0, 0.0)));
        assert_eq!(a.angles(49), None);
        // labels at γ = 0.3 and −0.05: the anchors nearest to them (25.7° and 0) move
        // onto them
        let samples: Vec<(f64, f64)> = (0..100)
            .map(|i| {
                let v = if i % 2 == 0 { 0.3 } else { -0.05 };
                (v, 0.5 * v)
            })
            .collect();
        let moved = a.refine(&samples, 10);
        assert!(moved < 1e-12, "converged");
        assert!(a.gamma.windows(2).all(|w| w[0] <= w[1]));
        assert!((a.gamma[4] - 0.3).abs() < 1e-12, "{:?}", a.gamma);
        assert!((a.gamma[3] + 0.05).abs() < 1e-12, "{:?}", a.gamma);
        // anchors without labels stay
        assert!((a.gamma[0] + 3.0 * PI / 7.0).abs() < 1e-12);
    }
}
