//! A skin-coloured forearm and right hand pointing at a point, for rendering pointing
//! cues with [`crate::render::render_with_hand`].
//!
//! The hand is a handful of parry shapes, all with analytic ray casts so that rendering
//! stays fast: a rounded slab for the palm (a cuboid inside four capsules), three capsules
//! per finger and for the thumb, three side by side for the forearm. The index finger is straight along the
//! pointing direction; middle, ring and pinky are curled into the palm (folded 90° at each
//! joint), the thumb lies tucked along the side of the palm under the index finger; the
//! back of the hand faces up, away from the table.
//!
//! [`PointingHand::keypoints`] are the 21 ground-truth landmarks in MediaPipe Hands' order
//! ([`WRIST`], [`THUMB_CMC`], ..., [`PINKY_TIP`]), at the joint centres of the rendered
//! capsules; a `*_TIP` keypoint is the far end of its finger's surface, along the
//! finger's axis. So the line through [`INDEX_MCP`]..=[`INDEX_TIP`] is the pointing ray,
//! exactly, and what a landmark model finds on the rendered image can be checked against
//! it.
//!
//! Hand frame (used in [`HandPart::pose`]'s shapes): origin at the wrist keypoint, x along
//! the fingers, y towards the thumb, z out of the back of the hand (a right hand).

use nalgebra::{
    Isometry3, Matrix3, Point2, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use parry3d_f64::query::Ray;
use parry3d_f64::shape::SharedShape;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tog_core::geometry::{to_parry_point, to_parry_pose, to_parry_vector};
use tog_core::{CameraIntrinsics, Error, Result};

/// Number of hand keypoints (MediaPipe Hands' 21 landmarks).
pub const NUM_KEYPOINTS: usize = 21;
/// Keypoint index: centre of the wrist.
pub const WRIST: usize = 0;
/// Keypoint index: thumb carpometacarpal joint.
pub const THUMB_CMC: usize = 1;
/// Keypoint index: thumb metacarpophalangeal joint.
pub const THUMB_MCP: usize = 2;
/// Keypoint index: thumb interphalangeal joint.
pub const THUMB_IP: usize = 3;
/// Keypoint index: thumb tip.
pub const THUMB_TIP: usize = 4;
/// Keypoint index: index finger metacarpophalangeal joint (knuckle).
pub const INDEX_MCP: usize = 5;
/// Keypoint index: index finger proximal interphalangeal joint.
pub const INDEX_PIP: usize = 6;
/// Keypoint index: index finger distal interphalangeal joint.
pub const INDEX_DIP: usize = 7;
/// Keypoint index: index finger tip.
pub const INDEX_TIP: usize = 8;
/// Keypoint index: middle finger metacarpophalangeal joint.
pub const MIDDLE_MCP: usize = 9;
/// Keypoint index: middle finger proximal interphalangeal joint.
pub const MIDDLE_PIP: usize = 10;
/// Keypoint index: middle finger distal interphalangeal joint.
pub const MIDDLE_DIP: usize = 11;
/// Keypoint index: middle finger tip.
pub const MIDDLE_TIP: usize = 12;
/// Keypoint index: ring finger metacarpophalangeal joint.
pub const RING_MCP: usize = 13;
/// Keypoint index: ring finger proximal interphalangeal joint.
pub const RING_PIP: usize = 14;
/// Keypoint index: ring finger distal interphalangeal joint.
pub const RING_DIP: usize = 15;
/// Keypoint index: ring finger tip.
pub const RING_TIP: usize = 16;
/// Keypoint index: little finger metacarpophalangeal joint.
pub const PINKY_MCP: usize = 17;
/// Keypoint index: little finger proximal interphalangeal joint.
pub const PINKY_PIP: usize = 18;
/// Keypoint index: little finger distal interphalangeal joint.
pub const PINKY_DIP: usize = 19;
/// Keypoint index: little finger tip.
pub const PINKY_TIP: usize = 20;

/// Size, colour and placement of the pointing hand.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HandParams {
    /// Skin albedo, sRGB. Default `[224, 172, 138]`: a light skin tone (about
    /// Fitzpatrick type II–III, close to the "light" swatches of skin-tone charts).
    pub skin: [u8; 3],
    /// Size of hand and forearm; 1.0 is an adult hand: palm 8.5 cm long (wrist to
    /// knuckles), 8 cm wide, 2.5 cm thick; index phalanges 4.2 / 2.5 / 2.0 cm with
    /// radii 0.90 / 0.85 / 0.80 cm.
    pub scale: f64,
    /// Forearm length from the wrist, metres at scale 1; 0 leaves the forearm out.
    pub forearm_length: f64,
    /// Forearm half-thickness, metres at scale 1. The forearm is three capsules of this
    /// radius side by side: 1.4 times as wide as thick at the wrist, 1.7 times at its far
    /// end.
    pub forearm_radius: f64,
    /// Distance from the fingertip to the target in [`PointingHand::for_view`], metres.
    pub tip_distance: f64,
    /// Height of the fingertip above the table in [`PointingHand::for_view`], metres.
    pub tip_height: f64,
}

