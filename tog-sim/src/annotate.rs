//! GraspNet-style grasp labels of an object model.
//!
//! As GraspNet-1Billion: grasp points on the object's surface (~5 mm apart), and at each
//! point 300 approach views (graspnetAPI's `generate_views`) × 12 in-plane angles × 4
//! depths (0.01–0.04 m). The gripper frame is graspnetAPI's
//! `viewpoint_params_to_matrix(−view, angle)`: x = approach, y = closing axis, z = height;
//! the gripper origin is the point and the contact line runs through
//! `point + depth · approach` along y.
//!
//! Each grasp is scored by closing two jaws along that line from outside: the contacts
//! are the outermost surface points on either side of the centre (the jaws close
//! symmetrically about it, so the opening is `2 · max(|s₊|, |s₋|)` plus
//! [`AnnotationParams::width_margin`]), and the score is the smallest friction
//! coefficient in 0.1…1.2 at which the contacts are in force closure
//! ([`crate::force_closure`]). A grasp is invalid (score −1) when the line misses the
//! object or does not straddle the centre, the opening exceeds the gripper's 0.1 m, a
//! jaw does not press into its contact, or a contact lies within
//! [`AnnotationParams::edge_margin`] of an edge (where a contact's normal is ill-defined).

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::{SharedShape, TriMesh};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tog_core::geometry::{from_parry_vector, to_parry_point, to_parry_vector};
use tog_core::io::graspnet::{
    GRASPS_PER_POINT, GraspLabels, NUM_ANGLES, NUM_DEPTHS, NUM_VIEWS, generate_views,
    viewpoint_params_to_matrix,
};
use tog_core::voxel::cell_of;
use tog_core::{Error, Result};

use crate::force_closure::{Contact, antipodal_min_friction, friction_score};
use crate::objects::ObjectModel;
use crate::shape::{ObjectShape, PieceGeometry};

/// Parameters of the annotation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AnnotationParams {
    /// Spacing of grasp points on the surface (one per voxel of this size), metres.
    pub point_spacing: f64,
    /// Widest opening of the gripper, metres.
    pub max_width: f64,
    /// Added to the opening that just clears the object, metres.
    pub width_margin: f64,
    /// Contacts closer than this to an edge are not scored, metres.
    pub edge_margin: f64,
    /// Normals that turn by more than this within `edge_margin` mark an edge, degrees.
    pub edge_angle_deg: f64,
}

impl Default for AnnotationParams {
    fn default() -> Self {
        Self {
            point_spacing: 0.005,
            max_width: 0.1,
            width_margin: 0.01,
            edge_margin: 0.003,
            edge_angle_deg: 30.0,
        }
    }
}

impl AnnotationParams {
    fn validate(&self) -> Result<()> {
        let ok = self.point_spacing >= 0.001
            && self.point_spacing <= 0.05
            && self.max_width > 0.0
            && self.width_margin >= 0.0
            && self.edge_margin >= 0.0
            && (0.0..=90.0).contains(&self.edge_angle_deg);
        if ok {
            Ok(())
        } else {
            Err(Error::invalid_argument(
                "annotation params",
                "need point_spacing in [1, 50] mm, max_width > 0, margins >= 0 and edge_angle_deg in [0, 90]",
            ))
        }
    }
}

/// Depth of grasp `d` (0..4), metres, as stored (`0.01 · (d + 1)`).
pub fn depth_of(d: usize) -> f32 {
    0.01 * (d + 1) as f32
}

/// In-plane angle `k` (0..12), radians, as stored (`k · π / 12`).
pub fn angle_of(k: usize) -> f32 {
    k as f32 * (std::f32::consts::PI / NUM_ANGLES as f32)
}

/// The labels of a library model (see the [module docs](self)).
pub fn annotate_model(model: &ObjectModel, params: &AnnotationParams) -> Result<GraspLabels> {
    annotate_shape(&model.shape, u64::from(model.id), params)
}

