//! Object shapes as unions of convex pieces: exact primitives (boxes, cylinders, balls,
//! capsules) and convex hulls. One description serves every consumer: parry (rendering,
//! ground truth, annotation) takes the pieces as a compound, DART takes primitives as its
//! own shapes and hulls as meshes, and the GraspNet writer tessellates the union.

use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, SharedShape};
use parry3d_f64::transformation::convex_hull;
use serde::{Deserialize, Serialize};
use tog_core::geometry::{from_parry_point, to_parry_point, to_parry_pose, to_parry_vector};
use tog_core::{Error, Result};

use crate::scene::Primitive;

/// A convex polyhedron: hull vertices and outward-wound triangles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConvexHull {
    /// Vertices, metres, in the piece frame.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles (indices into `vertices`), counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
}

impl ConvexHull {
    /// The hull of `points`; `None` when they span no volume.
    pub fn of(points: &[Point3<f64>]) -> Option<Self> {
        if points.len() < 4 {
            return None;
        }
        let pts: Vec<_> = points.iter().map(to_parry_point).collect();
        let (vertices, faces) = convex_hull(&pts);
        let hull = Self {
            vertices: vertices.iter().map(|v| [v.x, v.y, v.z]).collect(),
            faces,
        };
        (hull.faces.len() >= 4 && SharedShape::convex_hull(&pts).is_some()).then_some(hull)
    }
}

/// The geometry of one piece.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum PieceGeometry {
    /// An exact primitive.
    Primitive(Primitive),
    /// A convex polyhedron.
    Convex(ConvexHull),
}

/// One convex piece and its pose in the object frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Piece {
    /// Geometry.
    pub geometry: PieceGeometry,
    /// `T_object←piece`.
    pub pose: Isometry3<f64>,
}

/// Mass properties of an object at a given density.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassProperties {
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the object frame, metres.
    pub com: Point3<f64>,
    /// Inertia tensor about the centre of mass, object axes, kg·m².
    pub inertia: Matrix3<f64>,
}

/// A union of convex pieces in the object frame (z up when resting upright).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectShape {
    /// The pieces; they may overlap slightly.
    pub pieces: Vec<Piece>,
}

impl ObjectShape {
    /// A single primitive at the object origin.
    pub fn primitive(p: Primitive) -> Self {
        Self {
            pieces: vec![Piece {
                geometry: PieceGeometry::Primitive(p),
                pose: Isometry3::identity(),
            }],
        }
    }

    /// The convex hull of `points`.
    pub fn convex(points: &[Point3<f64>]) -> Result<Self> {
        let hull = ConvexHull::of(points)
            .ok_or_else(|| Error::invalid_argument("points", "the points span no volume"))?;
        Ok(Self {
            pieces: vec![Piece {
                geometry: PieceGeometry::Convex(hull),
                pose: Isometry3::identity(),
            }],
        })
    }

    /// The same shape moved by `t` (every piece's pose becomes `t · pose`).
    pub fn transformed(mut self, t: &Isometry3<f64>) -> Self {
        for p in &mut self.pieces {
            p.pose = t * p.pose;
        }
        self
    }

    /// Adds a piece.
    pub fn with(mut self, geometry: PieceGeometry, pose: Isometry3<f64>) -> Self {
        self.pieces.push(Piece { geometry, pose });
        self
    }

    /// The single primitive, if this shape is exactly one primitive at the origin.
    pub fn as_primitive(&self) -> Option<&Primitive> {
        match self.pieces.as_slice() {
            [
                Piece {
                    geometry: PieceGeometry::Primitive(p),
                    pose,
                },
            ] if *pose == Isometry3::identity() => Some(p),
            _ => None,
        }
    }

    /// Checks that every piece can be built as a parry shape: at least one piece, finite
    /// piece poses, primitive sizes finite and > 0 (a capsule's `half_height` >= 0), and
    /// hulls of at least 4 finite vertices and 4 faces, with face indices in range, that
    /// span a volume. Shapes of the library and of [`ObjectShape::convex`] pass; a
    /// hand-built or deserialized one may not. Rendering, ground truth, annotation,
    /// model files and settling call it (through [`TabletopScene::validate`] for
    /// scenes) before building parry shapes.
    ///
    /// [`TabletopScene::validate`]: crate::scene::TabletopScene::validate
    pub fn validate(&self) -> Result<()> {
        match self.problem() {
            Some(problem) => Err(Error::invalid_argument("shape", problem)),
            None => Ok(()),
        }
    }

