//! Seeded tabletop scenes of primitive objects.
//!
//! Table frame: z up, the table top at z = 0 (GraspNet's convention), the table a
//! 1 × 1 m slab 5 cm thick centred under the origin. Objects rest on the table without
//! overlapping: boxes upright with a random yaw, cylinders standing or lying, spheres.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::shape::{Cuboid, SharedShape};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tog_core::geometry::to_parry_vector;
use tog_core::{Error, Result};

use crate::shape::ObjectShape;

/// The geometric primitive of an object, metres, in its own frame (z up when upright).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Primitive {
    /// A box with these half extents.
    Box {
        /// Half extents x, y, z.
        half_extents: [f64; 3],
    },
    /// A cylinder along its local z axis.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Half of the height.
        half_height: f64,
    },
    /// A sphere.
    Sphere {
        /// Radius.
        radius: f64,
    },
    /// A capsule (a cylinder with hemispherical caps) along its local z axis.
    Capsule {
        /// Radius.
        radius: f64,
        /// Half of the straight part's length.
        half_height: f64,
    },
}

impl Primitive {
    /// Volume, m³.
    pub fn volume(&self) -> f64 {
        use std::f64::consts::PI;
        match *self {
            Primitive::Box {
                half_extents: [x, y, z],
            } => 8.0 * x * y * z,
            Primitive::Cylinder {
                radius,
                half_height,
            } => PI * radius * radius * 2.0 * half_height,
            Primitive::Sphere { radius } => 4.0 / 3.0 * PI * radius.powi(3),
            Primitive::Capsule {
                radius,
                half_height,
            } => PI * radius * radius * 2.0 * half_height + 4.0 / 3.0 * PI * radius.powi(3),
        }
    }

    /// Category name ("box", "cylinder", "ball").
    pub fn category(&self) -> &'static str {
        match self {
            Primitive::Box { .. } => "box",
            Primitive::Cylinder { .. } => "cylinder",
            Primitive::Sphere { .. } => "ball",
            Primitive::Capsule { .. } => "capsule",
        }
    }
}

/// One object of a scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneObject {
    /// Index in the scene (the label image shows `id + 1`).
    pub id: u16,
    /// Geometry, object frame.
    pub shape: ObjectShape,
    /// `T_table←object`.
    pub pose: Isometry3<f64>,
    /// Albedo.
    pub color: [u8; 3],
    /// Colour name ("red").
    pub color_name: String,
    /// Category name ("box").
    pub category: String,
    /// Library model (`crate::objects`) this object is an instance of, if any.
    #[serde(default)]
    pub model: Option<u16>,
}

impl SceneObject {
    /// An object with a palette colour (`(name, rgb)`, e.g. from [`PALETTE`]).
    pub fn new(
        id: u16,
        shape: ObjectShape,
        category: &str,
        pose: Isometry3<f64>,
        (color_name, color): (&str, [u8; 3]),
    ) -> Self {
        Self {
            id,
            shape,
            category: category.to_string(),
            pose,
            color,
            color_name: color_name.to_string(),
            model: None,
        }
    }

    /// An instance of a library model.
    pub fn of_model(id: u16, model: &crate::objects::ObjectModel, pose: Isometry3<f64>) -> Self {
        Self {
            model: Some(model.id),
            ..Self::new(
                id,
                model.shape.clone(),
                &model.category,
                pose,
                (&model.color_name, model.color),
            )
        }
    }

    /// A single-primitive object; the category comes from the primitive.
    pub fn primitive(
        id: u16,
        primitive: Primitive,
        pose: Isometry3<f64>,
        palette: (&str, [u8; 3]),
    ) -> Self {
        Self::new(
            id,
            ObjectShape::primitive(primitive),
            primitive.category(),
            pose,
            palette,
        )
    }