/// The labels of a shape in its own frame; `seed` fixes the surface sampling.
#[tracing::instrument(name = "annotate", skip(shape, params))]
pub fn annotate_shape(
    shape: &ObjectShape,
    seed: u64,
    params: &AnnotationParams,
) -> Result<GraspLabels> {
    params.validate()?;
    shape.validate()?;
    let annotator = Annotator::new(shape, params)?;
    let samples = surface_samples(shape, params.point_spacing, seed, 8.0);
    let points: Vec<Point3<f64>> = samples.iter().map(|(_, p, _)| *p).collect();
    // a convex shape (one piece) has no grasp whose approach leaves the surface: the
    // centre would lie outside the tangent plane, hence outside the shape
    let convex = shape.pieces.len() == 1;
    if points.is_empty() {
        return Err(Error::invalid_argument(
            "shape",
            "no surface points could be sampled",
        ));
    }
    let views = generate_views(NUM_VIEWS);
    let per_point: Vec<(Vec<[f32; 3]>, Vec<f32>)> = samples
        .par_iter()
        .map(|(_, p, n)| annotator.point(p, convex.then_some(n), &views))
        .collect();
    let mut offsets = Vec::with_capacity(points.len() * GRASPS_PER_POINT);
    let mut scores = Vec::with_capacity(points.len() * GRASPS_PER_POINT);
    for (o, s) in per_point {
        offsets.extend(o);
        scores.extend(s);
    }
    Ok(GraspLabels {
        points: points
            .iter()
            .map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .collect(),
        offsets,
        scores,
    })
}

/// The finest spacing [`surface_points`] takes, metres: finer ones would draw billions of
/// samples.
pub const MIN_SURFACE_SPACING: f64 = 1e-4;

/// Points on the outer surface of `shape` about `spacing` apart: an area-weighted sample
/// of its triangles (kept only where the union's surface is, not inside another piece),
/// thinned to the sample nearest each `spacing`-voxel's centre, in voxel order. `Err`
/// when `spacing` is not finite or below [`MIN_SURFACE_SPACING`], or the shape fails
/// [`ObjectShape::validate`].
pub fn surface_points(shape: &ObjectShape, spacing: f64, seed: u64) -> Result<Vec<Point3<f64>>> {
    check_spacing("spacing", spacing)?;
    shape.validate()?;
    Ok(checked_surface_points(shape, spacing, seed))
}

/// [`surface_points`] of a shape and spacing the caller has checked.
pub(crate) fn checked_surface_points(
    shape: &ObjectShape,
    spacing: f64,
    seed: u64,
) -> Vec<Point3<f64>> {
    surface_samples(shape, spacing, seed, 8.0)
        .into_iter()
        .map(|(_, p, _)| p)
        .collect()
}

/// `Err` naming `name` unless `spacing` is finite and at least [`MIN_SURFACE_SPACING`].
pub(crate) fn check_spacing(name: &'static str, spacing: f64) -> Result<()> {
    if spacing.is_finite() && spacing >= MIN_SURFACE_SPACING {
        Ok(())
    } else {
        Err(Error::invalid_argument(
            name,
            format!(
                "{name} must be finite and >= {MIN_SURFACE_SPACING} m (surface points are \
                 sampled every {name}), got {spacing}"
            ),
        ))
    }
}

