//! Per-scene collision labels (`collision_label/scene_%04d/collision_labels.npz`), with
//! the gripper graspnetAPI's evaluation uses (`collision_detection`).
//!
//! The gripper at a grasp, in its own frame (x approach, y closing, z height, origin at
//! the grasp point): two fingers `finger_width` wide and `height` high from
//! `x = −depth_base` to the grasp depth, outside `|y| = width / 2`, and a palm from
//! `x = −(depth_base + finger_width)` to `−depth_base` across the whole hand. The
//! obstacles are every object of the scene sampled on its surface every 8 mm (the eval's
//! voxel size; the grasped object included, as in the eval) and the table top, which a
//! gripper corner below `z = 0` hits. A grasp is labelled `true` (unusable) when a point
//! lies in a finger or the palm, when the corner test hits the table, or when fewer than
//! `empty_thresh` points of the grasped object lie between the fingers (the eval calls
//! such grasps empty). Grasps scored ≤ 0 are left `false`; loadGrasp drops them anyway.
//! For the labels the gripper is grown by [`LABEL_MARGIN`] (see there).

use nalgebra::{Matrix3, Point3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tog_core::io::graspnet::{
    GRASPS_PER_POINT, GraspLabels, NUM_ANGLES, NUM_DEPTHS, NUM_VIEWS, generate_views,
    viewpoint_params_to_matrix,
};
use tog_core::voxel::SpatialHash;
use tog_core::{Error, Result};

use crate::annotate::{angle_of, check_spacing, checked_surface_points};
use crate::scene::TabletopScene;

/// graspnetAPI's evaluation gripper.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalGripper {
    /// Finger extent along the height axis, metres.
    pub height: f64,
    /// Finger length behind the grasp point, metres.
    pub depth_base: f64,
    /// Finger (and palm) thickness, metres.
    pub finger_width: f64,
    /// Fewer object points between the fingers make the grasp "empty".
    pub empty_thresh: usize,
    /// Voxel size of the obstacle clouds, metres.
    pub voxel_size: f64,
}

impl Default for EvalGripper {
    fn default() -> Self {
        Self {
            height: 0.02,
            depth_base: 0.02,
            finger_width: 0.01,
            empty_thresh: 10,
            voxel_size: 0.008,
        }
    }
}

/// Labels grow the gripper by this much (finger and palm thickness, height, fingertip
/// reach): the eval voxelises the models' point clouds in each camera frame, so its
/// points sit up to a few millimetres from the 8 mm surface samples used here, and a
/// grasp labelled free should stay free there.
pub const LABEL_MARGIN: f64 = 0.002;

impl EvalGripper {
    /// Checks the sizes: `height` finite and > 0, `depth_base` and `finger_width` finite
    /// and >= 0, `voxel_size` finite and >= [`MIN_SURFACE_SPACING`](crate::annotate::MIN_SURFACE_SPACING), all metres.
    pub fn validate(&self) -> Result<()> {
        let checks = [
            ("height", self.height, false),
            ("depth_base", self.depth_base, true),
            ("finger_width", self.finger_width, true),
        ];
        for (name, v, zero_ok) in checks {
            if !(v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0))) {
                let bound = if zero_ok { ">= 0" } else { "> 0" };
                return Err(Error::invalid_argument(
                    "eval gripper",
                    format!("{name} must be finite and {bound} m, got {v}"),
                ));
            }
        }
        check_spacing("voxel_size", self.voxel_size)
    }

    /// The same gripper grown by `m`: fingers and palm `m` thicker outwards, `2m` higher.
    pub fn inflated(&self, m: f64) -> Self {
        Self {
            height: self.height + 2.0 * m,
            finger_width: self.finger_width + m,
            ..*self
        }
    }
}

/// What the gripper meets at one grasp.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GripperContact {
    /// A point lies inside a finger or the palm.
    pub collides: bool,
    /// Points of the grasped object between the fingers.
    pub inner: usize,
}