    /// Checks what building its parry shape needs: `id` below `u16::MAX` (labels are
    /// `id + 1`), a finite pose, and a shape that passes [`ObjectShape::validate`].
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] naming the object and the field.
    pub fn validate(&self) -> Result<()> {
        let what = || format!("object {} ({} {})", self.id, self.color_name, self.category);
        if self.id == u16::MAX {
            return Err(Error::invalid_argument(
                "scene objects",
                format!(
                    "{}: `id` must be below {} (labels are id + 1)",
                    what(),
                    u16::MAX
                ),
            ));
        }
        let pose = &self.pose;
        if !(pose.translation.vector.iter().all(|v| v.is_finite())
            && pose.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(Error::invalid_argument(
                "scene objects",
                format!("{}: `pose` must be finite, got {pose:?}", what()),
            ));
        }
        if let Some(problem) = self.shape.problem() {
            return Err(Error::invalid_argument(
                "scene objects",
                format!("{}: shape: {problem}", what()),
            ));
        }
        Ok(())
    }

    /// The parry shape and its pose `T_table←object`.
    ///
    /// # Errors
    /// As [`SceneObject::validate`].
    pub fn shape_and_pose(&self) -> Result<(SharedShape, Isometry3<f64>)> {
        self.validate()?;
        Ok(self.shape_and_pose_unchecked())
    }

    /// [`SceneObject::shape_and_pose`] of an object that passed
    /// [`SceneObject::validate`] (through [`TabletopScene::validate`], say).
    pub(crate) fn shape_and_pose_unchecked(&self) -> (SharedShape, Isometry3<f64>) {
        (self.shape.parry_shape_unchecked(), self.pose)
    }

    /// Its axis-aligned bounding box, table frame.
    ///
    /// # Errors
    /// As [`SceneObject::validate`].
    pub fn aabb(&self) -> Result<parry3d_f64::bounding_volume::Aabb> {
        let (shape, pose) = self.shape_and_pose()?;
        Ok(shape.compute_aabb(&tog_core::geometry::to_parry_pose(&pose)))
    }

    /// The top centre of its bounding box (the centre column's highest point), table
    /// frame: where a person points at it.
    ///
    /// # Errors
    /// As [`SceneObject::validate`].
    pub fn top_center(&self) -> Result<Point3<f64>> {
        let aabb = self.aabb()?;
        let c = aabb.center();
        Ok(Point3::new(c.x, c.y, aabb.maxs.z))
    }
}

/// Parameters of scene generation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneParams {
    /// Fewest objects.
    pub min_objects: usize,
    /// Most objects.
    pub max_objects: usize,
    /// Object centres lie in `[-spread, spread]²` on the table, metres.
    pub spread: f64,
    /// Smallest gap between object footprints, metres.
    pub gap: f64,
}

impl Default for SceneParams {
    fn default() -> Self {
        Self {
            min_objects: 3,
            max_objects: 6,
            spread: 0.13,
            gap: 0.015,
        }
    }
}

/// Named albedos; every object of a scene gets a different one.
pub const PALETTE: [(&str, [u8; 3]); 9] = [
    ("red", [200, 35, 35]),
    ("green", [40, 160, 60]),
    ("blue", [40, 70, 205]),
    ("yellow", [225, 200, 40]),
    ("orange", [235, 120, 25]),
    ("purple", [125, 55, 170]),
    ("cyan", [40, 180, 195]),
    ("white", [225, 225, 225]),
    ("pink", [235, 120, 170]),
];

/// The table's half extents; its top is the plane z = 0.
pub const TABLE_HALF_EXTENTS: [f64; 3] = [0.5, 0.5, 0.025];

/// Where the robot stands: `T_world←base` of the UR5e, on the table's edge at
/// x = −0.45 m, facing +x (its ready pose holds the tool above the table's centre).
/// The world frame is the table's: origin at the centre of its top, z up.
pub fn robot_base_pose() -> Isometry3<f64> {
    Isometry3::from_parts(
        nalgebra::Translation3::new(-0.45, 0.0, 0.0),
        nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    )
}

/// Albedo of the table.
pub const TABLE_COLOR: [u8; 3] = [165, 140, 105];

/// A seeded tabletop scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TabletopScene {
    /// The seed that generated it.
    pub seed: u64,
    /// The objects (index = id).
    pub objects: Vec<SceneObject>,
}

