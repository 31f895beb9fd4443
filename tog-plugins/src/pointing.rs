//! The pointing plugin: a pointing hand (or a ray already found) designates the first
//! object the index finger's line meets.
//!
//! 1. **Hand** ([`Cue::Gesture`]): a [`HandLandmarker`] reads the hands in the RGB image
//!    (MediaPipe's models by default, feature `mediapipe`; any implementation of the
//!    trait, e.g. [`crate::hands::FixedLandmarks`] with keypoints from your own tracker).
//!    The first hand whose presence is at least `min_presence` points; none is
//!    [`Error::NoHand`].
//! 2. **Ray**: the index finger's MCP, PIP, DIP and TIP landmarks are lifted to 3D with a
//!    robust depth (a low quantile, the lower quartile by default, of the valid readings
//!    in a `(2r+1)²` window around each: the finger is in front of what lies behind its
//!    silhouette), a 3D line is fitted to them by SVD (faer), oriented from the knuckle
//!    to the tip and started at the tip. When the fit is poor (`max_fit_rms`) the
//!    keypoint whose removal fits best is dropped: a reading that fell on the background. A [`Cue::Ray`] skips steps 1–2.
//! 3. **Hit**: the scene points beyond the fingertip (`min_beyond_tip`), within the
//!    widening tube `max_angle_deg` around the ray, not on the hand (farther than
//!    `hand_clearance` from its lifted landmarks) and not on the support plane are the
//!    candidates; the hit is the nearest run of `min_hit_points` candidates along the ray
//!    (within `hit_depth`), which ignores isolated noise. No such run is
//!    [`Error::RayMiss`].
//! 4. **Target**: the object's surface segment grown from the hit point, with region
//!    centres near it (as the click plugin does).
//!
//! The confidence is `1 − angle / max_angle` for the angle between the ray and the hit
//! point seen from the fingertip; the label reports the angle and the distance.

use std::sync::Arc;

use nalgebra::{Point2, Point3, Unit, Vector3};
use serde::{Deserialize, Serialize};
use tog_core::{Error, PlaneParams, PointCloud, Result, RgbdFrame, Target};
use tog_guidance::segment::SegmentParams;
use tog_guidance::{Cue, CueKind, DEFAULT_REGION_CENTRES, Guidance, unsupported};

use crate::hands::{HandLandmarker, INDEX_FINGER};
use crate::surface::{SurfaceTarget, support_plane};

/// Configuration of [`PointingGuidance`] (TOML keys = field names; all optional).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PointingConfig {
    /// Depth of a landmark: a low quantile of the valid readings within this many
    /// pixels ...
    pub depth_window_px: u32,
    /// ... this quantile (0.5 = the median; lower prefers the nearer surface, the finger
    /// in front of what is behind it, at the fingertip's silhouette edge).
    pub depth_quantile: f64,
    /// When the index finger's four lifted keypoints are farther than this from their
    /// fitted line (RMS, metres), the one whose removal fits best is dropped (a keypoint
    /// whose depth reading fell on the background).
    pub max_fit_rms: f64,
    /// Hands below this landmark presence are ignored.
    pub min_presence: f64,
    /// Half-angle of the cone around the ray that counts as hit, degrees.
    pub max_angle_deg: f64,
    /// Hits start this far beyond the fingertip along the ray, metres.
    pub min_beyond_tip: f64,
    /// Hits end this far along the ray, metres.
    pub max_range: f64,
    /// Points closer than this to a lifted hand landmark belong to the hand, metres.
    pub hand_clearance: f64,
    /// A hit needs this many candidate points ...
    pub min_hit_points: usize,
    /// ... within this depth along the ray, metres.
    pub hit_depth: f64,
    /// Region centres to sample.
    pub num_seeds: usize,
    /// Seeds lie within this distance of the hit point, metres.
    pub seed_radius: f64,
    /// Surface segmentation of the hit object.
    pub segment: SegmentParams,
    /// Ignore the dominant (support) plane as a hit and as part of the target.
    pub exclude_support_plane: bool,
    /// Support-plane fitting.
    pub plane: PlaneParams,
}

