//! Collision checking: a backend-neutral [`CollisionChecker`] (signed distances and
//! closest points between posed primitives), its parry3d-f64 backend [`ParryChecker`]
//! (the default), and the robot-level queries the planner and the IK's collision
//! dampers need ([`RobotCollider`]: every link against the others, the scene's boxes,
//! the scene cloud as voxels, and the target's voxels).
//!
//! A second backend, coal 3.0.3 through pyo3, is `tog_planning::coal::CoalChecker`
//! (feature `coal`); `tests/collision.rs` checks the two agree.
//!
//! Conventions: distances are signed (negative = penetration depth), metres, base
//! frame; [`Proximity::normal`] points from the first shape towards the second.

use std::collections::HashMap;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::query::{ClosestPoints, closest_points, contact};
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, SharedShape};
use tog_core::geometry::{from_parry_point, to_parry_pose, to_parry_vector};
use tog_core::voxel::{cell_of, floor_i64};
use tog_core::{Error, Result};

use crate::planner::{BoxObstacle, PlanningScene};
use crate::robot::{Collision, Geometry, LinkPoses, RobotModel};

/// Two posed shapes whose distance is asked for.
#[derive(Clone, Copy, Debug)]
pub struct ShapeQuery<'a> {
    /// First shape.
    pub a: &'a Geometry,
    /// `T_base←a`.
    pub pose_a: Isometry3<f64>,
    /// Second shape.
    pub b: &'a Geometry,
    /// `T_base←b`.
    pub pose_b: Isometry3<f64>,
}

/// Signed distance and witness points of two shapes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proximity {
    /// Signed distance, metres: > 0 apart, < 0 penetration depth.
    pub distance: f64,
    /// Witness point on the first shape, base frame.
    pub point_a: Point3<f64>,
    /// Witness point on the second shape, base frame.
    pub point_b: Point3<f64>,
    /// Unit normal from the first shape towards the second (moving the first along it
    /// reduces the distance).
    pub normal: Vector3<f64>,
}