impl TabletopScene {
    /// Generates a scene: the same seed gives the same scene on every machine.
    pub fn generate(seed: u64, params: &SceneParams) -> Result<Self> {
        if params.min_objects == 0
            || params.min_objects > params.max_objects
            || params.max_objects > PALETTE.len()
        {
            return Err(Error::invalid_argument(
                "scene params",
                format!(
                    "need 1 <= min_objects <= max_objects <= {}, got {}..={}",
                    PALETTE.len(),
                    params.min_objects,
                    params.max_objects
                ),
            ));
        }
        if !(params.spread > 0.0 && params.spread < 0.45 && params.gap >= 0.0) {
            return Err(Error::invalid_argument(
                "scene params",
                "spread must be in (0, 0.45) m and gap >= 0",
            ));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = rng.random_range(params.min_objects..=params.max_objects);
        let mut palette = PALETTE.to_vec();
        palette.shuffle(&mut rng);
        let mut objects: Vec<SceneObject> = Vec::with_capacity(n);
        let mut footprints: Vec<(f64, f64, f64)> = Vec::with_capacity(n);
        'objects: for (id, &(color_name, color)) in palette.iter().enumerate().take(n) {
            for _attempt in 0..200 {
                let (primitive, pose_z, upright, footprint) = sample_primitive(&mut rng);
                let x = rng.random_range(-params.spread..params.spread);
                let y = rng.random_range(-params.spread..params.spread);
                if footprints.iter().any(|&(fx, fy, fr)| {
                    ((fx - x).powi(2) + (fy - y).powi(2)).sqrt() < fr + footprint + params.gap
                }) {
                    continue;
                }
                let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                let pose = Isometry3::new(Vector3::new(x, y, pose_z), Vector3::z() * yaw) * upright;
                footprints.push((x, y, footprint));
                objects.push(SceneObject::primitive(
                    id as u16,
                    primitive,
                    pose,
                    (color_name, color),
                ));
                continue 'objects;
            }
            break; // the table is full: keep the objects placed so far
        }
        if objects.len() < params.min_objects {
            return Err(Error::invalid_argument(
                "scene params",
                format!(
                    "could only place {} of {} objects; raise spread or lower the count",
                    objects.len(),
                    n
                ),
            ));
        }
        Ok(Self { seed, objects })
    }

    /// Checks every object: its shape ([`ObjectShape::validate`]), a finite pose and an
    /// id below `u16::MAX` (labels are `id + 1`). Rendering, ground truth, collision
    /// labels and settling call it, so a hand-built or deserialized scene that parry
    /// would refuse is an error, not a panic.
    pub fn validate(&self) -> Result<()> {
        self.objects.iter().try_for_each(SceneObject::validate)
    }

    /// The object with this id.
    pub fn object(&self, id: u16) -> Option<&SceneObject> {
        self.objects.get(usize::from(id))
    }

    /// The table's shape and pose in the table frame.
    pub fn table(&self) -> (Cuboid, Isometry3<f64>) {
        (
            Cuboid::new(to_parry_vector(&Vector3::from(TABLE_HALF_EXTENTS))),
            Isometry3::translation(0.0, 0.0, -TABLE_HALF_EXTENTS[2]),
        )
    }
}

/// A primitive, the z of its centre when resting, the rotation that rests it, and the
/// radius of a circle containing its footprint.
fn sample_primitive(rng: &mut ChaCha8Rng) -> (Primitive, f64, Isometry3<f64>, f64) {
    match rng.random_range(0..10) {
        0..=3 => {
            let hx = rng.random_range(0.015..0.034);
            let hy = rng.random_range(0.015..0.034);
            let hz = rng.random_range(0.02..0.05);
            (
                Primitive::Box {
                    half_extents: [hx, hy, hz],
                },
                hz,
                Isometry3::identity(),
                (hx * hx + hy * hy).sqrt(),
            )
        }
        4..=7 => {
            let radius = rng.random_range(0.015..0.033);
            if rng.random_bool(0.3) {
                let half_height = rng.random_range(0.03..0.06);
                // lying: the axis along the table's x before the yaw
                (
                    Primitive::Cylinder {
                        radius,
                        half_height,
                    },
                    radius,
                    Isometry3::rotation(Vector3::y() * std::f64::consts::FRAC_PI_2),
                    (radius * radius + half_height * half_height).sqrt(),
                )
            } else {
                let half_height = rng.random_range(0.025..0.07);
                (
                    Primitive::Cylinder {
                        radius,
                        half_height,
                    },
                    half_height,
                    Isometry3::identity(),
                    radius,
                )
            }
        }
        _ => {
            let radius = rng.random_range(0.02..0.035);
            (
                Primitive::Sphere { radius },
                radius,
                Isometry3::identity(),
                radius,
            )
        }
    }
}

/// Where the camera looks from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewParams {
    /// Height of the camera above the table, metres (range).
    pub height: (f64, f64),
    /// Angle between the optical axis and the vertical, degrees (range).
    pub tilt_deg: (f64, f64),
    /// Random offset of the look-at point on the table, metres.
    pub look_jitter: f64,
}

impl Default for ViewParams {
    fn default() -> Self {
        Self {
            height: (0.5, 0.7),
            tilt_deg: (20.0, 40.0),
            look_jitter: 0.03,
        }
    }
}