impl Default for HandParams {
    fn default() -> Self {
        Self {
            skin: [224, 172, 138],
            scale: 1.0,
            forearm_length: 0.25,
            forearm_radius: 0.021,
            tip_distance: 0.15,
            tip_height: 0.10,
        }
    }
}

impl HandParams {
    /// Checks that sizes and distances are positive and finite.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("scale", self.scale),
            ("forearm_radius", self.forearm_radius),
            ("tip_distance", self.tip_distance),
            ("tip_height", self.tip_height),
        ];
        for (name, x) in positive {
            if !(x.is_finite() && x > 0.0) {
                return Err(Error::invalid_argument(
                    "hand params",
                    format!("{name} must be positive and finite, got {x}"),
                ));
            }
        }
        if !(self.forearm_length.is_finite() && self.forearm_length >= 0.0) {
            return Err(Error::invalid_argument(
                "hand params",
                format!("forearm_length must be >= 0, got {}", self.forearm_length),
            ));
        }
        Ok(())
    }
}

/// One rigid piece of the hand.
#[derive(Clone, Debug)]
pub struct HandPart {
    /// Geometry in the hand frame (see the module docs).
    pub shape: SharedShape,
    /// `T_table←hand`.
    pub pose: Isometry3<f64>,
    /// Albedo, sRGB.
    pub color: [u8; 3],
}

/// A forearm and right hand pointing with the index finger, in the table frame.
#[derive(Clone, Debug)]
pub struct PointingHand {
    /// The rigid pieces to render.
    pub parts: Vec<HandPart>,
    /// Ground-truth landmarks, table frame, MediaPipe's order ([`WRIST`], ...), metres.
    pub keypoints: [Point3<f64>; NUM_KEYPOINTS],
}

/// A finger at scale 1, hand frame: knuckle (MCP) centre, phalanx lengths (the last one
/// to the tip's surface) and radii, metres.
struct Finger {
    mcp: [f64; 3],
    lengths: [f64; 3],
    radii: [f64; 3],
}

