//! An analytic antipodal grasp detector: the fallback when no network weights are at
//! hand, and the first baseline TOGNet is measured against.
//!
//! 1. **Contact candidates** on the target: visible surface points (voxel-thinned) with
//!    PCA normals, plus *silhouette* points: target pixels on the occluding contour (the
//!    neighbour outside the mask is farther away or has no depth), where the surface
//!    continues out of sight. A silhouette normal is perpendicular to the viewing ray,
//!    pointing out of the mask in the image. With a support plane (the table, found by
//!    RANSAC) the hidden surface is taken to fall vertically from the silhouette, so its
//!    normal is the horizontal part of that direction: exact for boxes and cylinder
//!    caps, and the equator's normal for balls and lying cylinders; below the sharp rim
//!    of a top face the hidden wall also offers contacts (copies every `contact_spacing` down
//!    towards the table), so a grasp can close lower on a box's hidden far side. Without
//!    a plane,
//!    where the visible surface meets the silhouette at a sharp edge (normals more than
//!    45° apart) the hidden face is taken perpendicular to the visible one.
//! 2. **Antipodal pairs**: for sampled first contacts, the second contacts whose joining
//!    line lies inside both friction cones (half-angle `atan μ`), no farther apart than
//!    the gripper opens less the clearance; the friction needed, `max(tan α₁, tan α₂)`,
//!    gives the score `1 − needed / μ`.
//! 3. **Grasp poses**: the closing axis is the contact line; the approach is the camera
//!    ray projected perpendicular to it, tilted about the closing axis if that collides;
//!    the grasp point is where the approach line enters the target's surface, and the
//!    fingertips reach `finger_overlap` past the contacts (graspnet convention), or
//!    `min_finger_overlap` where the longer reach would hit the table.
//! 4. **Collision filtering** against the whole scene cloud ([`crate::collision`]),
//!    against the support plane (fitted by RANSAC) and with the palm kept in space the
//!    camera saw to be empty; then NMS and the best `max_grasps`.

use nalgebra::{Point3, Rotation3, Unit, Vector3};
use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::cloud::PointCloud;
use crate::collision::{CollisionFilter, CollisionParams};
use crate::detector::GraspDetector;
use crate::error::{Error, Result};
use crate::frame::RgbdFrame;
use crate::grasp::{Grasp, GraspSet};
use crate::nms::NmsParams;
use crate::plane::{Plane, PlaneParams, fit_dominant_plane};
use crate::target::Target;
use crate::voxel::{SpatialHash, voxel_representatives};

/// Configuration of [`AntipodalDetector`] (TOML keys = field names; all optional).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AntipodalConfig {
    /// Friction coefficient μ defining the friction cones.
    pub friction: f64,
    /// Number of first contacts sampled.
    pub num_samples: usize,
    /// Second contacts kept per first contact (best friction first).
    pub pairs_per_sample: usize,
    /// Spacing of contact candidates on the surface, metres.
    pub contact_spacing: f64,
    /// Half-size of the pixel window for normals.
    pub normal_window: u32,
    /// Neighbours within this distance enter a normal, metres.
    pub normal_radius: f64,
    /// Free space left on each side of the contacts when opening, metres.
    pub clearance: f64,
    /// Smallest distance between the two contacts, metres.
    pub min_contact_distance: f64,
    /// How far the fingertips reach past the contact line, metres.
    pub finger_overlap: f64,
    /// Shorter reach tried when `finger_overlap` collides, metres.
    pub min_finger_overlap: f64,
    /// Largest graspnet depth (fingertips past the grasp point), metres.
    pub max_depth: f64,
    /// Approach tilts about the closing axis tried in order, degrees.
    pub approach_tilts_deg: Vec<f64>,
    /// Use silhouette contacts (see the module docs).
    pub silhouette_contacts: bool,
    /// NMS translation threshold, metres.
    pub nms_translation: f64,
    /// NMS rotation threshold, degrees.
    pub nms_rotation_deg: f64,
    /// Grasps returned at most.
    pub max_grasps: usize,
    /// When fewer grasps than this survive NMS, a second, wider pass tries every contact
    /// with three times `pairs_per_sample` partners.
    pub min_grasps: usize,
    /// Gripper and cloud collision filter.
    pub collision: CollisionParams,
    /// Reject grasps reaching below the dominant plane of the scene (the table).
    pub support_plane: bool,
    /// Support-plane fitting.
    pub plane: PlaneParams,
    /// Keep the palm and wrist in space the camera saw to be empty.
    pub visibility: bool,

    /// Seed of the contact sampling.
    pub seed: u64,
}