impl ViewParams {
    /// Checks the ranges: `height` finite with `0 < low <= high` metres, `tilt_deg`
    /// finite with `0 <= low <= high < 90` degrees (the camera looks down at the table),
    /// `look_jitter` finite and >= 0 metres.
    pub fn validate(&self) -> Result<()> {
        let (h0, h1) = self.height;
        if !(h0.is_finite() && h1.is_finite() && h0 > 0.0 && h0 <= h1) {
            return Err(Error::invalid_argument(
                "view params",
                format!(
                    "height must be a range (low, high) of finite heights above the table with \
                     0 < low <= high, metres, got ({h0}, {h1})"
                ),
            ));
        }
        let (t0, t1) = self.tilt_deg;
        if !(t0.is_finite() && t1.is_finite() && t0 >= 0.0 && t0 <= t1 && t1 < 90.0) {
            return Err(Error::invalid_argument(
                "view params",
                format!(
                    "tilt_deg must be a range (low, high) with 0 <= low <= high < 90 degrees \
                     (the camera looks down at the table), got ({t0}, {t1})"
                ),
            ));
        }
        let j = self.look_jitter;
        if !(j.is_finite() && j >= 0.0) {
            return Err(Error::invalid_argument(
                "view params",
                format!("look_jitter must be finite and >= 0 m (0 turns it off), got {j}"),
            ));
        }
        Ok(())
    }
}

/// A camera pose `T_table←camera` looking down at the table centre, sampled with `seed`;
/// `Err` when `params` fail [`ViewParams::validate`].
pub fn sample_camera_pose(seed: u64, params: &ViewParams) -> Result<Isometry3<f64>> {
    params.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_ca3e_0000_0001);
    let h = rng.random_range(params.height.0..=params.height.1);
    let tilt = rng
        .random_range(params.tilt_deg.0..=params.tilt_deg.1)
        .to_radians();
    let azimuth = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    let jx = rng.random_range(-params.look_jitter..=params.look_jitter);
    let jy = rng.random_range(-params.look_jitter..=params.look_jitter);
    let look = Point3::new(jx, jy, 0.0);
    let horizontal = h * tilt.tan();
    let eye = Point3::new(
        look.x + horizontal * azimuth.cos(),
        look.y + horizontal * azimuth.sin(),
        h,
    );
    Ok(tog_core::geometry::look_at(&eye, &look))
}

/// The visible pixel of object `id` nearest the centroid of its visible pixels (a
/// "click on its visible centre"), and how many pixels are visible.
pub fn visible_center(labels: &tog_core::LabelImage, id: u16) -> Option<((u32, u32), usize)> {
    let mask = labels.mask_of(id);
    let (cu, cv) = mask.centroid()?;
    let best = mask.pixels().min_by(|a, b| {
        let da = (f64::from(a.0) - cu).powi(2) + (f64::from(a.1) - cv).powi(2);
        let db = (f64::from(b.0) - cu).powi(2) + (f64::from(b.1) - cv).powi(2);
        da.total_cmp(&db)
    })?;
    Some((best, mask.count()))
}

/// The first object (in id order) showing at least `min_pixels`, and its visible centre
/// (see [`visible_center`]): a default target for demos and tests.
pub fn first_visible(
    scene: &TabletopScene,
    labels: &tog_core::LabelImage,
    min_pixels: usize,
) -> Option<(u16, (u32, u32))> {
    scene.objects.iter().find_map(|o| {
        visible_center(labels, o.id)
            .filter(|(_, n)| *n >= min_pixels)
            .map(|(uv, _)| (o.id, uv))
    })
}