impl EvalGripper {
    /// Classifies points given in the gripper frame (`[x, y, z]`, `own` = belongs to the
    /// grasped object) for a grasp of `width` and `depth`.
    pub fn contact(
        &self,
        points: impl IntoIterator<Item = ([f64; 3], bool)>,
        width: f64,
        depth: f64,
    ) -> GripperContact {
        let (hw, fw, db, hh) = (
            width / 2.0,
            self.finger_width,
            self.depth_base,
            self.height / 2.0,
        );
        let mut out = GripperContact::default();
        for ([x, y, z], own) in points {
            if !(z > -hh && z < hh && y > -(hw + fw) && y < hw + fw) {
                continue;
            }
            let along_fingers = x > -db && x < depth;
            if along_fingers {
                if y < -hw || y > hw {
                    out.collides = true;
                } else if own {
                    out.inner += 1;
                }
            } else if x > -(db + fw) && x < -db {
                out.collides = true;
            }
        }
        out
    }

    /// Whether the gripper's bounding box dips below the table top, given the table's
    /// up axis and height of the gripper origin in the gripper frame.
    pub fn hits_table(
        &self,
        up: &Vector3<f64>,
        origin_height: f64,
        width: f64,
        depth: f64,
    ) -> bool {
        let (hw, hh) = (width / 2.0 + self.finger_width, self.height / 2.0);
        let lowest = [-(self.depth_base + self.finger_width), depth]
            .iter()
            .map(|x| x * up.x)
            .fold(f64::INFINITY, f64::min)
            - hw * up.y.abs()
            - hh * up.z.abs();
        origin_height + lowest < 0.0
    }
}

/// The obstacle cloud of a scene in the table frame: each object's surface every
/// `voxel_size`, with the index of the object each point belongs to. `Err` when
/// `voxel_size` is not finite or below [`MIN_SURFACE_SPACING`](crate::annotate::MIN_SURFACE_SPACING), or a shape is bad
/// ([`TabletopScene::validate`]).
pub fn scene_cloud(scene: &TabletopScene, voxel_size: f64) -> Result<Vec<(Point3<f64>, usize)>> {
    check_spacing("voxel_size", voxel_size)?;
    scene.validate()?;
    Ok(scene
        .objects
        .iter()
        .enumerate()
        .flat_map(|(i, o)| {
            let seed = u64::from(o.model.unwrap_or(o.id));
            checked_surface_points(&o.shape, voxel_size, seed)
                .into_iter()
                .map(move |p| (o.pose * p, i))
        })
        .collect())
}