    /// What [`ObjectShape::validate`] objects to, if anything.
    pub(crate) fn problem(&self) -> Option<String> {
        if self.pieces.is_empty() {
            return Some(
                "`pieces` is empty; a shape needs at least one piece (build it with \
                 ObjectShape::primitive or ObjectShape::convex)"
                    .into(),
            );
        }
        self.pieces
            .iter()
            .enumerate()
            .find_map(|(i, p)| piece_problem(p).map(|problem| format!("pieces[{i}]: {problem}")))
    }

    /// Each piece as a parry shape and its pose in the object frame.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when the shape fails [`ObjectShape::validate`].
    pub fn parts(&self) -> Result<Vec<(Isometry3<f64>, SharedShape)>> {
        self.validate()?;
        Ok(self.parts_unchecked())
    }

    /// [`ObjectShape::parts`] of a shape that passed [`ObjectShape::validate`] (parry
    /// panics on a bad piece).
    pub(crate) fn parts_unchecked(&self) -> Vec<(Isometry3<f64>, SharedShape)> {
        self.pieces
            .iter()
            .map(|p| {
                let (offset, shape) = piece_shape(&p.geometry);
                (p.pose * offset, shape)
            })
            .collect()
    }

    /// The parry shape of the union in the object frame.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when the shape fails [`ObjectShape::validate`].
    pub fn parry_shape(&self) -> Result<SharedShape> {
        self.validate()?;
        Ok(self.parry_shape_unchecked())
    }

    /// [`ObjectShape::parry_shape`] of a shape that passed [`ObjectShape::validate`]
    /// (parry panics on an empty compound or a bad piece).
    pub(crate) fn parry_shape_unchecked(&self) -> SharedShape {
        let parts = self.parts_unchecked();
        match parts.as_slice() {
            [(pose, shape)] if *pose == Isometry3::identity() => shape.clone(),
            _ => SharedShape::compound(
                parts
                    .into_iter()
                    .map(|(pose, shape)| (to_parry_pose(&pose), shape))
                    .collect(),
            ),
        }
    }

    /// Mass, centre of mass and inertia at `density` kg/m³ (overlaps counted twice; the
    /// library keeps them small).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when the shape fails [`ObjectShape::validate`] or
    /// `density` is not finite and > 0.
    pub fn mass_properties(&self, density: f64) -> Result<MassProperties> {
        if !(density.is_finite() && density > 0.0) {
            return Err(Error::invalid_argument(
                "density",
                format!("must be finite and > 0 kg/m³ (water: 1000), got {density}"),
            ));
        }
        self.validate()?;
        Ok(self.mass_properties_unchecked(density))
    }

    /// [`ObjectShape::mass_properties`] of a shape that passed [`ObjectShape::validate`].
    pub(crate) fn mass_properties_unchecked(&self, density: f64) -> MassProperties {
        let mp = self.parry_shape_unchecked().mass_properties(density);
        let inertia = mp.reconstruct_inertia_matrix();
        MassProperties {
            mass: mp.mass(),
            com: from_parry_point(mp.local_com),
            inertia: Matrix3::from_fn(|r, c| inertia.col(c)[r]),
        }
    }

    /// A triangle mesh of the union (pieces tessellated and concatenated, so interiors of
    /// overlapping pieces stay inside), object frame.
    pub fn trimesh(&self) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
        let mut vertices = Vec::new();
        let mut faces = Vec::new();
        for piece in &self.pieces {
            let (v, f) = piece_mesh(&piece.geometry);
            let base = vertices.len() as u32;
            vertices.extend(v.iter().map(|p| piece.pose.transform_point(p)));
            faces.extend(f.iter().map(|t| [t[0] + base, t[1] + base, t[2] + base]));
        }
        (vertices, faces)
    }

    /// Whether an object-frame point is inside any piece.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when the shape fails [`ObjectShape::validate`].
    pub fn contains(&self, p: &Point3<f64>) -> Result<bool> {
        Ok(self
            .parry_shape()?
            .contains_point(&to_parry_pose(&Isometry3::identity()), to_parry_point(p)))
    }
}

