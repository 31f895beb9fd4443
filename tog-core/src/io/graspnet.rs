//! The GraspNet-1Billion on-disk layout, read as graspnetAPI reads it (real scenes or
//! the synthetic ones tog-sim writes), and the pieces a writer needs.
//!
//! ```text
//! ROOT/
//!   scenes/scene_%04d/object_id_list.txt        model ids, one per line (0-based)
//!   scenes/scene_%04d/objects.json              TOG's extension: names, colours, categories
//!   scenes/scene_%04d/<camera>/rgb/%04d.png     8-bit RGB
//!   scenes/scene_%04d/<camera>/depth/%04d.png   uint16 camera z in millimetres
//!   scenes/scene_%04d/<camera>/label/%04d.png   uint8 model id + 1, 0 = table/background
//!   scenes/scene_%04d/<camera>/meta/%04d.mat    poses (3,4,n), intrinsic_matrix, factor_depth, cls_indexes
//!   scenes/scene_%04d/<camera>/annotations/%04d.xml   T_cam←obj per object ("w x y z" quaternions)
//!   scenes/scene_%04d/<camera>/{camK,camera_poses,cam0_wrt_table}.npy
//!   scenes/scene_%04d/<camera>/targets.json     TOG's extension: one evaluation target per view
//!   models/%03d/{nontextured.ply,textured.obj,textured.sdf}
//!   grasp_label/%03d_labels.npz                 points (N,3), offsets (N,300,12,4,3), scores (N,300,12,4)
//!   collision_label/scene_%04d/collision_labels.npz   arr_i: (N,300,12,4) bool per object
//! ```
//!
//! Frames: `camera_poses[i]` is `T_cam0←cam_i`, `cam0_wrt_table` is `T_table←cam0`, poses
//! in the xml and the meta are in the camera of that view. [`GraspNetScene::grasps`]
//! computes exactly what graspnetAPI's `loadGrasp(format='6d')` returns, in its order.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion,
    Vector3,
};
use serde::{Deserialize, Serialize};

use crate::camera::CameraIntrinsics;
use crate::error::{Error, Result};
use crate::frame::RgbdFrame;
use crate::grasp::{Grasp, GraspSet};
use crate::images::{DepthImage, LabelImage, RgbImage};
use crate::io::frame_folder::open_image;
use crate::io::mat::{MatArray, read_mat, write_mat};
use crate::io::npy::{read_npy, write_npy};
use crate::io::npz::{NpyArray, read_npz, write_npz_with_level};

/// Approach views per grasp point (`generate_views(300)`).
pub const NUM_VIEWS: usize = 300;
/// In-plane angles per view, `k·π/12`.
pub const NUM_ANGLES: usize = 12;
/// Depths per angle, `0.01·(d+1)` m.
pub const NUM_DEPTHS: usize = 4;
/// Grasps per label point.
pub const GRASPS_PER_POINT: usize = NUM_VIEWS * NUM_ANGLES * NUM_DEPTHS;
/// Deflate level of the label archives (fast; numpy's default is 6).
const LABEL_DEFLATE_LEVEL: u32 = 1;
/// graspnetAPI's `GRASP_HEIGHT`.
pub const GRASP_HEIGHT: f64 = 0.02;

/// GraspNet-1Billion's scene splits and their scene ids.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneSplit {
    /// Scenes 0–99 (seen objects).
    Train,
    /// Scenes 100–129 (seen objects).
    TestSeen,
    /// Scenes 130–159 (similar objects).
    TestSimilar,
    /// Scenes 160–189 (novel objects).
    TestNovel,
}

impl SceneSplit {
    /// Every split, in scene-id order.
    pub const ALL: [SceneSplit; 4] = [
        SceneSplit::Train,
        SceneSplit::TestSeen,
        SceneSplit::TestSimilar,
        SceneSplit::TestNovel,
    ];

    /// The split's scene ids.
    pub fn scene_ids(self) -> std::ops::Range<u32> {
        match self {
            SceneSplit::Train => 0..100,
            SceneSplit::TestSeen => 100..130,
            SceneSplit::TestSimilar => 130..160,
            SceneSplit::TestNovel => 160..190,
        }
    }

    /// The split a scene id belongs to.
    pub fn of_scene(scene_id: u32) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|s| s.scene_ids().contains(&scene_id))
    }

    /// `"train"`, `"test_seen"`, `"test_similar"`, `"test_novel"`.
    pub fn as_str(self) -> &'static str {
        match self {
            SceneSplit::Train => "train",
            SceneSplit::TestSeen => "test_seen",
            SceneSplit::TestSimilar => "test_similar",
            SceneSplit::TestNovel => "test_novel",
        }
    }
}

impl fmt::Display for SceneSplit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for SceneSplit {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|split| split.as_str() == s)
            .ok_or_else(|| {
                Error::invalid_argument(
                    "split",
                    format!(
                        "unknown split `{s}`; GraspNet's splits are train, test_seen, test_similar, test_novel"
                    ),
                )
            })
    }
}

/// graspnetAPI's `generate_views(n)`: a Fibonacci sphere, computed in float32 with the
/// operation order numpy 1.23 uses, so the directions equal graspnetAPI's bit for bit
/// up to the last ulp of `cos`/`sin`.
pub fn generate_views(n: usize) -> Vec<Vector3<f64>> {
    let phi = ((5f64.sqrt() - 1.0) / 2.0) as f32;
    let pi = std::f64::consts::PI as f32;
    let nf = n as f32;
    (0..n)
        .map(|i| {
            let idx = i as f32;
            let z = (2.0 * idx + 1.0) / nf - 1.0;
            let r = (1.0 - z * z).sqrt();
            let arg = 2.0 * idx * pi * phi;
            Vector3::new(
                f64::from(r * arg.cos()),
                f64::from(r * arg.sin()),
                f64::from(z),
            )
        })
        .collect()
}