/// Collision labels of every object of `scene` (object order), given each object's grasp
/// labels (`labels[i]` for `scene.objects[i]`). The gripper is `gripper` grown by
/// [`LABEL_MARGIN`]; fingertips reach `LABEL_MARGIN` further too.
#[tracing::instrument(name = "collision_labels", skip_all, fields(objects = scene.objects.len()))]
pub fn collision_labels(
    scene: &TabletopScene,
    labels: &[&GraspLabels],
    gripper: &EvalGripper,
) -> Result<Vec<Vec<bool>>> {
    gripper.validate()?;
    if labels.len() != scene.objects.len() {
        return Err(Error::invalid_argument(
            "labels",
            format!(
                "{} label sets for {} objects",
                labels.len(),
                scene.objects.len()
            ),
        ));
    }
    let cloud = scene_cloud(scene, gripper.voxel_size)?;
    let grown = gripper.inflated(LABEL_MARGIN);
    let views = generate_views(NUM_VIEWS);
    scene
        .objects
        .iter()
        .zip(labels)
        .enumerate()
        .map(|(i, (object, l))| {
            l.validate()?;
            let inv = object.pose.inverse();
            // everything in this object's model frame
            let own: Vec<bool> = cloud.iter().map(|(_, j)| *j == i).collect();
            let local = SpatialHash::new(cloud.iter().map(|(p, _)| inv * p).collect(), 0.05);
            let up = inv.rotation * Vector3::z();
            let table_offset = object.pose.translation.vector.z;
            let per_point: Vec<Vec<bool>> = l
                .points
                .par_iter()
                .enumerate()
                .map(|(pi, p)| {
                    let p = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    let base = pi * GRASPS_PER_POINT;
                    point_labels(
                        &p,
                        &l.scores[base..base + GRASPS_PER_POINT],
                        &l.offsets[base..base + GRASPS_PER_POINT],
                        &local,
                        &own,
                        &views,
                        &up,
                        up.dot(&p) + table_offset,
                        &grown,
                    )
                })
                .collect();
            Ok(per_point.concat())
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn point_labels(
    p: &Vector3<f64>,
    scores: &[f32],
    offsets: &[[f32; 3]],
    cloud: &SpatialHash,
    own: &[bool],
    views: &[Vector3<f64>],
    up: &Vector3<f64>,
    origin_height: f64,
    gripper: &EvalGripper,
) -> Vec<bool> {
    let mut out = vec![false; GRASPS_PER_POINT];
    // the gripper reaches at most this far from its origin
    let reach = {
        let (mut depth, mut width) = (0.0f64, 0.0f64);
        for (s, o) in scores.iter().zip(offsets) {
            if *s > 0.0 {
                depth = depth.max(f64::from(o[1]));
                width = width.max(f64::from(o[2]));
            }
        }
        let x = (gripper.depth_base + gripper.finger_width).max(depth + LABEL_MARGIN);
        let y = width / 2.0 + gripper.finger_width;
        (x * x + y * y + gripper.height * gripper.height / 4.0).sqrt() + 1e-6
    };
    let mut near: Vec<(Vector3<f64>, bool)> = Vec::new();
    cloud.for_each_within(&Point3::from(*p), reach, |i, q| {
        near.push((q - Point3::from(*p), own[i]));
    });
    let mut local: Vec<([f64; 3], bool)> = Vec::with_capacity(near.len());
    for (v, view) in views.iter().enumerate() {
        for k in 0..NUM_ANGLES {
            let first = (v * NUM_ANGLES + k) * NUM_DEPTHS;
            if !scores[first..first + NUM_DEPTHS].iter().any(|&s| s > 0.0) {
                continue;
            }
            let r: Matrix3<f64> = viewpoint_params_to_matrix(&-view, f64::from(angle_of(k)));
            let rt = r.transpose();
            local.clear();
            local.extend(near.iter().map(|(d, own)| ((rt * d).into(), *own)));
            let up_local = rt * up;
            for d in 0..NUM_DEPTHS {
                let idx = first + d;
                if scores[idx] <= 0.0 {
                    continue;
                }
                let [_, depth, width] = offsets[idx];
                let (width, depth) = (f64::from(width), f64::from(depth));
                let c = gripper.contact(local.iter().copied(), width, depth + LABEL_MARGIN);
                out[idx] = c.collides
                    || c.inner < gripper.empty_thresh
                    || gripper.hits_table(&up_local, origin_height, width, depth + LABEL_MARGIN);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingers_palm_and_inside_are_told_apart() {
        let g = EvalGripper::default();
        let w = 0.05;
        let c = g.contact([([0.0, 0.03, 0.0], false)], w, 0.02);
        assert!(c.collides, "right finger");
        let c = g.contact([([-0.025, 0.0, 0.0], false)], w, 0.02);
        assert!(c.collides, "palm");
        let c = g.contact(
            [([0.0, 0.0, 0.0], true), ([0.0, 0.03, 0.015], false)],
            w,
            0.02,
        );
        assert_eq!(
            c,
            GripperContact {
                collides: false,
                inner: 1
            },
            "inside, and above the fingers"
        );
        let c = g.contact([([0.03, 0.03, 0.0], false)], w, 0.02);
        assert!(!c.collides, "beyond the fingertips");
    }

    #[test]
    fn a_bad_gripper_is_named_before_any_sampling() {
        assert!(EvalGripper::default().validate().is_ok());
        let scene = TabletopScene {
            seed: 0,
            objects: Vec::new(),
        };
        let cases = [
            (
                EvalGripper {
                    voxel_size: 0.0,
                    ..EvalGripper::default()
                },
                "voxel_size",
            ),
            (
                EvalGripper {
                    voxel_size: f64::NAN,
                    ..EvalGripper::default()
                },
                "voxel_size",
            ),
            (
                EvalGripper {
                    height: -0.02,
                    ..EvalGripper::default()
                },
                "height",
            ),
        ];
        for (gripper, field) in cases {
            let err = collision_labels(&scene, &[], &gripper).expect_err("bad gripper");
            assert!(err.to_string().contains(field), "{field}: {err}");
        }
        let err = scene_cloud(&scene, 1e-9).expect_err("too fine");
        assert!(err.to_string().contains("voxel_size"), "{err}");
    }

    #[test]
    fn a_gripper_pointing_down_hits_the_table_only_when_low() {
        let g = EvalGripper::default();
        // approach straight down: the table's up axis is −x in the gripper frame
        let up = Vector3::new(-1.0, 0.0, 0.0);
        assert!(!g.hits_table(&up, 0.05, 0.05, 0.02), "tips 3 cm above");
        assert!(g.hits_table(&up, 0.01, 0.05, 0.02), "tips 1 cm below");
    }
}