impl Default for PointingConfig {
    fn default() -> Self {
        Self {
            depth_window_px: 3,
            depth_quantile: 0.25,
            max_fit_rms: 0.004,
            min_presence: 0.5,
            max_angle_deg: 10.0,
            min_beyond_tip: 0.03,
            max_range: 3.0,
            hand_clearance: 0.03,
            min_hit_points: 8,
            hit_depth: 0.02,
            num_seeds: DEFAULT_REGION_CENTRES,
            seed_radius: 0.03,
            segment: SegmentParams::default(),
            exclude_support_plane: true,
            plane: PlaneParams {
                threshold: 0.006,
                ..PlaneParams::default()
            },
        }
    }
}

impl PointingConfig {
    fn validate(&self) -> Result<()> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let ok = positive(self.max_angle_deg)
            && self.max_angle_deg < 90.0
            && self.min_beyond_tip.is_finite()
            && self.min_beyond_tip >= 0.0
            && positive(self.max_range)
            && self.hand_clearance.is_finite()
            && self.hand_clearance >= 0.0
            && self.min_hit_points > 0
            && positive(self.hit_depth)
            && self.num_seeds > 0
            && positive(self.seed_radius)
            && (0.0..=1.0).contains(&self.min_presence)
            && (0.0..=1.0).contains(&self.depth_quantile)
            && self.max_fit_rms.is_finite()
            && self.max_fit_rms >= 0.0;
        let config_error = |reason: String| Error::Config {
            plugin: "pointing".into(),
            reason,
        };
        if !ok {
            return Err(config_error(format!(
                "max_angle_deg must be in (0, 90), distances finite and >= 0 (max_range, hit_depth, seed_radius > 0), min_hit_points and num_seeds >= 1, min_presence in [0, 1]; got {self:?}"
            )));
        }
        self.segment
            .validate()
            .map_err(|e| config_error(format!("segment: {e}")))?;
        if self.exclude_support_plane {
            self.plane
                .validate()
                .map_err(|e| config_error(format!("plane: {e}")))?;
        }
        Ok(())
    }
}

/// A pointing ray in the camera frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointingRay {
    /// Start (the fingertip on the fitted line), metres.
    pub origin: Point3<f64>,
    /// Direction, knuckle → tip.
    pub direction: Unit<Vector3<f64>>,
    /// RMS distance of the lifted keypoints from the line, metres (0 for a given ray).
    pub fit_rms: f64,
}

/// Where a ray meets the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Index of the hit point in the frame's cloud.
    pub index: usize,
    /// The hit point, metres.
    pub point: Point3<f64>,
    /// Distance from the ray's origin along the ray, metres.
    pub distance: f64,
    /// Angle between the ray and the hit point seen from the origin, radians.
    pub angle: f64,
}

/// The depth at `(u, v)`: the median of the valid readings within `r` pixels, metres.
pub fn robust_depth(frame: &RgbdFrame, px: &Point2<f64>, r: u32) -> Option<f64> {
    depth_quantile(frame, px, r, 0.5)
}