/// A collision backend: signed distances between posed primitives.
///
/// Implementations answer a whole batch per call (a backend behind Python pays its
/// round trip once per batch, not per pair). [`Geometry::Mesh`] is not a primitive: a
/// backend returns `Err` for it.
pub trait CollisionChecker: Send + Sync {
    /// A short stable name (`"parry"`, `"coal"`).
    fn name(&self) -> &str;
    /// One [`Proximity`] per query, in order.
    fn proximities(&self, queries: &[ShapeQuery<'_>]) -> Result<Vec<Proximity>>;
    /// Like [`CollisionChecker::proximities`], for a caller that only cares about pairs
    /// closer than `max_distance`: a backend may answer farther pairs less precisely (but
    /// never below `max_distance`). The default answers all precisely.
    fn proximities_within(
        &self,
        queries: &[ShapeQuery<'_>],
        max_distance: f64,
    ) -> Result<Vec<Proximity>> {
        let _ = max_distance;
        self.proximities(queries)
    }
}

impl<T: CollisionChecker + ?Sized> CollisionChecker for &T {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn proximities(&self, queries: &[ShapeQuery<'_>]) -> Result<Vec<Proximity>> {
        (**self).proximities(queries)
    }
    fn proximities_within(
        &self,
        queries: &[ShapeQuery<'_>],
        max_distance: f64,
    ) -> Result<Vec<Proximity>> {
        (**self).proximities_within(queries, max_distance)
    }
}

impl<T: CollisionChecker + ?Sized> CollisionChecker for Box<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn proximities(&self, queries: &[ShapeQuery<'_>]) -> Result<Vec<Proximity>> {
        (**self).proximities(queries)
    }
    fn proximities_within(
        &self,
        queries: &[ShapeQuery<'_>],
        max_distance: f64,
    ) -> Result<Vec<Proximity>> {
        (**self).proximities_within(queries, max_distance)
    }
}

impl<T: CollisionChecker + ?Sized> CollisionChecker for std::sync::Arc<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn proximities(&self, queries: &[ShapeQuery<'_>]) -> Result<Vec<Proximity>> {
        (**self).proximities(queries)
    }
    fn proximities_within(
        &self,
        queries: &[ShapeQuery<'_>],
        max_distance: f64,
    ) -> Result<Vec<Proximity>> {
        (**self).proximities_within(queries, max_distance)
    }
}

/// The error for a mesh handed to a primitive backend.
pub(crate) fn mesh_unsupported(filename: &str) -> Error {
    Error::invalid_argument(
        "geometry",
        format!(
            "mesh `{filename}`: the collision backends take primitives (box, cylinder, capsule, \
             sphere); give the link primitive <collision> shapes"
        ),
    )
}

/// Radius of a sphere about the shape frame's origin that holds the shape.
pub fn bounding_radius(g: &Geometry) -> f64 {
    match g {
        Geometry::Box { half_extents } => half_extents.norm(),
        Geometry::Cylinder { radius, length } => (radius * radius + length * length / 4.0).sqrt(),
        Geometry::Capsule { radius, length } => radius + length / 2.0,
        Geometry::Sphere { radius } => *radius,
        Geometry::Mesh { .. } => f64::INFINITY,
    }
}

/// The parry shape of a primitive, and the pose of parry's shape frame in the URDF
/// shape frame (parry's cylinders run along y, URDF's along z).
fn parry_shape(g: &Geometry) -> Result<(SharedShape, Option<UnitQuaternion<f64>>)> {
    let y_to_z =
        || UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
    Ok(match g {
        Geometry::Box { half_extents } => (
            SharedShape::new(Cuboid::new(to_parry_vector(half_extents))),
            None,
        ),
        Geometry::Cylinder { radius, length } => (
            SharedShape::new(Cylinder::new(length / 2.0, *radius)),
            Some(y_to_z()),
        ),
        Geometry::Capsule { radius, length } => (
            SharedShape::new(Capsule::new_z(length / 2.0, *radius)),
            None,
        ),
        Geometry::Sphere { radius } => (SharedShape::new(Ball::new(*radius)), None),
        Geometry::Mesh { filename, .. } => return Err(mesh_unsupported(filename)),
    })
}

/// Refines the distance of two separated convex shapes. parry's GJK stops when a new
/// support point is too close to its simplex, which on curved shapes (cylinders,
/// capsules, balls) leaves the distance up to ~10 µm long. The distance is also
/// `max_{|n| = 1} n · (s_B(−n) − s_A(n))` (the support functions' dual, a lower bound
/// for every `n`); a pattern search on the unit sphere from GJK's normal maximises it.
/// Returns the refined distance and normal when the search converged (its step fell
/// below 1e-11 rad) and the bound is consistent with GJK's, else `None` (keep GJK's).
fn refine_distance(
    ma: &dyn parry3d_f64::shape::SupportMap,
    pa: &parry3d_f64::math::Pose,
    mb: &dyn parry3d_f64::shape::SupportMap,
    pb: &parry3d_f64::math::Pose,
    upper: f64,
    n0: Vector3<f64>,
) -> Option<(f64, Vector3<f64>)> {
    let lower = |n: &Vector3<f64>| {
        let v = to_parry_vector(n);
        let a = ma.support_point(pa, v);
        let b = mb.support_point(pb, -v);
        v.dot(b - a)
    };
    let mut n = n0;
    let mut best = lower(&n);
    let mut step = 1e-3;
    let mut evals = 0;
    while step > 1e-11 {
        if evals > 2000 {
            return None;
        }
        // eight directions in the tangent plane
        let t1 = n
            .cross(&Vector3::x())
            .try_normalize(1e-6)
            .unwrap_or_else(|| n.cross(&Vector3::y()).normalize());
        let t2 = n.cross(&t1);
        let mut improved = false;
        for k in 0..8 {
            let ang = std::f64::consts::FRAC_PI_4 * k as f64;
            let m = (n + (t1 * ang.cos() + t2 * ang.sin()) * step).normalize();
            let l = lower(&m);
            evals += 1;
            if l > best {
                best = l;
                n = m;
                improved = true;
                break;
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    (best <= upper + 1e-12 && best > 0.0).then_some((best, n))
}

/// The parry3d-f64 backend: GJK/EPA and parry's closed forms, with the distance of
/// separated pairs refined on the support functions' dual (parry's GJK alone is up to
/// ~10 µm long on curved shapes; refined, it agrees with coal to ~1e-9 m). The witness
/// points stay GJK's (within micrometres of the exact ones).
#[derive(Clone, Copy, Debug, Default)]
pub struct ParryChecker;

impl ParryChecker {
    /// One pair, precisely.
    pub fn proximity(&self, q: &ShapeQuery<'_>) -> Result<Proximity> {
        self.proximity_refined_below(q, f64::INFINITY)
    }

    /// One pair; GJK's distance is refined only when it is below `refine_below`.
    fn proximity_refined_below(&self, q: &ShapeQuery<'_>, refine_below: f64) -> Result<Proximity> {
        let (sa, ra) = parry_shape(q.a)?;
        let (sb, rb) = parry_shape(q.b)?;
        let pose = |p: &Isometry3<f64>, r: Option<UnitQuaternion<f64>>| {
            to_parry_pose(&match r {
                Some(r) => p * Isometry3::from_parts(Translation3::identity(), r),
                None => *p,
            })
        };
        let (pa, pb) = (pose(&q.pose_a, ra), pose(&q.pose_b, rb));
        let unsupported = |e| Error::Backend {
            name: "parry".into(),
            source: format!("unsupported shape pair: {e:?}").into(),
        };
        match closest_points(&pa, sa.as_ref(), &pb, sb.as_ref(), f64::MAX).map_err(unsupported)? {
            ClosestPoints::WithinMargin(p1, p2) => {
                let (a, b) = (from_parry_point(p1), from_parry_point(p2));
                let d = b - a;
                let mut distance = d.norm();
                let mut normal = if distance > 0.0 {
                    d / distance
                } else {
                    (q.pose_b.translation.vector - q.pose_a.translation.vector)
                        .try_normalize(1e-12)
                        .unwrap_or_else(Vector3::z)
                };
                if let (Some(ma), Some(mb), true) = (
                    sa.as_support_map(),
                    sb.as_support_map(),
                    distance > 0.0 && distance < refine_below,
                ) && let Some((dr, nr)) = refine_distance(ma, &pa, mb, &pb, distance, normal)
                {
                    (distance, normal) = (dr, nr);
                }
                Ok(Proximity {
                    distance,
                    point_a: a,
                    point_b: b,
                    normal,
                })
            }
            _ => {
                let c = contact(&pa, sa.as_ref(), &pb, sb.as_ref(), 0.0)
                    .map_err(unsupported)?
                    .ok_or_else(|| Error::Backend {
                        name: "parry".into(),
                        source: "shapes intersect but no contact was found".into(),
                    })?;
                Ok(Proximity {
                    distance: c.dist.min(0.0),
                    point_a: from_parry_point(c.point1),
                    point_b: from_parry_point(c.point2),
                    normal: Vector3::new(c.normal1.x, c.normal1.y, c.normal1.z),
                })
            }
        }
    }
}

impl CollisionChecker for ParryChecker {
    fn name(&self) -> &str {
        "parry"
    }
    fn proximities(&self, queries: &[ShapeQuery<'_>]) -> Result<Vec<Proximity>> {
        queries.iter().map(|q| self.proximity(q)).collect()
    }
    fn proximities_within(
        &self,
        queries: &[ShapeQuery<'_>],
        max_distance: f64,
    ) -> Result<Vec<Proximity>> {
        // GJK's distance is at most ~10 µm long: 0.1 mm past the threshold is safe
        queries
            .iter()
            .map(|q| self.proximity_refined_below(q, max_distance + 1e-4))
            .collect()
    }
}

/// A point cloud reduced to occupied voxels, each checked as the ball of radius
/// `voxel / 2` about the mean of its points, and hashed for neighbourhood queries.
#[derive(Clone, Debug, Default)]
pub struct VoxelCloud {
    voxel: f64,
    centres: Vec<Point3<f64>>,
    /// Cell (of `CELL` voxels) → indices into `centres`.
    cells: HashMap<[i64; 3], Vec<usize>>,
    cell: f64,
}

impl VoxelCloud {
    /// Voxelises `points` at `voxel` metres (non-finite points are skipped).
    pub fn new(points: impl IntoIterator<Item = Point3<f64>>, voxel: f64) -> Result<Self> {
        if !(voxel.is_finite() && voxel > 0.0) {
            return Err(Error::invalid_argument(
                "voxel",
                format!("the voxel size must be a positive number of metres, got {voxel}"),
            ));
        }
        // each voxel's ball sits at the mean of its points: on the observed surface, where
        // the voxel's centre may lie up to half a diagonal off it (a 1 cm grid moves
        // surfaces by up to ±8.7 mm)
        let mut index: HashMap<[i64; 3], usize> = HashMap::new();
        let mut sums: Vec<(Vector3<f64>, f64)> = Vec::new();
        for p in points {
            if p.coords.iter().all(|v| v.is_finite()) {
                let i = *index.entry(voxel_key(&p, voxel)).or_insert_with(|| {
                    sums.push((Vector3::zeros(), 0.0));
                    sums.len() - 1
                });
                sums[i].0 += p.coords;
                sums[i].1 += 1.0;
            }
        }
        let centres: Vec<Point3<f64>> = sums.iter().map(|(s, n)| Point3::from(s / *n)).collect();
        let cell = voxel * 8.0;
        let mut cells: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
        for (i, c) in centres.iter().enumerate() {
            cells.entry(voxel_key(c, cell)).or_default().push(i);
        }
        Ok(Self {
            voxel,
            centres,
            cells,
            cell,
        })
    }

    /// Voxel size, metres.
    pub fn voxel(&self) -> f64 {
        self.voxel
    }
    /// The balls' centres: the mean of each occupied voxel's points.
    pub fn centres(&self) -> &[Point3<f64>] {
        &self.centres
    }
    /// Number of occupied voxels.
    pub fn len(&self) -> usize {
        self.centres.len()
    }
    /// Whether no voxel is occupied.
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }
    /// The ball each voxel is checked as.
    pub fn ball(&self) -> Geometry {
        Geometry::Sphere {
            radius: self.voxel / 2.0,
        }
    }

    /// Indices of voxels whose centre lies within `radius` of `centre`.
    pub fn within(&self, centre: &Point3<f64>, radius: f64) -> Vec<usize> {
        if self.centres.is_empty() || !radius.is_finite() {
            return Vec::new();
        }
        let lo = (centre.coords - Vector3::repeat(radius)) / self.cell;
        let hi = (centre.coords + Vector3::repeat(radius)) / self.cell;
        let mut out = Vec::new();
        for x in floor_i64(lo.x)..=floor_i64(hi.x) {
            for y in floor_i64(lo.y)..=floor_i64(hi.y) {
                for z in floor_i64(lo.z)..=floor_i64(hi.z) {
                    if let Some(ids) = self.cells.get(&[x, y, z]) {
                        out.extend(
                            ids.iter()
                                .copied()
                                .filter(|&i| (self.centres[i] - centre).norm() <= radius),
                        );
                    }
                }
            }
        }
        out
    }
}

/// What a robot collision element was checked against.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Obstacle {
    /// Another link of the robot.
    Link(String),
    /// A box of the scene, by index and name (`"table"` for box 0 of a frame's scene).
    Box(usize),
    /// The scene cloud (not the target).
    Cloud,
    /// The target's points.
    Target,
}

impl std::fmt::Display for Obstacle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Obstacle::Link(l) => write!(f, "link {l}"),
            Obstacle::Box(i) => write!(f, "box {i}"),
            Obstacle::Cloud => f.write_str("scene cloud"),
            Obstacle::Target => f.write_str("target"),
        }
    }
}

/// The closest obstacle of one robot collision element.
#[derive(Clone, Debug, PartialEq)]
pub struct Hit {
    /// The robot link.
    pub link: usize,
    /// With what.
    pub with: Obstacle,
    /// For [`Obstacle::Link`]: the other link's index.
    pub other_link: Option<usize>,
    /// Distance and witness points (`a` on the robot link).
    pub proximity: Proximity,
}

/// How [`Obstacles::from_scene_with`] turns a [`PlanningScene`] into obstacles.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObstacleParams {
    /// Voxel size of the cloud and the target, metres.
    pub voxel: f64,
    /// Scene points this close to a target point count as the target, metres.
    pub target_dilation: f64,
    /// Scene points (not the target's) inside a box grown by this are left out, metres.
    pub box_tolerance: f64,
}

/// The scene as the collider sees it: boxes, the cloud and the target as voxels.
#[derive(Clone, Debug, Default)]
pub struct Obstacles {
    /// Boxes, base frame.
    pub boxes: Vec<BoxObstacle>,
    /// The scene cloud without the target.
    pub cloud: VoxelCloud,
    /// The target's points.
    pub target: VoxelCloud,
}

impl Obstacles {
    /// Voxelises a [`PlanningScene`] (`voxel` metres, e.g. 0.01).
    pub fn from_scene(scene: &PlanningScene, voxel: f64) -> Result<Self> {
        Self::from_scene_dilated(scene, voxel, 0.0)
    }

    /// [`Obstacles::from_scene`], with every scene point within `dilation` metres of a
    /// target point counted as the target: a mask's boundary misses a ring of the
    /// object's own pixels (mixed depth at the silhouette), which would otherwise stand
    /// in the fingers' way as obstacles.
    pub fn from_scene_dilated(scene: &PlanningScene, voxel: f64, dilation: f64) -> Result<Self> {
        Self::from_scene_with(
            scene,
            &ObstacleParams {
                voxel,
                target_dilation: dilation,
                box_tolerance: 0.0,
            },
        )
    }

    /// The scene with `params`: [`Obstacles::from_scene_dilated`] at
    /// `params.voxel` and `params.target_dilation`, and the scene points that lie on or
    /// within `params.box_tolerance` of a known box left out of the cloud. The box stands
    /// for them exactly; as voxels, a table's own noisy surface points would raise it by
    /// up to a voxel and keep the fingers off anything low on it.
    pub fn from_scene_with(scene: &PlanningScene, params: &ObstacleParams) -> Result<Self> {
        let ObstacleParams {
            voxel,
            target_dilation: dilation,
            box_tolerance,
        } = *params;
        if !(dilation.is_finite() && dilation >= 0.0) {
            return Err(Error::invalid_argument(
                "dilation",
                format!("must be a finite distance >= 0, got {dilation}"),
            ));
        }
        if !(box_tolerance.is_finite() && box_tolerance >= 0.0) {
            return Err(Error::invalid_argument(
                "box_tolerance",
                format!("must be a finite distance >= 0, got {box_tolerance}"),
            ));
        }
        let mut is_target = vec![false; scene.points.len()];
        for &i in &scene.target_points {
            if let Some(t) = is_target.get_mut(i) {
                *t = true;
            } else {
                return Err(Error::invalid_argument(
                    "scene.target_points",
                    format!(
                        "index {i} is out of range for {} points",
                        scene.points.len()
                    ),
                ));
            }
        }
        for b in &scene.boxes {
            if !(b.half_extents.iter().all(|v| v.is_finite() && *v > 0.0)
                && b.pose.translation.vector.iter().all(|v| v.is_finite())
                && b.pose.rotation.coords.iter().all(|v| v.is_finite()))
            {
                return Err(Error::invalid_argument(
                    "scene.boxes",
                    format!("a box needs a finite pose and positive half extents, got {b:?}"),
                ));
            }
        }
        if dilation > 0.0 && !scene.target_points.is_empty() {
            // target points hashed in cells of the dilation: a point's neighbours within
            // it are in the 27 cells around its own
            let cell = |p: &Point3<f64>| voxel_key(p, dilation);
            let mut grid: HashMap<[i64; 3], Vec<Point3<f64>>> = HashMap::new();
            for &i in &scene.target_points {
                let p = scene.points[i];
                if p.coords.iter().all(|v| v.is_finite()) {
                    grid.entry(cell(&p)).or_default().push(p);
                }
            }
            let (mut lo, mut hi) = (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            );
            for v in grid.values().flatten() {
                lo = lo.inf(&v.coords);
                hi = hi.sup(&v.coords);
            }
            let (lo, hi) = (
                lo - Vector3::repeat(dilation),
                hi + Vector3::repeat(dilation),
            );
            for (p, t) in scene.points.iter().zip(is_target.iter_mut()) {
                let inside = (0..3).all(|k| p[k] >= lo[k] && p[k] <= hi[k]);
                if *t || !inside {
                    continue;
                }
                let c = cell(p);
                *t = (-1..=1).any(|dx| {
                    (-1..=1).any(|dy| {
                        (-1..=1).any(|dz| {
                            grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                                .is_some_and(|v| v.iter().any(|q| (q - p).norm() <= dilation))
                        })
                    })
                });
            }
        }
        // scene points a box explains (inside it grown by the tolerance)
        let to_box: Vec<_> = scene
            .boxes
            .iter()
            .map(|b| (b.pose.inverse(), b.half_extents.add_scalar(box_tolerance)))
            .collect();
        let on_box = |p: &Point3<f64>| {
            box_tolerance > 0.0
                && to_box.iter().any(|(inv, half)| {
                    let l = inv * p;
                    (0..3).all(|k| l[k].abs() <= half[k])
                })
        };
        let pick = |want: bool| {
            scene
                .points
                .iter()
                .zip(&is_target)
                .filter(move |(p, t)| **t == want && (want || !on_box(p)))
                .map(|(p, _)| *p)
        };
        Ok(Self {
            boxes: scene.boxes.clone(),
            cloud: VoxelCloud::new(pick(false), voxel)?,
            target: VoxelCloud::new(pick(true), voxel)?,
        })
    }
}

/// What a collision query includes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckOptions {
    /// Report only obstacles closer than this, metres (the dampers' influence distance).
    pub max_distance: f64,
    /// Check link pairs of the robot.
    pub self_collision: bool,
    /// Check the end effector against the target (off while grasping it: the fingers are
    /// meant to touch it).
    pub gripper_vs_target: bool,
    /// Check the arm (everything but the end effector) against the target.
    pub arm_vs_target: bool,
    /// Check the end effector against the scene cloud (off while carrying the object,
    /// whose neighbours the cloud still shows).
    pub gripper_vs_cloud: bool,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            max_distance: 0.05,
            self_collision: true,
            gripper_vs_target: true,
            arm_vs_target: true,
            gripper_vs_cloud: true,
        }
    }
}

/// The robot's collision elements, its self-collision pairs, and queries against
/// [`Obstacles`] through any [`CollisionChecker`].
///
/// Self-collision skips pairs on the same rigid body (links joined by fixed joints),
/// on adjacent bodies (one joint apart) and on sibling bodies of one parent (the two
/// fingers); [`RobotCollider::allow_pair`] removes more. The root body (the base and
/// what is fixed to it) is not checked against the scene: it stands in it.
#[derive(Clone, Debug)]
pub struct RobotCollider<'a> {
    robot: &'a RobotModel,
    /// (link, element) for every primitive collision element.
    elements: Vec<(usize, Collision)>,
    /// Pairs of element indices checked for self-collision.
    self_pairs: Vec<(usize, usize)>,
    /// Per link: part of the end effector (at or below the end-effector link).
    gripper: Vec<bool>,
    /// Per link: rigidly attached to the root (never moves, so it is not checked
    /// against the scene it stands in: the table the robot is mounted on).
    fixed: Vec<bool>,
}

impl<'a> RobotCollider<'a> {
    /// The collider of `robot`, whose end effector is everything at or below
    /// `end_effector` (e.g. `"tool0"`). Meshes are refused (primitives only).
    pub fn new(robot: &'a RobotModel, end_effector: &str) -> Result<Self> {
        let ee = robot.require_link(end_effector)?;
        let links = robot.links();
        let joints = robot.joints();
        let mut elements = Vec::new();
        for (l, link) in links.iter().enumerate() {
            for c in &link.collisions {
                if let Geometry::Mesh { filename, .. } = &c.geometry {
                    return Err(Error::InvalidRobot {
                        origin: robot.name().into(),
                        reason: format!("link `{}`: {}", link.name, mesh_unsupported(filename)),
                    });
                }
                elements.push((l, c.clone()));
            }
        }
        // rigid bodies: follow fixed joints up
        let body = |mut l: usize| {
            while let Some(j) = links[l].parent_joint {
                if joints[j].dof.is_some() || joints[j].mimic.is_some() {
                    break;
                }
                l = joints[j].parent;
            }
            l
        };
        let parent_body = |b: usize| links[b].parent_joint.map(|j| body(joints[j].parent));
        let mut gripper = vec![false; links.len()];
        for (l, is_gripper) in gripper.iter_mut().enumerate() {
            let mut cur = Some(l);
            while let Some(c) = cur {
                if c == ee {
                    *is_gripper = true;
                    break;
                }
                cur = links[c].parent_joint.map(|j| joints[j].parent);
            }
        }
        let fixed: Vec<bool> = (0..links.len()).map(|l| body(l) == 0).collect();
        let mut self_pairs = Vec::new();
        for i in 0..elements.len() {
            for k in i + 1..elements.len() {
                let (bi, bk) = (body(elements[i].0), body(elements[k].0));
                let (pi, pk) = (parent_body(bi), parent_body(bk));
                let related =
                    bi == bk || pi == Some(bk) || pk == Some(bi) || (pi.is_some() && pi == pk);
                if !related {
                    self_pairs.push((i, k));
                }
            }
        }
        Ok(Self {
            robot,
            elements,
            self_pairs,
            gripper,
            fixed,
        })
    }

    /// The robot.
    pub fn robot(&self) -> &RobotModel {
        self.robot
    }

    /// Link pairs checked for self-collision, by name.
    pub fn self_pairs(&self) -> Vec<(&str, &str)> {
        let name = |e: usize| self.robot.links()[self.elements[e].0].name.as_str();
        self.self_pairs
            .iter()
            .map(|&(a, b)| (name(a), name(b)))
            .collect()
    }

    /// Stops checking links `a` and `b` against each other.
    pub fn allow_pair(&mut self, a: &str, b: &str) -> Result<()> {
        let (la, lb) = (self.robot.require_link(a)?, self.robot.require_link(b)?);
        let elements = &self.elements;
        self.self_pairs.retain(|&(i, k)| {
            let (x, y) = (elements[i].0, elements[k].0);
            !((x == la && y == lb) || (x == lb && y == la))
        });
        Ok(())
    }

    /// Whether link `link` belongs to the end effector.
    pub fn is_gripper(&self, link: usize) -> bool {
        self.gripper.get(link).copied().unwrap_or(false)
    }

    /// For every collision element, its closest obstacle within `opts.max_distance`
    /// (self-collision pairs, boxes, cloud and target voxels as `opts` says), at the link
    /// poses `fk`. Elements with nothing that close are left out. `Err` when `fk` is not
    /// this robot's ([`RobotModel::check_link_poses`]).
    pub fn hits(
        &self,
        checker: &dyn CollisionChecker,
        fk: &LinkPoses,
        obstacles: &Obstacles,
        opts: &CheckOptions,
    ) -> Result<Vec<Hit>> {
        self.robot.check_link_poses(fk)?;
        let ball_cloud = obstacles.cloud.ball();
        let ball_target = obstacles.target.ball();
        let boxes: Vec<Geometry> = obstacles
            .boxes
            .iter()
            .map(|b| Geometry::Box {
                half_extents: b.half_extents,
            })
            .collect();
        let pose = |e: usize| fk.poses[self.elements[e].0] * self.elements[e].1.origin;
        let mut queries = Vec::new();
        // (element, obstacle, other element)
        let mut tags: Vec<(usize, Obstacle, Option<usize>)> = Vec::new();
        let reach = opts.max_distance.max(0.0);
        for (e, (link, col)) in self.elements.iter().enumerate() {
            if self.fixed[*link] {
                continue;
            }
            let pa = pose(e);
            let r = bounding_radius(&col.geometry);
            let centre = Point3::from(pa.translation.vector);
            for (i, b) in obstacles.boxes.iter().enumerate() {
                // a cheap sphere test first
                if (b.pose.translation.vector - pa.translation.vector).norm()
                    <= r + b.half_extents.norm() + reach
                {
                    queries.push(ShapeQuery {
                        a: &col.geometry,
                        pose_a: pa,
                        b: &boxes[i],
                        pose_b: b.pose,
                    });
                    tags.push((e, Obstacle::Box(i), None));
                }
            }
            let grip = self.gripper[*link];
            let clouds = [
                (
                    &obstacles.cloud,
                    &ball_cloud,
                    Obstacle::Cloud,
                    !grip || opts.gripper_vs_cloud,
                ),
                (
                    &obstacles.target,
                    &ball_target,
                    Obstacle::Target,
                    if grip {
                        opts.gripper_vs_target
                    } else {
                        opts.arm_vs_target
                    },
                ),
            ];
            for (cloud, ball, what, on) in clouds {
                if !on {
                    continue;
                }
                for v in cloud.within(&centre, r + reach + cloud.voxel()) {
                    queries.push(ShapeQuery {
                        a: &col.geometry,
                        pose_a: pa,
                        b: ball,
                        pose_b: Isometry3::translation(
                            cloud.centres[v].x,
                            cloud.centres[v].y,
                            cloud.centres[v].z,
                        ),
                    });
                    tags.push((e, what.clone(), None));
                }
            }
        }
        if opts.self_collision {
            for &(i, k) in &self.self_pairs {
                let (pi, pk) = (pose(i), pose(k));
                let ri = bounding_radius(&self.elements[i].1.geometry);
                let rk = bounding_radius(&self.elements[k].1.geometry);
                if (pi.translation.vector - pk.translation.vector).norm() <= ri + rk + reach {
                    queries.push(ShapeQuery {
                        a: &self.elements[i].1.geometry,
                        pose_a: pi,
                        b: &self.elements[k].1.geometry,
                        pose_b: pk,
                    });
                    let other = self.elements[k].0;
                    tags.push((
                        i,
                        Obstacle::Link(self.robot.links()[other].name.clone()),
                        Some(other),
                    ));
                }
            }
        }
        let prox = checker.proximities_within(&queries, opts.max_distance)?;
        if prox.len() != queries.len() {
            return Err(Error::Backend {
                name: checker.name().into(),
                source: format!(
                    "answered {} of {} distance queries",
                    prox.len(),
                    queries.len()
                )
                .into(),
            });
        }
        // the closest per (element, obstacle kind)
        let mut best: HashMap<(usize, Obstacle), Hit> = HashMap::new();
        for ((e, with, other), p) in tags.into_iter().zip(prox) {
            if p.distance > opts.max_distance {
                continue;
            }
            let link = self.elements[e].0;
            let hit = Hit {
                link,
                with: with.clone(),
                other_link: other,
                proximity: p,
            };
            best.entry((e, with))
                .and_modify(|h| {
                    if hit.proximity.distance < h.proximity.distance {
                        *h = hit.clone();
                    }
                })
                .or_insert(hit);
        }
        let mut hits: Vec<Hit> = best.into_values().collect();
        hits.sort_by(|a, b| a.proximity.distance.total_cmp(&b.proximity.distance));
        Ok(hits)
    }

    /// The closest hit at joint vector `q` if it is nearer than `margin` (a collision
    /// for the planner), else `None`.
    pub fn first_collision(
        &self,
        checker: &dyn CollisionChecker,
        q: &[f64],
        obstacles: &Obstacles,
        opts: &CheckOptions,
        margin: f64,
    ) -> Result<Option<Hit>> {
        let fk = self.robot.forward_kinematics(q)?;
        let opts = CheckOptions {
            max_distance: margin,
            ..*opts
        };
        Ok(self
            .hits(checker, &fk, obstacles, &opts)?
            .into_iter()
            .find(|h| h.proximity.distance < margin))
    }

    /// Describes a hit for a rejection ("link wrist_3_link vs table").
    pub fn describe(&self, hit: &Hit, obstacles: &Obstacles) -> String {
        let link = &self.robot.links()[hit.link].name;
        match &hit.with {
            Obstacle::Box(i) => match obstacles.boxes.get(*i) {
                Some(b) if !b.name.is_empty() => format!("link {link} vs {}", b.name),
                _ => format!("link {link} vs box {i}"),
            },
            Obstacle::Cloud | Obstacle::Target => {
                let p = hit.proximity.point_b;
                format!(
                    "link {link} vs {} near ({:.3}, {:.3}, {:.3})",
                    hit.with, p.x, p.y, p.z
                )
            }
            other => format!("link {link} vs {other}"),
        }
    }
}

/// Settings of the collision velocity dampers.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DamperConfig {
    /// Obstacles closer than this get a row, metres.
    pub influence_distance: f64,
    /// Distance the dampers keep, metres.
    pub safety_distance: f64,
    /// Fraction of the remaining margin `d − d_s` a step may close.
    pub gain: f64,
}

impl Default for DamperConfig {
    fn default() -> Self {
        Self {
            influence_distance: 0.05,
            safety_distance: 0.005,
            gain: 0.3,
        }
    }
}

/// Collision velocity dampers (Faverjon and Tournassoud; as in pink and mink) as IK
/// rows: for every robot element closer than the influence distance `d_i` to an
/// obstacle, with witness point `p` on the link, normal `n` towards the obstacle and
/// distance `d`, the step may close at most a fraction `ξ` of the margin:
/// `n · J_p(q) dq ≤ ξ (d − d_s)` (for two links, `n · (J_pa − J_pb) dq`).
pub struct CollisionDampers<'a> {
    /// The robot's elements.
    pub collider: &'a RobotCollider<'a>,
    /// The backend.
    pub checker: &'a dyn CollisionChecker,
    /// The scene.
    pub obstacles: &'a Obstacles,
    /// What is checked.
    pub options: CheckOptions,
    /// Distances and gain.
    pub config: DamperConfig,
}

