//! The object library, in GraspNet-1Billion's three splits.
//!
//! - **seen**: boxes, cylinders, balls, capsules and ellipsoids ("eggs") of graspable
//!   sizes;
//! - **similar**: their cousins — superquadrics, rounded boxes and cylinders, tapered
//!   cups (frusta) and chamfered boxes;
//! - **novel**: concave and composite objects — mugs with handles, bowls, bottles with
//!   necks, L and T blocks, curved bananas, random convex "rocks".
//!
//! Every model is a union of convex pieces ([`ObjectShape`]): exact primitives where the
//! shape is one, convex hulls otherwise (concave objects are several hulls: a mug's wall
//! is 16 sectors). The same pieces are rendered, annotated and simulated, so what DART
//! settles is what the camera sees. Each model has a colour name and a category name for
//! language grounding, and a fixed id (`models/%03d` in the GraspNet layout). The library
//! is generated from a fixed seed: the same on every machine.

use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tog_core::{Error, Result};

use crate::scene::{PALETTE, Primitive};
use crate::shape::{ConvexHull, ObjectShape, PieceGeometry};

/// GraspNet-1Billion's object splits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Objects of the training scenes and `test_seen`.
    Seen,
    /// `test_similar`.
    Similar,
    /// `test_novel`.
    Novel,
}

impl Split {
    /// Every split.
    pub const ALL: [Split; 3] = [Split::Seen, Split::Similar, Split::Novel];

    /// `"seen"`, `"similar"`, `"novel"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Seen => "seen",
            Split::Similar => "similar",
            Split::Novel => "novel",
        }
    }
}

/// Models per split in [`library`].
pub const MODELS_PER_SPLIT: usize = 16;

/// Seed of the library; changing it changes every dataset.
pub const LIBRARY_SEED: u64 = 0x7067_6f62_6a65_6374;

/// One object model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectModel {
    /// Model id (`models/%03d`).
    pub id: u16,
    /// Unique name, e.g. `"similar_07_rounded_box"`.
    pub name: String,
    /// Split.
    pub split: Split,
    /// Category noun ("mug", "box").
    pub category: String,
    /// Colour name ("red").
    pub color_name: String,
    /// Albedo.
    pub color: [u8; 3],
    /// Geometry in the model frame (z up when upright, resting on z = min).
    pub shape: ObjectShape,
    /// Friction coefficient (≥ 0.5).
    pub friction: f64,
    /// Density, kg/m³.
    pub density: f64,
}

/// The whole library: [`MODELS_PER_SPLIT`] models per split, ids `0..` in split order
/// (seen, similar, novel). Built once per process.
pub fn library() -> &'static [ObjectModel] {
    static LIBRARY: std::sync::OnceLock<Vec<ObjectModel>> = std::sync::OnceLock::new();
    LIBRARY.get_or_init(build_library)
}

fn build_library() -> Vec<ObjectModel> {
    let mut rng = ChaCha8Rng::seed_from_u64(LIBRARY_SEED);
    let mut out = Vec::with_capacity(3 * MODELS_PER_SPLIT);
    for split in Split::ALL {
        for k in 0..MODELS_PER_SPLIT {
            let (category, shape) = match split {
                Split::Seen => seen(k, &mut rng),
                Split::Similar => similar(k, &mut rng),
                Split::Novel => novel(k, &mut rng),
            };
            let id = out.len() as u16;
            let (color_name, color) = PALETTE[(id as usize * 5 + k) % PALETTE.len()];
            out.push(ObjectModel {
                id,
                name: format!("{}_{k:02}_{}", split.as_str(), category.replace(' ', "_")),
                split,
                category: category.to_string(),
                color_name: color_name.to_string(),
                color,
                shape,
                friction: rng.random_range(0.6..1.0),
                density: rng.random_range(300.0..900.0),
            });
        }
    }
    out
}

/// The models of one split.
pub fn models_of(split: Split) -> Vec<&'static ObjectModel> {
    library().iter().filter(|m| m.split == split).collect()
}