/// The `q`-quantile (`[0, 1]`) of the valid depth readings within `r` pixels of
/// `(u, v)`, metres; `None` when there is none or `px` is outside the image.
pub fn depth_quantile(frame: &RgbdFrame, px: &Point2<f64>, r: u32, q: f64) -> Option<f64> {
    let (w, h) = frame.size();
    if !(px.x.is_finite() && px.y.is_finite()) {
        return None;
    }
    let (cu, cv) = (px.x.round(), px.y.round());
    if cu < 0.0 || cv < 0.0 || cu >= f64::from(w) || cv >= f64::from(h) {
        return None;
    }
    let (cu, cv) = (cu as i64, cv as i64);
    let r = i64::from(r);
    let mut values: Vec<f32> = Vec::new();
    for v in (cv - r).max(0)..=(cv + r).min(i64::from(h) - 1) {
        for u in (cu - r).max(0)..=(cu + r).min(i64::from(w) - 1) {
            if let Some(d) = frame.depth().get(u as u32, v as u32) {
                values.push(d);
            }
        }
    }
    if values.is_empty() {
        return None;
    }
    values.sort_by(f32::total_cmp);
    let k = ((values.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    Some(f64::from(values[k]))
}

/// The least-squares 3D line through `points` (at least 2): centroid and principal
/// direction by SVD of the centred points (faer), with the RMS distance of the points
/// from the line. The direction points from the first point towards the last.
pub fn fit_line(points: &[Point3<f64>]) -> Option<(Point3<f64>, Unit<Vector3<f64>>, f64)> {
    if points.len() < 2
        || points
            .iter()
            .any(|p| !p.coords.iter().all(|v| v.is_finite()))
    {
        return None;
    }
    let n = points.len();
    let centroid = Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n as f64);
    let a = faer::Mat::<f64>::from_fn(n, 3, |i, j| points[i][j] - centroid[j]);
    let svd = a.thin_svd().ok()?;
    let v = svd.V();
    let mut d = Vector3::new(v[(0, 0)], v[(1, 0)], v[(2, 0)]);
    let span = points[n - 1] - points[0];
    if d.dot(&span) < 0.0 {
        d = -d;
    }
    let d = Unit::try_new(d, 1e-12)?;
    let rms = (points
        .iter()
        .map(|p| {
            let q = p - centroid;
            (q - d.into_inner() * q.dot(&d)).norm_squared()
        })
        .sum::<f64>()
        / n as f64)
        .sqrt();
    Some((centroid, d, rms))
}

/// Accepts [`Cue::Gesture`] (with a landmarker) and [`Cue::Ray`] (see the
/// [module docs](self)).
#[derive(Clone)]
pub struct PointingGuidance {
    config: PointingConfig,
    landmarker: Option<Arc<dyn HandLandmarker>>,
}

impl std::fmt::Debug for PointingGuidance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointingGuidance")
            .field("config", &self.config)
            .field("landmarker", &self.landmarker.is_some())
            .finish()
    }
}

