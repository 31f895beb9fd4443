//! Gripper-vs-scene collision filtering on a point cloud, after graspnet-baseline's
//! model-free collision detector.
//!
//! The scene cloud is voxelised; for each grasp the voxel points are moved into the
//! grasp frame and counted inside the fingers (opened [`CollisionParams::opening_margin`]
//! wider than the grasp, as a robot opens them before it closes), the palm and the
//! approach corridor ([`crate::gripper`]). A grasp **collides** when that count, divided by the parts'
//! volume in voxels, exceeds `collision_thresh` (graspnet-baseline's "IoU"); it is
//! **empty** when fewer than `max(min_inner_points, empty_thresh · closing volume in
//! voxels)` points lie between the fingers, i.e. the jaws would close on nothing.
//!
//! A single view hides what lies behind the objects, so two optional checks cover the
//! unseen space:
//! - [`CollisionFilter::with_support`]: no corner of the gripper may go below the
//!   support plane (the table the camera partly sees), which catches fingers reaching
//!   the table behind an object; and the scene is taken as supported from below: the
//!   space under every observed point, down to the plane, counts as occupied (a height
//!   map over the plane), which covers the hidden far sides of objects standing on it;
//! - [`CollisionFilter::with_visibility`]: the palm and the approach corridor must stay
//!   in space the camera saw to be empty (in front of the observed surface), so the
//!   wrist never sweeps through space hidden behind an object.

use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::CameraIntrinsics;
use crate::error::Result;
use crate::grasp::{Grasp, GraspSet};
use crate::gripper::{GripperBox, GripperModel};
use crate::images::DepthImage;
use crate::plane::Plane;
use crate::voxel::{CellMap, SpatialHash, voxel_downsample};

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
    /// With a support plane: gripper corners must stay this far above it, metres.
    pub plane_clearance: f64,
    /// With visibility: a palm or corridor point more than this behind the observed
    /// surface is in hidden space, metres.
    pub hidden_tolerance: f64,
    /// The fingers, palm and corridor are inflated by this much for the checks, metres:
    /// a voxelised cloud cannot see penetrations finer than its voxels.
    pub safety_margin: f64,
    /// The fingers are checked opened this much wider than the grasp's width (up to the
    /// gripper's `max_width`), metres: a robot opens the jaws past the object before it
    /// closes them (`tog_planning::QpPlanner` by at least 6 mm). The closing region
    /// (for the empty check) stays at the grasp's width.
    pub opening_margin: f64,
}

