//! Executing a grasp plan in DART (feature `dart`): the robot of the plan's URDF stands
//! at `robot_base_pose` with its root welded, every arm joint a velocity servo with
//! position feedback, both fingers force-limited servos squeezing with a safety factor
//! over the weight the friction must carry; the trajectory runs up to the end of the
//! lift (the retreat is not executed), then the arm holds still for `hold_time`. From
//! the close on, the driven finger closes until the object stops it and squeezes with
//! its force limit; the other follows through DART's mimic coupling (the 2F-85's
//! linkage: two independent force-limited fingers drift together until one hits its
//! stop).
//!
//! [`PickOutcome`] classifies what happened: the target lifted at least `lift_height`
//! above where it lay and between both fingers at the end is a success; another object
//! held that way is [`PickOutcome::WrongObject`]; the robot touching anything but the
//! target (or the base its table) before the close is
//! [`PickOutcome::CollisionDuringApproach`]; a target that rose and fell back is
//! [`PickOutcome::Slipped`]; one that never rose is [`PickOutcome::Missed`].

use std::collections::BTreeMap;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use tog_core::{Error, Result};
use tog_planning::{GraspPlan, Phase, RobotModel};

use crate::clutter::{SettleParams, object_spec, row_major};
use crate::dart::call_json;
use crate::scene::{TABLE_HALF_EXTENTS, TabletopScene};

/// Settings of [`execute_plan`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PickParams {
    /// The world: time step (1 ms), collision detector, table friction, objects' rolling
    /// resistance (as the scene was settled with).
    pub world: SettleParams,
    /// Friction of the robot's shapes (fingers included); DART takes a pair's minimum.
    pub finger_friction: f64,
    /// Squeeze force per finger = this × m·g / (2 μ), clamped to the finger's range.
    pub squeeze_safety: f64,
    /// Smallest and largest squeeze force per finger, N (the 2F-85 reaches 235 N).
    pub finger_force_range: (f64, f64),
    /// Soft-finger contact: the radius of each pad's contact patch, metres. While both
    /// fingers touch the target, twisting it about the closing axis takes a torque up
    /// to μ × ⅔ × this × the pads' normal forces on it (a uniformly pressed disc per
    /// pad; the forces of DART's last step), which DART's point contacts lack: without
    /// it a target held off its centre of mass swings about the line between the
    /// contacts. 0 turns it off. Default 5 mm, a rubber pad pressed with tens of
    /// newtons (not fitted to the benchmark).
    pub torsion_patch_radius: f64,
    /// Position feedback of the arm servos, 1/s.
    pub kp: f64,
    /// Position feedback of the finger servos while they open, 1/s.
    pub kp_finger: f64,
    /// From the close on, each finger closes at this speed until the object stops it
    /// and then squeezes with its force limit, m/s.
    pub close_speed: f64,
    /// Hold after the lift, seconds.
    pub hold_time: f64,
    /// The target must rise this much, metres.
    pub lift_height: f64,
    /// Keep the joint and object poses every this many steps (for recordings).
    pub record_every: usize,
    /// Return those poses.
    pub record: bool,
}

impl Default for PickParams {
    fn default() -> Self {
        Self {
            world: SettleParams::default(),
            finger_friction: 1.0,
            squeeze_safety: 5.0,
            finger_force_range: (20.0, 235.0),
            torsion_patch_radius: 0.005,
            kp: 10.0,
            kp_finger: 20.0,
            close_speed: 0.05,
            hold_time: 1.0,
            lift_height: 0.10,
            record_every: 20,
            record: false,
        }
    }
}