/// A model by id.
pub fn model(id: u16) -> Result<&'static ObjectModel> {
    library().get(usize::from(id)).ok_or_else(|| {
        Error::invalid_argument(
            "model id",
            format!(
                "the library has models 0..{}, not {id}",
                3 * MODELS_PER_SPLIT
            ),
        )
    })
}

fn hull(points: &[Point3<f64>]) -> ObjectShape {
    ObjectShape::convex(points).expect("library point sets span a volume")
}

fn hull_piece(points: &[Point3<f64>]) -> PieceGeometry {
    PieceGeometry::Convex(ConvexHull::of(points).expect("library point sets span a volume"))
}

/// Points of a superellipsoid with semi-axes `a` and exponents `e1` (north–south) and
/// `e2` (east–west); `e = 1` is an ellipsoid, small `e` a rounded box.
fn superellipsoid(a: [f64; 3], e1: f64, e2: f64) -> Vec<Point3<f64>> {
    let f = |w: f64, e: f64| w.signum() * w.abs().powf(e);
    let mut pts = Vec::new();
    for i in 0..=16 {
        let eta = -PI / 2.0 + PI * i as f64 / 16.0;
        for j in 0..32 {
            let omega = -PI + TAU * j as f64 / 32.0;
            pts.push(Point3::new(
                a[0] * f(eta.cos(), e1) * f(omega.cos(), e2),
                a[1] * f(eta.cos(), e1) * f(omega.sin(), e2),
                a[2] * f(eta.sin(), e1),
            ));
        }
    }
    pts
}

/// Points of a ring of radius `r` at height `z`.
fn ring(r: f64, z: f64, n: usize) -> impl Iterator<Item = Point3<f64>> {
    (0..n).map(move |k| {
        let a = TAU * k as f64 / n as f64;
        Point3::new(r * a.cos(), r * a.sin(), z)
    })
}

fn seen(k: usize, rng: &mut ChaCha8Rng) -> (&'static str, ObjectShape) {
    match k % 5 {
        0 => (
            "box",
            ObjectShape::primitive(Primitive::Box {
                half_extents: [
                    rng.random_range(0.015..0.034),
                    rng.random_range(0.015..0.034),
                    rng.random_range(0.02..0.05),
                ],
            }),
        ),
        1 => (
            "cylinder",
            ObjectShape::primitive(Primitive::Cylinder {
                radius: rng.random_range(0.015..0.033),
                half_height: rng.random_range(0.025..0.065),
            }),
        ),
        2 => (
            "ball",
            ObjectShape::primitive(Primitive::Sphere {
                radius: rng.random_range(0.02..0.035),
            }),
        ),
        3 => (
            "capsule",
            ObjectShape::primitive(Primitive::Capsule {
                radius: rng.random_range(0.015..0.03),
                half_height: rng.random_range(0.015..0.04),
            }),
        ),
        _ => {
            let a = [
                rng.random_range(0.02..0.04),
                rng.random_range(0.018..0.03),
                rng.random_range(0.018..0.03),
            ];
            ("egg", hull(&superellipsoid(a, 1.0, 1.0)))
        }
    }
}