/// graspnetAPI's `viewpoint_params_to_matrix(towards, angle)`: columns approach
/// (`towards`, normalised), closing axis and height axis, the last two turned by `angle`
/// about the approach.
pub fn viewpoint_params_to_matrix(towards: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let x = towards.normalize();
    let mut y = Vector3::new(-towards.y, towards.x, 0.0);
    if y.norm() == 0.0 {
        y = Vector3::y();
    }
    let y = y.normalize();
    let z = x.cross(&y);
    let (s, c) = angle.sin_cos();
    Matrix3::from_columns(&[x, c * y + s * z, -s * y + c * z])
}

/// One object's grasp labels (`grasp_label/%03d_labels.npz`), object frame.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspLabels {
    /// Grasp points on the surface, metres.
    pub points: Vec<[f32; 3]>,
    /// `[angle, depth, width]` per grasp, `points.len() · GRASPS_PER_POINT` entries in
    /// `(point, view, angle, depth)` C order.
    pub offsets: Vec<[f32; 3]>,
    /// Smallest friction coefficient of force closure per grasp (same order); `-1` or 0 =
    /// not a grasp.
    pub scores: Vec<f32>,
}

impl GraspLabels {
    /// Checks that the arrays agree.
    pub fn validate(&self) -> Result<()> {
        let n = self.points.len() * GRASPS_PER_POINT;
        if self.offsets.len() != n || self.scores.len() != n {
            return Err(Error::invalid_argument(
                "grasp labels",
                format!(
                    "{} points need {n} offsets and scores, got {} and {}",
                    self.points.len(),
                    self.offsets.len(),
                    self.scores.len()
                ),
            ));
        }
        Ok(())
    }

    /// Flat index of `(point, view, angle, depth)`.
    pub fn index(point: usize, view: usize, angle: usize, depth: usize) -> usize {
        ((point * NUM_VIEWS + view) * NUM_ANGLES + angle) * NUM_DEPTHS + depth
    }

    /// Reads `grasp_label/%03d_labels.npz`.
    pub fn read(path: &Path) -> Result<Self> {
        let arrays = read_npz(path)?;
        let get = |name: &str| {
            arrays
                .get(name)
                .ok_or_else(|| Error::format(path, format!("no `{name}` array")))
        };
        let (points, offsets, scores) = (get("points")?, get("offsets")?, get("scores")?);
        let n = match points.shape.as_slice() {
            [n, 3] => *n,
            other => {
                return Err(Error::format(
                    path,
                    format!("`points` must have shape (N, 3), got {other:?}"),
                ));
            }
        };
        let want_offsets = [n, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS, 3];
        if offsets.shape != want_offsets {
            return Err(Error::format(
                path,
                format!(
                    "`offsets` must have shape {want_offsets:?}, got {:?}",
                    offsets.shape
                ),
            ));
        }
        let want_scores = [n, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS];
        if scores.shape != want_scores {
            return Err(Error::format(
                path,
                format!(
                    "`scores` must have shape {want_scores:?}, got {:?}",
                    scores.shape
                ),
            ));
        }
        let triples = |a: &NpyArray| {
            a.to_f32()
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect::<Vec<_>>()
        };
        Ok(Self {
            points: triples(points),
            offsets: triples(offsets),
            scores: scores.to_f32(),
        })
    }

    /// Writes `grasp_label/%03d_labels.npz` (float32 arrays, deflated).
    pub fn write(&self, path: &Path) -> Result<()> {
        self.validate()?;
        let n = self.points.len();
        let points = NpyArray::f32(vec![n, 3], self.points.iter().flatten().copied().collect())?;
        let offsets = NpyArray::f32(
            vec![n, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS, 3],
            self.offsets.iter().flatten().copied().collect(),
        )?;
        let scores = NpyArray::f32(
            vec![n, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS],
            self.scores.clone(),
        )?;
        write_npz_with_level(
            path,
            &[
                ("points", &points),
                ("offsets", &offsets),
                ("scores", &scores),
            ],
            Some(LABEL_DEFLATE_LEVEL),
        )
    }
}

/// Reads `collision_label/scene_%04d/collision_labels.npz`: `arr_0, arr_1, …` in
/// object-list order, each flattened `(N, 300, 12, 4)`.
pub fn read_collision_labels(path: &Path) -> Result<Vec<Vec<bool>>> {
    let arrays = read_npz(path)?;
    let mut out = Vec::with_capacity(arrays.len());
    for i in 0..arrays.len() {
        let a = arrays.get(&format!("arr_{i}")).ok_or_else(|| {
            Error::format(
                path,
                format!(
                    "expected arrays arr_0..arr_{}, `arr_{i}` is missing",
                    arrays.len() - 1
                ),
            )
        })?;
        match a.shape.as_slice() {
            [_, NUM_VIEWS, NUM_ANGLES, NUM_DEPTHS] => out.push(a.to_bool()),
            other => {
                return Err(Error::format(
                    path,
                    format!("`arr_{i}` must have shape (N, 300, 12, 4), got {other:?}"),
                ));
            }
        }
    }
    Ok(out)
}