impl PickParams {
    /// Checks the parameters: `finger_force_range` finite with `0 <= min <= max` and
    /// `max > 0` N; `finger_friction`, `squeeze_safety`, `torsion_patch_radius`, `kp`,
    /// `kp_finger`, `close_speed`, `hold_time` and `lift_height` finite and >= 0.
    pub fn validate(&self) -> Result<()> {
        let (fmin, fmax) = self.finger_force_range;
        if !(fmin.is_finite() && fmax.is_finite() && fmin >= 0.0 && fmin <= fmax && fmax > 0.0) {
            return Err(Error::invalid_argument(
                "pick params",
                format!(
                    "finger_force_range must be (min, max) with 0 <= min <= max and max > 0 N, \
                     finite (the 2F-85 reaches 235 N), got ({fmin}, {fmax})"
                ),
            ));
        }
        let r = self.torsion_patch_radius;
        if !(r.is_finite() && r >= 0.0) {
            return Err(Error::invalid_argument(
                "pick params",
                format!(
                    "torsion_patch_radius must be ≥ 0 m (0 turns the soft fingers off), not {r}"
                ),
            ));
        }
        let non_negative = [
            ("finger_friction", self.finger_friction),
            ("squeeze_safety", self.squeeze_safety),
            ("kp", self.kp),
            ("kp_finger", self.kp_finger),
            ("close_speed", self.close_speed),
            ("hold_time", self.hold_time),
            ("lift_height", self.lift_height),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid_argument(
                    "pick params",
                    format!("{name} must be finite and >= 0, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// How an episode ended.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "class")]
#[non_exhaustive]
pub enum PickOutcome {
    /// The target is lifted and held.
    Success,
    /// The detector returned no grasp.
    NoGrasp,
    /// The planner found no feasible grasp.
    NoFeasiblePlan,
    /// The robot hit something other than the target before closing.
    CollisionDuringApproach {
        /// The robot link.
        link: String,
        /// What it hit (`"table"`, `"object_3"`).
        with: String,
    },
    /// The fingers closed without lifting the target.
    Missed,
    /// The target rose (at least half the lift height) but ended lower than the lift
    /// height or out of the fingers.
    Slipped,
    /// Another object was lifted and is held.
    WrongObject {
        /// Its id.
        id: u16,
    },
}

impl PickOutcome {
    /// A short class name (`"success"`, `"slipped"`, …) for tables.
    pub fn class(&self) -> &'static str {
        match self {
            PickOutcome::Success => "success",
            PickOutcome::NoGrasp => "no_grasp",
            PickOutcome::NoFeasiblePlan => "no_feasible_plan",
            PickOutcome::CollisionDuringApproach { .. } => "collision_during_approach",
            PickOutcome::Missed => "missed",
            PickOutcome::Slipped => "slipped",
            PickOutcome::WrongObject { .. } => "wrong_object",
        }
    }
}

/// How the target moved in the hand from the start of the lift ([`motion_in_hand`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandMotion {
    /// Its rotation relative to the TCP from where it sat when the lift began, degrees,
    /// at the last kept pose before it had shifted [`HandMotion::LOST`] (so that a fall
    /// does not swamp the figure).
    pub rotation_deg: f64,
    /// The largest such rotation up to that pose, degrees.
    pub max_rotation_deg: f64,
    /// Its shift relative to the TCP at that pose, metres.
    pub shift: f64,
    /// That pose's time after the lift began, seconds.
    pub after_lift_start: f64,
}

impl HandMotion {
    /// A target shifted this far in the hand is taken as leaving it, metres.
    pub const LOST: f64 = 0.03;
}

/// How the target (`id`) moved relative to the robot's `tcp_link` from the start of the
/// plan's lift, read from the report's kept poses (run with [`PickParams::record`]). A
/// target that pivots about the line between the finger contacts turns before it
/// shifts; one that slides out shifts without turning. `None` when the plan has no
/// lift or the report kept no pose after its start; `Err` for an unknown target or
/// link, or poses of another robot.
pub fn motion_in_hand(
    report: &PickReport,
    plan: &GraspPlan,
    robot: &RobotModel,
    robot_base: &Isometry3<f64>,
    scene: &TabletopScene,
    id: u16,
    tcp_link: &str,
) -> Result<Option<HandMotion>> {
    let index = scene
        .objects
        .iter()
        .position(|o| o.id == id)
        .ok_or_else(|| Error::invalid_argument("id", format!("no object {id} in the scene")))?;
    let Some(lift_start) = plan.trajectory.as_ref().and_then(|t| {
        t.points
            .iter()
            .find(|p| p.phase == Phase::Lift)
            .map(|p| p.time)
    }) else {
        return Ok(None);
    };
    let mut first: Option<Isometry3<f64>> = None;
    let mut motion = None;
    let mut max_rotation_deg = 0.0_f64;
    for f in report.frames.iter().filter(|f| f.time >= lift_start) {
        let Some(object) = f.objects.get(index) else {
            continue;
        };
        let in_hand = (robot_base * robot.link_pose(&f.q, tcp_link)?).inverse() * object;
        let start = *first.get_or_insert(in_hand);
        let shift = (in_hand.translation.vector - start.translation.vector).norm();
        if shift >= HandMotion::LOST {
            break;
        }
        let rotation_deg = (start.rotation.inverse() * in_hand.rotation)
            .angle()
            .to_degrees();
        max_rotation_deg = max_rotation_deg.max(rotation_deg);
        motion = Some(HandMotion {
            rotation_deg,
            max_rotation_deg,
            shift,
            after_lift_start: f.time - lift_start,
        });
    }
    Ok(motion)
}

/// Joint and object poses at one instant of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct PickFrame {
    /// Simulated time, seconds.
    pub time: f64,
    /// Joint positions, in the trajectory's joint order.
    pub q: Vec<f64>,
    /// `T_world←object`, by object index.
    pub objects: Vec<Isometry3<f64>>,
}

/// What [`execute_plan`] measured.
#[derive(Clone, Debug, PartialEq)]
pub struct PickReport {
    /// The class.
    pub outcome: PickOutcome,
    /// How far the target rose by the end, metres.
    pub target_lift: f64,
    /// How far it rose at most, metres.
    pub target_max_lift: f64,
    /// Objects touching both fingers at the end.
    pub held: Vec<u16>,
    /// The squeeze force used per finger, N.
    pub finger_force: f64,
    /// Simulated seconds.
    pub sim_time: f64,
    /// Both finger joints at the end (each 0 = closed on the centre line), metres.
    pub finger_positions: Vec<f64>,
    /// The robot's first contact with something other than the target, per phase.
    pub contacts: BTreeMap<String, (String, String)>,
    /// Each finger's first push on the target from the close on, by finger link; a
    /// finger that never pushed it is absent.
    pub finger_touches: BTreeMap<String, FingerTouch>,
    /// Poses over time, when [`PickParams::record`] was set.
    pub frames: Vec<PickFrame>,
}

/// A finger's first push on the target ([`PickReport::finger_touches`]): the first step
/// from the close on at which one of its contacts with the target carries a normal force.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct FingerTouch {
    /// Simulated time, seconds.
    pub time: f64,
    /// The angle between that contact's normal and the finger's closing axis, degrees: 0
    /// when the pad presses on a face square to it; beyond the friction cone (atan μ) the
    /// squeeze pushes the target sideways out of the grasp.
    pub angle_deg: f64,
    /// The contact's normal force, N.
    pub force: f64,
}

#[derive(Deserialize)]
struct Contact {
    link: String,
    with: String,
}

#[derive(Deserialize)]
struct Reply {
    time: f64,
    first_contact: BTreeMap<String, Contact>,
    first_touch: BTreeMap<String, FingerTouch>,
    z_start: Vec<f64>,
    z_end: Vec<f64>,
    z_max: Vec<f64>,
    held: Vec<usize>,
    finger_positions: Vec<f64>,
    frames: Vec<ReplyFrame>,
}

#[derive(Deserialize)]
struct ReplyFrame {
    time: f64,
    q: Vec<f64>,
    objects: Vec<Vec<f64>>,
}

/// Runs `plan` in DART on `scene` (settled, world frame) with the robot at `base`
/// (`T_world←base`) and reports the outcome for target `target`. A plan without a
/// trajectory is [`PickOutcome::NoFeasiblePlan`] without simulating. `Err` for params
/// that fail [`PickParams::validate`], a scene that fails [`TabletopScene::validate`] or
/// a plan that does not fit the robot.
pub fn execute_plan(
    scene: &TabletopScene,
    target: u16,
    plan: &GraspPlan,
    robot: &RobotModel,
    urdf: &str,
    base: &Isometry3<f64>,
    params: &PickParams,
) -> Result<PickReport> {
    params.validate()?;
    let Some(traj) = &plan.trajectory else {
        return Ok(PickReport {
            outcome: PickOutcome::NoFeasiblePlan,
            target_lift: 0.0,
            target_max_lift: 0.0,
            held: Vec::new(),
            finger_force: 0.0,
            sim_time: 0.0,
            finger_positions: Vec::new(),
            contacts: BTreeMap::new(),
            finger_touches: BTreeMap::new(),
            frames: Vec::new(),
        });
    };
    scene.validate()?;
    let Some(t) = scene.objects.iter().position(|o| o.id == target) else {
        return Err(Error::invalid_argument(
            "target",
            format!(
                "the scene has no object {target} (ids 0..{})",
                scene.objects.len()
            ),
        ));
    };
    // up to the end of the lift; the retreat is not executed
    let points: Vec<_> = traj
        .points
        .iter()
        .filter(|p| p.phase != Phase::Retreat)
        .collect();
    if points.len() < 2 {
        return Err(Error::invalid_argument(
            "plan",
            "the trajectory needs at least two waypoints before the retreat",
        ));
    }
    let names: Vec<&str> = traj.joint_names.iter().map(String::as_str).collect();
    if names != robot.dof_names() {
        return Err(Error::invalid_argument(
            "plan",
            format!(
                "the trajectory's joints {names:?} are not the robot's {:?}",
                robot.dof_names()
            ),
        ));
    }
    let finger = robot
        .joints()
        .iter()
        .find(|j| j.mimic.is_some())
        .and_then(|mimic| {
            let src = mimic.mimic.map(|m| m.dof)?;
            Some((src, mimic.name.clone()))
        });
    let Some((finger_dof, mimic_name)) = finger else {
        return Err(Error::invalid_argument(
            "robot",
            "execution needs a gripper with a mimic finger (the 2F-85 of the shipped URDF)",
        ));
    };
    let finger_name = names[finger_dof].to_string();
    let finger_joints: Vec<_> = robot
        .joints()
        .iter()
        .filter(|j| j.name == finger_name || j.name == mimic_name)
        .collect();
    let finger_links: Vec<String> = finger_joints
        .iter()
        .map(|j| robot.links()[j.child].name.clone())
        .collect();
    // the closing axis in the first finger's frame (its prismatic joint's axis; the
    // driven finger's joint is always among them)
    let finger_axis: Vec<f64> = finger_joints
        .first()
        .map(|j| j.axis.iter().copied().collect())
        .unwrap_or_default();
    let objects: Vec<serde_json::Value> = scene
        .objects
        .iter()
        .map(|o| object_spec(o, &params.world))
        .collect();
    let mass = objects[t]["mass"].as_f64().unwrap_or(0.1);
    let mu = objects[t]["friction"]
        .as_f64()
        .unwrap_or(params.world.friction)
        .min(params.finger_friction);
    let (fmin, fmax) = params.finger_force_range;
    let finger_force = (params.squeeze_safety * mass * 9.81 / (2.0 * mu)).clamp(fmin, fmax);
    let effort: Vec<f64> = robot
        .dof_names()
        .iter()
        .map(|n| {
            robot
                .joints()
                .iter()
                .find(|j| j.name == *n)
                .map_or(100.0, |j| j.limits.effort.clamp(1.0, 1e4))
        })
        .collect();
    let spec = serde_json::json!({
        "dt": params.world.dt,
        "gravity": -9.81,
        "table": {"half_extents": TABLE_HALF_EXTENTS, "friction": params.world.table_friction},
        "rolling_time": params.world.rolling_time,
        "detector": params.world.collision_detector.as_str(),
        "objects": objects,
        "robot": {
            "urdf": urdf,
            "base_pose": row_major(base),
            "joint_names": names,
            "finger_joints": [finger_name, mimic_name],
            "finger_links": finger_links,
            "q0": points[0].positions,
            "effort": effort,
            "finger_force": finger_force,
            "finger_axis": finger_axis,
            "torsion_per_newton": mu * 2.0 / 3.0 * params.torsion_patch_radius,
            "mimic_force": 10.0 * fmax,
            "friction": params.finger_friction,
            "kp": params.kp,
            "kp_finger": params.kp_finger,
            "close_speed": params.close_speed,
        },
        "trajectory": {
            "times": points.iter().map(|p| p.time).collect::<Vec<_>>(),
            "positions": points.iter().map(|p| &p.positions).collect::<Vec<_>>(),
            "velocities": points.iter().map(|p| &p.velocities).collect::<Vec<_>>(),
            "phases": points.iter().map(|p| p.phase.as_str()).collect::<Vec<_>>(),
        },
        "target": t,
        "hold_time": params.hold_time,
        "record_every": params.record_every,
        "record": params.record,
    });
    let raw = call_json("execute", &spec.to_string())?;
    let reply: Reply = serde_json::from_str(&raw).map_err(|e| Error::Backend {
        name: "dartpy".into(),
        source: format!("unreadable reply from the DART helper: {e}").into(),
    })?;
    let n = scene.objects.len();
    if reply.z_start.len() != n || reply.z_end.len() != n || reply.z_max.len() != n {
        return Err(Error::Backend {
            name: "dartpy".into(),
            source: format!(
                "DART reported heights of {} objects, not {n}",
                reply.z_end.len()
            )
            .into(),
        });
    }
    let lift = |i: usize| reply.z_end[i] - reply.z_start[i];
    let held: Vec<u16> = reply.held.iter().map(|&i| scene.objects[i].id).collect();
    let contacts: BTreeMap<String, (String, String)> = reply
        .first_contact
        .into_iter()
        .map(|(k, c)| (k, (c.link, c.with)))
        .collect();
    let before_close = ["to_pre_grasp", "approach"]
        .iter()
        .find_map(|p| contacts.get(*p));
    let outcome = if lift(t) >= params.lift_height && reply.held.contains(&t) {
        PickOutcome::Success
    } else if let Some(i) =
        (0..n).find(|&i| i != t && lift(i) >= params.lift_height && reply.held.contains(&i))
    {
        PickOutcome::WrongObject {
            id: scene.objects[i].id,
        }
    } else if let Some((link, with)) = before_close {
        PickOutcome::CollisionDuringApproach {
            link: link.clone(),
            with: with.clone(),
        }
    } else if reply.z_max[t] - reply.z_start[t] >= params.lift_height / 2.0 {
        PickOutcome::Slipped
    } else {
        PickOutcome::Missed
    };
    let frames = reply
        .frames
        .into_iter()
        .map(|f| {
            Ok(PickFrame {
                time: f.time,
                q: f.q,
                objects: f
                    .objects
                    .iter()
                    .map(|m| crate::clutter::isometry_from_row_major(m))
                    .collect::<Result<_>>()?,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(PickReport {
        outcome,
        target_lift: lift(t),
        target_max_lift: reply.z_max[t] - reply.z_start[t],
        held,
        finger_force,
        sim_time: reply.time,
        finger_positions: reply.finger_positions,
        contacts,
        finger_touches: reply.first_touch,
        frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tog_planning::{PlanOutcome, UR5E_2F85_URDF};

    #[test]
    fn a_bad_finger_force_range_is_an_error_before_any_physics() {
        assert!(PickParams::default().validate().is_ok());
        let scene = TabletopScene {
            seed: 0,
            objects: Vec::new(),
        };
        let plan = GraspPlan::failed(PlanOutcome::NoGrasps, Vec::new());
        let robot = RobotModel::ur5e_2f85();
        for range in [
            (235.0, 20.0),
            (f64::NAN, 235.0),
            (20.0, f64::INFINITY),
            (-1.0, 235.0),
        ] {
            let params = PickParams {
                finger_force_range: range,
                ..PickParams::default()
            };
            let err = execute_plan(
                &scene,
                0,
                &plan,
                &robot,
                UR5E_2F85_URDF,
                &Isometry3::identity(),
                &params,
            )
            .expect_err("bad force range");
            assert!(
                err.to_string().contains("finger_force_range"),
                "{range:?}: {err}"
            );
        }
    }
}