/// What makes `piece` unusable as a parry shape, if anything (see
/// [`ObjectShape::validate`]).
fn piece_problem(piece: &Piece) -> Option<String> {
    let pose = &piece.pose;
    if !(pose.translation.vector.iter().all(|v| v.is_finite())
        && pose.rotation.coords.iter().all(|v| v.is_finite()))
    {
        return Some(format!("`pose` must be finite, got {pose:?}"));
    }
    let positive = |v: f64| v.is_finite() && v > 0.0;
    match &piece.geometry {
        PieceGeometry::Primitive(Primitive::Box { half_extents }) => (!half_extents
            .iter()
            .all(|&v| positive(v)))
        .then(|| format!("box `half_extents` must be finite and > 0 m, got {half_extents:?}")),
        PieceGeometry::Primitive(Primitive::Cylinder {
            radius,
            half_height,
        }) => (!(positive(*radius) && positive(*half_height))).then(|| {
            format!(
                "cylinder `radius` and `half_height` must be finite and > 0 m, got radius \
                 {radius} and half_height {half_height}"
            )
        }),
        PieceGeometry::Primitive(Primitive::Sphere { radius }) => (!positive(*radius))
            .then(|| format!("sphere `radius` must be finite and > 0 m, got {radius}")),
        PieceGeometry::Primitive(Primitive::Capsule {
            radius,
            half_height,
        }) => (!(positive(*radius) && half_height.is_finite() && *half_height >= 0.0)).then(|| {
            format!(
                "capsule `radius` must be finite and > 0 m and `half_height` finite and \
                     >= 0 m, got radius {radius} and half_height {half_height}"
            )
        }),
        PieceGeometry::Convex(h) => hull_problem(h),
    }
}

/// What makes a hull unusable (see [`ObjectShape::validate`]), if anything.
fn hull_problem(h: &ConvexHull) -> Option<String> {
    if h.vertices.len() < 4 || h.faces.len() < 4 {
        return Some(format!(
            "a convex hull needs at least 4 `vertices` and 4 `faces`, got {} and {}; build it \
             with ConvexHull::of",
            h.vertices.len(),
            h.faces.len()
        ));
    }
    if let Some(v) = h.vertices.iter().find(|v| !v.iter().all(|c| c.is_finite())) {
        return Some(format!("convex hull `vertices` must be finite, got {v:?}"));
    }
    let n = h.vertices.len();
    if let Some(f) = h.faces.iter().find(|f| f.iter().any(|&i| i as usize >= n)) {
        return Some(format!(
            "convex hull face {f:?} in `faces` indexes past its {n} vertices"
        ));
    }
    if convex_shape(h).is_none() {
        return Some(
            "convex hull `vertices` span no volume (they are coplanar or repeated); build \
             it with ConvexHull::of"
                .into(),
        );
    }
    None
}

/// The parry shape of a piece and the pose of that shape in the piece frame (parry
/// cylinders stand along y, ours along z: a quarter turn about x).
fn piece_shape(g: &PieceGeometry) -> (Isometry3<f64>, SharedShape) {
    let id = Isometry3::identity();
    match g {
        PieceGeometry::Primitive(p) => match *p {
            Primitive::Box { half_extents } => (
                id,
                SharedShape::new(Cuboid::new(to_parry_vector(&Vector3::from(half_extents)))),
            ),
            Primitive::Cylinder {
                radius,
                half_height,
            } => (
                Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2),
                SharedShape::new(Cylinder::new(half_height, radius)),
            ),
            Primitive::Sphere { radius } => (id, SharedShape::new(Ball::new(radius))),
            Primitive::Capsule {
                radius,
                half_height,
            } => (
                id,
                SharedShape::new(Capsule::new(
                    to_parry_vector(&Vector3::new(0.0, 0.0, -half_height)),
                    to_parry_vector(&Vector3::new(0.0, 0.0, half_height)),
                    radius,
                )),
            ),
        },
        PieceGeometry::Convex(h) => (
            id,
            convex_shape(h).expect("ObjectShape::validate at the entry points checked the hull"),
        ),
    }
}

/// The parry hull of `h`'s vertices; `None` when they span no volume.
fn convex_shape(h: &ConvexHull) -> Option<SharedShape> {
    let pts: Vec<_> = h
        .vertices
        .iter()
        .map(|v| to_parry_vector(&Vector3::from(*v)))
        .collect();
    SharedShape::convex_hull(&pts)
}