impl TabletopScene {
    /// The table as a planning obstacle in the robot base frame (`world_to_base` =
    /// `T_base←world`, e.g. `robot_base_pose().inverse()`).
    pub fn table_obstacle(&self, world_to_base: &Isometry3<f64>) -> tog_planning::BoxObstacle {
        let (_, pose) = self.table();
        tog_planning::BoxObstacle::new(
            "table",
            world_to_base * pose,
            Vector3::from(TABLE_HALF_EXTENTS),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::query::intersection_test;
    use tog_core::geometry::to_parry_pose;

    #[test]
    fn scenes_are_deterministic_and_valid() {
        for seed in 0..50 {
            let a = TabletopScene::generate(seed, &SceneParams::default()).expect("valid params");
            let b = TabletopScene::generate(seed, &SceneParams::default()).expect("valid params");
            assert_eq!(a, b);
            assert!((3..=6).contains(&a.objects.len()));
            let (table, table_pose) = a.table();
            for (i, o) in a.objects.iter().enumerate() {
                let (s, p) = o.shape_and_pose().expect("generated shapes are valid");
                // resting on the table: touching it, not sunk into it
                let aabb = s.as_ref().compute_aabb(&to_parry_pose(&p));
                assert!(
                    aabb.mins.z.abs() < 1e-9,
                    "seed {seed} object {i} bottom at {}",
                    aabb.mins.z
                );
                let lifted = Isometry3::translation(0.0, 0.0, 1e-6) * p;
                assert!(
                    !intersection_test(
                        &to_parry_pose(&lifted),
                        s.as_ref(),
                        &to_parry_pose(&table_pose),
                        &table
                    )
                    .expect("supported")
                    .intersecting
                );
                for o2 in &a.objects[i + 1..] {
                    let (s2, p2) = o2.shape_and_pose().expect("generated shapes are valid");
                    assert!(
                        !intersection_test(
                            &to_parry_pose(&p),
                            s.as_ref(),
                            &to_parry_pose(&p2),
                            s2.as_ref()
                        )
                        .expect("supported")
                        .intersecting
                    );
                }
            }
            let names: std::collections::HashSet<_> =
                a.objects.iter().map(|o| &o.color_name).collect();
            assert_eq!(
                names.len(),
                a.objects.len(),
                "colours are unique in a scene"
            );
        }
    }

    #[test]
    fn bad_params_are_errors() {
        let p = SceneParams {
            min_objects: 5,
            max_objects: 3,
            ..Default::default()
        };
        assert!(TabletopScene::generate(0, &p).is_err());
        let p = SceneParams {
            spread: 0.0,
            ..Default::default()
        };
        assert!(TabletopScene::generate(0, &p).is_err());
    }

    #[test]
    fn bad_view_params_are_named() {
        let cases = [
            (
                ViewParams {
                    height: (0.7, 0.5),
                    ..ViewParams::default()
                },
                "height",
            ),
            (
                ViewParams {
                    height: (0.5, f64::INFINITY),
                    ..ViewParams::default()
                },
                "height",
            ),
            (
                ViewParams {
                    tilt_deg: (40.0, 20.0),
                    ..ViewParams::default()
                },
                "tilt_deg",
            ),
            (
                ViewParams {
                    tilt_deg: (f64::NAN, 40.0),
                    ..ViewParams::default()
                },
                "tilt_deg",
            ),
            (
                ViewParams {
                    look_jitter: -0.01,
                    ..ViewParams::default()
                },
                "look_jitter",
            ),
        ];
        for (p, field) in cases {
            let err = sample_camera_pose(0, &p).expect_err("invalid view params");
            assert!(err.to_string().contains(field), "{field}: {err}");
        }
        let still = ViewParams {
            height: (0.6, 0.6),
            tilt_deg: (30.0, 30.0),
            look_jitter: 0.0,
        };
        assert!(
            sample_camera_pose(0, &still).is_ok(),
            "empty ranges are valid"
        );
    }

    #[test]
    fn a_scene_with_a_bad_shape_is_refused() {
        let mut scene = TabletopScene::generate(0, &SceneParams::default()).expect("valid params");
        assert!(scene.validate().is_ok());
        scene.objects[0].shape = ObjectShape::primitive(Primitive::Cylinder {
            radius: -0.02,
            half_height: 0.05,
        });
        let err = scene.validate().expect_err("negative radius");
        assert!(err.to_string().contains("radius"), "{err}");
        // what builds the object's parry shape refuses it instead of panicking in parry
        let o = &scene.objects[0];
        let p = Point3::new(0.0, 0.0, 0.1);
        for err in [
            o.shape_and_pose().map(|_| ()).expect_err("shape_and_pose"),
            o.aabb().map(|_| ()).expect_err("aabb"),
            o.top_center().map(|_| ()).expect_err("top_center"),
            crate::distance_to_object(&scene, o.id, &p)
                .map(|_| ())
                .expect_err("distance"),
            crate::resting_report(&scene)
                .map(|_| ())
                .expect_err("resting"),
        ] {
            assert!(
                err.to_string().contains("object 0") && err.to_string().contains("radius"),
                "{err}"
            );
        }
        scene.objects[0].pose.translation.vector.x = f64::NAN;
        scene.objects[0].shape = ObjectShape::primitive(Primitive::Sphere { radius: 0.02 });
        let err = scene.objects[0].aabb().expect_err("NaN pose");
        assert!(err.to_string().contains("`pose` must be finite"), "{err}");
        assert_eq!(
            crate::distance_to_object(&scene, 99, &p).expect("no such object"),
            None
        );
    }

    #[test]
    fn cameras_look_down_at_the_table() {
        for seed in 0..20 {
            let t = sample_camera_pose(seed, &ViewParams::default()).expect("valid params");
            let z = t.rotation * Vector3::z();
            let tilt = (-z.z).acos().to_degrees();
            assert!((19.9..=40.1).contains(&tilt), "tilt {tilt}");
            assert!((0.5..=0.7).contains(&t.translation.vector.z));
        }
    }
}