const INDEX: Finger = Finger {
    mcp: [0.082, 0.028, 0.0],
    lengths: [0.042, 0.025, 0.020],
    radii: [0.0090, 0.0085, 0.0080],
};
/// Middle, ring and pinky, curled.
const CURLED: [Finger; 3] = [
    Finger {
        mcp: [0.085, 0.009, 0.0],
        lengths: [0.045, 0.028, 0.021],
        radii: [0.0095, 0.0090, 0.0085],
    },
    Finger {
        mcp: [0.082, -0.0095, 0.0],
        lengths: [0.042, 0.026, 0.020],
        radii: [0.0090, 0.0085, 0.0080],
    },
    Finger {
        mcp: [0.077, -0.027, 0.0],
        lengths: [0.034, 0.020, 0.018],
        radii: [0.0080, 0.0075, 0.0070],
    },
];
/// Flexion at MCP, PIP and DIP of the curled fingers, degrees.
const CURL_DEG: [f64; 3] = [90.0, 90.0, 90.0];
/// Thumb CMC, MCP, IP and tip (tip: the surface's far end), hand frame, scale 1.
const THUMB: [[f64; 3]; 4] = [
    [0.012, 0.024, -0.008],
    [0.046, 0.041, -0.014],
    [0.072, 0.034, -0.024],
    [0.093, 0.021, -0.032],
];
/// Radii of the thumb's metacarpal, proximal and distal capsules.
const THUMB_RADII: [f64; 3] = [0.0110, 0.0100, 0.0092];
/// Palm outline (outer surface), hand frame, scale 1: x of the wrist and the knuckle
/// edge, half-width and half-thickness: 9.4 cm long (8.5 cm wrist keypoint to index
/// knuckle), 8 cm wide, 2.5 cm thick.
const PALM_X: [f64; 2] = [-0.006, 0.088];
const PALM_HALF_WIDTH: f64 = 0.040;
const PALM_HALF_THICKNESS: f64 = 0.0125;
/// Offsets of the forearm's two side capsules from its middle one at the wrist and at the
/// far end, relative to [`HandParams::forearm_radius`].
const FOREARM_SPREAD: [f64; 2] = [0.4, 0.7];
/// The forearm rises at least this much going back from the wrist (the wrist bends when
/// the finger points upwards), degrees.
const MIN_FOREARM_ELEVATION_DEG: f64 = 10.0;
/// [`PointingHand::for_view`] keeps every part this far above the table, metres.
const TABLE_CLEARANCE: f64 = 0.003;
/// Index keypoints stay this far inside the image, pixels.
const IMAGE_MARGIN_PX: f64 = 4.0;
/// Placements whose keypoints are all this far inside the image (fraction of its width)
/// are preferred, the first margin more: the hand's surface reaches beyond its keypoints,
/// and a hand detector wants to see all of it.
const WHOLE_HAND_MARGINS: [f64; 2] = [0.08, 0.03];
/// A placement that shows the index finger at least this side-on is preferred (sine of the
/// angle between finger and line of sight; 0.7 ≈ 45°).
const MIN_SIDE_VIEW_SINE: f64 = 0.7;
/// Azimuths of the hand around the target tried by [`PointingHand::for_view`], degrees
/// from the direction of the camera, best first (each with a seeded side and jitter).
const AZIMUTHS_DEG: [f64; 8] = [65.0, 85.0, 45.0, 105.0, 30.0, 125.0, 145.0, 165.0];
const AZIMUTH_JITTER_DEG: f64 = 10.0;