/// Tessellation of a piece: 48 segments around, 24 rings for balls.
fn piece_mesh(g: &PieceGeometry) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    const SEG: usize = 48;
    match g {
        PieceGeometry::Convex(h) => (
            h.vertices.iter().map(|v| Point3::from(*v)).collect(),
            h.faces.clone(),
        ),
        PieceGeometry::Primitive(Primitive::Box {
            half_extents: [x, y, z],
        }) => {
            let v: Vec<Point3<f64>> = (0..8)
                .map(|i| {
                    Point3::new(
                        if i & 1 == 0 { -x } else { *x },
                        if i & 2 == 0 { -y } else { *y },
                        if i & 4 == 0 { -z } else { *z },
                    )
                })
                .collect();
            let f = vec![
                [0, 2, 3],
                [0, 3, 1],
                [4, 5, 7],
                [4, 7, 6],
                [0, 1, 5],
                [0, 5, 4],
                [2, 6, 7],
                [2, 7, 3],
                [0, 4, 6],
                [0, 6, 2],
                [1, 3, 7],
                [1, 7, 5],
            ];
            (v, f)
        }
        PieceGeometry::Primitive(Primitive::Cylinder {
            radius,
            half_height,
        }) => lathe(
            &[
                (0.0, -half_height),
                (*radius, -half_height),
                (*radius, *half_height),
                (0.0, *half_height),
            ],
            SEG,
        ),
        PieceGeometry::Primitive(Primitive::Sphere { radius }) => {
            let profile: Vec<(f64, f64)> = (0..=24)
                .map(|i| {
                    let a = -PI / 2.0 + PI * i as f64 / 24.0;
                    (radius * a.cos(), radius * a.sin())
                })
                .collect();
            lathe(&profile, SEG)
        }
        PieceGeometry::Primitive(Primitive::Capsule {
            radius,
            half_height,
        }) => {
            let mut profile = Vec::new();
            for i in 0..=12 {
                let a = -PI / 2.0 + PI / 2.0 * i as f64 / 12.0;
                profile.push((radius * a.cos(), radius * a.sin() - half_height));
            }
            for i in 0..=12 {
                let a = PI / 2.0 * i as f64 / 12.0;
                profile.push((radius * a.cos(), radius * a.sin() + half_height));
            }
            lathe(&profile, SEG)
        }
    }
}

/// A closed surface of revolution about z from a profile `(radius, z)` running bottom to
/// top; end points with radius 0 become poles.
pub fn lathe(profile: &[(f64, f64)], segments: usize) -> (Vec<Point3<f64>>, Vec<[u32; 3]>) {
    let mut v = Vec::new();
    let mut rings: Vec<Vec<u32>> = Vec::new();
    for &(r, z) in profile {
        if r <= 1e-12 {
            rings.push(vec![v.len() as u32]);
            v.push(Point3::new(0.0, 0.0, z));
        } else {
            let ring: Vec<u32> = (0..segments)
                .map(|k| {
                    let a = TAU * k as f64 / segments as f64;
                    v.push(Point3::new(r * a.cos(), r * a.sin(), z));
                    (v.len() - 1) as u32
                })
                .collect();
            rings.push(ring);
        }
    }
    let mut f = Vec::new();
    for w in rings.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        match (a.len(), b.len()) {
            (1, 1) => {}
            (1, _) => (0..segments).for_each(|k| f.push([a[0], b[(k + 1) % segments], b[k]])),
            (_, 1) => (0..segments).for_each(|k| f.push([a[k], a[(k + 1) % segments], b[0]])),
            _ => (0..segments).for_each(|k| {
                let k1 = (k + 1) % segments;
                f.push([a[k], a[k1], b[k1]]);
                f.push([a[k], b[k1], b[k]]);
            }),
        }
    }
    // close open ends with a fan around the centre
    if let Some(first) = rings.first().filter(|r| r.len() > 1) {
        let c = v.len() as u32;
        v.push(Point3::new(0.0, 0.0, profile[0].1));
        (0..segments).for_each(|k| f.push([c, first[(k + 1) % segments], first[k]]));
    }
    if let Some(last) = rings.last().filter(|r| r.len() > 1) {
        let c = v.len() as u32;
        v.push(Point3::new(0.0, 0.0, profile[profile.len() - 1].1));
        (0..segments).for_each(|k| f.push([c, last[k], last[(k + 1) % segments]]));
    }
    (v, f)
}