fn similar(k: usize, rng: &mut ChaCha8Rng) -> (&'static str, ObjectShape) {
    match k % 5 {
        0 => {
            let a = [
                rng.random_range(0.018..0.035),
                rng.random_range(0.018..0.03),
                rng.random_range(0.02..0.04),
            ];
            let (e1, e2) = (rng.random_range(0.4..0.8), rng.random_range(0.4..0.8));
            ("superquadric", hull(&superellipsoid(a, e1, e2)))
        }
        1 => {
            let a = [
                rng.random_range(0.018..0.034),
                rng.random_range(0.018..0.032),
                rng.random_range(0.02..0.045),
            ];
            ("rounded box", hull(&superellipsoid(a, 0.2, 0.2)))
        }
        2 => {
            // a tapered cup: wider at the top
            let h = rng.random_range(0.03..0.055);
            let r0 = rng.random_range(0.016..0.024);
            let r1 = r0 + rng.random_range(0.006..0.012);
            let pts: Vec<_> = ring(r0, -h, 48).chain(ring(r1, h, 48)).collect();
            ("tapered cup", hull(&pts))
        }
        3 => {
            let [x, y, z] = [
                rng.random_range(0.018..0.034),
                rng.random_range(0.018..0.032),
                rng.random_range(0.02..0.045),
            ];
            let c = rng.random_range(0.004..0.008);
            let mut pts = Vec::new();
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    for sz in [-1.0, 1.0] {
                        pts.push(Point3::new(sx * (x - c), sy * y, sz * z));
                        pts.push(Point3::new(sx * x, sy * (y - c), sz * z));
                        pts.push(Point3::new(sx * x, sy * y, sz * (z - c)));
                    }
                }
            }
            ("chamfered box", hull(&pts))
        }
        _ => {
            // a puck: a cylinder with rounded rims
            let r = rng.random_range(0.02..0.033);
            let h = rng.random_range(0.015..0.035);
            let fillet = rng.random_range(0.004..0.008);
            let mut pts = Vec::new();
            for i in 0..=6 {
                let a = PI / 2.0 * i as f64 / 6.0;
                let (dr, dz) = (fillet * a.cos(), fillet * a.sin());
                pts.extend(ring(r - fillet + dr, h - fillet + dz, 48));
                pts.extend(ring(r - fillet + dr, -(h - fillet + dz), 48));
            }
            ("puck", hull(&pts))
        }
    }
}

/// A wall of revolution made of `n` convex sectors: radii `r_in..r_out` at the bottom
/// (`z0`) growing by `flare` at the top (`z1`).
fn wall(
    shape: ObjectShape,
    r_in: f64,
    r_out: f64,
    flare: f64,
    z0: f64,
    z1: f64,
    n: usize,
) -> ObjectShape {
    let mut s = shape;
    for k in 0..n {
        let (a0, a1) = (TAU * k as f64 / n as f64, TAU * (k + 1) as f64 / n as f64);
        let mut pts = Vec::new();
        for a in [a0, a1] {
            for (r, z) in [
                (r_in, z0),
                (r_out, z0),
                (r_in + flare, z1),
                (r_out + flare, z1),
            ] {
                pts.push(Point3::new(r * a.cos(), r * a.sin(), z));
            }
        }
        s = s.with(hull_piece(&pts), Isometry3::identity());
    }
    s
}

/// A vessel of radius `r` and half height `h` with 4 mm walls: a bottom disc and a wall
/// of 16 sectors, flaring out by `flare` at the rim (0 for a mug).
fn vessel(r: f64, h: f64, flare: f64) -> ObjectShape {
    let t = 0.004;
    let bottom = ObjectShape::primitive(Primitive::Cylinder {
        radius: r,
        half_height: t / 2.0,
    })
    .transformed(&Isometry3::translation(0.0, 0.0, -h + t / 2.0));
    wall(bottom, r - t, r, flare, -h, h, 16)
}

/// Length, width and thickness of an L or T block.
fn bar_dims(rng: &mut ChaCha8Rng) -> (f64, f64, f64) {
    (
        rng.random_range(0.05..0.07),
        rng.random_range(0.018..0.025),
        rng.random_range(0.015..0.022),
    )
}

/// Two bars of length `l`, width `w`, thickness `t`: one along x centred at
/// `cross_x`, one along y rising from the origin (L: `cross_x = l/2 − w/2`; T: 0).
fn bar_block(l: f64, w: f64, t: f64, cross_x: f64) -> ObjectShape {
    ObjectShape::primitive(Primitive::Box {
        half_extents: [l / 2.0, w / 2.0, t / 2.0],
    })
    .transformed(&Isometry3::translation(cross_x, 0.0, 0.0))
    .with(
        PieceGeometry::Primitive(Primitive::Box {
            half_extents: [w / 2.0, (l - w) / 2.0, t / 2.0],
        }),
        Isometry3::translation(0.0, l / 2.0, 0.0),
    )
}