impl PointingHand {
    /// A hand with its index fingertip at `tip`, the index finger pointing at `target`,
    /// the back of the hand up (its normal as close to the table's +z as the pointing
    /// direction allows). Assumes valid `params` ([`HandParams::validate`]); `target`
    /// equal to `tip` points along +x.
    pub fn pointing_at(target: Point3<f64>, tip: Point3<f64>, params: &HandParams) -> Self {
        let s = params.scale;
        let x = (target - tip)
            .try_normalize(1e-12)
            .unwrap_or_else(Vector3::x);
        let z = (Vector3::z() - x * x.z)
            .try_normalize(1e-9)
            // pointing straight up or down: the back of the hand faces table +x or -x
            .unwrap_or_else(|| (Vector3::x() * -x.z.signum() - x * x.x).normalize());
        let y = z.cross(&x);
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            Matrix3::from_columns(&[x, y, z]),
        ));

        // hand-frame keypoints and capsules at scale s
        let p = |a: [f64; 3]| Point3::from(Vector3::from(a) * s);
        let mut local = [Point3::origin(); NUM_KEYPOINTS];
        let mut capsules: Vec<(Point3<f64>, Point3<f64>, f64)> = Vec::with_capacity(16);
        let mut chain = |first: usize, joints: [Point3<f64>; 4], radii: [f64; 3]| {
            local[first..first + 4].copy_from_slice(&joints);
            for k in 0..3 {
                let (a, mut b) = (joints[k], joints[k + 1]);
                let r = radii[k] * s;
                if k == 2 {
                    // the tip keypoint is the surface's end: stop the segment a radius short
                    let axis = b - a;
                    b -= axis * (r / axis.norm()).min(1.0);
                }
                capsules.push((a, b, r));
            }
        };
        let straight = |f: &Finger| {
            let mut j = [p(f.mcp); 4];
            for k in 0..3 {
                j[k + 1] = j[k] + Vector3::x() * f.lengths[k] * s;
            }
            j
        };
        chain(INDEX_MCP, straight(&INDEX), INDEX.radii);
        for (f, first) in CURLED.iter().zip([MIDDLE_MCP, RING_MCP, PINKY_MCP]) {
            let mut j = [p(f.mcp); 4];
            let mut angle = 0.0_f64;
            for k in 0..3 {
                angle += CURL_DEG[k].to_radians();
                // flexion turns +x towards the palm (-z)
                let dir = Vector3::new(angle.cos(), 0.0, -angle.sin());
                j[k + 1] = j[k] + dir * f.lengths[k] * s;
            }
            chain(first, j, f.radii);
        }
        chain(THUMB_CMC, THUMB.map(p), THUMB_RADII);

        let pose = Isometry3::from_parts(
            Translation3::from(tip.coords - rot * local[INDEX_TIP].coords),
            rot,
        );

        let skin = params.skin;
        let part = |shape: SharedShape| HandPart {
            shape,
            pose,
            color: skin,
        };
        let mut parts = Vec::with_capacity(capsules.len() + 2);
        for (shape, offset) in palm_parts(s) {
            parts.push(HandPart {
                shape,
                pose: pose * offset,
                color: skin,
            });
        }
        for (a, b, r) in capsules {
            parts.push(part(SharedShape::capsule(
                to_parry_point(&a),
                to_parry_point(&b),
                r,
            )));
        }
        if params.forearm_length > 0.0 {
            let back = rot.inverse() * forearm_direction(&x);
            parts.extend(forearm_capsules(&back, params).into_iter().map(part));
        }
        Self {
            parts,
            keypoints: local.map(|k| pose * k),
        }
    }

    /// A hand pointing at `target` that a camera with `intrinsics` at `camera_pose`
    /// (`T_table←camera`) sees well: fingertip [`HandParams::tip_distance`] from the
    /// target at [`HandParams::tip_height`] above the table, coming in from the side
    /// (about 65° from the camera's direction first, then other seeded azimuths), with the
    /// index finger's keypoints inside the image, at least four of the five palm keypoints
    /// (wrist and knuckles) inside, the whole hand above the table and the line of sight
    /// to the target clear of it; among those, the first with all 21 keypoints well inside
    /// the image. `None` when no azimuth works or `params` are invalid.
    /// Other objects of the scene are not looked at: check with
    /// [`PointingHand::intersects_scene`] and try another seed.
    pub fn for_view(
        target: Point3<f64>,
        camera_pose: &Isometry3<f64>,
        intrinsics: &CameraIntrinsics,
        params: &HandParams,
        seed: u64,
    ) -> Option<Self> {
        params.validate().ok()?;
        intrinsics.validate().ok()?;
        let dz = params.tip_height - target.z;
        let horizontal = (params.tip_distance.powi(2) - dz * dz).sqrt();
        if !horizontal.is_finite() {
            return None;
        }
        let eye = Point3::from(camera_pose.translation.vector);
        let camera_azimuth = (eye.y - target.y).atan2(eye.x - target.x);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4a4d_0000_0000_0001);
        let mut azimuths = Vec::with_capacity(2 * AZIMUTHS_DEG.len());
        for offset in AZIMUTHS_DEG {
            let first = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            for side in [first, -first] {
                let jitter = rng.random_range(-AZIMUTH_JITTER_DEG..=AZIMUTH_JITTER_DEG);
                azimuths.push(camera_azimuth + side * (offset + jitter).to_radians());
            }
        }
        let hands: Vec<Self> = azimuths
            .iter()
            .map(|a| {
                let tip = Point3::new(
                    target.x + horizontal * a.cos(),
                    target.y + horizontal * a.sin(),
                    params.tip_height,
                );
                Self::pointing_at(target, tip, params)
            })
            .filter(|h| h.fits_view(&target, camera_pose, intrinsics))
            .collect();
        // best: every landmark well inside and the finger seen from the side; then every
        // landmark inside; then the first that shows its index finger
        let eye = Point3::from(camera_pose.translation.vector);
        let best = hands
            .iter()
            .enumerate()
            .min_by_key(|(_, h)| {
                if h.shows_all_keypoints(camera_pose, intrinsics, WHOLE_HAND_MARGINS[0])
                    && h.side_view_sine(&eye) >= MIN_SIDE_VIEW_SINE
                {
                    0
                } else if h.shows_all_keypoints(camera_pose, intrinsics, WHOLE_HAND_MARGINS[1]) {
                    1
                } else {
                    2
                }
            })?
            .0;
        hands.into_iter().nth(best)
    }

    /// Sine of the angle between the index finger and the line of sight to its middle: 1
    /// seen from the side, 0 end-on.
    fn side_view_sine(&self, eye: &Point3<f64>) -> f64 {
        let k = &self.keypoints;
        let finger = (k[INDEX_TIP] - k[INDEX_MCP]).normalize();
        let sight = (nalgebra::center(&k[INDEX_TIP], &k[INDEX_MCP]) - eye).normalize();
        finger.cross(&sight).norm()
    }

    /// Keypoints projected into the image, pixels (continuous; integer values are pixel
    /// centres, as the renderer casts its rays); `None` behind the camera. Points outside
    /// the image are returned too.
    pub fn keypoints_in_image(
        &self,
        intrinsics: &CameraIntrinsics,
        camera_pose: &Isometry3<f64>,
    ) -> [Option<Point2<f64>>; NUM_KEYPOINTS] {
        self.keypoints
            .map(|k| intrinsics.project(&camera_pose.inverse_transform_point(&k)))
    }

    /// Lowest point of the hand's bounding boxes, table frame z, metres.
    pub fn lowest_z(&self) -> f64 {
        self.parts
            .iter()
            .map(|p| p.shape.compute_aabb(&to_parry_pose(&p.pose)).mins.z)
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether any part of the hand overlaps an object of `scene`.
    ///
    /// # Errors
    /// As [`TabletopScene::validate`](crate::scene::TabletopScene::validate).
    pub fn intersects_scene(&self, scene: &crate::scene::TabletopScene) -> Result<bool> {
        scene.validate()?;
        let objects: Vec<_> = scene
            .objects
            .iter()
            .map(|o| o.shape_and_pose_unchecked())
            .collect();
        Ok(self.parts.iter().any(|p| {
            let pp = to_parry_pose(&p.pose);
            objects.iter().any(|(s, pose)| {
                parry3d_f64::query::intersection_test(
                    &pp,
                    p.shape.as_ref(),
                    &to_parry_pose(pose),
                    s.as_ref(),
                )
                // unsupported shape pairs: fall back to "no"
                .is_ok_and(|x| x.intersecting)
            })
        }))
    }

    /// Whether the ray from `from` to `to` passes through the hand before reaching `to`.
    fn blocks(&self, from: &Point3<f64>, to: &Point3<f64>) -> bool {
        let ray = Ray::new(to_parry_point(from), to_parry_vector(&(to - from)));
        // stop 1 mm short of `to` (relative to the segment length)
        let max = 1.0 - 1e-3 / (to - from).norm().max(1e-3);
        self.parts.iter().any(|p| {
            p.shape
                .cast_ray(&to_parry_pose(&p.pose), &ray, max, true)
                .is_some()
        })
    }

    /// Which keypoints project at least `margin` pixels inside the image.
    fn inside_image(
        &self,
        camera_pose: &Isometry3<f64>,
        intrinsics: &CameraIntrinsics,
        margin: f64,
    ) -> [bool; NUM_KEYPOINTS] {
        let (w, h) = (f64::from(intrinsics.width), f64::from(intrinsics.height));
        self.keypoints_in_image(intrinsics, camera_pose).map(|q| {
            q.is_some_and(|q| {
                q.x >= margin - 0.5
                    && q.y >= margin - 0.5
                    && q.x <= w - 0.5 - margin
                    && q.y <= h - 0.5 - margin
            })
        })
    }

    /// Whether all keypoints are `margin` (fraction of the image width) inside the image.
    fn shows_all_keypoints(
        &self,
        camera_pose: &Isometry3<f64>,
        intrinsics: &CameraIntrinsics,
        margin: f64,
    ) -> bool {
        let margin = margin * f64::from(intrinsics.width);
        self.inside_image(camera_pose, intrinsics, margin)
            .iter()
            .all(|&x| x)
    }

    fn fits_view(
        &self,
        target: &Point3<f64>,
        camera_pose: &Isometry3<f64>,
        intrinsics: &CameraIntrinsics,
    ) -> bool {
        if self.lowest_z() < TABLE_CLEARANCE {
            return false;
        }
        let flags = self.inside_image(camera_pose, intrinsics, IMAGE_MARGIN_PX);
        let inside = |k: usize| flags[k];
        if !(INDEX_MCP..=INDEX_TIP).all(inside) {
            return false;
        }
        let palm_inside = [WRIST, INDEX_MCP, MIDDLE_MCP, RING_MCP, PINKY_MCP]
            .into_iter()
            .filter(|&k| inside(k))
            .count();
        palm_inside >= 4 && !self.blocks(&Point3::from(camera_pose.translation.vector), target)
    }
}