/// Writes collision labels (one flattened `(N, 300, 12, 4)` array per object, object-list
/// order), deflated.
pub fn write_collision_labels(path: &Path, labels: &[Vec<bool>]) -> Result<()> {
    let arrays = labels
        .iter()
        .map(|l| {
            if l.len() % GRASPS_PER_POINT != 0 {
                return Err(Error::invalid_argument(
                    "collision labels",
                    format!(
                        "{} entries is not a multiple of {GRASPS_PER_POINT}",
                        l.len()
                    ),
                ));
            }
            NpyArray::bool(
                vec![
                    l.len() / GRASPS_PER_POINT,
                    NUM_VIEWS,
                    NUM_ANGLES,
                    NUM_DEPTHS,
                ],
                l.clone(),
            )
        })
        .collect::<Result<Vec<_>>>()?;
    let names: Vec<String> = (0..arrays.len()).map(|i| format!("arr_{i}")).collect();
    let members: Vec<(&str, &NpyArray)> = names.iter().map(String::as_str).zip(&arrays).collect();
    write_npz_with_level(path, &members, Some(LABEL_DEFLATE_LEVEL))
}

/// One object of an annotation file.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectPose {
    /// Model id (`models/%03d`).
    pub obj_id: u32,
    /// `obj_name`.
    pub name: String,
    /// `obj_path`.
    pub path: String,
    /// `T_cam←obj` in the camera of the view.
    pub pose: Isometry3<f64>,
}

/// Parses `annotations/%04d.xml` the way graspnetAPI's `xmlReader` does: the children of
/// every object are read by position (`obj_id`, `obj_name`, `obj_path`, `pos_in_world`
/// "x y z", `ori_in_world` "w x y z").
pub fn read_annotation(path: &Path) -> Result<Vec<ObjectPose>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let root = xml::parse(&text).map_err(|reason| Error::format(path, reason))?;
    root.children
        .iter()
        .enumerate()
        .map(|(i, obj)| {
            let field = |k: usize, what: &str| {
                obj.children
                    .get(k)
                    .map(|c| c.text.trim())
                    .ok_or_else(|| Error::format(path, format!("object {i} has no `{what}`")))
            };
            let numbers = |k: usize, what: &str, n: usize| -> Result<Vec<f64>> {
                let v: Vec<f64> = field(k, what)?
                    .split_whitespace()
                    .map(str::parse)
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|e| Error::format(path, format!("object {i}: bad `{what}`: {e}")))?;
                if v.len() != n || !v.iter().all(|x| x.is_finite()) {
                    return Err(Error::format(
                        path,
                        format!("object {i}: `{what}` must hold {n} finite numbers"),
                    ));
                }
                Ok(v)
            };
            let obj_id = field(0, "obj_id")?
                .parse()
                .map_err(|e| Error::format(path, format!("object {i}: bad `obj_id`: {e}")))?;
            let t = numbers(3, "pos_in_world", 3)?;
            let q = numbers(4, "ori_in_world", 4)?;
            let q = Quaternion::new(q[0], q[1], q[2], q[3]);
            if q.norm() < 1e-6 {
                return Err(Error::format(
                    path,
                    format!("object {i}: `ori_in_world` is a zero quaternion"),
                ));
            }
            Ok(ObjectPose {
                obj_id,
                name: field(1, "obj_name")?.to_string(),
                path: field(2, "obj_path")?.to_string(),
                pose: Isometry3::from_parts(
                    Translation3::new(t[0], t[1], t[2]),
                    UnitQuaternion::from_quaternion(q),
                ),
            })
        })
        .collect()
}

/// Writes an annotation file in graspnetAPI's `xmlWriter` layout (10 decimals instead of
/// its 4, quaternions "w x y z" with w ≥ 0).
pub fn write_annotation(path: &Path, objects: &[ObjectPose]) -> Result<()> {
    let mut s = String::from("<?xml version=\"1.0\" ?>\n<scene>\n");
    for o in objects {
        let t = o.pose.translation.vector;
        let mut q = *o.pose.rotation.quaternion();
        if q.w < 0.0 {
            q = -q;
        }
        s.push_str(&format!(
            "    <obj>\n        <obj_id>{}</obj_id>\n        <obj_name>{}</obj_name>\n        <obj_path>{}</obj_path>\n        <pos_in_world>{:.10} {:.10} {:.10}</pos_in_world>\n        <ori_in_world>{:.10} {:.10} {:.10} {:.10}</ori_in_world>\n    </obj>\n",
            o.obj_id,
            xml::escape(&o.name),
            xml::escape(&o.path),
            t.x,
            t.y,
            t.z,
            q.w,
            q.i,
            q.j,
            q.k
        ));
    }
    s.push_str("</scene>\n");
    std::fs::write(path, s).map_err(|e| Error::io(path, e))
}

/// Contents of `meta/%04d.mat`.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneMeta {
    /// `T_cam←obj` per object (from `poses`, shape (3, 4, n)).
    pub poses: Vec<Matrix4<f64>>,
    /// `intrinsic_matrix`.
    pub intrinsic_matrix: Matrix3<f64>,
    /// `factor_depth` (depth units per metre, 1000).
    pub factor_depth: f64,
    /// `cls_indexes`: model id + 1 per object.
    pub cls_indexes: Vec<u32>,
}