/// Signed volume of a closed triangle mesh (positive when wound outwards).
pub fn mesh_volume(vertices: &[Point3<f64>], faces: &[[u32; 3]]) -> f64 {
    faces
        .iter()
        .map(|t| {
            let (a, b, c) = (
                vertices[t[0] as usize],
                vertices[t[1] as usize],
                vertices[t[2] as usize],
            );
            a.coords.dot(&b.coords.cross(&c.coords)) / 6.0
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tessellations_are_closed_outward_and_close_to_exact() {
        for p in [
            Primitive::Box {
                half_extents: [0.03, 0.02, 0.01],
            },
            Primitive::Cylinder {
                radius: 0.02,
                half_height: 0.05,
            },
            Primitive::Sphere { radius: 0.03 },
            Primitive::Capsule {
                radius: 0.02,
                half_height: 0.03,
            },
        ] {
            let s = ObjectShape::primitive(p);
            let (v, f) = s.trimesh();
            let vol = mesh_volume(&v, &f);
            assert!(vol > 0.0, "{p:?}: faces wound inwards");
            assert!(
                (vol / p.volume() - 1.0).abs() < 0.01,
                "{p:?}: {vol} vs {}",
                p.volume()
            );
            let mp = s.mass_properties(1000.0).expect("valid shape");
            assert!(
                (mp.mass / (1000.0 * p.volume()) - 1.0).abs() < 1e-6,
                "{p:?} mass"
            );
            assert!(mp.com.coords.norm() < 1e-9);
        }
    }

    #[test]
    fn shapes_parry_refuses_are_named_by_validate() {
        let cylinder = |radius: f64, half_height: f64| {
            ObjectShape::primitive(Primitive::Cylinder {
                radius,
                half_height,
            })
        };
        assert!(cylinder(0.02, 0.05).validate().is_ok());
        for m in crate::objects::library() {
            assert!(m.shape.validate().is_ok(), "library model {}", m.name);
        }
        let triangle = ConvexHull {
            vertices: vec![[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]],
            faces: vec![[0, 1, 2], [0, 2, 1]],
        };
        let out_of_range = ConvexHull {
            vertices: vec![
                [0.0, 0.0, 0.0],
                [0.01, 0.0, 0.0],
                [0.0, 0.01, 0.0],
                [0.0, 0.0, 0.01],
            ],
            faces: vec![[0, 1, 9]; 4],
        };
        let cases = [
            (ObjectShape { pieces: Vec::new() }, "pieces"),
            (cylinder(0.0, 0.05), "radius"),
            (cylinder(f64::NAN, 0.05), "radius"),
            (cylinder(0.02, -0.05), "half_height"),
            (
                ObjectShape::primitive(Primitive::Sphere { radius: 0.02 })
                    .with(PieceGeometry::Convex(triangle), Isometry3::identity()),
                "pieces[1]",
            ),
            (
                ObjectShape {
                    pieces: vec![Piece {
                        geometry: PieceGeometry::Convex(out_of_range),
                        pose: Isometry3::identity(),
                    }],
                },
                "faces",
            ),
        ];
        for (shape, field) in cases {
            let err = shape.validate().expect_err("invalid shape");
            assert!(err.to_string().contains(field), "{field}: {err}");
            // what builds parry shapes refuses it the same way instead of panicking
            let p = Point3::origin();
            for err in [
                shape.parts().map(|_| ()).expect_err("parts"),
                shape.parry_shape().map(|_| ()).expect_err("parry_shape"),
                shape.mass_properties(1000.0).map(|_| ()).expect_err("mass"),
                shape.contains(&p).map(|_| ()).expect_err("contains"),
            ] {
                assert!(err.to_string().contains(field), "{field}: {err}");
            }
        }
        let ok = cylinder(0.02, 0.05);
        for density in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let err = ok.mass_properties(density).expect_err("density");
            assert!(err.to_string().contains("density"), "{err}");
        }
    }

    #[test]
    fn compounds_have_offset_centres_of_mass() {
        let s = ObjectShape::primitive(Primitive::Box {
            half_extents: [0.01, 0.01, 0.01],
        })
        .with(
            PieceGeometry::Primitive(Primitive::Box {
                half_extents: [0.01, 0.01, 0.01],
            }),
            Isometry3::translation(0.02, 0.0, 0.0),
        );
        let mp = s.mass_properties(1000.0).expect("valid shape");
        assert!((mp.com.x - 0.01).abs() < 1e-9 && mp.com.y.abs() < 1e-9);
        assert!((mp.mass - 2.0 * 1000.0 * 8e-6).abs() < 1e-12);
        assert!(s.contains(&Point3::new(0.02, 0.0, 0.0)).expect("valid"));
        assert!(!s.contains(&Point3::new(0.04, 0.0, 0.0)).expect("valid"));
        let hull = ObjectShape::convex(&s.trimesh().0).expect("hull");
        let (v, f) = hull.trimesh();
        assert!((mesh_volume(&v, &f) - 2.0 * 8e-6).abs() < 1e-12);
    }
}