/// The palm, hand frame, at scale `s`: a box with edges rounded to half its thickness (a
/// cuboid inside a ring of four capsules), each piece with its pose in the hand frame.
/// Capsules and cuboids, not parry's round shapes, because their ray casts are analytic.
fn palm_parts(s: f64) -> Vec<(SharedShape, Isometry3<f64>)> {
    let t = PALM_HALF_THICKNESS * s;
    let (x0, x1) = (PALM_X[0] * s + t, PALM_X[1] * s - t);
    let y = PALM_HALF_WIDTH * s - t;
    let corners = [
        Point3::new(x0, -y, 0.0),
        Point3::new(x1, -y, 0.0),
        Point3::new(x1, y, 0.0),
        Point3::new(x0, y, 0.0),
    ];
    let mut parts = vec![(
        SharedShape::cuboid(0.5 * (x1 - x0), y, t),
        Isometry3::translation(0.5 * (x0 + x1), 0.0, 0.0),
    )];
    for k in 0..4 {
        let (a, b) = (corners[k], corners[(k + 1) % 4]);
        parts.push((
            SharedShape::capsule(to_parry_point(&a), to_parry_point(&b), t),
            Isometry3::identity(),
        ));
    }
    parts
}

/// The forearm, hand frame: three capsules side by side (an elliptic rod, wider than
/// thick, widening away from the wrist), starting at the wrist keypoint with its back
/// flush with the back of the hand and reaching `forearm_length` along `back`. Empty when
/// degenerate.
fn forearm_capsules(back: &Vector3<f64>, params: &HandParams) -> Vec<SharedShape> {
    let s = params.scale;
    let r = params.forearm_radius * s;
    // across the forearm: along the hand's y (level)
    let Some(across) = (Vector3::y() - back * back.y).try_normalize(1e-9) else {
        return Vec::new();
    };
    let a = Point3::new(0.0, 0.0, PALM_HALF_THICKNESS * s - r);
    let far = a + back * params.forearm_length * s;
    let [e0, e1] = FOREARM_SPREAD.map(|e| e * r);
    [-1.0, 0.0, 1.0]
        .into_iter()
        .map(|side| {
            SharedShape::capsule(
                to_parry_point(&(a + across * side * e0)),
                to_parry_point(&(far + across * side * e1)),
                r,
            )
        })
        .collect()
}