impl SceneMeta {
    /// Reads a meta file (what `scipy.io.loadmat` returns).
    pub fn read(path: &Path) -> Result<Self> {
        let vars = read_mat(path)?;
        let get = |name: &str| {
            vars.get(name)
                .ok_or_else(|| Error::format(path, format!("no `{name}` variable")))
        };
        let poses = get("poses")?;
        let n = match poses.dims.as_slice() {
            [3, 4, n] => *n,
            [3, 4] => 1,
            other => {
                return Err(Error::format(
                    path,
                    format!("`poses` must be 3x4xN, got {other:?}"),
                ));
            }
        };
        let pose = |k: usize| {
            let mut m = Matrix4::identity();
            for r in 0..3 {
                for c in 0..4 {
                    m[(r, c)] = poses.data[r + 3 * c + 12 * k];
                }
            }
            m
        };
        let k = get("intrinsic_matrix")?;
        if k.dims != [3, 3] {
            return Err(Error::format(
                path,
                format!("`intrinsic_matrix` must be 3x3, got {:?}", k.dims),
            ));
        }
        let factor = get("factor_depth")?;
        let factor_depth = *factor
            .data
            .first()
            .ok_or_else(|| Error::format(path, "`factor_depth` is empty"))?;
        if !(factor_depth.is_finite() && factor_depth > 0.0) {
            return Err(Error::format(
                path,
                format!("`factor_depth` must be > 0, got {factor_depth}"),
            ));
        }
        let cls = get("cls_indexes")?;
        if cls.data.len() != n {
            return Err(Error::format(
                path,
                format!("`cls_indexes` has {} entries for {n} poses", cls.data.len()),
            ));
        }
        Ok(Self {
            poses: (0..n).map(pose).collect(),
            intrinsic_matrix: Matrix3::from_fn(|r, c| k.data[r + 3 * c]),
            factor_depth,
            cls_indexes: cls.data.iter().map(|&x| x as u32).collect(),
        })
    }

    /// Writes a meta file (double matrices, as `scipy.io.savemat` does).
    pub fn write(&self, path: &Path) -> Result<()> {
        let n = self.poses.len();
        let mut poses = vec![0.0; 12 * n];
        for (k, p) in self.poses.iter().enumerate() {
            for r in 0..3 {
                for c in 0..4 {
                    poses[r + 3 * c + 12 * k] = p[(r, c)];
                }
            }
        }
        let k: Vec<f64> = self.intrinsic_matrix.as_slice().to_vec(); // column-major
        write_mat(
            path,
            &[
                MatArray::new("poses", vec![3, 4, n], poses)?,
                MatArray::new("intrinsic_matrix", vec![3, 3], k)?,
                MatArray::new("factor_depth", vec![1, 1], vec![self.factor_depth])?,
                MatArray::new(
                    "cls_indexes",
                    vec![1, n],
                    self.cls_indexes.iter().map(|&c| f64::from(c)).collect(),
                )?,
            ],
        )
    }
}

/// One object of TOG's `objects.json` (not part of GraspNet; optional when reading).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectInfo {
    /// Model id.
    pub obj_id: u32,
    /// Model name.
    pub name: String,
    /// Category noun ("mug").
    pub category: String,
    /// Colour name ("red").
    pub color_name: String,
    /// Albedo.
    pub color: [u8; 3],
    /// Object split ("seen", "similar", "novel").
    pub split: String,
}

/// A dataset root in the GraspNet-1Billion layout.
#[derive(Clone, Debug)]
pub struct GraspNetDataset {
    root: PathBuf,
}

impl GraspNetDataset {
    /// Opens `root` (it must hold `scenes/`).
    pub fn open(root: impl AsRef<Path>) -> Result<Self> {
        let root = root.as_ref().to_path_buf();
        let scenes = root.join("scenes");
        if !scenes.is_dir() {
            return Err(Error::format(
                &root,
                "not a GraspNet-1Billion root: it has no `scenes/` folder",
            ));
        }
        Ok(Self { root })
    }