fn novel(k: usize, rng: &mut ChaCha8Rng) -> (&'static str, ObjectShape) {
    match k % 6 {
        0 => {
            // a mug: bottom, wall of 16 sectors, a handle of 6 torus sectors
            let r = rng.random_range(0.025..0.032);
            let h = rng.random_range(0.035..0.05);
            let mut s = vessel(r, h, 0.0);
            let (hr, hw) = (rng.random_range(0.013..0.018), 0.005);
            for i in 0..6 {
                let (b0, b1) = (
                    -PI / 2.0 + PI * i as f64 / 6.0,
                    -PI / 2.0 + PI * (i + 1) as f64 / 6.0,
                );
                let mut pts = Vec::new();
                for b in [b0, b1] {
                    let c = Point3::new(r + hr * b.cos() - 0.002, 0.0, hr * b.sin());
                    for (dx, dy, dz) in [
                        (-1.0, -1.0, 0.0),
                        (-1.0, 1.0, 0.0),
                        (1.0, -1.0, 0.0),
                        (1.0, 1.0, 0.0),
                    ] {
                        let radial = Vector3::new(b.cos(), 0.0, b.sin());
                        pts.push(c + radial * (dx * hw / 2.0) + Vector3::new(0.0, dy * hw, dz));
                    }
                }
                s = s.with(hull_piece(&pts), Isometry3::identity());
            }
            ("mug", s)
        }
        1 => {
            // a bowl: bottom disc and a flared wall
            let r = rng.random_range(0.03..0.04);
            let h = rng.random_range(0.018..0.026);
            let flare = rng.random_range(0.008..0.014);
            ("bowl", vessel(r, h, flare))
        }
        2 => {
            // a bottle: body, shoulder, neck
            let r = rng.random_range(0.018..0.026);
            let hb = rng.random_range(0.035..0.05);
            let rn = rng.random_range(0.007..0.01);
            let hs = 0.015;
            let hn = rng.random_range(0.01..0.018);
            let body = ObjectShape::primitive(Primitive::Cylinder {
                radius: r,
                half_height: hb,
            });
            let shoulder: Vec<_> = ring(r, hb, 32).chain(ring(rn, hb + hs, 32)).collect();
            let s = body
                .with(hull_piece(&shoulder), Isometry3::identity())
                .with(
                    PieceGeometry::Primitive(Primitive::Cylinder {
                        radius: rn,
                        half_height: hn,
                    }),
                    Isometry3::translation(0.0, 0.0, hb + hs + hn),
                );
            ("bottle", s)
        }
        3 => {
            let (l, w, t) = bar_dims(rng);
            ("L block", bar_block(l, w, t, l / 2.0 - w / 2.0))
        }
        4 => {
            let (l, w, t) = bar_dims(rng);
            ("T block", bar_block(l, w, t, 0.0))
        }
        _ if k % 12 == 5 => {
            // a banana: capsules along an arc
            let rc = rng.random_range(0.06..0.09);
            let radius = rng.random_range(0.012..0.017);
            let span = rng.random_range(1.0..1.4);
            let n = 5;
            let mut s = ObjectShape { pieces: Vec::new() };
            for i in 0..n {
                let a = -span / 2.0 + span * (i as f64 + 0.5) / n as f64;
                let seg = rc * span / n as f64;
                let pose = Isometry3::from_parts(
                    Translation3::new(rc * a.sin(), rc * (1.0 - a.cos()) - rc * 0.1, 0.0),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a)
                        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI / 2.0),
                );
                let r = radius * (1.0 - 0.5 * (2.0 * (i as f64 + 0.5) / n as f64 - 1.0).powi(2));
                s = s.with(
                    PieceGeometry::Primitive(Primitive::Capsule {
                        radius: r,
                        half_height: seg / 2.0,
                    }),
                    pose,
                );
            }
            ("banana", s)
        }
        _ => {
            // a rock: the hull of random points in an ellipsoid
            let a = [
                rng.random_range(0.02..0.035),
                rng.random_range(0.018..0.03),
                rng.random_range(0.015..0.028),
            ];
            let pts: Vec<_> = (0..rng.random_range(10..20))
                .map(|_| {
                    let d = Vector3::new(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    )
                    .normalize();
                    Point3::new(a[0] * d.x, a[1] * d.y, a[2] * d.z)
                })
                .collect();
            ("rock", hull(&pts))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::{ObjectShape, mesh_volume};

    /// Width of a point set along a unit direction.
    fn extent(pts: &[Point3<f64>], d: &Vector3<f64>) -> f64 {
        let (lo, hi) = pts
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.coords.dot(d)), hi.max(p.coords.dot(d)))
            });
        hi - lo
    }

    #[test]
    fn the_library_is_deterministic_and_complete() {
        let a = library();
        assert_eq!(a, build_library().as_slice());
        assert_eq!(a.len(), 3 * MODELS_PER_SPLIT);
        for split in Split::ALL {
            assert_eq!(models_of(split).len(), MODELS_PER_SPLIT);
        }
        let names: std::collections::HashSet<_> = a.iter().map(|m| &m.name).collect();
        assert_eq!(names.len(), a.len(), "names are unique");
        let novel: std::collections::HashSet<_> = models_of(Split::Novel)
            .into_iter()
            .map(|m| m.category.as_str())
            .collect();
        for c in [
            "mug", "bowl", "bottle", "L block", "T block", "banana", "rock",
        ] {
            assert!(novel.contains(c), "novel split lacks {c}");
        }
        assert!(model(999).is_err());
    }

    #[test]
    fn every_model_is_graspable_and_physical() {
        for m in library().iter() {
            let (v, f) = m.shape.trimesh();
            assert!(mesh_volume(&v, &f) > 1e-6, "{}: no volume", m.name);
            assert!(m.friction >= 0.5, "{}", m.name);
            let mp = m
                .shape
                .mass_properties(m.density)
                .expect("library shapes are valid");
            assert!(
                (0.005..1.0).contains(&mp.mass),
                "{}: {} kg",
                m.name,
                mp.mass
            );
            // graspable by an 85 mm gripper: some horizontal direction is narrow enough,
            // or (vessels) a thin wall reaches the rim
            let narrowest = |pts: &[Point3<f64>]| {
                (0..36)
                    .map(|k| {
                        let a = k as f64 * PI / 36.0;
                        let d = Vector3::new(a.cos(), a.sin(), 0.0);
                        extent(pts, &d)
                    })
                    .fold(f64::INFINITY, f64::min)
            };
            let top = v.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
            let thinnest = |pts: &[Point3<f64>]| {
                // over 200 directions of a Fibonacci sphere
                (0..200)
                    .map(|i| {
                        let z = 1.0 - 2.0 * (i as f64 + 0.5) / 200.0;
                        let a = i as f64 * PI * (3.0 - 5f64.sqrt());
                        let d = Vector3::new(
                            (1.0 - z * z).sqrt() * a.cos(),
                            (1.0 - z * z).sqrt() * a.sin(),
                            z,
                        );
                        extent(pts, &d)
                    })
                    .fold(f64::INFINITY, f64::min)
            };
            let rim = m.shape.pieces.iter().any(|piece| {
                let (pv, _) = ObjectShape {
                    pieces: vec![piece.clone()],
                }
                .trimesh();
                pv.iter().any(|p| p.z > top - 0.005) && thinnest(&pv) < 0.012
            });
            assert!(
                narrowest(&v) < 0.075 || rim,
                "{}: narrowest extent {}",
                m.name,
                narrowest(&v)
            );
        }
    }
}