impl PointingGuidance {
    /// A pointing plugin that reads hands with `landmarker` (gestures and rays).
    pub fn new(config: PointingConfig, landmarker: Arc<dyn HandLandmarker>) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            landmarker: Some(landmarker),
        })
    }

    /// A plugin for given rays only ([`Cue::Ray`]; it does not accept gestures).
    pub fn rays_only(config: PointingConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            landmarker: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PointingConfig {
        &self.config
    }

    /// The pointing ray of the first hand in `frame` with enough presence.
    pub fn ray_from_hand(&self, frame: &RgbdFrame) -> Result<(PointingRay, Vec<Point3<f64>>)> {
        let landmarker = self.landmarker.as_ref().ok_or_else(|| Error::NoHand {
            reason:
                "this pointing plugin has no hand landmarker; build it with PointingGuidance::new"
                    .into(),
        })?;
        let hands = landmarker.landmarks(frame.rgb())?;
        let best = hands.iter().map(|h| h.presence).fold(f64::NAN, f64::max);
        let hand = hands
            .iter()
            .find(|h| h.presence >= self.config.min_presence)
            .ok_or_else(|| Error::NoHand {
                reason: if hands.is_empty() {
                    "the hand landmarker found no hand in the image; the pointing hand must be in the camera's view".to_string()
                } else {
                    format!(
                        "the best hand's presence is {best:.2}, below min_presence {:.2}",
                        self.config.min_presence
                    )
                },
            })?;
        let k = frame.intrinsics();
        let lift = |px: &Point2<f64>| {
            depth_quantile(
                frame,
                px,
                self.config.depth_window_px,
                self.config.depth_quantile,
            )
            .map(|z| k.deproject(px.x, px.y, z))
        };
        let finger: Vec<Point3<f64>> = INDEX_FINGER
            .iter()
            .filter_map(|&i| lift(&hand.landmarks[i]))
            .collect();
        if finger.len() < 2 {
            return Err(Error::NoHand {
                reason: format!(
                    "only {} of the index finger's 4 keypoints have depth within {} px; the finger is outside the depth image or over invalid depth",
                    finger.len(),
                    self.config.depth_window_px
                ),
            });
        }
        let degenerate = || Error::NoHand {
            reason: "the index finger's keypoints are degenerate (all at one point)".into(),
        };
        let (mut centroid, mut direction, mut fit_rms) =
            fit_line(&finger).ok_or_else(degenerate)?;
        let mut finger = finger;
        if finger.len() == 4 && fit_rms > self.config.max_fit_rms {
            // one keypoint's depth fell off the finger: drop the one whose removal fits best
            let best = (0..4)
                .filter_map(|drop| {
                    let rest: Vec<Point3<f64>> =
                        (0..4).filter(|&i| i != drop).map(|i| finger[i]).collect();
                    fit_line(&rest).map(|fit| (fit, rest))
                })
                .min_by(|a, b| a.0.2.total_cmp(&b.0.2));
            if let Some(((c, d, rms), rest)) = best {
                tracing::debug!(
                    before = fit_rms,
                    after = rms,
                    "dropped an index keypoint off the line"
                );
                (centroid, direction, fit_rms) = (c, d, rms);
                finger = rest;
            }
        }
        let tip = finger[finger.len() - 1];
        let origin = centroid + direction.into_inner() * (tip - centroid).dot(&direction);
        let hand_points = hand.landmarks.iter().filter_map(lift).collect();
        Ok((
            PointingRay {
                origin,
                direction,
                fit_rms,
            },
            hand_points,
        ))
    }

    /// The first object point the ray meets (see the [module docs](self), step 3).
    pub fn cast(
        &self,
        cloud: &PointCloud,
        ray: &PointingRay,
        hand: &[Point3<f64>],
        plane: Option<&(tog_core::Plane, f64)>,
    ) -> Result<RayHit> {
        let c = &self.config;
        let cos_max = c.max_angle_deg.to_radians().cos();
        let d = ray.direction.into_inner();
        let clear2 = c.hand_clearance * c.hand_clearance;
        let mut candidates: Vec<(f64, f64, usize)> = cloud
            .points()
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                let q = p - ray.origin;
                let t = q.dot(&d);
                if t < c.min_beyond_tip || t > c.max_range {
                    return None;
                }
                let cos = t / q.norm().max(1e-12);
                if cos < cos_max {
                    return None;
                }
                if hand.iter().any(|h| (p - h).norm_squared() < clear2) {
                    return None;
                }
                if plane.is_some_and(|(pl, th)| pl.signed_distance(p) < *th) {
                    return None;
                }
                Some((t, cos.min(1.0).acos(), i))
            })
            .collect();
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)));
        let need = c.min_hit_points;
        let start = (0..candidates.len().saturating_sub(need - 1))
            .find(|&i| candidates[i + need - 1].0 - candidates[i].0 <= c.hit_depth)
            .ok_or_else(|| Error::RayMiss {
                reason: format!(
                    "no {need} scene points within {:.0} deg of the ray and {:.0} mm of each other along it between {:.2} and {:.2} m ({} candidates); point more directly at an object, or widen max_angle_deg",
                    c.max_angle_deg,
                    c.hit_depth * 1e3,
                    c.min_beyond_tip,
                    c.max_range,
                    candidates.len()
                ),
            })?;
        let t0 = candidates[start].0;
        let &(t, angle, index) = candidates[start..]
            .iter()
            .take_while(|(t, ..)| *t - t0 <= c.hit_depth)
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.2.cmp(&b.2)))
            .expect("the window holds at least min_hit_points candidates");
        Ok(RayHit {
            index,
            point: cloud.points()[index],
            distance: t,
            angle,
        })
    }

    fn locate_ray(
        &self,
        frame: &RgbdFrame,
        ray: &PointingRay,
        hand: &[Point3<f64>],
        what: &str,
    ) -> Result<Target> {
        let c = &self.config;
        let cloud = PointCloud::from_frame(frame);
        let plane = support_plane(&cloud, c.exclude_support_plane.then_some(&c.plane));
        let hit = self.cast(&cloud, ray, hand, plane.as_ref())?;
        let found = SurfaceTarget {
            num_seeds: c.num_seeds,
            seed_radius: c.seed_radius,
            segment: &c.segment,
            support_plane: plane,
        }
        .locate(&cloud, hit.index, &hit.point)?;
        let confidence = (1.0 - hit.angle / c.max_angle_deg.to_radians()).clamp(0.0, 1.0);
        tracing::debug!(
            angle_deg = hit.angle.to_degrees(),
            distance = hit.distance,
            segment = found.segment.len(),
            "pointing target"
        );
        Ok(Target::new(found.mask, found.seeds)
            .with_label(format!(
                "{what}: hit {:.2} m along the ray, {:.1} deg off it",
                hit.distance,
                hit.angle.to_degrees()
            ))
            .with_confidence(confidence))
    }
}

