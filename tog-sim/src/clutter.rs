//! Cluttered scenes settled in DART (feature `dart`): objects dropped onto the table from
//! random poses and simulated until everything is at rest.
//!
//! Objects are placed one by one at a random table position and orientation, as low as
//! they fit above the table and the objects already placed (1 cm of air), so they fall a
//! few centimetres, tumble, lean on and stack on each other. DART (ODE collision,
//! dt = 1 ms, friction 0.8, restitution 0, a little rotational damping standing in for
//! rolling resistance) then runs until all speeds have stayed below
//! the rest thresholds for `calm_time`. Objects that leave the table are removed; with
//! fewer than `min_objects` left the drop is redone with a derived seed.

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use parry3d_f64::query::intersection_test;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;
use tog_core::geometry::to_parry_pose;
use tog_core::{Error, Result};

use crate::dart::call_json;
use crate::objects::{MODELS_PER_SPLIT, Split, model, models_of};
use crate::scene::{Primitive, SceneObject, TABLE_HALF_EXTENTS, TabletopScene};
use crate::shape::PieceGeometry;

/// DART's collision detector for settling.
///
/// Measured on 30 dropped scenes per split (max penetration between exact shapes after
/// settling): ODE 0.3 / 0.0 / 0.0 mm (seen / similar / novel); Bullet 31 mm on seen (its
/// triangle-mesh path lets boxes sink into hulls); FCL 37 mm (and lying cylinders sink).
/// ODE's capsules sink, so capsules go to ODE as a cylinder and two balls (exactly the
/// same solid).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionDetector {
    /// ODE (the default).
    Ode,
    /// Bullet.
    Bullet,
}

impl CollisionDetector {
    pub(crate) fn as_str(self) -> &'static str {
        match self {
            CollisionDetector::Ode => "ode",
            CollisionDetector::Bullet => "bullet",
        }
    }
}

/// Physics settings of settling.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SettleParams {
    /// Time step, seconds.
    pub dt: f64,
    /// Give up after this much simulated time, seconds.
    pub max_time: f64,
    /// Check speeds every this many steps.
    pub check_every: usize,
    /// At rest once every speed stayed below the thresholds this long, seconds.
    pub calm_time: f64,
    /// Linear speed threshold, m/s.
    pub linear_tolerance: f64,
    /// Angular speed threshold, rad/s.
    pub angular_tolerance: f64,
    /// Friction coefficient of objects that are not library models (models carry their
    /// own; DART uses the smaller of a pair's).
    pub friction: f64,
    /// Friction coefficient of the table.
    pub table_friction: f64,
    /// Density of objects that are not library models, kg/m³.
    pub density: f64,
    /// Collision detector.
    pub collision_detector: CollisionDetector,
    /// Rolling resistance as viscous damping of each object's rotation, expressed as the
    /// time constant of an object rolling on its outermost point, seconds (DART has no
    /// rolling friction; without it balls roll until they leave the table). 0 disables.
    pub rolling_time: f64,
}

impl Default for SettleParams {
    fn default() -> Self {
        Self {
            dt: 0.001,
            max_time: 10.0,
            check_every: 50,
            calm_time: 0.25,
            linear_tolerance: 0.002,
            angular_tolerance: 0.02,
            friction: 0.8,
            table_friction: 0.8,
            density: 600.0,
            rolling_time: 0.3,
            collision_detector: CollisionDetector::Ode,
        }
    }
}

/// How settling ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SettleReport {
    /// Simulated time, seconds.
    pub time: f64,
    /// Whether everything came to rest within `max_time`.
    pub at_rest: bool,
    /// Largest linear speed at the end, m/s.
    pub max_linear_speed: f64,
    /// Largest angular speed at the end, rad/s.
    pub max_angular_speed: f64,
    /// Ids (in the dropped scene) of objects that left the table and were removed.
    pub removed: Vec<u16>,
    /// Final largest velocity component of each dropped object (m/s or rad/s).
    pub speeds: Vec<f64>,
}