/// `(voxel, point, outward normal)` per occupied `spacing`-voxel of the outer surface, from
/// `density · area / spacing²` area-weighted samples.
fn surface_samples(
    shape: &ObjectShape,
    spacing: f64,
    seed: u64,
    density: f64,
) -> Vec<(Voxel, Point3<f64>, Vector3<f64>)> {
    let (vertices, faces) = shape.trimesh();
    let parry = shape.parry_shape_unchecked();
    let id = parry3d_f64::math::Pose::identity();
    let areas: Vec<f64> = faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| vertices[i as usize]);
            0.5 * (b - a).cross(&(c - a)).norm()
        })
        .collect();
    let total: f64 = areas.iter().sum();
    if !(total.is_finite() && total > 0.0) {
        return Vec::new();
    }
    let samples = ((density * total / (spacing * spacing)).ceil() as usize).max(64);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7375_7266_6163_6521);
    let mut cumulative = Vec::with_capacity(areas.len());
    let mut acc = 0.0;
    for a in &areas {
        acc += a;
        cumulative.push(acc);
    }
    let eps = 5e-4;
    // draw the candidates in order, test them in parallel, keep them in draw order: the
    // result does not depend on the thread count
    let mut candidates = Vec::with_capacity(samples);
    for _ in 0..samples {
        let r = rng.random_range(0.0..total);
        let fi = cumulative.partition_point(|&c| c < r).min(faces.len() - 1);
        let [a, b, c] = faces[fi].map(|i| vertices[i as usize]);
        let (mut u, mut v): (f64, f64) = (rng.random(), rng.random());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        if let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-15) {
            candidates.push((a + (b - a) * u + (c - a) * v, n));
        }
    }
    let kept: Vec<Option<(Point3<f64>, Vector3<f64>)>> = candidates
        .par_iter()
        .map(|&(p, n)| {
            // on the union's surface: solid just inside on one side, air on the other
            let inside = |q: Point3<f64>| parry.contains_point(&id, to_parry_point(&q));
            let (plus, minus) = (inside(p + n * eps), inside(p - n * eps));
            (plus != minus).then_some((p, if plus { -n } else { n }))
        })
        .collect();
    let mut best: BTreeMap<Voxel, (f64, Point3<f64>, Vector3<f64>)> = BTreeMap::new();
    for (p, outward) in kept.into_iter().flatten() {
        let key = cell_of(&p, spacing);
        let centre =
            Point3::new(key.0 as f64 + 0.5, key.1 as f64 + 0.5, key.2 as f64 + 0.5) * spacing;
        let d = (p - centre).norm_squared();
        match best.get(&key) {
            Some((old, _, _)) if *old <= d => {}
            _ => {
                best.insert(key, (d, p, outward));
            }
        }
    }
    best.into_iter().map(|(k, (_, p, n))| (k, p, n)).collect()
}

/// A voxel index ([`cell_of`]).
type Voxel = (i64, i64, i64);

/// Voxel size of the edge map, metres.
const EDGE_VOXEL: f64 = 0.001;

/// Precomputed geometry of one shape.
struct Annotator<'a> {
    /// What rays are cast against.
    caster: Caster,
    /// Outward planes `(n, d)` of a 26-DOP around the shape, grown by 1 mm: a grasp
    /// centre outside them cannot be straddled by two surface points.
    hull: Vec<(Vector3<f64>, f64)>,
    /// How far from a grasp centre the jaws start: beyond the whole shape.
    reach: f64,
    /// Per 1 mm voxel of the surface: whether it lies near an edge (see
    /// [`Annotator::near_edge`]); contacts in voxels without a sample are tested directly.
    edges: std::collections::HashMap<Voxel, bool>,
    params: &'a AnnotationParams,
}

/// The exact shape when it is made of primitives only (analytic casts), else the union's
/// tessellation: rays from outside first meet its outer surface, and a BVH over triangles
/// casts far faster than parry's convex polyhedra.
enum Caster {
    Exact(SharedShape),
    Mesh(Box<TriMesh>),
}