    /// The root folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The scene ids present (folders `scenes/scene_%04d` with an `object_id_list.txt`
    /// that names at least one object), sorted.
    pub fn scene_ids(&self) -> Result<Vec<u32>> {
        let dir = self.root.join("scenes");
        let mut ids = Vec::new();
        for entry in std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))? {
            let entry = entry.map_err(|e| Error::io(&dir, e))?;
            let name = entry.file_name();
            let Some(id) = name
                .to_str()
                .and_then(|n| n.strip_prefix("scene_"))
                .and_then(|n| n.parse::<u32>().ok())
            else {
                continue;
            };
            let list = entry.path().join("object_id_list.txt");
            if std::fs::read_to_string(&list).is_ok_and(|t| !t.trim().is_empty()) {
                ids.push(id);
            }
        }
        ids.sort_unstable();
        Ok(ids)
    }

    /// `scenes/scene_%04d`.
    pub fn scene_dir(&self, scene_id: u32) -> PathBuf {
        self.root
            .join("scenes")
            .join(format!("scene_{scene_id:04}"))
    }

    /// Opens one scene as seen by `camera` (`"realsense"` or `"kinect"`).
    pub fn scene(&self, scene_id: u32, camera: &str) -> Result<GraspNetScene> {
        let dir = self.scene_dir(scene_id);
        let list_path = dir.join("object_id_list.txt");
        let text = std::fs::read_to_string(&list_path).map_err(|e| Error::io(&list_path, e))?;
        let object_ids = text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                l.trim().parse::<u32>().map_err(|e| {
                    Error::format(&list_path, format!("bad object id `{}`: {e}", l.trim()))
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let cam_dir = dir.join(camera);
        let k = read_matrix(&cam_dir.join("camK.npy"), 3)?;
        let camera_poses = read_matrices(&cam_dir.join("camera_poses.npy"))?;
        let t = read_matrix(&cam_dir.join("cam0_wrt_table.npy"), 4)?;
        let cam0_wrt_table = Matrix4::from_fn(|r, c| t[(r, c)]);
        Ok(GraspNetScene {
            root: self.root.clone(),
            scene_id,
            dir: cam_dir,
            object_ids,
            camera_k: Matrix3::from_fn(|r, c| k[(r, c)]),
            camera_poses,
            cam0_wrt_table,
        })
    }

    /// `grasp_label/%03d_labels.npz` of a model.
    pub fn grasp_labels(&self, obj_id: u32) -> Result<GraspLabels> {
        GraspLabels::read(
            &self
                .root
                .join("grasp_label")
                .join(format!("{obj_id:03}_labels.npz")),
        )
    }

    /// `collision_label/scene_%04d/collision_labels.npz`.
    pub fn collision_labels(&self, scene_id: u32) -> Result<Vec<Vec<bool>>> {
        read_collision_labels(
            &self
                .root
                .join("collision_label")
                .join(format!("scene_{scene_id:04}"))
                .join("collision_labels.npz"),
        )
    }
}

/// One scene of a [`GraspNetDataset`] for one camera.
#[derive(Clone, Debug)]
pub struct GraspNetScene {
    root: PathBuf,
    scene_id: u32,
    dir: PathBuf,
    /// Model ids of `object_id_list.txt`.
    pub object_ids: Vec<u32>,
    /// `camK.npy`.
    pub camera_k: Matrix3<f64>,
    /// `camera_poses.npy`: `T_cam0←cam_i`.
    pub camera_poses: Vec<Matrix4<f64>>,
    /// `cam0_wrt_table.npy`: `T_table←cam0`.
    pub cam0_wrt_table: Matrix4<f64>,
}

impl GraspNetScene {
    /// Scene id.
    pub fn scene_id(&self) -> u32 {
        self.scene_id
    }

    /// Number of views (`camera_poses.npy`'s length).
    pub fn num_views(&self) -> usize {
        self.camera_poses.len()
    }

    fn file(&self, kind: &str, ann: usize, ext: &str) -> Result<PathBuf> {
        if ann >= self.num_views() {
            return Err(Error::invalid_argument(
                "ann_id",
                format!(
                    "scene {} has {} views (camera_poses.npy), not view {ann}",
                    self.scene_id,
                    self.num_views()
                ),
            ));
        }
        Ok(self.dir.join(kind).join(format!("{ann:04}.{ext}")))
    }

    /// `T_table←cam_ann` (`cam0_wrt_table · camera_poses[ann]`).
    pub fn camera_to_table(&self, ann: usize) -> Result<Matrix4<f64>> {
        self.file("rgb", ann, "png")?;
        Ok(self.cam0_wrt_table * self.camera_poses[ann])
    }

    /// `rgb/%04d.png`.
    pub fn rgb(&self, ann: usize) -> Result<RgbImage> {
        let path = self.file("rgb", ann, "png")?;
        let img = open_image(&path)?.to_rgb8();
        RgbImage::new(img.width(), img.height(), img.into_raw())
    }

    /// `depth/%04d.png` in metres (`factor_depth` 1000, as graspnetAPI assumes).
    pub fn depth(&self, ann: usize) -> Result<DepthImage> {
        let path = self.file("depth", ann, "png")?;
        match open_image(&path)? {
            image::DynamicImage::ImageLuma16(d) => {
                DepthImage::from_units(d.width(), d.height(), d.as_raw(), 0.001)
            }
            other => Err(Error::format(
                &path,
                format!(
                    "depth images are 16-bit greyscale millimetres, got {:?}",
                    other.color()
                ),
            )),
        }
    }

    /// `label/%04d.png`: model id + 1 per pixel, 0 = table and background.
    pub fn label(&self, ann: usize) -> Result<LabelImage> {
        let path = self.file("label", ann, "png")?;
        let img = open_image(&path)?;
        let (w, h) = (img.width(), img.height());
        let data: Vec<u16> = match img {
            image::DynamicImage::ImageLuma8(l) => l.into_raw().into_iter().map(u16::from).collect(),
            image::DynamicImage::ImageLuma16(l) => l.into_raw(),
            other => {
                return Err(Error::format(
                    &path,
                    format!("label images are 8-bit greyscale, got {:?}", other.color()),
                ));
            }
        };
        LabelImage::new(w, h, data)
    }

    /// The RGB-D frame of a view, with `camera_to_base = T_table←camera` and the
    /// intrinsics of `camK.npy`.
    pub fn frame(&self, ann: usize) -> Result<RgbdFrame> {
        let rgb = self.rgb(ann)?;
        let depth = self.depth(ann)?;
        let k = &self.camera_k;
        let intrinsics = CameraIntrinsics::new(
            k[(0, 0)],
            k[(1, 1)],
            k[(0, 2)],
            k[(1, 2)],
            rgb.width(),
            rgb.height(),
        )?;
        let t = self.camera_to_table(ann)?;
        Ok(RgbdFrame::new(rgb, depth, intrinsics)?.with_camera_to_base(isometry_of(&t)))
    }

    /// `annotations/%04d.xml`.
    pub fn annotation(&self, ann: usize) -> Result<Vec<ObjectPose>> {
        let path = self.file("annotations", ann, "xml")?;
        let objects = read_annotation(&path)?;
        let ids: Vec<u32> = objects.iter().map(|o| o.obj_id).collect();
        if ids != self.object_ids {
            return Err(Error::format(
                &path,
                format!(
                    "objects {ids:?} differ from object_id_list.txt {:?}; graspnetAPI pairs them by position",
                    self.object_ids
                ),
            ));
        }
        Ok(objects)
    }

    /// `meta/%04d.mat`.
    pub fn meta(&self, ann: usize) -> Result<SceneMeta> {
        SceneMeta::read(&self.file("meta", ann, "mat")?)
    }

    /// `<camera>/targets.json`: the evaluation target of each view (see
    /// [`choose_targets`]), `None` when the scene has none (real GraspNet scenes: choose
    /// them with [`choose_targets`]).
    pub fn targets(&self) -> Result<Option<Vec<EvalTarget>>> {
        let path = self.dir.join("targets.json");
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let targets: Vec<EvalTarget> = serde_json::from_str(&text)
            .map_err(|e| Error::format(&path, format!("invalid targets.json: {e}")))?;
        for t in &targets {
            if t.ann >= self.num_views() || !self.object_ids.contains(&t.obj_id) {
                return Err(Error::format(
                    &path,
                    format!("target {t:?} names a view or object the scene does not have"),
                ));
            }
        }
        Ok(Some(targets))
    }

    /// Writes `<camera>/targets.json`.
    pub fn write_targets(&self, targets: &[EvalTarget]) -> Result<()> {
        let path = self.dir.join("targets.json");
        let text = serde_json::to_string_pretty(targets)
            .map_err(|e| Error::invalid_argument("targets", e.to_string()))?;
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))
    }

    /// TOG's `objects.json`, `None` for scenes without one (real GraspNet scenes).
    pub fn objects_info(&self) -> Result<Option<Vec<ObjectInfo>>> {
        let path = self
            .root
            .join("scenes")
            .join(format!("scene_{:04}", self.scene_id))
            .join("objects.json");
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| Error::format(&path, format!("invalid objects.json: {e}")))
    }

    /// The grasps of a view in its camera frame, exactly as graspnetAPI's
    /// `loadGrasp(sceneId, annId, format='6d', fric_coef_thresh)` computes them: for each
    /// object (annotation order) every label with `0 < μ ≤ fric_coef_thresh` (compared in
    /// float32, like numpy) and no collision, in `(point, view, angle, depth)` order;
    /// score `1.1 − μ` (float32), height 0.02, rotation `R_cam←obj · viewpoint_params_to_matrix(−view,
    /// angle)`, translation `T_cam←obj · point`, `object_id` = model id.
    ///
    /// `labels` must hold every object of the scene (see [`GraspNetDataset::grasp_labels`]),
    /// `collisions` the scene's collision labels ([`GraspNetDataset::collision_labels`]).
    pub fn grasps(
        &self,
        ann: usize,
        labels: &BTreeMap<u32, GraspLabels>,
        collisions: &[Vec<bool>],
        fric_coef_thresh: f64,
    ) -> Result<GraspSet> {
        let objects = self.annotation(ann)?;
        if collisions.len() != objects.len() {
            return Err(Error::invalid_argument(
                "collisions",
                format!(
                    "scene {} has {} objects but {} collision arrays",
                    self.scene_id,
                    objects.len(),
                    collisions.len()
                ),
            ));
        }
        let views = generate_views(NUM_VIEWS);
        let thresh = fric_coef_thresh as f32;
        let mut out = GraspSet::new();
        for (object, collision) in objects.iter().zip(collisions) {
            let l = labels.get(&object.obj_id).ok_or_else(|| {
                Error::invalid_argument(
                    "labels",
                    format!("no grasp labels for model {}", object.obj_id),
                )
            })?;
            l.validate()?;
            if collision.len() != l.scores.len() {
                return Err(Error::invalid_argument(
                    "collisions",
                    format!(
                        "model {}: {} collision labels for {} grasps",
                        object.obj_id,
                        collision.len(),
                        l.scores.len()
                    ),
                ));
            }
            let rot = object.pose.rotation.to_rotation_matrix().into_inner();
            for (idx, (&fric, &hit)) in l.scores.iter().zip(collision).enumerate() {
                if !(fric <= thresh && fric > 0.0) || hit {
                    continue;
                }
                let point = idx / GRASPS_PER_POINT;
                let view = (idx / (NUM_ANGLES * NUM_DEPTHS)) % NUM_VIEWS;
                let [angle, depth, width] = l.offsets[idx];
                let p = l.points[point];
                let r = viewpoint_params_to_matrix(&-views[view], f64::from(angle));
                let t =
                    object.pose * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                out.push(Grasp {
                    score: f64::from(1.1f32 - fric),
                    width: f64::from(width),
                    height: GRASP_HEIGHT,
                    depth: f64::from(depth),
                    rotation: rot * r,
                    translation: t.coords,
                    object_id: object.obj_id as i32,
                });
            }
        }
        Ok(out)
    }
}