/// Direction of the forearm from the wrist, table frame: straight back along the hand
/// unless that would not rise by [`MIN_FOREARM_ELEVATION_DEG`].
fn forearm_direction(pointing: &Vector3<f64>) -> Vector3<f64> {
    let back = -pointing;
    let min = MIN_FOREARM_ELEVATION_DEG.to_radians();
    if back.z >= min.sin() {
        return back;
    }
    let horizontal = Vector3::new(back.x, back.y, 0.0)
        .try_normalize(1e-9)
        .unwrap_or_else(Vector3::x);
    horizontal * min.cos() + Vector3::z() * min.sin()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::{HAND_LABEL, render, render_with_hand};
    use crate::scene::{SceneParams, TabletopScene, ViewParams, sample_camera_pose};

    /// Distance of `p` from the line through `a` and `b`.
    fn distance_to_line(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
        let d = (b - a).normalize();
        let v = p - a;
        (v - d * v.dot(&d)).norm()
    }

    fn top_center(scene: &TabletopScene, id: u16) -> Point3<f64> {
        scene.objects[usize::from(id)]
            .top_center()
            .expect("generated shapes are valid")
    }

    #[test]
    fn pointing_at_puts_the_tip_at_tip_and_the_index_finger_on_the_ray() {
        let params = HandParams::default();
        for (target, tip) in [
            (Point3::new(0.0, 0.0, 0.05), Point3::new(0.12, 0.05, 0.1)),
            (Point3::new(0.1, -0.1, 0.12), Point3::new(-0.03, -0.05, 0.1)),
            (Point3::new(0.0, 0.0, 0.0), Point3::new(0.0, 0.0, 0.2)),
        ] {
            let hand = PointingHand::pointing_at(target, tip, &params);
            assert!((hand.keypoints[INDEX_TIP] - tip).norm() < 1e-12);
            for k in INDEX_MCP..INDEX_TIP {
                let d = distance_to_line(&target, &hand.keypoints[k], &hand.keypoints[INDEX_TIP]);
                assert!(d < 1e-9, "keypoint {k}: {d} m off the ray");
            }
            // phalanx lengths at scale 1
            let k = &hand.keypoints;
            assert!(((k[INDEX_PIP] - k[INDEX_MCP]).norm() - 0.042).abs() < 1e-12);
            // no roll: the hand's y axis (towards the thumb) is level, and the back of the
            // hand (z) faces up unless the finger is vertical
            let rot = hand.parts[0].pose.rotation;
            assert!((rot * Vector3::y()).z.abs() < 1e-9);
            let up = (rot * Vector3::z()).z;
            assert!(up > 0.0 || (target - tip).normalize().z.abs() > 1.0 - 1e-9);
        }
    }

    #[test]
    fn keypoints_sit_inside_the_rendered_parts() {
        let params = HandParams::default();
        let hand = PointingHand::pointing_at(
            Point3::new(0.0, 0.0, 0.05),
            Point3::new(0.15, 0.0, 0.1),
            &params,
        );
        for (k, p) in hand.keypoints.iter().enumerate() {
            // joints inside (or, for tips, on the surface of) some part, within 0.1 mm
            let inside = hand.parts.iter().any(|part| {
                part.shape
                    .distance_to_point(&to_parry_pose(&part.pose), to_parry_point(p), true)
                    < 1e-4
            });
            assert!(inside, "keypoint {k} at {p:?} is not on the hand");
        }
    }

    #[test]
    fn a_hand_from_for_view_points_at_a_visible_target_and_renders_on_its_keypoints() {
        let k = CameraIntrinsics::d435_640x480();
        let params = HandParams::default();
        let mut checked = 0;
        for seed in 0..6 {
            let scene = TabletopScene::generate(seed, &SceneParams::default()).expect("valid");
            let cam = sample_camera_pose(seed, &ViewParams::default()).expect("valid view params");
            let id = (seed % scene.objects.len() as u64) as u16;
            let target = top_center(&scene, id);
            let Some(hand) = (0..8)
                .filter_map(|s| PointingHand::for_view(target, &cam, &k, &params, seed * 8 + s))
                .find(|h| !h.intersects_scene(&scene).expect("valid scene"))
            else {
                continue;
            };
            checked += 1;
            // a scene whose object parry cannot build is refused, not a panic
            let mut broken = scene.clone();
            broken.objects[0].shape.pieces.clear();
            let err = hand.intersects_scene(&broken).expect_err("no pieces");
            assert!(err.to_string().contains("pieces"), "{err}");
            // above the table, 1 mm tolerance
            for part in &hand.parts {
                let z = part.shape.compute_aabb(&to_parry_pose(&part.pose)).mins.z;
                assert!(z > -1e-3, "seed {seed}: part below the table at {z}");
            }
            // the pointing line goes through the target
            let kp = &hand.keypoints;
            for i in INDEX_MCP..INDEX_TIP {
                let d = distance_to_line(&target, &kp[i], &kp[INDEX_TIP]);
                assert!(d < 0.005, "seed {seed}: line {i}→tip misses by {d} m");
            }
            assert!(((kp[INDEX_TIP] - target).norm() - params.tip_distance).abs() < 1e-9);
            assert!((kp[INDEX_TIP].z - params.tip_height).abs() < 1e-9);

            let out = render_with_hand(&scene, &k, &cam, Some(&hand)).expect("renders");
            // index keypoints land on hand pixels (within 2 px)
            for (i, q) in hand.keypoints_in_image(&k, &cam).iter().enumerate() {
                if !(INDEX_MCP..=INDEX_TIP).contains(&i) {
                    continue;
                }
                let q = q.expect("in front of the camera");
                let (u0, v0) = k.pixel(q.x, q.y).expect("inside the image");
                let near = (-2i64..=2).any(|du| {
                    (-2i64..=2).any(|dv| {
                        let (u, v) = (i64::from(u0) + du, i64::from(v0) + dv);
                        u >= 0 && v >= 0 && out.labels.get(u as u32, v as u32) == Some(HAND_LABEL)
                    })
                });
                assert!(near, "seed {seed}: keypoint {i} at {q:?} not on the hand");
            }
            // the target is still visible
            let visible = out.labels.mask_of(id).count();
            assert!(visible > 50, "seed {seed}: target {id} shows {visible} px");
            let hand_px = out
                .labels
                .as_slice()
                .iter()
                .filter(|&&l| l == HAND_LABEL)
                .count();
            assert!(hand_px > 2000, "seed {seed}: hand shows {hand_px} px");
            // and the hand only adds pixels: without it the scene renders as before elsewhere
            let plain = render(&scene, &k, &cam).expect("renders");
            for (a, b) in out.labels.as_slice().iter().zip(plain.labels.as_slice()) {
                assert!(*a == HAND_LABEL || a == b);
            }
        }
        assert!(checked >= 4, "only {checked} of 6 scenes got a hand");
    }

    #[test]
    fn impossible_placements_are_none() {
        let k = CameraIntrinsics::d435_640x480();
        let cam = tog_core::geometry::look_at(&Point3::new(0.0, -0.4, 0.6), &Point3::origin());
        // the target is higher than tip_height + tip_distance
        let params = HandParams::default();
        assert!(PointingHand::for_view(Point3::new(0.0, 0.0, 0.3), &cam, &k, &params, 0).is_none());
        let bad = HandParams {
            scale: 0.0,
            ..params
        };
        assert!(bad.validate().is_err());
        assert!(PointingHand::for_view(Point3::origin(), &cam, &k, &bad, 0).is_none());
        // a target far outside the view
        assert!(PointingHand::for_view(Point3::new(3.0, 3.0, 0.0), &cam, &k, &params, 0).is_none());
    }

    #[test]
    fn params_round_trip_through_toml_like_json() {
        let p = HandParams::default();
        let s = serde_json::to_string(&p).expect("serialises");
        let q: HandParams = serde_json::from_str(&s).expect("parses");
        assert_eq!(p, q);
        let partial: HandParams = serde_json::from_str(r#"{"scale": 0.9}"#).expect("parses");
        assert_eq!(partial.scale, 0.9);
        assert!(serde_json::from_str::<HandParams>(r#"{"sclae": 0.9}"#).is_err());
    }
}