#[derive(Deserialize)]
struct HelperReply {
    time: f64,
    at_rest: bool,
    max_linear_speed: f64,
    max_angular_speed: f64,
    poses: Vec<Vec<f64>>,
    speeds: Vec<f64>,
}

/// The DART description of an object: its pieces, mass properties (from parry: exact for
/// convex pieces, where DART would use the bounding box), friction and pose.
pub(crate) fn object_spec(o: &SceneObject, params: &SettleParams) -> serde_json::Value {
    let parts: Vec<serde_json::Value> = o
        .shape
        .pieces
        .iter()
        .map(|piece| {
            let mut part = match &piece.geometry {
                PieceGeometry::Primitive(p) => primitive_spec(p),
                PieceGeometry::Convex(h) => {
                    json!({"kind": "convex", "vertices": h.vertices, "faces": h.faces})
                }
            };
            part["offset"] = json!(row_major(&piece.pose));
            part
        })
        .collect();
    let model = o.model.and_then(|id| model(id).ok());
    let density = model.map_or(params.density, |m| m.density);
    let friction = model.map_or(params.friction, |m| m.friction);
    let mp = o.shape.mass_properties_unchecked(density);
    let (vertices, _) = o.shape.trimesh();
    let reach = vertices
        .iter()
        .map(|v| (v - mp.com).norm())
        .fold(0.0, f64::max);
    json!({
        "parts": parts,
        "mass": mp.mass,
        "com": [mp.com.x, mp.com.y, mp.com.z],
        "inertia": (0..9).map(|i| mp.inertia[(i / 3, i % 3)]).collect::<Vec<_>>(),
        "reach": reach,
        "friction": friction,
        "pose": row_major(&o.pose),
    })
}

fn primitive_spec(p: &Primitive) -> serde_json::Value {
    match *p {
        Primitive::Box { half_extents } => {
            json!({"kind": "box", "dims": {"half_extents": half_extents}})
        }
        Primitive::Cylinder {
            radius,
            half_height,
        } => {
            json!({"kind": "cylinder", "dims": {"radius": radius, "half_height": half_height}})
        }
        Primitive::Sphere { radius } => json!({"kind": "sphere", "dims": {"radius": radius}}),
        Primitive::Capsule {
            radius,
            half_height,
        } => {
            json!({"kind": "capsule", "dims": {"radius": radius, "half_height": half_height}})
        }
    }
}

pub(crate) fn row_major(iso: &Isometry3<f64>) -> Vec<f64> {
    let m = iso.to_homogeneous();
    (0..16).map(|i| m[(i / 4, i % 4)]).collect()
}

pub(crate) fn isometry_from_row_major(v: &[f64]) -> Result<Isometry3<f64>> {
    if v.len() != 16 || !v.iter().all(|x| x.is_finite()) {
        return Err(Error::Backend {
            name: "dartpy".into(),
            source: format!("DART returned a malformed pose {v:?}").into(),
        });
    }
    let m = Matrix4::from_row_slice(v);
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    Ok(Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r)),
    ))
}