/// The object a detector is asked to grasp in one view (the paper's protocol: one target
/// per image, its ground-truth mask as the guidance).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EvalTarget {
    /// View (annotation id).
    pub ann: usize,
    /// Model id of the target.
    pub obj_id: u32,
    /// Pixels of the target in the view's label image.
    pub visible_px: usize,
}

/// Objects with fewer visible pixels than this share of the image are too occluded to be
/// targets (0.1 %: 922 px at 1280×720).
pub const MIN_VISIBLE_FRACTION: f64 = 0.001;

/// One target per view of `scene`, drawn with `seed` among the objects whose label-image
/// area is at least [`MIN_VISIBLE_FRACTION`] of the image; views where no object is
/// visible enough get none. The same seed, scene and labels give the same targets on
/// every machine.
pub fn choose_targets(scene: &GraspNetScene, seed: u64) -> Result<Vec<EvalTarget>> {
    use rand::{Rng, SeedableRng};
    let mut out = Vec::with_capacity(scene.num_views());
    for ann in 0..scene.num_views() {
        let label = scene.label(ann)?;
        let min_px = (MIN_VISIBLE_FRACTION * label.as_slice().len() as f64).ceil() as usize;
        let candidates: Vec<(u32, usize)> = scene
            .object_ids
            .iter()
            .filter_map(|&id| {
                let px = u16::try_from(id).map_or(0, |id| label.count_of(id));
                (px >= min_px.max(1)).then_some((id, px))
            })
            .collect();
        if candidates.is_empty() {
            continue;
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
            seed ^ u64::from(scene.scene_id).wrapping_mul(0x9e37_79b9_7f4a_7c15)
                ^ (ann as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f),
        );
        let (obj_id, visible_px) = candidates[rng.random_range(0..candidates.len())];
        out.push(EvalTarget {
            ann,
            obj_id,
            visible_px,
        });
    }
    Ok(out)
}