impl Default for AntipodalConfig {
    fn default() -> Self {
        Self {
            friction: 0.5,
            num_samples: 600,
            pairs_per_sample: 2,
            contact_spacing: 0.003,
            normal_window: 3,
            normal_radius: 0.012,
            clearance: 0.008,
            min_contact_distance: 0.008,
            finger_overlap: 0.015,
            min_finger_overlap: 0.007,
            max_depth: 0.04,
            approach_tilts_deg: vec![0.0, 20.0, -20.0, 40.0, -40.0],
            silhouette_contacts: true,
            nms_translation: 0.02,
            nms_rotation_deg: 30.0,
            max_grasps: 50,
            min_grasps: 5,
            collision: CollisionParams::default(),
            support_plane: true,
            plane: PlaneParams::default(),
            visibility: true,
            seed: 0,
        }
    }
}

/// The finest [`AntipodalConfig::contact_spacing`], metres.
pub const MIN_CONTACT_SPACING: f64 = 1e-4;
/// The widest [`AntipodalConfig::normal_window`], pixels.
pub const MAX_NORMAL_WINDOW: u32 = 50;

impl AntipodalConfig {
    fn validate(&self) -> Result<()> {
        let positive = [
            ("friction", self.friction),
            ("contact_spacing", self.contact_spacing),
            ("normal_radius", self.normal_radius),
            ("finger_overlap", self.finger_overlap),
            ("min_finger_overlap", self.min_finger_overlap),
            ("max_depth", self.max_depth),
            ("nms_translation", self.nms_translation),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid_argument(
                    "antipodal config",
                    format!("{name} must be finite and > 0, got {v}"),
                ));
            }
        }
        // the contacts are spaced and the normals fitted in pixels and metres of a
        // camera's view: finer than 0.1 mm or wider than 50 px is a unit mistake
        if self.contact_spacing < MIN_CONTACT_SPACING {
            return Err(Error::invalid_argument(
                "antipodal config",
                format!(
                    "contact_spacing must be at least {MIN_CONTACT_SPACING} m, got {}",
                    self.contact_spacing
                ),
            ));
        }
        if self.normal_window > MAX_NORMAL_WINDOW {
            return Err(Error::invalid_argument(
                "antipodal config",
                format!(
                    "normal_window must be at most {MAX_NORMAL_WINDOW} px, got {}",
                    self.normal_window
                ),
            ));
        }
        if !(self.clearance >= 0.0
            && 2.0 * self.clearance + self.min_contact_distance < self.collision.gripper.max_width)
        {
            return Err(Error::invalid_argument(
                "antipodal config",
                "clearance must be >= 0 and 2 * clearance + min_contact_distance < gripper.max_width",
            ));
        }
        if self.approach_tilts_deg.is_empty() || self.num_samples == 0 || self.pairs_per_sample == 0
        {
            return Err(Error::invalid_argument(
                "antipodal config",
                "approach_tilts_deg, num_samples and pairs_per_sample must not be empty or zero",
            ));
        }
        if self.support_plane {
            self.plane.validate()?;
        }
        self.collision.gripper.validate()
    }
}

/// A contact candidate: a point on (or at the silhouette of) the target and its outward
/// normal.
#[derive(Clone, Copy, Debug)]
struct Contact {
    p: Point3<f64>,
    n: Unit<Vector3<f64>>,
}

/// The analytic antipodal detector (see the [module docs](self)).
#[derive(Clone, Debug, Default)]
pub struct AntipodalDetector {
    config: AntipodalConfig,
}