impl<'a> Annotator<'a> {
    fn new(shape: &ObjectShape, params: &'a AnnotationParams) -> Result<Self> {
        let (vertices, tris) = shape.trimesh();
        if vertices.len() < 4 {
            return Err(Error::invalid_argument(
                "shape",
                "the shape spans no volume",
            ));
        }
        // a 26-DOP around the vertices: axes, edge and corner diagonals
        let mut hull = Vec::with_capacity(26);
        for i in -1i32..=1 {
            for j in -1i32..=1 {
                for k in -1i32..=1 {
                    let Some(n) =
                        Vector3::new(f64::from(i), f64::from(j), f64::from(k)).try_normalize(1e-12)
                    else {
                        continue;
                    };
                    let d = vertices
                        .iter()
                        .map(|v| n.dot(&v.coords))
                        .fold(f64::NEG_INFINITY, f64::max);
                    hull.push((n, d + 0.001));
                }
            }
        }
        let primitives_only = shape
            .pieces
            .iter()
            .all(|p| matches!(p.geometry, PieceGeometry::Primitive(_)));
        let caster = if primitives_only {
            Caster::Exact(shape.parry_shape_unchecked())
        } else {
            let pts: Vec<_> = vertices.iter().map(to_parry_point).collect();
            Caster::Mesh(Box::new(TriMesh::new(pts, tris).map_err(|e| {
                Error::invalid_argument("shape", format!("cannot mesh the shape: {e}"))
            })?))
        };
        let radius = vertices.iter().map(|v| v.coords.norm()).fold(0.0, f64::max);
        let mut annotator = Self {
            caster,
            hull,
            // centres lie inside the 26-DOP, within √3·radius + 2 mm of the origin: a jaw
            // starting 3·radius + 1 cm away starts outside
            reach: 3.0 * radius + 0.01,
            edges: std::collections::HashMap::new(),
            params,
        };
        if params.edge_margin > 0.0 {
            let samples = surface_samples(shape, EDGE_VOXEL, 0x6564_6765, 4.0);
            let flags: Vec<(Voxel, bool)> = samples
                .par_iter()
                .map(|(key, p, n)| {
                    let (a, b) = crate::force_closure::tangent_basis(n);
                    let origin = p + n * 0.005;
                    (*key, annotator.near_edge(&origin, &-n, n, &a, &b))
                })
                .collect();
            annotator.edges = flags.into_iter().collect();
        }
        Ok(annotator)
    }

    /// Whether a contact at `point` (outward `normal`, hit by a ray from `origin` along
    /// `dir`) lies near an edge: looked up in the edge map, tested directly when its voxel
    /// holds no sample.
    #[allow(clippy::too_many_arguments)]
    fn contact_near_edge(
        &self,
        point: &Point3<f64>,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        normal: &Vector3<f64>,
        a: &Vector3<f64>,
        b: &Vector3<f64>,
    ) -> bool {
        let key = cell_of(point, EDGE_VOXEL);
        match self.edges.get(&key) {
            Some(&edge) => edge,
            None => self.near_edge(origin, dir, normal, a, b),
        }
    }

    fn in_hull(&self, p: &Point3<f64>) -> bool {
        self.hull.iter().all(|(n, d)| n.dot(&p.coords) <= *d)
    }