/// A rigid transform from a 4×4 matrix (rotation re-orthonormalised).
pub fn isometry_of(m: &Matrix4<f64>) -> Isometry3<f64> {
    let rot = m.fixed_view::<3, 3>(0, 0).into_owned();
    Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rot)),
    )
}

/// Shape and values (C order, widened to f64) of a numeric `.npy` array.
fn read_npy_f64(path: &Path) -> Result<(Vec<usize>, Vec<f64>)> {
    let array = read_npy(path)?;
    let values = array.to_f64();
    Ok((array.shape, values))
}

fn read_matrix(path: &Path, n: usize) -> Result<nalgebra::DMatrix<f64>> {
    let (shape, v) = read_npy_f64(path)?;
    if shape != [n, n] {
        return Err(Error::format(
            path,
            format!("expected a {n}x{n} matrix, got shape {shape:?}"),
        ));
    }
    Ok(nalgebra::DMatrix::from_row_slice(n, n, &v))
}

fn read_matrices(path: &Path) -> Result<Vec<Matrix4<f64>>> {
    let (shape, v) = read_npy_f64(path)?;
    match shape.as_slice() {
        [_, 4, 4] => Ok(v.chunks_exact(16).map(Matrix4::from_row_slice).collect()),
        other => Err(Error::format(
            path,
            format!("expected (n_views, 4, 4) camera poses, got shape {other:?}"),
        )),
    }
}

/// Writes a row-major `.npy` float64 array (camK, camera poses).
pub fn write_npy_f64(path: &Path, shape: &[usize], c_order: &[f64]) -> Result<()> {
    write_npy(path, &NpyArray::f64(shape.to_vec(), c_order.to_vec())?)
}

/// The smallest XML subset GraspNet's annotation files need: elements, text, the
/// declaration, comments; attributes are skipped.
mod xml {
    #[derive(Debug, Default)]
    pub struct Element {
        pub children: Vec<Element>,
        pub text: String,
    }

    pub fn escape(s: &str) -> String {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
    }

    fn unescape(s: &str) -> String {
        s.replace("&lt;", "<")
            .replace("&gt;", ">")
            .replace("&quot;", "\"")
            .replace("&apos;", "'")
            .replace("&amp;", "&")
    }