impl AntipodalDetector {
    /// A detector with a validated configuration.
    pub fn new(config: AntipodalConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &AntipodalConfig {
        &self.config
    }

    fn contacts(
        &self,
        frame: &RgbdFrame,
        target: &Target,
        cloud: &PointCloud,
        plane: Option<&Plane>,
    ) -> Vec<Contact> {
        let up = plane.map(|p| p.normal.into_inner());
        let up = up.as_ref();
        let c = &self.config;
        let mut out = Vec::new();
        for i in voxel_representatives(cloud.points(), c.contact_spacing) {
            if let Some(n) = cloud.normal_at(i, c.normal_window, c.normal_radius) {
                out.push(Contact {
                    p: cloud.points()[i],
                    n,
                });
            }
        }
        if !c.silhouette_contacts {
            return out;
        }
        let k = frame.intrinsics();
        let depth = frame.depth();
        let boundary = target.mask.boundary();
        let mut sil_idx = Vec::new();
        let mut sil_dir = Vec::new();
        for (u, v) in boundary.pixels() {
            let (Some(i), Some(z)) = (cloud.index_at(u, v), depth.get(u, v)) else {
                continue;
            };
            // Outward image direction: towards the neighbours that are outside the mask
            // and farther away (or without depth), i.e. where the target occludes.
            let (mut du, mut dv, mut n) = (0.0, 0.0, 0);
            for (ou, ov) in [
                (-1i64, 0i64),
                (1, 0),
                (0, -1),
                (0, 1),
                (-1, -1),
                (1, -1),
                (-1, 1),
                (1, 1),
            ] {
                let (nu, nv) = (i64::from(u) + ou, i64::from(v) + ov);
                if nu < 0 || nv < 0 || nu >= i64::from(k.width) || nv >= i64::from(k.height) {
                    continue;
                }
                let (nu, nv) = (nu as u32, nv as u32);
                if target.mask.get(nu, nv) {
                    continue;
                }
                let behind = depth.get(nu, nv).is_none_or(|zn| zn > z + 0.01 + 0.01 * z);
                if behind {
                    du += ou as f64;
                    dv += ov as f64;
                    n += 1;
                }
            }
            if n == 0 || (du == 0.0 && dv == 0.0) {
                continue;
            }
            sil_idx.push(i);
            sil_dir.push((du, dv));
        }
        let sil_points: Vec<Point3<f64>> = sil_idx.iter().map(|&i| cloud.points()[i]).collect();
        for r in voxel_representatives(&sil_points, c.contact_spacing) {
            let i = sil_idx[r];
            let p = cloud.points()[i];
            let (u, v) = cloud.pixels()[i];
            let (du, dv) = sil_dir[r];
            let norm = (du * du + dv * dv).sqrt();
            let q = k.deproject(f64::from(u) + du / norm, f64::from(v) + dv / norm, p.z);
            let ray = p.coords.normalize();
            let o = q - p;
            let Some(n_sil) = (o - ray * ray.dot(&o)).try_normalize(1e-12) else {
                continue;
            };
            let n = match (up, cloud.normal_at(i, c.normal_window, c.normal_radius)) {
                (Some(up), _) => match (n_sil - up * up.dot(&n_sil)).try_normalize(1e-3) {
                    Some(h) => h,
                    None => continue,
                },
                (None, Some(n_vis)) if n_vis.dot(&n_sil) < std::f64::consts::FRAC_1_SQRT_2 => {
                    match (n_sil - n_vis.into_inner() * n_vis.dot(&n_sil)).try_normalize(1e-6) {
                        Some(h) => h,
                        None => continue,
                    }
                }
                _ => n_sil,
            };
            out.push(Contact {
                p,
                n: Unit::new_unchecked(n),
            });
            // under the sharp rim of a top face (visible normal within 30° of up and more
            // than 45° from the silhouette direction) the hidden side is taken as a
            // vertical wall; smooth limbs (balls, lying cylinders) bulge out below the
            // silhouette, so no contacts are made up there
            let top_rim = cloud
                .normal_at(i, c.normal_window, c.normal_radius)
                .zip(plane)
                .is_some_and(|(n_vis, plane)| {
                    n_vis.dot(&plane.normal) > 30f64.to_radians().cos()
                        && n_vis.dot(&n_sil) < std::f64::consts::FRAC_1_SQRT_2
                });
            if let Some(plane) = plane.filter(|_| top_rim) {
                // the hidden wall below the silhouette, down to 5 mm above the support
                let mut q = p - plane.normal.into_inner() * c.contact_spacing;
                while plane.signed_distance(&q) > 0.005 {
                    out.push(Contact {
                        p: q,
                        n: Unit::new_unchecked(n),
                    });
                    q -= plane.normal.into_inner() * c.contact_spacing;
                }
            }
        }
        out
    }
}

impl GraspDetector for AntipodalDetector {
    fn name(&self) -> &str {
        "antipodal"
    }