    /// The first surface hit of a ray from `origin` along `dir`: point and outward normal.
    fn hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let ray = Ray::new(to_parry_point(origin), to_parry_vector(dir));
        match &self.caster {
            Caster::Exact(s) => s.cast_local_ray_and_get_normal(&ray, 2.0 * self.reach, true),
            Caster::Mesh(m) => m.cast_local_ray_and_get_normal(&ray, 2.0 * self.reach, true),
        }
        .map(|h| {
            // the face normal, turned to face the ray: outward for a hit from outside
            let n = from_parry_vector(h.normal);
            (h.time_of_impact, if n.dot(dir) > 0.0 { -n } else { n })
        })
    }

    /// Whether the surface around a contact (hit by a ray along `dir`) stays smooth within
    /// the edge margin across the two directions `a` and `b` perpendicular to the ray.
    fn near_edge(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        normal: &Vector3<f64>,
        a: &Vector3<f64>,
        b: &Vector3<f64>,
    ) -> bool {
        let m = self.params.edge_margin;
        if m == 0.0 {
            return false;
        }
        let cos_max = self.params.edge_angle_deg.to_radians().cos();
        [a * m, -a * m, b * m, -b * m]
            .iter()
            .any(|o| match self.hit(&(origin + o), dir) {
                Some((_, n)) => n.dot(normal) < cos_max,
                None => true,
            })
    }

    /// Offsets and scores of the grasps at one point, `(view, angle, depth)` order.
    ///
    /// `outward_only`: the surface normal of a convex shape; views whose approach points
    /// out of the surface are invalid without casting a ray.
    fn point(
        &self,
        p: &Point3<f64>,
        outward_only: Option<&Vector3<f64>>,
        views: &[Vector3<f64>],
    ) -> (Vec<[f32; 3]>, Vec<f32>) {
        let mut offsets = Vec::with_capacity(GRASPS_PER_POINT);
        let mut scores = Vec::with_capacity(GRASPS_PER_POINT);
        for view in views {
            if outward_only.is_some_and(|n| (-view).dot(n) > 1e-9) {
                for k in 0..NUM_ANGLES {
                    for d in 0..NUM_DEPTHS {
                        offsets.push([angle_of(k), depth_of(d), 0.0]);
                        scores.push(-1.0);
                    }
                }
                continue;
            }
            for k in 0..NUM_ANGLES {
                let angle = angle_of(k);
                let r = viewpoint_params_to_matrix(&-view, f64::from(angle));
                let (x, y, z) = (
                    r.column(0).into_owned(),
                    r.column(1).into_owned(),
                    r.column(2).into_owned(),
                );
                for d in 0..NUM_DEPTHS {
                    let depth = depth_of(d);
                    let c = p + x * f64::from(depth);
                    let (width, score) = self.grasp(&c, &x, &y, &z);
                    offsets.push([angle, depth, width]);
                    scores.push(score);
                }
            }
        }
        (offsets, scores)
    }

    /// `(width, score)` of the grasp with centre `c`, approach `x`, closing axis `y` and
    /// height axis `z`; width 0 when the line misses the object.
    fn grasp(
        &self,
        c: &Point3<f64>,
        x: &Vector3<f64>,
        y: &Vector3<f64>,
        z: &Vector3<f64>,
    ) -> (f32, f32) {
        if !self.in_hull(c) {
            return (0.0, -1.0);
        }
        let from_plus = c + y * self.reach;
        let from_minus = c - y * self.reach;
        let (Some((t1, n1)), Some((t2, n2))) =
            (self.hit(&from_plus, &-y), self.hit(&from_minus, y))
        else {
            return (0.0, -1.0);
        };
        let (s_plus, s_minus) = (self.reach - t1, t2 - self.reach);
        if !(s_plus > 0.0 && s_minus < 0.0) {
            return (0.0, -1.0);
        }
        let width = 2.0 * s_plus.max(-s_minus) + self.params.width_margin;
        if width > self.params.max_width {
            return (width as f32, -1.0);
        }
        let mu = antipodal_min_friction(
            &Contact {
                point: c + y * s_plus,
                normal: n1,
            },
            &Contact {
                point: c + y * s_minus,
                normal: n2,
            },
        );
        let score = friction_score(mu);
        if score > 0.0
            && (self.contact_near_edge(&(c + y * s_plus), &from_plus, &-y, &n1, x, z)
                || self.contact_near_edge(&(c + y * s_minus), &from_minus, y, &n2, x, z))
        {
            return (width as f32, -1.0);
        }
        (width as f32, score)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Primitive;

    #[test]
    fn surface_points_lie_on_the_surface_about_a_spacing_apart() {
        let shape = ObjectShape::primitive(Primitive::Box {
            half_extents: [0.02, 0.03, 0.04],
        });
        let pts = surface_points(&shape, 0.005, 1).expect("valid spacing");
        // area 2·(4·6 + 4·8 + 6·8) cm² = 208 cm², 0.25 cm² per point → ~830 points
        assert!((600..1100).contains(&pts.len()), "{} points", pts.len());
        for p in &pts {
            let d = [p.x.abs() - 0.02, p.y.abs() - 0.03, p.z.abs() - 0.04];
            let on_face = d.iter().any(|v| v.abs() < 1e-9) && d.iter().all(|v| *v < 1e-9);
            assert!(on_face, "{p} is not on the box");
        }
        assert_eq!(
            pts,
            surface_points(&shape, 0.005, 1).expect("valid spacing"),
            "deterministic"
        );
    }

    #[test]
    fn a_spacing_too_fine_to_sample_is_an_error() {
        let shape = ObjectShape::primitive(Primitive::Sphere { radius: 0.02 });
        for spacing in [0.0, -0.005, 1e-9, f64::NAN, f64::INFINITY] {
            let err = surface_points(&shape, spacing, 1).expect_err("bad spacing");
            assert!(err.to_string().contains("spacing"), "{spacing}: {err}");
        }
        let hollow = ObjectShape { pieces: Vec::new() };
        let err = annotate_shape(&hollow, 0, &AnnotationParams::default()).expect_err("no pieces");
        assert!(err.to_string().contains("pieces"), "{err}");
    }
}