/// Simulates `scene` until it is at rest and returns it with the settled poses (objects
/// that left the table removed and the rest renumbered in order).
#[tracing::instrument(name = "settle", skip_all, fields(objects = scene.objects.len()))]
pub fn settle(
    scene: &TabletopScene,
    params: &SettleParams,
) -> Result<(TabletopScene, SettleReport)> {
    scene.validate()?;
    let objects: Vec<serde_json::Value> = scene
        .objects
        .iter()
        .map(|o| object_spec(o, params))
        .collect();
    let spec = json!({
        "dt": params.dt,
        "gravity": -9.81,
        "max_time": params.max_time,
        "check_every": params.check_every,
        "calm_time": params.calm_time,
        "lin_tol": params.linear_tolerance,
        "ang_tol": params.angular_tolerance,
        "table": {"half_extents": TABLE_HALF_EXTENTS, "friction": params.table_friction},
        "rolling_time": params.rolling_time,
        "detector": params.collision_detector.as_str(),
        "objects": objects,
    });
    let reply: HelperReply = serde_json::from_str(&call_json("settle", &spec.to_string())?)
        .map_err(|e| Error::Backend {
            name: "dartpy".into(),
            source: format!("unreadable reply from the DART helper: {e}").into(),
        })?;
    if reply.poses.len() != scene.objects.len() {
        return Err(Error::Backend {
            name: "dartpy".into(),
            source: format!(
                "DART returned {} poses for {} objects",
                reply.poses.len(),
                scene.objects.len()
            )
            .into(),
        });
    }
    let mut settled = Vec::with_capacity(scene.objects.len());
    let mut removed = Vec::new();
    for (o, pose) in scene.objects.iter().zip(&reply.poses) {
        let pose = isometry_from_row_major(pose)?;
        let t = pose.translation.vector;
        let on_table =
            t.x.abs() < TABLE_HALF_EXTENTS[0] && t.y.abs() < TABLE_HALF_EXTENTS[1] && t.z > -0.01;
        if on_table {
            settled.push(SceneObject {
                id: settled.len() as u16,
                pose,
                ..o.clone()
            });
        } else {
            removed.push(o.id);
        }
    }
    tracing::debug!(
        time = reply.time,
        at_rest = reply.at_rest,
        removed = removed.len(),
        "settled"
    );
    Ok((
        TabletopScene {
            seed: scene.seed,
            objects: settled,
        },
        SettleReport {
            time: reply.time,
            at_rest: reply.at_rest,
            max_linear_speed: reply.max_linear_speed,
            max_angular_speed: reply.max_angular_speed,
            removed,
            speeds: reply.speeds,
        },
    ))
}

/// Parameters of dropped clutter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClutterParams {
    /// Fewest objects.
    pub min_objects: usize,
    /// Most objects.
    pub max_objects: usize,
    /// Drop positions lie in `[-spread, spread]²`, metres.
    pub spread: f64,
    /// Which split's models to drop.
    pub split: Split,
    /// Physics.
    pub settle: SettleParams,
}

impl Default for ClutterParams {
    fn default() -> Self {
        Self {
            min_objects: 4,
            max_objects: 8,
            spread: 0.12,
            split: Split::Seen,
            settle: SettleParams::default(),
        }
    }
}

impl ClutterParams {
    /// Checks the counts (`1 <= min_objects <= max_objects <=` [`MODELS_PER_SPLIT`]) and
    /// the drop area (`spread` finite and in `(0, 0.5]` m, so that drops lie on the
    /// table).
    pub fn validate(&self) -> Result<()> {
        if self.min_objects == 0
            || self.min_objects > self.max_objects
            || self.max_objects > MODELS_PER_SPLIT
        {
            return Err(Error::invalid_argument(
                "clutter params",
                format!(
                    "need 1 <= min_objects <= max_objects <= {}, got min_objects {} and max_objects {}",
                    MODELS_PER_SPLIT, self.min_objects, self.max_objects
                ),
            ));
        }
        let half = TABLE_HALF_EXTENTS[0].min(TABLE_HALF_EXTENTS[1]);
        if !(self.spread.is_finite() && self.spread > 0.0 && self.spread <= half) {
            return Err(Error::invalid_argument(
                "clutter params",
                format!(
                    "spread must be in (0, {half}] m (drops lie in [-spread, spread]² on the table), got {}",
                    self.spread
                ),
            ));
        }
        Ok(())
    }
}