    /// Parses a document and returns its root element.
    pub fn parse(text: &str) -> Result<Element, String> {
        let mut stack: Vec<(String, Element)> = Vec::new();
        let mut root = None;
        let mut rest = text;
        while let Some(lt) = rest.find('<') {
            let (before, after) = rest.split_at(lt);
            if let Some((_, e)) = stack.last_mut() {
                e.text.push_str(&unescape(before));
            } else if !before.trim().is_empty() {
                return Err("text outside the root element".into());
            }
            let skip = |end: &str| {
                after.find(end).map(|i| i + end.len()).ok_or_else(|| {
                    format!(
                        "unterminated `{}`",
                        after.chars().take(12).collect::<String>()
                    )
                })
            };
            if after.starts_with("<?") {
                rest = &after[skip("?>")?..];
                continue;
            }
            if after.starts_with("<!--") {
                rest = &after[skip("-->")?..];
                continue;
            }
            if after.starts_with("<!") {
                rest = &after[skip(">")?..];
                continue;
            }
            let gt = skip(">")?;
            let tag = &after[1..gt - 1];
            rest = &after[gt..];
            if let Some(name) = tag.strip_prefix('/') {
                let (open, element) = stack.pop().ok_or("closing tag without an opening one")?;
                if open != name.trim() {
                    return Err(format!("`<{open}>` closed by `</{}>`", name.trim()));
                }
                match stack.last_mut() {
                    Some((_, parent)) => parent.children.push(element),
                    None if root.is_none() => root = Some(element),
                    None => return Err("more than one root element".into()),
                }
            } else {
                let self_closing = tag.ends_with('/');
                let name = tag
                    .trim_end_matches('/')
                    .split_whitespace()
                    .next()
                    .ok_or("empty tag")?
                    .to_string();
                if self_closing {
                    match stack.last_mut() {
                        Some((_, parent)) => parent.children.push(Element::default()),
                        None if root.is_none() => root = Some(Element::default()),
                        None => return Err("more than one root element".into()),
                    }
                } else {
                    stack.push((name, Element::default()));
                }
            }
        }
        if let Some((open, _)) = stack.last() {
            return Err(format!("`<{open}>` is never closed (truncated file?)"));
        }
        root.ok_or_else(|| "no root element".to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_are_unit_and_match_graspnetapi_samples() {
        let v = generate_views(300);
        assert_eq!(v.len(), 300);
        for d in &v {
            assert!((d.norm() - 1.0).abs() < 1e-6);
        }
        // graspnetAPI (numpy 1.23.5): generate_views(300)[0] and [299]
        assert!((v[0].z - (1.0 / 300.0 - 1.0)).abs() < 1e-7);
        assert!((v[299].z - (599.0 / 300.0 - 1.0)).abs() < 1e-6);
    }

    #[test]
    fn viewpoint_matrix_is_a_rotation_with_the_approach_first() {
        for (t, a) in [
            (Vector3::new(0.3, -0.2, 0.9), 0.7),
            (Vector3::new(0.0, 0.0, -1.0), 2.0),
        ] {
            let r = viewpoint_params_to_matrix(&t, a);
            assert!((r.transpose() * r - Matrix3::identity()).amax() < 1e-12);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
            assert!((r.column(0) - t.normalize()).amax() < 1e-12);
        }
    }

    #[test]
    fn splits_parse_and_cover_graspnet_ids() {
        assert_eq!(
            "test_novel".parse::<SceneSplit>().ok(),
            Some(SceneSplit::TestNovel)
        );
        let err = "val".parse::<SceneSplit>().expect_err("unknown");
        assert!(err.to_string().contains("test_seen"), "{err}");
        assert_eq!(SceneSplit::of_scene(129), Some(SceneSplit::TestSeen));
        assert_eq!(SceneSplit::of_scene(130), Some(SceneSplit::TestSimilar));
        assert_eq!(SceneSplit::of_scene(190), None);
    }

    #[test]
    fn annotation_round_trip_and_bad_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("0000.xml");
        let objects = vec![
            ObjectPose {
                obj_id: 3,
                name: "003.ply".into(),
                path: "models/003/nontextured.ply".into(),
                pose: Isometry3::new(Vector3::new(0.1, -0.2, 0.6), Vector3::new(0.3, 0.2, -1.0)),
            },
            ObjectPose {
                obj_id: 12,
                name: "012.ply".into(),
                path: "models/012/nontextured.ply".into(),
                pose: Isometry3::translation(0.0, 0.0, 0.5),
            },
        ];
        write_annotation(&path, &objects).expect("write");
        let back = read_annotation(&path).expect("read");
        assert_eq!(back.len(), 2);
        for (a, b) in objects.iter().zip(&back) {
            assert_eq!(a.obj_id, b.obj_id);
            assert!((a.pose.to_matrix() - b.pose.to_matrix()).amax() < 1e-9);
        }
        let text = std::fs::read_to_string(&path).expect("read");
        let cut = dir.path().join("cut.xml");
        std::fs::write(&cut, &text[..text.len() / 2]).expect("write");
        let err = read_annotation(&cut).expect_err("truncated");
        assert!(err.to_string().contains("cut.xml"), "{err}");
        let bad = dir.path().join("bad.xml");
        std::fs::write(
            &bad,
            "<scene><obj><obj_id>1</obj_id><obj_name>a</obj_name><obj_path>b</obj_path><pos_in_world>1 2</pos_in_world><ori_in_world>1 0 0 0</ori_in_world></obj></scene>",
        )
        .expect("write");
        let err = read_annotation(&bad).expect_err("2 numbers");
        assert!(err.to_string().contains("pos_in_world"), "{err}");
    }

    #[test]
    fn meta_round_trip() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("0000.mat");
        let meta = SceneMeta {
            poses: vec![
                Isometry3::new(Vector3::new(0.1, 0.2, 0.7), Vector3::new(0.1, 0.5, 0.2))
                    .to_matrix(),
                Isometry3::translation(0.0, 0.1, 0.5).to_matrix(),
            ],
            intrinsic_matrix: Matrix3::new(631.5, 0.0, 638.4, 0.0, 631.2, 366.5, 0.0, 0.0, 1.0),
            factor_depth: 1000.0,
            cls_indexes: vec![4, 13],
        };
        meta.write(&path).expect("write");
        assert_eq!(SceneMeta::read(&path).expect("read"), meta);
    }

    #[test]
    fn labels_round_trip_and_shape_errors() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("000_labels.npz");
        let n = 2;
        let labels = GraspLabels {
            points: vec![[0.01, 0.02, 0.03], [-0.01, 0.0, 0.05]],
            offsets: (0..n * GRASPS_PER_POINT)
                .map(|i| [(i % 12) as f32, 0.01, (i % 7) as f32 * 0.01])
                .collect(),
            scores: (0..n * GRASPS_PER_POINT)
                .map(|i| {
                    if i % 3 == 0 {
                        -1.0
                    } else {
                        0.1 * (i % 12) as f32
                    }
                })
                .collect(),
        };
        labels.write(&path).expect("write");
        assert_eq!(GraspLabels::read(&path).expect("read"), labels);
        let wrong = dir.path().join("wrong.npz");
        let p = NpyArray::f32(vec![1, 3], vec![0.0; 3]).expect("valid");
        let o = NpyArray::f32(vec![1, 3], vec![0.0; 3]).expect("valid");
        crate::io::npz::write_npz(
            &wrong,
            &[("points", &p), ("offsets", &o), ("scores", &o)],
            false,
        )
        .expect("write");
        let err = GraspLabels::read(&wrong).expect_err("shape");
        assert!(err.to_string().contains("offsets") && err.to_string().contains("wrong.npz"));
    }
}