/// The Jacobian (3 × dof) of a point fixed to `link`, at base-frame position `p`.
fn point_jacobian(
    robot: &RobotModel,
    fk: &LinkPoses,
    link: usize,
    p: &Point3<f64>,
) -> Result<nalgebra::Matrix3xX<f64>> {
    let j = robot.jacobian_from(fk, link)?;
    let r = p.coords - fk.poses[link].translation.vector;
    let lin = j.fixed_rows::<3>(0).into_owned();
    let ang = j.fixed_rows::<3>(3).into_owned();
    // v_p = v_o + ω × r = v_o − r × ω
    Ok(lin - r.cross_matrix() * ang)
}

impl crate::ik::StepConstraints for CollisionDampers<'_> {
    fn rows(&self, _q: &[f64], fk: &LinkPoses) -> Result<Vec<crate::ik::LinearConstraint>> {
        let c = &self.config;
        let opts = CheckOptions {
            max_distance: c.influence_distance,
            ..self.options
        };
        let robot = self.collider.robot();
        let hits = self
            .collider
            .hits(self.checker, fk, self.obstacles, &opts)?;
        let mut rows = Vec::with_capacity(hits.len());
        for h in hits {
            let p = &h.proximity;
            let mut coef = point_jacobian(robot, fk, h.link, &p.point_a)?.transpose() * p.normal;
            if let Some(other) = h.other_link {
                coef -= point_jacobian(robot, fk, other, &p.point_b)?.transpose() * p.normal;
            }
            rows.push(crate::ik::LinearConstraint {
                coefficients: coef.iter().copied().collect(),
                upper: c.gain * (p.distance - c.safety_distance),
            });
        }
        Ok(rows)
    }
}

/// The key of the cell of side `cell` that `p` falls in ([`cell_of`] as an array).
fn voxel_key(p: &Point3<f64>, cell: f64) -> [i64; 3] {
    let (x, y, z) = cell_of(p, cell);
    [x, y, z]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_of_another_robot_are_an_error() {
        let robot = RobotModel::ur5e_2f85();
        let collider = RobotCollider::new(&robot, "tool0").expect("primitives only");
        let fk = robot
            .forward_kinematics(&crate::robot::UR5E_READY)
            .expect("valid q");
        let short = LinkPoses {
            poses: fk.poses[..fk.poses.len() - 1].to_vec(),
            joint_frames: fk.joint_frames.clone(),
        };
        let obstacles = Obstacles {
            boxes: Vec::new(),
            cloud: VoxelCloud::default(),
            target: VoxelCloud::default(),
        };
        let err = collider
            .hits(&ParryChecker, &short, &obstacles, &CheckOptions::default())
            .expect_err("a pose missing");
        assert!(err.to_string().contains("fk"), "{err}");
        assert!(
            collider
                .hits(&ParryChecker, &fk, &obstacles, &CheckOptions::default())
                .is_ok()
        );
    }
}