/// Drops 4–8 objects (`params`) onto the table and settles them in DART; the same seed
/// gives the same scene.
pub fn generate_settled(
    seed: u64,
    params: &ClutterParams,
) -> Result<(TabletopScene, SettleReport)> {
    params.validate()?;
    for attempt in 0..5u64 {
        let dropped = drop_scene(seed, attempt, params);
        let (scene, report) = settle(&dropped, &params.settle)?;
        if scene.objects.len() >= params.min_objects {
            return Ok((TabletopScene { seed, ..scene }, report));
        }
        tracing::debug!(
            seed,
            attempt,
            left = scene.objects.len(),
            "too many objects fell off; dropping again"
        );
    }
    Err(Error::invalid_argument(
        "clutter params",
        format!("objects kept falling off the table for seed {seed}; reduce spread"),
    ))
}

/// The unsettled drop: distinct models of the split at random poses, each as low as it
/// fits, 1 cm above whatever is below.
fn drop_scene(seed: u64, attempt: u64, params: &ClutterParams) -> TabletopScene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ attempt);
    let n = rng.random_range(params.min_objects..=params.max_objects);
    let mut models = models_of(params.split);
    models.shuffle(&mut rng);
    let (table, table_pose) = TabletopScene {
        seed,
        objects: Vec::new(),
    }
    .table();
    let mut objects: Vec<SceneObject> = Vec::with_capacity(n);
    let mut placed: Vec<(parry3d_f64::shape::SharedShape, Isometry3<f64>)> = Vec::with_capacity(n);
    for (id, model) in models.into_iter().enumerate().take(n) {
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ));
        let x = rng.random_range(-params.spread..params.spread);
        let y = rng.random_range(-params.spread..params.spread);
        let shape = model.shape.parry_shape_unchecked();
        // obstacles raised by 1 cm: what fits leaves 1 cm of air below it
        let fits = |z: f64| {
            let pose = to_parry_pose(&Isometry3::from_parts(Translation3::new(x, y, z), q));
            let clear_of = |other_shape: &dyn parry3d_f64::shape::Shape, other: &Isometry3<f64>| {
                !intersection_test(&pose, shape.as_ref(), &to_parry_pose(other), other_shape)
                    .map(|r| r.intersecting)
                    .unwrap_or(true)
            };
            clear_of(
                &table,
                &(Isometry3::translation(0.0, 0.0, 0.01) * table_pose),
            ) && placed
                .iter()
                .all(|(s, p)| clear_of(s.as_ref(), &(Isometry3::translation(0.0, 0.0, 0.01) * p)))
        };
        let mut z = 0.0;
        while !fits(z) && z < 1.0 {
            z += 0.005;
        }
        let object = SceneObject::of_model(
            id as u16,
            model,
            Isometry3::from_parts(Translation3::new(x, y, z), q),
        );
        // the parry shapes of what is placed, built once instead of at every height tried
        placed.push(object.shape_and_pose_unchecked());
        objects.push(object);
    }
    TabletopScene { seed, objects }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_spread_is_an_error_before_any_physics() {
        assert!(ClutterParams::default().validate().is_ok());
        for spread in [0.0, -0.1, f64::NAN, f64::INFINITY, 0.6] {
            let p = ClutterParams {
                spread,
                ..ClutterParams::default()
            };
            let Err(err) = generate_settled(0, &p) else {
                panic!("spread {spread} was accepted");
            };
            assert!(err.to_string().contains("spread"), "{spread}: {err}");
        }
    }

    #[test]
    fn settling_a_shape_without_pieces_is_an_error_before_any_physics() {
        let mut object = SceneObject::primitive(
            0,
            Primitive::Sphere { radius: 0.02 },
            Isometry3::translation(0.0, 0.0, 0.02),
            ("red", [200, 35, 35]),
        );
        object.shape.pieces.clear();
        let scene = TabletopScene {
            seed: 0,
            objects: vec![object],
        };
        let Err(err) = settle(&scene, &SettleParams::default()) else {
            panic!("a shape without pieces was settled");
        };
        assert!(err.to_string().contains("pieces"), "{err}");
    }
}
