//! A pick episode as an MCAP file for Foxglove (feature `mcap`).
//!
//! [`record_episode`] writes, through [`tog_core::io::mcap::McapRecorder`]:
//!
//! - at t = 0, the observation: `/camera/rgb`, `/camera/depth`, `/camera/calibration`,
//!   `/camera/points` and `/target/mask` in frame `observation_camera`, and the detected
//!   grasps (`/grasps`, coloured by score) with the executed one again on `/grasps/executed`;
//! - the shapes, once, frame-locked so that they move with their frames: `/scene/table`,
//!   `/scene/objects` (each object's mesh in frame `object_<id>`) and `/robot` (each link's
//!   collision primitives in the link's frame);
//! - over the episode, `/tf`: `world → base_link` and `base_link → observation_camera`,
//!   every link `base_link → <link>`, `<camera link> → wrist_camera` when the camera is
//!   wrist-mounted, and `world → object_<id>`, at every [`PickReport::frames`] instant.
//!
//! Open it in Foxglove, add a 3D panel with display frame `world` and an Image panel on
//! `/camera/rgb`, and press play.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, Vector3};
use tog_core::io::mcap::foxglove::messages::{
    CubePrimitive, CylinderPrimitive, SceneEntity, SpherePrimitive, TriangleListPrimitive,
    Vector3 as FoxVector3,
};
use tog_core::io::mcap::{McapRecorder, to_color, to_point, to_pose};
use tog_core::{Error, GraspSet, GripperModel, Mask, PointCloud, Result, RgbdFrame};
use tog_planning::{Geometry, RobotModel};

use crate::pick::PickReport;
use crate::scene::{TABLE_COLOR, TABLE_HALF_EXTENTS, TabletopScene};
use crate::wrist::WristCamera;

/// Frame of the observation image, point cloud and grasps.
pub const OBSERVATION_FRAME: &str = "observation_camera";
/// Frame of the wrist camera while the arm moves.
pub const WRIST_CAMERA_FRAME: &str = "wrist_camera";
/// Frame of the scene (the table's top centre).
pub const WORLD_FRAME: &str = "world";

/// Everything [`record_episode`] writes.
#[derive(Debug)]
pub struct EpisodeRecording<'a> {
    /// The settled scene (world = table frame), for the object and table shapes.
    pub scene: &'a TabletopScene,
    /// The observation; its `camera_to_base` must be set.
    pub frame: &'a RgbdFrame,
    /// The target the guidance located.
    pub target_mask: Option<&'a Mask>,
    /// The detected grasps, camera frame.
    pub grasps: &'a GraspSet,
    /// Index of the grasp the plan executes.
    pub executed: Option<usize>,
    /// The gripper drawn for the grasps.
    pub gripper: GripperModel,
    /// The robot (link shapes and kinematics).
    pub robot: &'a RobotModel,
    /// `T_world←base`.
    pub base: Isometry3<f64>,
    /// The wrist camera, when the observation came from one.
    pub wrist_camera: Option<&'a WristCamera>,
    /// Joints before the motion (drawn at t = 0 and when there is no report).
    pub start: &'a [f64],
    /// The executed episode, recorded with [`crate::PickParams::record`].
    pub report: Option<&'a PickReport>,
    /// Stored as the file's `episode` metadata (seed, cue, detector, outcome, ...).
    pub metadata: BTreeMap<String, String>,
}

