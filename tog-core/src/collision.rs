//! Gripper-vs-scene collision filtering on a point cloud, after graspnet-baseline's
//! model-free collision detector.
//!
//! The scene cloud is voxelised; for each grasp the voxel points are moved into the
//! grasp frame and counted inside the fingers, the palm and the approach corridor
//! ([`crate::gripper`]). A grasp **collides** when that count, divided by the parts'
//! volume in voxels, exceeds `collision_thresh` (graspnet-baseline's "IoU"); it is
//! **empty** when fewer than `max(min_inner_points, empty_thresh · closing volume in
//! voxels)` points lie between the fingers, i.e. the jaws would close on nothing.

use nalgebra::{Matrix3, Point3};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::grasp::{Grasp, GraspSet};
use crate::gripper::GripperModel;
use crate::voxel::{SpatialHash, voxel_downsample};

/// Parameters of the cloud collision filter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CollisionParams {
    /// The gripper.
    pub gripper: GripperModel,
    /// Voxel edge for downsampling the scene cloud, metres.
    pub voxel_size: f64,
    /// Collision when (points in the gripper) / (gripper volume in voxels) exceeds this.
    /// graspnet-baseline evaluates with 0.01 at 1 cm voxels (≈ 1 point); 0 means any point.
    pub collision_thresh: f64,
    /// Empty when (points between the fingers) / (closing volume in voxels) is below this
    /// (graspnet-baseline: 0.01).
    pub empty_thresh: f64,
    /// Empty when fewer points than this lie between the fingers (HGGD needs > 2).
    pub min_inner_points: usize,
}

impl Default for CollisionParams {
    fn default() -> Self {
        Self {
            gripper: GripperModel::robotiq_2f85(),
            voxel_size: 0.004,
            collision_thresh: 0.0,
            empty_thresh: 0.01,
            min_inner_points: 3,
        }
    }
}

/// What the filter found for one grasp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollisionReport {
    /// Scene points inside the fingers, palm or approach corridor.
    pub colliding_points: usize,
    /// Scene points between the fingers.
    pub inner_points: usize,
    /// The gripper hits the scene.
    pub collides: bool,
    /// The jaws would close on (almost) nothing.
    pub empty: bool,
}

impl CollisionReport {
    /// Neither colliding nor empty.
    pub fn is_free(&self) -> bool {
        !self.collides && !self.empty
    }
}

/// A voxelised scene cloud ready to check grasps against.
#[derive(Clone, Debug)]
pub struct CollisionFilter {
    params: CollisionParams,
    scene: SpatialHash,
}

impl CollisionFilter {
    /// Voxelises `scene_points` (camera frame, metres).
    pub fn new(scene_points: &[Point3<f64>], params: CollisionParams) -> Result<Self> {
        params.gripper.validate()?;
        if !(params.voxel_size.is_finite() && params.voxel_size > 0.0) {
            return Err(crate::Error::invalid_argument(
                "voxel_size",
                format!("must be finite and > 0 metres, got {}", params.voxel_size),
            ));
        }
        let pts = voxel_downsample(scene_points, params.voxel_size);
        Ok(Self {
            params,
            scene: SpatialHash::new(pts, 0.03),
        })
    }

    /// The parameters in use.
    pub fn params(&self) -> &CollisionParams {
        &self.params
    }

    /// Checks one grasp (its width and depth; the gripper's own height and finger sizes).
    pub fn check(&self, grasp: &Grasp) -> CollisionReport {
        let gm = &self.params.gripper;
        let boxes = gm.boxes(grasp.width, grasp.depth);
        let rt: Matrix3<f64> = grasp.rotation.transpose();
        let t = grasp.point();
        let (mut colliding, mut inner) = (0usize, 0usize);
        self.scene
            .for_each_within(&t, gm.bounding_radius(grasp.width, grasp.depth), |_, p| {
                let local = Point3::from(rt * (p - t));
                if boxes.left.contains(&local)
                    || boxes.right.contains(&local)
                    || boxes.palm.contains(&local)
                    || boxes.approach.contains(&local)
                {
                    colliding += 1;
                } else if boxes.closing.contains(&local) {
                    inner += 1;
                }
            });
        let voxel_volume = self.params.voxel_size.powi(3);
        let gripper_volume = boxes.left.volume() + boxes.right.volume() + boxes.palm.volume() + boxes.approach.volume();
        let collides = colliding as f64 / (gripper_volume / voxel_volume + 1e-6) > self.params.collision_thresh;
        let empty_by_volume = (inner as f64) < self.params.empty_thresh * boxes.closing.volume() / voxel_volume;
        let empty = inner < self.params.min_inner_points || empty_by_volume;
        CollisionReport {
            colliding_points: colliding,
            inner_points: inner,
            collides,
            empty,
        }
    }

    /// The grasps that neither collide nor are empty, in their order.
    pub fn filter(&self, grasps: &GraspSet) -> GraspSet {
        grasps.iter().filter(|g| self.check(g).is_free()).copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// A 4 cm cube of points centred 0.5 m in front of the camera, 2 mm spacing, on a
    /// "table" plane 2 cm behind it.
    fn cube_scene() -> Vec<Point3<f64>> {
        let mut pts = Vec::new();
        for i in 0..=20 {
            for j in 0..=20 {
                for k in 0..=20 {
                    let on_surface = [i, j, k].iter().any(|&c| c == 0 || c == 20);
                    if on_surface {
                        pts.push(Point3::new(
                            -0.02 + 0.002 * i as f64,
                            -0.02 + 0.002 * j as f64,
                            0.48 + 0.002 * k as f64,
                        ));
                    }
                }
            }
        }
        for i in -100..=100 {
            for j in -100..=100 {
                pts.push(Point3::new(0.002 * i as f64, 0.002 * j as f64, 0.52));
            }
        }
        pts
    }

    fn top_down(x: f64, width: f64, depth: f64) -> Grasp {
        // approach along +z (into the scene), closing along x
        Grasp::from_axes(&Point3::new(x, 0.0, 0.48), &Vector3::z(), &Vector3::x(), width, depth, 1.0)
            .expect("valid axes")
    }

    #[test]
    fn a_wide_enough_grasp_is_free_and_a_narrow_one_collides() {
        let f = CollisionFilter::new(&cube_scene(), CollisionParams::default()).expect("valid");
        let ok = f.check(&top_down(0.0, 0.06, 0.015));
        assert!(ok.is_free(), "{ok:?}");
        let narrow = f.check(&top_down(0.0, 0.03, 0.015));
        assert!(narrow.collides, "{narrow:?}");
        // so deep that the fingertips hit the table 4 cm below the top face
        let deep = f.check(&top_down(0.0, 0.06, 0.045));
        assert!(deep.collides, "{deep:?}");
    }

    #[test]
    fn grasping_air_is_empty() {
        let f = CollisionFilter::new(&cube_scene(), CollisionParams::default()).expect("valid");
        let air = f.check(&top_down(0.12, 0.06, 0.01));
        assert!(air.empty && !air.collides, "{air:?}");
        let set: GraspSet = vec![top_down(0.0, 0.06, 0.015), top_down(0.12, 0.06, 0.01)].into();
        assert_eq!(f.filter(&set).len(), 1);
    }
}