impl PointingGuidance {
    /// The ray of a cue this plugin accepts, with the lifted hand landmarks (none for a
    /// given ray).
    fn ray_of(
        &self,
        frame: &RgbdFrame,
        cue: &Cue,
    ) -> Result<(PointingRay, Vec<Point3<f64>>, &'static str)> {
        match cue {
            Cue::Ray { origin, direction } => {
                if !origin
                    .coords
                    .iter()
                    .chain(direction.iter())
                    .all(|v| v.is_finite())
                {
                    return Err(Error::invalid_argument(
                        "ray",
                        "origin and direction must be finite",
                    ));
                }
                let ray = PointingRay {
                    origin: *origin,
                    direction: *direction,
                    fit_rms: 0.0,
                };
                Ok((ray, Vec::new(), "ray"))
            }
            Cue::Gesture if self.landmarker.is_some() => {
                let (ray, hand) = self.ray_from_hand(frame)?;
                Ok((ray, hand, "pointing"))
            }
            _ => {
                let accepted: &[CueKind] = if self.landmarker.is_some() {
                    &[CueKind::Gesture, CueKind::Ray]
                } else {
                    &[CueKind::Ray]
                };
                Err(unsupported(self.name(), cue, accepted))
            }
        }
    }
}

impl Guidance for PointingGuidance {
    fn name(&self) -> &str {
        "pointing"
    }

    fn accepts(&self, cue: &Cue) -> bool {
        match cue.kind() {
            CueKind::Ray => true,
            CueKind::Gesture => self.landmarker.is_some(),
            _ => false,
        }
    }

    #[tracing::instrument(name = "pointing_locate", skip_all)]
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        let (ray, hand, what) = self.ray_of(frame, cue)?;
        self.locate_ray(frame, &ray, &hand, what)
    }

    /// Each candidate scores `exp(−½ (θ / σ)²)` for the smallest angle θ between the ray
    /// and the candidate's points beyond the fingertip (off the hand), σ half of
    /// `max_angle_deg`; 0 for a candidate wholly behind the tip. Occlusion is not
    /// considered: fused with other cues, an object just behind the first one along the
    /// ray still scores.
    fn score_candidates(
        &self,
        frame: &RgbdFrame,
        cue: &Cue,
        candidates: &[tog_core::Mask],
    ) -> Result<Vec<f64>> {
        let (ray, hand, _) = self.ray_of(frame, cue)?;
        let c = &self.config;
        let sigma = c.max_angle_deg.to_radians() / 2.0;
        let d = ray.direction.into_inner();
        let clear2 = c.hand_clearance * c.hand_clearance;
        candidates
            .iter()
            .map(|m| {
                if m.size() != frame.size() {
                    return Err(Error::SizeMismatch {
                        what: "candidate mask",
                        expected: frame.size(),
                        got: m.size(),
                    });
                }
                // a candidate without depth readings cannot be hit
                let points = tog_guidance::sampling::masked_points(frame, m).unwrap_or_default();
                let best = points
                    .iter()
                    .filter(|p| !hand.iter().any(|h| (*p - h).norm_squared() < clear2))
                    .filter_map(|p| {
                        let q = p - ray.origin;
                        let t = q.dot(&d);
                        (t >= c.min_beyond_tip && t <= c.max_range)
                            .then(|| (t / q.norm().max(1e-12)).min(1.0).acos())
                    })
                    .fold(f64::INFINITY, f64::min);
                Ok(if best.is_finite() {
                    (-0.5 * (best / sigma).powi(2)).exp()
                } else {
                    0.0
                })
            })
            .collect()
    }
}
