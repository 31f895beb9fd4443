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

use std::ops::ControlFlow;

use nalgebra::{Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::CameraIntrinsics;
use crate::error::Result;
use crate::grasp::{Grasp, GraspSet};
use crate::gripper::{GripperBox, GripperModel};
use crate::images::DepthImage;
use crate::plane::Plane;
use crate::voxel::{CellMap, SpatialHash, floor_i64, in_box, voxel_downsample};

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

/// A gripper part placed in the camera frame: centre, axes (the grasp's rotation) and
/// half extents.
#[derive(Clone, Copy, Debug)]
struct PlacedBox {
    center: Point3<f64>,
    axes: Matrix3<f64>,
    half: Vector3<f64>,
}

impl PlacedBox {
    fn new(b: &GripperBox, grasp: &Grasp) -> Self {
        Self {
            center: Point3::from(grasp.rotation * b.center.coords + grasp.translation),
            axes: grasp.rotation,
            half: b.half_extents,
        }
    }
}

/// Whether an oriented box (centre offset `t` from an axis-aligned box's centre, unit
/// axes as the columns of `r`, half extents `hb`) overlaps the axis-aligned box of half
/// extents `ha`: the separating-axis test over the 15 candidate axes (Ericson,
/// *Real-Time Collision Detection*, 4.4.1). Touching boxes do not overlap.
pub(crate) fn obb_overlaps_aabb(
    t: &Vector3<f64>,
    r: &Matrix3<f64>,
    hb: &Vector3<f64>,
    ha: &Vector3<f64>,
) -> bool {
    // the epsilon keeps the cross-product axes robust when two edges are parallel
    let abs_r = r.abs().add_scalar(1e-12);
    for i in 0..3 {
        let rb = abs_r[(i, 0)] * hb.x + abs_r[(i, 1)] * hb.y + abs_r[(i, 2)] * hb.z;
        if t[i].abs() >= ha[i] + rb {
            return false;
        }
    }
    for j in 0..3 {
        let ra = abs_r[(0, j)] * ha.x + abs_r[(1, j)] * ha.y + abs_r[(2, j)] * ha.z;
        let d = t.x * r[(0, j)] + t.y * r[(1, j)] + t.z * r[(2, j)];
        if d.abs() >= ra + hb[j] {
            return false;
        }
    }
    for i in 0..3 {
        let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
        for j in 0..3 {
            let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
            let ra = ha[i1] * abs_r[(i2, j)] + ha[i2] * abs_r[(i1, j)];
            let rb = hb[j1] * abs_r[(i, j2)] + hb[j2] * abs_r[(i, j1)];
            let d = t[i2] * r[(i1, j)] - t[i1] * r[(i2, j)];
            if d.abs() >= ra + rb {
                return false;
            }
        }
    }
    true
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
    /// Camera frame → plane frame (rows e1, e2, normal).
    to_plane: Matrix3<f64>,
    cell: f64,
    cells: CellMap<(i64, i64), f64>,
    /// The highest top of each block of [`COARSE`] × [`COARSE`] cells, so that a box
    /// test skips whole blocks below it.
    blocks: CellMap<(i64, i64), f64>,
}

/// Cells along each side of a [`HeightMap`] block.
const COARSE: i64 = 8;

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
            to_plane: Matrix3::from_rows(&[e1.transpose(), e2.transpose(), n.transpose()]),
            cell,
            cells: CellMap::default(),
            blocks: CellMap::default(),
        };
        for p in points {
            let h = plane.signed_distance(p);
            let key = map.key(p);
            let e = map.cells.entry(key).or_insert(h);
            *e = e.max(h);
            let b = map.blocks.entry(block_of(key)).or_insert(h);
            *b = b.max(h);
        }
        map
    }

    fn key(&self, p: &Point3<f64>) -> (i64, i64) {
        (
            floor_i64(p.coords.dot(&self.e1) / self.cell),
            floor_i64(p.coords.dot(&self.e2) / self.cell),
        )
    }

    /// Whether `p` lies under an observed point (or under the plane).
    pub fn is_occupied(&self, p: &Point3<f64>) -> bool {
        let h = self.plane.signed_distance(p);
        h < 0.0 || self.cells.get(&self.key(p)).is_some_and(|&top| top > h)
    }

    /// Whether any point of the box (camera-frame `center`, unit `axes` as columns,
    /// `half` extents) is occupied ([`HeightMap::is_occupied`]). Exact: each cell under
    /// the box's footprint is a column from the plane up to its top, tested against the
    /// box with the separating-axis test.
    pub fn overlaps_box(
        &self,
        center: &Point3<f64>,
        axes: &Matrix3<f64>,
        half: &Vector3<f64>,
    ) -> bool {
        // the box's axes in the plane frame: e1, e2 along the plane, the normal up from it
        let r = self.to_plane * axes;
        let c = Vector3::new(
            center.coords.dot(&self.e1),
            center.coords.dot(&self.e2),
            self.plane.signed_distance(center),
        );
        let reach = r.abs() * half;
        let low = c.z - reach.z;
        if low < 0.0 {
            return true;
        }
        let (i0, i1) = (
            floor_i64((c.x - reach.x) / self.cell),
            floor_i64((c.x + reach.x) / self.cell),
        );
        let (j0, j1) = (
            floor_i64((c.y - reach.y) / self.cell),
            floor_i64((c.y + reach.y) / self.cell),
        );
        let half_cell = self.cell / 2.0;
        // blocks whose highest point is below the box hold no cell that reaches it
        for bi in i0.div_euclid(COARSE)..=i1.div_euclid(COARSE) {
            for bj in j0.div_euclid(COARSE)..=j1.div_euclid(COARSE) {
                if self.blocks.get(&(bi, bj)).is_none_or(|&top| top <= low) {
                    continue;
                }
                for i in i0.max(bi * COARSE)..=i1.min(bi * COARSE + COARSE - 1) {
                    for j in j0.max(bj * COARSE)..=j1.min(bj * COARSE + COARSE - 1) {
                        let Some(&top) = self.cells.get(&(i, j)) else {
                            continue;
                        };
                        if top <= low {
                            continue;
                        }
                        // the cell's occupied column, cut off a cell below the box
                        let bottom = low - self.cell;
                        let column_center = Vector3::new(
                            (i as f64 + 0.5) * self.cell,
                            (j as f64 + 0.5) * self.cell,
                            (bottom + top) / 2.0,
                        );
                        let column_half = Vector3::new(half_cell, half_cell, (top - bottom) / 2.0);
                        if obb_overlaps_aabb(&(c - column_center), &r, half, &column_half) {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }
}

/// The [`HeightMap`] block of a cell.
fn block_of((i, j): (i64, i64)) -> (i64, i64) {
    (i.div_euclid(COARSE), j.div_euclid(COARSE))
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
        self.evaluate(grasp, false, false)
    }

    /// `self.check(grasp).is_free()`, stopping at the first check that fails (the
    /// cheapest run first), so rejected grasps cost less.
    pub fn is_free(&self, grasp: &Grasp) -> bool {
        self.evaluate(grasp, true, false).is_free()
    }

    /// Whether no grasp of `grasp`'s pose at its width or narrower can be free: its
    /// opened jaws stay within [`GripperModel::body_fixed_up_to`], so the gripper's body
    /// (palm and approach corridor) is the same at every such width, and that body fails
    /// a check. A caller about to narrow a grasp (TOGNet's `fit_width`) rules it out
    /// first, for the cost of the body's checks alone.
    pub fn rules_out_narrower(&self, grasp: &Grasp) -> bool {
        self.checked_opening(grasp.width) <= self.params.gripper.body_fixed_up_to()
            && !self.body_is_free(grasp)
    }

    /// Whether the gripper's body alone, its palm and approach corridor without the
    /// fingers and the closing region, passes the collision, support and visibility
    /// checks ([`Self::is_free`] implies it).
    fn body_is_free(&self, grasp: &Grasp) -> bool {
        let r = self.evaluate(grasp, true, true);
        !r.collides && !r.below_support && !r.hidden
    }

    /// The opening the fingers are checked at: the grasp's, `opening_margin` wider, at
    /// most the gripper's largest (never narrower than the grasp's).
    fn checked_opening(&self, width: f64) -> f64 {
        (width + self.params.opening_margin)
            .min(self.params.gripper.max_width)
            .max(width)
    }

    /// The checks of one grasp. With `stop_early` the first failing check returns at
    /// once: the report's `is_free()` is still exact, its other fields may be partial.
    /// With `body_only` only the palm and approach corridor are checked (never empty).
    fn evaluate(&self, grasp: &Grasp, stop_early: bool, body_only: bool) -> CollisionReport {
        let gm = &self.params.gripper;
        let opened = self.checked_opening(grasp.width);
        let boxes = gm.boxes(opened, grasp.depth);
        let solid = boxes.inflated(self.params.safety_margin);
        let closing = gm.boxes(grasp.width, grasp.depth).closing;
        let all = [solid.left, solid.right, solid.palm, solid.approach];
        let parts = if body_only { &all[2..] } else { &all[..] };
        let mut report = CollisionReport {
            colliding_points: 0,
            inner_points: 0,
            collides: false,
            empty: false,
            below_support: false,
            hidden: false,
        };
        let to_camera = |b: &GripperBox, x: f64, y: f64, z: f64| {
            let local = b.center
                + Vector3::new(
                    x * b.half_extents.x,
                    y * b.half_extents.y,
                    z * b.half_extents.z,
                );
            Point3::from(grasp.rotation * local.coords + grasp.translation)
        };
        let below_plane = self.support.as_ref().is_some_and(|(plane, _)| {
            parts.iter().any(|b| {
                CORNERS.iter().any(|&(x, y, z)| {
                    plane.signed_distance(&to_camera(b, x, y, z)) < self.params.plane_clearance
                })
            })
        });
        report.below_support = below_plane;
        if stop_early && below_plane {
            return report;
        }
        report.hidden = self.visibility.as_ref().is_some_and(|(depth, k)| {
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
        if stop_early && report.hidden {
            return report;
        }
        // the scene points in the parts' camera-frame bounding boxes, each visited once
        // (in the first box that holds it); the whole gripper's volume also for the body
        // alone, so that a body that collides means the whole gripper does
        let voxel_volume = self.params.voxel_size.powi(3);
        let gripper_volume = boxes.left.volume()
            + boxes.right.volume()
            + boxes.palm.volume()
            + boxes.approach.volume();
        let in_voxels = gripper_volume / voxel_volume + 1e-6;
        let too_many =
            |colliding: usize| colliding as f64 / in_voxels > self.params.collision_thresh;
        let rt: Matrix3<f64> = grasp.rotation.transpose();
        let t = grasp.point();
        let all_aabbs = [solid.left, solid.right, solid.palm, solid.approach, closing]
            .map(|b| b.camera_aabb(grasp));
        let aabbs = if body_only {
            &all_aabbs[2..4]
        } else {
            &all_aabbs[..]
        };
        let (mut colliding, mut inner) = (0usize, 0usize);
        for (k, (lo, hi)) in aabbs.iter().enumerate() {
            let flow = self.scene.try_for_each_in_box(lo, hi, |_, p| {
                if aabbs[..k].iter().any(|(l, h)| in_box(p, l, h)) {
                    return ControlFlow::Continue(());
                }
                let local = Point3::from(rt * (p - t));
                if parts.iter().any(|b| b.contains(&local)) {
                    colliding += 1;
                    if stop_early && too_many(colliding) {
                        return ControlFlow::Break(());
                    }
                } else if closing.contains(&local) {
                    inner += 1;
                }
                ControlFlow::Continue(())
            });
            if flow.is_break() {
                break;
            }
        }
        report.colliding_points = colliding;
        report.inner_points = inner;
        report.collides = too_many(colliding);
        if stop_early && report.collides {
            return report;
        }
        let empty_by_volume =
            (inner as f64) < self.params.empty_thresh * closing.volume() / voxel_volume;
        report.empty = !body_only && (inner < self.params.min_inner_points || empty_by_volume);
        // only grasps that pass the cheaper checks pay for the height map
        if !below_plane
            && !report.collides
            && !report.empty
            && let Some((_, heights)) = &self.support
        {
            report.below_support = parts.iter().any(|b| {
                let placed = PlacedBox::new(b, grasp);
                heights.overlaps_box(&placed.center, &placed.axes, &placed.half)
            });
        }
        report
    }

    /// The grasps that neither collide nor are empty, in their order.
    pub fn filter(&self, grasps: &GraspSet) -> GraspSet {
        grasps.iter().filter(|g| self.is_free(g)).copied().collect()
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

    /// Grasps of every orientation, width and depth around the cube scene.
    fn random_grasps(n: usize, seed: u64) -> Vec<Grasp> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        while out.len() < n {
            let unit = |rng: &mut rand_chacha::ChaCha8Rng| -> Vector3<f64> {
                Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                )
            };
            let mut approach = unit(&mut rng);
            // mostly from the camera's side, as a detector proposes them
            approach.z = approach.z.abs() + 0.3;
            let closing = unit(&mut rng);
            let centre = Point3::new(
                rng.random_range(-0.04..0.04),
                rng.random_range(-0.04..0.04),
                rng.random_range(0.46..0.5),
            );
            let width = rng.random_range(0.01..0.085);
            let depth = rng.random_range(0.0..0.04);
            if let Some(g) = Grasp::from_axes(&centre, &approach, &closing, width, depth, 1.0) {
                out.push(g);
            }
        }
        out
    }

    fn cube_filter() -> CollisionFilter {
        let pts = cube_scene();
        let plane = Plane {
            normal: nalgebra::Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0)),
            offset: -0.52,
        };
        let k = CameraIntrinsics::graspnet_realsense();
        let mut depth = vec![0.0f32; (k.width * k.height) as usize];
        for p in &pts {
            if let Some(uv) = k.project(p)
                && let Some((u, v)) = k.pixel(uv.x, uv.y)
            {
                let d = &mut depth[(v * k.width + u) as usize];
                if *d == 0.0 || (p.z as f32) < *d {
                    *d = p.z as f32;
                }
            }
        }
        let depth = DepthImage::new(k.width, k.height, depth).expect("depth");
        CollisionFilter::new(&pts, CollisionParams::default())
            .expect("valid")
            .with_support(plane, &pts)
            .with_visibility(depth, k)
    }

    #[test]
    fn the_point_counts_match_a_scan_of_every_point_and_is_free_matches_check() {
        let f = cube_filter();
        let gm = f.params.gripper;
        let (mut free, mut collides, mut empty, mut below, mut hidden) = (0, 0, 0, 0, 0);
        for g in random_grasps(400, 5) {
            let r = f.check(&g);
            // the reference: every downsampled point against the boxes
            let opened = (g.width + f.params.opening_margin)
                .min(gm.max_width)
                .max(g.width);
            let solid = gm.boxes(opened, g.depth).inflated(f.params.safety_margin);
            let closing = gm.boxes(g.width, g.depth).closing;
            let (mut c, mut i) = (0, 0);
            for p in f.scene.points() {
                let q = Point3::from(g.rotation.transpose() * (p - g.point()));
                if [solid.left, solid.right, solid.palm, solid.approach]
                    .iter()
                    .any(|b| b.contains(&q))
                {
                    c += 1;
                } else if closing.contains(&q) {
                    i += 1;
                }
            }
            assert_eq!((r.colliding_points, r.inner_points), (c, i), "{g:?}");
            assert_eq!(f.is_free(&g), r.is_free(), "{g:?} {r:?}");
            free += usize::from(r.is_free());
            collides += usize::from(r.collides);
            empty += usize::from(r.empty);
            below += usize::from(r.below_support);
            hidden += usize::from(r.hidden);
        }
        // the sample reaches every outcome
        assert!(
            free > 0 && collides > 0 && empty > 0 && below > 0 && hidden > 0,
            "free {free} collides {collides} empty {empty} below {below} hidden {hidden}"
        );
    }

    #[test]
    fn a_grasp_whose_body_is_not_free_is_free_at_no_narrower_width() {
        let f = cube_filter();
        let fixed = f.params.gripper.body_fixed_up_to();
        // the 2F-85's 13 cm housing less two 1 cm fingers
        assert!((fixed - 0.11).abs() < 1e-12, "{fixed}");
        assert_eq!(GripperModel::graspnet_baseline().body_fixed_up_to(), 0.0);
        let (mut body_blocked, mut free) = (0, 0);
        for g in random_grasps(400, 7) {
            let body = f.body_is_free(&g);
            // the body check is part of the full one
            assert!(!f.is_free(&g) || body, "{g:?}");
            assert_eq!(f.rules_out_narrower(&g), !body, "{g:?}");
            free += usize::from(f.is_free(&g));
            if body {
                continue;
            }
            body_blocked += 1;
            for k in 0..=8 {
                let mut narrower = g;
                narrower.width = g.width * f64::from(k) / 8.0;
                assert!(f.checked_opening(narrower.width) <= fixed);
                assert!(
                    !f.is_free(&narrower),
                    "{narrower:?} {:?}",
                    f.check(&narrower)
                );
                assert!(!f.body_is_free(&narrower), "{narrower:?}");
            }
        }
        assert!(body_blocked > 50 && free > 0, "{body_blocked} {free}");
    }

    #[test]
    fn the_height_map_box_test_agrees_with_dense_sampling() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        // a tilted plane and a few blocks standing on it
        let plane = Plane {
            normal: nalgebra::Unit::new_normalize(Vector3::new(0.2, -0.1, 1.0)),
            offset: 0.0,
        };
        let n = plane.normal.into_inner();
        let (u, v) = (
            n.cross(&Vector3::x()).normalize(),
            n.cross(&n.cross(&Vector3::x()).normalize()),
        );
        let mut pts = Vec::new();
        for (cu, cv, top) in [(0.0, 0.0, 0.03), (0.03, -0.01, 0.012), (-0.02, 0.025, 0.05)] {
            for a in 0..10 {
                for b in 0..10 {
                    let h: f64 = rng.random_range(0.5..1.0) * top;
                    pts.push(Point3::from(
                        u * (cu + 0.001 * a as f64) + v * (cv + 0.001 * b as f64) + n * h,
                    ));
                }
            }
        }
        let map = HeightMap::new(&pts, plane, 0.003);
        let (mut hits, mut misses) = (0, 0);
        for _ in 0..300 {
            let axes = *nalgebra::Rotation3::from_scaled_axis(Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            ))
            .matrix();
            let half = Vector3::new(
                rng.random_range(0.001..0.01),
                rng.random_range(0.001..0.01),
                rng.random_range(0.001..0.01),
            );
            let c = Point3::from(
                u * rng.random_range(-0.04..0.05)
                    + v * rng.random_range(-0.03..0.05)
                    + n * rng.random_range(0.0..0.08),
            );
            let sampled = |grow: f64, steps: i32| {
                let s = f64::from(steps);
                (-steps..=steps).any(|i| {
                    (-steps..=steps).any(|j| {
                        (-steps..=steps).any(|k| {
                            let l = Vector3::new(f64::from(i), f64::from(j), f64::from(k)) / s;
                            let p = c + axes * (l.component_mul(&half.add_scalar(grow)));
                            map.is_occupied(&p)
                        })
                    })
                })
            };
            let exact = map.overlaps_box(&c, &axes, &half);
            if sampled(0.0, 12) {
                assert!(exact, "a sample inside is occupied: {c:?} {half:?}");
            }
            if exact {
                // what the test found lies within 0.5 mm of the box
                assert!(
                    sampled(0.0005, 40),
                    "no occupied sample near: {c:?} {half:?}"
                );
                hits += 1;
            } else {
                misses += 1;
            }
        }
        assert!(hits > 30 && misses > 30, "hits {hits} misses {misses}");
    }
}