fn fox_vec(v: Vector3<f64>) -> FoxVector3 {
    FoxVector3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn entity(id: String, frame_id: String) -> SceneEntity {
    SceneEntity {
        id,
        frame_id,
        frame_locked: true,
        ..Default::default()
    }
}

fn object_frame(id: u16) -> String {
    format!("object_{id}")
}

/// The robot's collision primitives, one entity per link in the link's frame.
fn robot_entities(robot: &RobotModel) -> Vec<SceneEntity> {
    let grey = to_color([150, 155, 160], 0.9);
    robot
        .links()
        .iter()
        .filter(|l| !l.collisions.is_empty())
        .map(|link| {
            let mut e = entity(format!("link_{}", link.name), link.name.clone());
            for c in &link.collisions {
                match &c.geometry {
                    Geometry::Box { half_extents } => e.cubes.push(CubePrimitive {
                        pose: Some(to_pose(&c.origin)),
                        size: Some(fox_vec(2.0 * half_extents)),
                        color: Some(grey),
                    }),
                    Geometry::Cylinder { radius, length } => e.cylinders.push(CylinderPrimitive {
                        pose: Some(to_pose(&c.origin)),
                        size: Some(fox_vec(Vector3::new(2.0 * radius, 2.0 * radius, *length))),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: Some(grey),
                    }),
                    Geometry::Capsule { radius, length } => {
                        e.cylinders.push(CylinderPrimitive {
                            pose: Some(to_pose(&c.origin)),
                            size: Some(fox_vec(Vector3::new(2.0 * radius, 2.0 * radius, *length))),
                            bottom_scale: 1.0,
                            top_scale: 1.0,
                            color: Some(grey),
                        });
                        for end in [-0.5, 0.5] {
                            let p = c.origin * Translation3::new(0.0, 0.0, end * length);
                            e.spheres.push(SpherePrimitive {
                                pose: Some(to_pose(&p)),
                                size: Some(fox_vec(Vector3::repeat(2.0 * radius))),
                                color: Some(grey),
                            });
                        }
                    }
                    Geometry::Sphere { radius } => e.spheres.push(SpherePrimitive {
                        pose: Some(to_pose(&c.origin)),
                        size: Some(fox_vec(Vector3::repeat(2.0 * radius))),
                        color: Some(grey),
                    }),
                    // meshes are not loaded by the planning model; nothing to draw
                    Geometry::Mesh { .. } => {}
                }
            }
            e
        })
        .collect()
}

/// Each object's triangle mesh, in its own frame.
fn object_entities(scene: &TabletopScene) -> Vec<SceneEntity> {
    scene
        .objects
        .iter()
        .map(|o| {
            let (vertices, faces) = o.shape.trimesh();
            let mut e = entity(object_frame(o.id), object_frame(o.id));
            e.triangles.push(TriangleListPrimitive {
                pose: Some(to_pose(&Isometry3::identity())),
                points: faces
                    .iter()
                    .flat_map(|f| f.iter().map(|&i| to_point(&vertices[i as usize])))
                    .collect(),
                color: Some(to_color(o.color, 1.0)),
                ..Default::default()
            });
            e
        })
        .collect()
}

/// A recorded instant: time, joints, `T_world←object` by object.
type Instant<'a> = (f64, &'a [f64], &'a [Isometry3<f64>]);

/// Writes `rec` to `path` (see the [module docs](self)); returns the path.
pub fn record_episode(path: impl AsRef<Path>, rec: &EpisodeRecording<'_>) -> Result<PathBuf> {
    rec.scene.validate()?;
    let Some(camera_to_base) = rec.frame.camera_to_base().copied() else {
        return Err(Error::invalid_argument(
            "frame",
            "the observation has no camera pose; set it with RgbdFrame::with_camera_to_base",
        ));
    };
    if rec.start.len() != rec.robot.dof() {
        return Err(Error::invalid_argument(
            "start",
            format!(
                "{} joints for a robot with {} dofs",
                rec.start.len(),
                rec.robot.dof()
            ),
        ));
    }
    let executed: Option<GraspSet> = match rec.executed {
        None => None,
        Some(i) => match rec.grasps.as_slice().get(i) {
            Some(g) => Some(std::iter::once(*g).collect()),
            None => {
                return Err(Error::invalid_argument(
                    "executed",
                    format!("grasp {i} of a set of {}", rec.grasps.len()),
                ));
            }
        },
    };
    let base_name = rec.robot.links()[0].name.clone();
    let out = McapRecorder::create(path)?;

    // the observation
    out.log_frame(0.0, rec.frame, OBSERVATION_FRAME)?;
    out.log_point_cloud(0.0, &PointCloud::from_frame(rec.frame), OBSERVATION_FRAME)?;
    if let Some(mask) = rec.target_mask {
        out.log_mask(0.0, mask, OBSERVATION_FRAME)?;
    }
    out.log_grasps(0.0, rec.grasps, &rec.gripper, OBSERVATION_FRAME)?;
    if let Some(chosen) = &executed {
        out.log_grasps_on(
            "/grasps/executed",
            0.0,
            chosen,
            &rec.gripper,
            OBSERVATION_FRAME,
        )?;
    }

    // the shapes
    let (_, table_pose) = rec.scene.table();
    let mut table_entity = entity("table".into(), WORLD_FRAME.into());
    table_entity.cubes.push(CubePrimitive {
        pose: Some(to_pose(&table_pose)),
        size: Some(fox_vec(2.0 * Vector3::from(TABLE_HALF_EXTENTS))),
        color: Some(to_color(TABLE_COLOR, 1.0)),
    });
    out.log_entities("/scene/table", 0.0, vec![table_entity])?;
    out.log_entities("/scene/objects", 0.0, object_entities(rec.scene))?;
    out.log_entities("/robot", 0.0, robot_entities(rec.robot))?;

    // the motion
    let static_tf = [
        (WORLD_FRAME, base_name.as_str(), rec.base),
        (base_name.as_str(), OBSERVATION_FRAME, camera_to_base),
    ];
    let start_objects: Vec<Isometry3<f64>> = rec.scene.objects.iter().map(|o| o.pose).collect();
    let mut instants: Vec<Instant<'_>> = vec![(0.0, rec.start, start_objects.as_slice())];
    if let Some(report) = rec.report {
        instants.extend(
            report
                .frames
                .iter()
                .filter(|f| f.time > 0.0)
                .map(|f| (f.time, f.q.as_slice(), f.objects.as_slice())),
        );
    }
    let object_names: Vec<String> = rec
        .scene
        .objects
        .iter()
        .map(|o| object_frame(o.id))
        .collect();
    for (t, q, objects) in instants {
        let fk = rec.robot.forward_kinematics(q)?;
        let mut tf: Vec<(&str, &str, Isometry3<f64>)> = static_tf.to_vec();
        for (link, pose) in rec.robot.links().iter().zip(&fk.poses).skip(1) {
            tf.push((base_name.as_str(), link.name.as_str(), *pose));
        }
        if let Some(cam) = rec.wrist_camera {
            tf.push((cam.link.as_str(), WRIST_CAMERA_FRAME, cam.mount));
        }
        for (name, pose) in object_names.iter().zip(objects) {
            tf.push((WORLD_FRAME, name.as_str(), *pose));
        }
        out.log_transforms(t, &tf)?;
    }
    let mut metadata = rec.metadata.clone();
    if let Some(report) = rec.report {
        metadata.insert("outcome".into(), report.outcome.class().into());
        metadata.insert("target_lift_m".into(), format!("{:.4}", report.target_lift));
    }
    out.metadata("episode", metadata)?;
    out.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::render;
    use crate::scene::{SceneParams, ViewParams, robot_base_pose, sample_camera_pose};
    use tog_core::CameraIntrinsics;
    use tog_core::io::mcap::McapLog;
    use tog_planning::UR5E_READY;

    #[test]
    fn an_episode_without_execution_records_the_observation_and_bad_input_is_refused() {
        let scene = TabletopScene::generate(3, &SceneParams::default()).expect("scene");
        let camera = sample_camera_pose(3, &ViewParams::default()).expect("valid view params");
        let out = render(&scene, &CameraIntrinsics::d435_640x480(), &camera).expect("render");
        let robot = RobotModel::ur5e_2f85();
        let base = robot_base_pose();
        let no_pose = RgbdFrame::new(
            out.frame.rgb().clone(),
            out.frame.depth().clone(),
            *out.frame.intrinsics(),
        )
        .expect("frame");
        let frame = out.frame.with_camera_to_base(base.inverse() * camera);
        let grasps = GraspSet::new();
        let dir = tempfile::tempdir().expect("tempdir");
        let rec = |frame: &'_ RgbdFrame, executed: Option<usize>| {
            record_episode(
                dir.path().join("e.mcap"),
                &EpisodeRecording {
                    scene: &scene,
                    frame,
                    target_mask: None,
                    grasps: &grasps,
                    executed,
                    gripper: GripperModel::robotiq_2f85(),
                    robot: &robot,
                    base,
                    wrist_camera: None,
                    start: &UR5E_READY,
                    report: None,
                    metadata: BTreeMap::new(),
                },
            )
        };
        assert!(matches!(
            rec(&no_pose, None),
            Err(Error::InvalidArgument { .. })
        ));
        assert!(matches!(
            rec(&frame, Some(0)),
            Err(Error::InvalidArgument { .. })
        ));
        let path = rec(&frame, None).expect("records");
        let log = McapLog::read(&path).expect("reads");
        assert_eq!(log.count("/tf"), 1);
        assert_eq!(log.count("/camera/rgb"), 1);
        assert_eq!(log.count("/target/mask"), 0);
        assert_eq!(log.count("/grasps/executed"), 0);
    }
}