impl Default for CollisionParams {
    fn default() -> Self {
        Self {
            gripper: GripperModel::robotiq_2f85(),
            voxel_size: 0.004,
            collision_thresh: 0.0,
            empty_thresh: 0.01,
            min_inner_points: 3,
            plane_clearance: 0.002,
            hidden_tolerance: 0.01,
            safety_margin: 0.0015,
            opening_margin: 0.006,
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
    /// A gripper corner goes below the support plane.
    pub below_support: bool,
    /// The palm or corridor enters space hidden from the camera.
    pub hidden: bool,
}

impl CollisionReport {
    /// Neither colliding nor empty.
    pub fn is_free(&self) -> bool {
        !self.collides && !self.empty && !self.below_support && !self.hidden
    }
}

const CORNERS: [(f64, f64, f64); 8] = [
    (-1.0, -1.0, -1.0),
    (-1.0, -1.0, 1.0),
    (-1.0, 1.0, -1.0),
    (-1.0, 1.0, 1.0),
    (1.0, -1.0, -1.0),
    (1.0, -1.0, 1.0),
    (1.0, 1.0, -1.0),
    (1.0, 1.0, 1.0),
];
/// Sample positions across a box, in half extents.
const GRID: [f64; 5] = [-1.0, -0.5, 0.0, 0.5, 1.0];

/// Points on the surface of a box at spacing ≤ `step`, in half-extent units.
fn box_surface_samples(b: &GripperBox, step: f64) -> impl Iterator<Item = (f64, f64, f64)> {
    let n = |half: f64| ((2.0 * half / step).ceil() as usize).max(1);
    let (nx, ny, nz) = (
        n(b.half_extents.x),
        n(b.half_extents.y),
        n(b.half_extents.z),
    );
    let coord = |i: usize, n: usize| -1.0 + 2.0 * i as f64 / n as f64;
    (0..=nx).flat_map(move |i| {
        (0..=ny).flat_map(move |j| {
            (0..=nz).filter_map(move |k| {
                let on_face = i == 0 || i == nx || j == 0 || j == ny || k == 0 || k == nz;
                on_face.then(|| (coord(i, nx), coord(j, ny), coord(k, nz)))
            })
        })
    })
}

/// A voxelised scene cloud ready to check grasps against.
#[derive(Clone, Debug)]
pub struct CollisionFilter {
    params: CollisionParams,
    scene: SpatialHash,
    support: Option<(Plane, HeightMap)>,
    visibility: Option<(DepthImage, CameraIntrinsics)>,
}

/// Highest observed point above a plane, per square cell of the plane.
#[derive(Clone, Debug)]
pub struct HeightMap {
    plane: Plane,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    cell: f64,
    cells: CellMap<(i64, i64), f64>,
}

impl HeightMap {
    /// The height map of `points` over `plane`, cells of edge `cell` metres.
    pub fn new(points: &[Point3<f64>], plane: Plane, cell: f64) -> Self {
        let n = plane.normal.into_inner();
        let e1 = n
            .cross(&Vector3::x())
            .try_normalize(1e-6)
            .unwrap_or_else(|| n.cross(&Vector3::y()).normalize());
        let e2 = n.cross(&e1);
        let mut map = Self {
            plane,
            e1,
            e2,
            cell,
            cells: CellMap::default(),
        };
        for p in points {
            let h = plane.signed_distance(p);
            let key = map.key(p);
            let e = map.cells.entry(key).or_insert(h);
            *e = e.max(h);
        }
        map
    }

    fn key(&self, p: &Point3<f64>) -> (i64, i64) {
        (
            (p.coords.dot(&self.e1) / self.cell).floor() as i64,
            (p.coords.dot(&self.e2) / self.cell).floor() as i64,
        )
    }

    /// Whether `p` lies under an observed point (or under the plane).
    pub fn is_occupied(&self, p: &Point3<f64>) -> bool {
        let h = self.plane.signed_distance(p);
        h < 0.0 || self.cells.get(&self.key(p)).is_some_and(|&top| top > h)
    }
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
        if !(params.opening_margin.is_finite() && params.opening_margin >= 0.0) {
            return Err(crate::Error::invalid_argument(
                "opening_margin",
                format!(
                    "must be finite and >= 0 metres, got {}",
                    params.opening_margin
                ),
            ));
        }
        let pts = voxel_downsample(scene_points, params.voxel_size);
        Ok(Self {
            params,
            scene: SpatialHash::new(pts, 0.03),
            support: None,
            visibility: None,
        })
    }

    /// Also rejects grasps that reach below `plane` (camera frame; its normal points to
    /// the free side) or into the space under the observed `points` (usually the same
    /// cloud as given to [`CollisionFilter::new`]).
    pub fn with_support(mut self, plane: Plane, points: &[Point3<f64>]) -> Self {
        let cell = (self.params.voxel_size * 0.75).max(1e-4);
        self.support = Some((plane, HeightMap::new(points, plane, cell)));
        self
    }

    /// Also rejects grasps whose palm or approach corridor enters space hidden behind
    /// the surface seen in `depth` by a camera with `intrinsics`.
    pub fn with_visibility(mut self, depth: DepthImage, intrinsics: CameraIntrinsics) -> Self {
        self.visibility = Some((depth, intrinsics));
        self
    }

    /// The parameters in use.
    pub fn params(&self) -> &CollisionParams {
        &self.params
    }

    /// Checks one grasp (its width and depth; the gripper's own height and finger sizes).
    pub fn check(&self, grasp: &Grasp) -> CollisionReport {
        let gm = &self.params.gripper;
        let opened = (grasp.width + self.params.opening_margin)
            .min(gm.max_width)
            .max(grasp.width);
        let boxes = gm.boxes(opened, grasp.depth);
        let solid = boxes.inflated(self.params.safety_margin);
        let closing = gm.boxes(grasp.width, grasp.depth).closing;
        let rt: Matrix3<f64> = grasp.rotation.transpose();
        let t = grasp.point();
        let (mut colliding, mut inner) = (0usize, 0usize);
        self.scene.for_each_within(
            &t,
            gm.bounding_radius(opened, grasp.depth) + self.params.safety_margin,
            |_, p| {
                let local = Point3::from(rt * (p - t));
                if solid.left.contains(&local)
                    || solid.right.contains(&local)
                    || solid.palm.contains(&local)
                    || solid.approach.contains(&local)
                {
                    colliding += 1;
                } else if closing.contains(&local) {
                    inner += 1;
                }
            },
        );
        let voxel_volume = self.params.voxel_size.powi(3);
        let gripper_volume = boxes.left.volume()
            + boxes.right.volume()
            + boxes.palm.volume()
            + boxes.approach.volume();
        let collides = colliding as f64 / (gripper_volume / voxel_volume + 1e-6)
            > self.params.collision_thresh;
        let empty_by_volume =
            (inner as f64) < self.params.empty_thresh * closing.volume() / voxel_volume;
        let empty = inner < self.params.min_inner_points || empty_by_volume;
        let to_camera = |b: &GripperBox, x: f64, y: f64, z: f64| {
            let local = b.center
                + Vector3::new(
                    x * b.half_extents.x,
                    y * b.half_extents.y,
                    z * b.half_extents.z,
                );
            Point3::from(grasp.rotation * local.coords + grasp.translation)
        };
        let parts = [solid.left, solid.right, solid.palm, solid.approach];
        let below_support = self.support.as_ref().is_some_and(|(plane, heights)| {
            let below_plane = parts.iter().any(|b| {
                CORNERS.iter().any(|&(x, y, z)| {
                    plane.signed_distance(&to_camera(b, x, y, z)) < self.params.plane_clearance
                })
            });
            // only grasps that pass the cheaper checks pay for the height map
            below_plane
                || (!collides
                    && !empty
                    && parts.iter().any(|b| {
                        box_surface_samples(b, heights.cell)
                            .any(|(x, y, z)| heights.is_occupied(&to_camera(b, x, y, z)))
                    }))
        });
        let hidden = self.visibility.as_ref().is_some_and(|(depth, k)| {
            [solid.palm, solid.approach].iter().any(|b| {
                GRID.iter().any(|&x| {
                    GRID.iter().any(|&y| {
                        GRID.iter().any(|&z| {
                            let p = to_camera(b, x, y, z);
                            let Some(uv) = k.project(&p) else {
                                return false;
                            };
                            let Some((u, v)) = k.pixel(uv.x, uv.y) else {
                                return false;
                            };
                            depth
                                .get(u, v)
                                .is_some_and(|d| p.z > f64::from(d) + self.params.hidden_tolerance)
                        })
                    })
                })
            })
        });
        CollisionReport {
            colliding_points: colliding,
            inner_points: inner,
            collides,
            empty,
            below_support,
            hidden,
        }
    }

    /// The grasps that neither collide nor are empty, in their order.
    pub fn filter(&self, grasps: &GraspSet) -> GraspSet {
        grasps
            .iter()
            .filter(|g| self.check(g).is_free())
            .copied()
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        Grasp::from_axes(
            &Point3::new(x, 0.0, 0.48),
            &Vector3::z(),
            &Vector3::x(),
            width,
            depth,
            1.0,
        )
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
    fn the_fingers_are_checked_opened_past_the_grasp_width() {
        // a neighbour's wall of points 2.5 mm outside the right finger of a 6 cm grasp
        // on the cube: free when the fingers stay at 6 cm, a collision once they open by
        // the default 6 mm (3 mm a side) before closing
        let mut pts = cube_scene();
        let wall_x = 0.03 + 0.0085 + 0.0015 + 0.0025;
        for j in -10..=10 {
            for k in 0..=10 {
                pts.push(Point3::new(
                    wall_x,
                    0.002 * j as f64,
                    0.48 + 0.002 * k as f64,
                ));
            }
        }
        let grasp = top_down(0.0, 0.06, 0.015);
        let at_width = CollisionFilter::new(
            &pts,
            CollisionParams {
                opening_margin: 0.0,
                ..CollisionParams::default()
            },
        )
        .expect("valid");
        assert!(
            at_width.check(&grasp).is_free(),
            "{:?}",
            at_width.check(&grasp)
        );
        let opened = CollisionFilter::new(&pts, CollisionParams::default()).expect("valid");
        let r = opened.check(&grasp);
        assert!(r.collides, "{r:?}");
        // the closing region (and so the empty check) stays at the grasp's width
        assert_eq!(r.inner_points, at_width.check(&grasp).inner_points);
    }

    #[test]
    fn a_negative_opening_margin_is_refused() {
        let err = CollisionFilter::new(
            &cube_scene(),
            CollisionParams {
                opening_margin: -0.001,
                ..CollisionParams::default()
            },
        )
        .expect_err("negative margin");
        assert!(err.to_string().contains("opening_margin"), "{err}");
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