    #[tracing::instrument(name = "antipodal_detect", skip_all, fields(mask_pixels = target.mask.count()))]
    fn detect(&self, frame: &RgbdFrame, target: &Target) -> Result<GraspSet> {
        target.validate_for(frame)?;
        let c = &self.config;
        let cloud = PointCloud::from_frame_masked(frame, &target.mask)?;
        let scene = PointCloud::from_frame(frame);
        let plane = if c.support_plane {
            fit_dominant_plane(scene.points(), &c.plane)
        } else {
            None
        };
        let contacts = self.contacts(frame, target, &cloud, plane.as_ref());
        tracing::debug!(
            points = cloud.len(),
            contacts = contacts.len(),
            "contact candidates"
        );
        if contacts.len() < 2 {
            return Ok(GraspSet::new());
        }
        let mut filter = CollisionFilter::new(scene.points(), c.collision)?;
        if let Some(plane) = plane {
            filter = filter.with_support(plane, scene.points());
        }
        if c.visibility {
            filter = filter.with_visibility(frame.depth().clone(), *frame.intrinsics());
        }
        let surface = SpatialHash::new(cloud.points().to_vec(), 0.01);

        let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
        let firsts: Vec<usize> = if contacts.len() <= c.num_samples {
            (0..contacts.len()).collect()
        } else {
            let mut v = sample(&mut rng, contacts.len(), c.num_samples).into_vec();
            v.sort_unstable();
            v
        };
        let cos_cone = c.friction.atan().cos();
        let max_dist = c.collision.gripper.max_width - 2.0 * c.clearance;
        let tilts: Vec<f64> = c
            .approach_tilts_deg
            .iter()
            .map(|d| d.to_radians())
            .collect();
        let object_id = target.object_id.unwrap_or(-1);

        let mut grasps = GraspSet::new();
        let mut pairs: Vec<(f64, usize)> = Vec::new();
        let mut tried: std::collections::HashSet<(usize, usize)> = std::collections::HashSet::new();
        // why candidate poses were dropped, for the debug log
        let (mut n_pairs, mut no_view, mut no_entry, mut too_deep) =
            (0usize, 0usize, 0usize, 0usize);
        let (mut n_collide, mut n_empty, mut n_support, mut n_hidden) =
            (0usize, 0usize, 0usize, 0usize);
        let nms = NmsParams {
            translation: c.nms_translation,
            rotation: c.nms_rotation_deg.to_radians(),
            symmetric: true,
        };
        let all: Vec<usize> = (0..contacts.len()).collect();
        for (pass, (firsts, partners)) in [
            (&firsts, c.pairs_per_sample),
            (&all, 3 * c.pairs_per_sample),
        ]
        .into_iter()
        .enumerate()
        {
            if pass == 1 && grasps.nms(&nms).len() >= c.min_grasps {
                break;
            }
            for &i in firsts.iter() {
                let a = &contacts[i];
                pairs.clear();
                for (j, b) in contacts.iter().enumerate() {
                    let d = b.p - a.p;
                    let dist = d.norm();
                    if j == i || dist < c.min_contact_distance || dist > max_dist {
                        continue;
                    }
                    let l = d / dist;
                    let cos1 = -l.dot(&a.n);
                    let cos2 = l.dot(&b.n);
                    if cos1 < cos_cone || cos2 < cos_cone {
                        continue;
                    }
                    let tan = |cos: f64| (1.0 - cos * cos).max(0.0).sqrt() / cos;
                    pairs.push((tan(cos1).max(tan(cos2)), j));
                }
                pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
                for &(needed, j) in pairs.iter().take(partners) {
                    if !tried.insert((i, j)) {
                        continue;
                    }
                    n_pairs += 1;
                    let b = &contacts[j];
                    let d = b.p - a.p;
                    let dist = d.norm();
                    let closing = d / dist;
                    let mid = Point3::from((a.p.coords + b.p.coords) / 2.0);
                    let view = mid.coords.normalize();
                    let Some(a0) = (view - closing * closing.dot(&view)).try_normalize(0.3) else {
                        no_view += 1;
                        continue;
                    };
                    let width = dist + 2.0 * c.clearance;
                    let score = 1.0 - needed / c.friction;
                    'poses: for &tilt in &tilts {
                        let rot = Rotation3::from_axis_angle(&Unit::new_unchecked(closing), tilt);
                        let approach = rot * a0;
                        let Some(entry) = surface_entry(&surface, &mid, &approach, c.max_depth)
                        else {
                            no_entry += 1;
                            continue;
                        };
                        for overlap in [c.finger_overlap, c.min_finger_overlap] {
                            let depth = (entry + overlap).min(c.max_depth);
                            if depth - entry < 0.005 {
                                too_deep += 1;
                                continue;
                            }
                            let point = mid - approach * entry;
                            let Some(mut g) =
                                Grasp::from_axes(&point, &approach, &closing, width, depth, score)
                            else {
                                continue;
                            };
                            g.height = c.collision.gripper.height;
                            g.object_id = object_id;
                            let report = filter.check(&g);
                            tracing::trace!(
                                height = plane.map(|p| p.signed_distance(&mid)),
                                tilt,
                                overlap,
                                width,
                                ?report,
                                "candidate"
                            );
                            if report.is_free() {
                                grasps.push(g);
                                break 'poses;
                            }
                            n_collide += usize::from(report.collides);
                            n_empty += usize::from(report.empty);
                            n_support += usize::from(report.below_support);
                            n_hidden += usize::from(report.hidden);
                        }
                    }
                }
            }
        }
        tracing::debug!(
            pairs = n_pairs,
            no_view,
            no_entry,
            too_deep,
            collide = n_collide,
            empty = n_empty,
            below_support = n_support,
            hidden = n_hidden,
            free = grasps.len(),
            "antipodal candidates"
        );
        let mut out = grasps.nms(&nms);
        let mut kept: Vec<Grasp> = out.iter().copied().collect();
        kept.truncate(c.max_grasps);
        out = kept.into();
        tracing::debug!(grasps = out.len(), "antipodal grasps");
        Ok(out)
    }
}

/// How far back from `mid` (against `approach`) the target surface starts: the largest
/// `s` in `[-5 mm, max_s]` such that a surface point lies within 4 mm of `mid − s ·
/// approach`. `None` if the line misses the surface.
fn surface_entry(
    surface: &SpatialHash,
    mid: &Point3<f64>,
    approach: &Vector3<f64>,
    max_s: f64,
) -> Option<f64> {
    const STEP: f64 = 0.002;
    const RADIUS: f64 = 0.004;
    let steps = ((max_s + 0.005) / STEP).ceil() as i64;
    for k in 0..=steps {
        let s = max_s - k as f64 * STEP;
        let q = mid - approach * s;
        let mut best: Option<f64> = None;
        surface.for_each_within(&q, RADIUS, |_, p| {
            let along = (mid - p).dot(approach);
            best = Some(best.map_or(along, |b: f64| b.max(along)));
        });
        if let Some(b) = best {
            return Some(b.min(max_s).max(-0.005));
        }
    }
    None
}
