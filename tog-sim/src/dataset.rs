//! Synthetic scenes written in the GraspNet-1Billion layout (see
//! [`tog_core::io::graspnet`] for the layout and the reader).
//!
//! A scene id decides its split as in GraspNet (train 0–99 and test_seen 100–129 drop
//! *seen* models, test_similar 130–159 *similar* ones, test_novel 160–189 *novel* ones)
//! and, with the dataset seed, everything else: the clutter dropped and settled in DART,
//! the camera views on a cap above the table, the sensor noise. Object models are written
//! once per [`DatasetWriter`] (mesh, point cloud, SDF and grasp labels). The bytes written
//! depend only on the seed, the scene id and the parameters, so shards (`--shard i/n` in
//! the `make_dataset` example) can write into one root and any scene can be regenerated.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use nalgebra::Matrix4;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use tog_core::io::graspnet::{
    GraspLabels, GraspNetDataset, ObjectInfo, ObjectPose, SceneMeta, SceneSplit, choose_targets,
    write_annotation, write_collision_labels, write_npy_f64,
};
use tog_core::{CameraIntrinsics, Error, Result};

use crate::annotate::{AnnotationParams, annotate_model};
use crate::clutter::{ClutterParams, generate_settled};
use crate::collision_labels::{EvalGripper, collision_labels};
use crate::model_files::write_model_files;
use crate::objects::{Split, model};
use crate::render::render;
use crate::sensor::{CapParams, SensorModel, cap_views};

/// Everything that shapes a dataset besides the seed and the scene ids.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetParams {
    /// Views per scene (GraspNet has 256).
    pub views: usize,
    /// Camera folder name.
    pub camera: String,
    /// Intrinsics (GraspNet's RealSense at 1280×720 by default; `.scaled(640, 360)` for
    /// the small mode).
    pub intrinsics: CameraIntrinsics,
    /// Where the views are.
    pub cap: CapParams,
    /// Depth and colour noise.
    pub sensor: SensorModel,
    /// Clutter and physics (its split is set per scene).
    pub clutter: ClutterParams,
    /// Grasp labels.
    pub annotation: AnnotationParams,
    /// Collision labels.
    pub gripper: EvalGripper,
}

impl Default for DatasetParams {
    fn default() -> Self {
        Self {
            views: 16,
            camera: "realsense".into(),
            intrinsics: CameraIntrinsics::graspnet_realsense(),
            cap: CapParams::default(),
            sensor: SensorModel::default(),
            clutter: ClutterParams::default(),
            annotation: AnnotationParams::default(),
            gripper: EvalGripper::default(),
        }
    }
}

/// The object split whose models a scene split drops.
pub fn object_split(split: SceneSplit) -> Split {
    match split {
        SceneSplit::Train | SceneSplit::TestSeen => Split::Seen,
        SceneSplit::TestSimilar => Split::Similar,
        SceneSplit::TestNovel => Split::Novel,
    }
}

/// The seed of one scene of a dataset (splitmix64 of both).
pub fn scene_seed(seed: u64, scene_id: u32) -> u64 {
    let mut z = seed ^ (u64::from(scene_id).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Where the time of one scene went, and what it produced.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SceneReport {
    /// Scene id.
    pub scene_id: u32,
    /// Objects on the table after settling.
    pub objects: usize,
    /// Views rendered.
    pub views: usize,
    /// Models annotated for this scene (first use in this writer).
    pub models_annotated: usize,
    /// Seconds settling in DART.
    pub settle_s: f64,
    /// Seconds annotating models (labels, mesh, point cloud, SDF) and writing them.
    pub annotate_s: f64,
    /// Seconds computing and writing collision labels.
    pub collision_s: f64,
    /// Seconds rendering and applying the sensor model.
    pub render_s: f64,
    /// Seconds writing images, meta and annotations.
    pub write_s: f64,
    /// Bytes written under `scenes/` and `collision_label/` for this scene.
    pub scene_bytes: u64,
}

/// Writes scenes into one dataset root.
pub struct DatasetWriter {
    root: PathBuf,
    seed: u64,
    params: DatasetParams,
    written_models: Mutex<HashSet<u16>>,
    reuse_labels: bool,
}

impl DatasetWriter {
    /// A writer into `root` (created if missing); `Err` for bad parameters (views, camera
    /// name, intrinsics, [`ClutterParams::validate`], [`EvalGripper::validate`]) before
    /// anything is created.
    pub fn new(root: impl AsRef<Path>, seed: u64, params: DatasetParams) -> Result<Self> {
        if params.views == 0 || params.views > 256 {
            return Err(Error::invalid_argument(
                "views",
                format!("need 1..=256 views per scene, got {}", params.views),
            ));
        }
        if params.camera.is_empty() || params.camera.contains(['/', '\\']) {
            return Err(Error::invalid_argument(
                "camera",
                "the camera name is a folder name such as `realsense`",
            ));
        }
        params.intrinsics.validate()?;
        params.clutter.validate()?;
        params.gripper.validate()?;
        let root = root.as_ref().to_path_buf();
        std::fs::create_dir_all(root.join("scenes")).map_err(|e| Error::io(&root, e))?;
        Ok(Self {
            root,
            seed,
            params,
            written_models: Mutex::new(HashSet::new()),
            reuse_labels: false,
        })
    }

    /// With `true`, a model whose labels (`grasp_label/%03d_labels.npz`) and model files
    /// are already under the root is read back instead of annotated again, e.g. when a
    /// later run adds scenes to a root, or shards started one after the other share
    /// one. The files are not checked against this writer's annotation parameters: use
    /// it only on a root written with the same ones (the same `--point-spacing`).
    pub fn reuse_existing_labels(mut self, reuse: bool) -> Self {
        self.reuse_labels = reuse;
        self
    }

    /// The dataset root.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Writes an empty `object_id_list.txt` for every scene of `split` that has none, so
    /// graspnetAPI's `GraspNet(root, split=...)` (which opens all of them) loads a
    /// dataset with fewer scenes.
    pub fn write_split_stubs(&self, split: SceneSplit) -> Result<()> {
        for id in split.scene_ids() {
            let dir = self.scene_dir(id);
            let list = dir.join("object_id_list.txt");
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            // create_new: never clobbers a list another shard has written meanwhile
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&list)
            {
                Ok(_) => {}
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(Error::io(&list, e)),
            }
        }
        Ok(())
    }

    fn scene_dir(&self, scene_id: u32) -> PathBuf {
        self.root
            .join("scenes")
            .join(format!("scene_{scene_id:04}"))
    }

    /// The labels of a model: annotated (and its files written) on first use, read back
    /// from `grasp_label/` afterwards. Returns whether it was annotated now.
    pub fn model_labels(&self, model_id: u16) -> Result<(GraspLabels, bool)> {
        let path = self
            .root
            .join("grasp_label")
            .join(format!("{model_id:03}_labels.npz"));
        let done = self
            .written_models
            .lock()
            .map_err(|_| Error::invalid_argument("writer", "a writer thread panicked"))?
            .contains(&model_id);
        if done {
            return Ok((GraspLabels::read(&path)?, false));
        }
        let model_dir = self.root.join("models").join(format!("{model_id:03}"));
        if self.reuse_labels && path.is_file() && model_dir.is_dir() {
            let labels = GraspLabels::read(&path)?;
            if let Ok(mut set) = self.written_models.lock() {
                set.insert(model_id);
            }
            return Ok((labels, false));
        }
        let m = model(model_id)?;
        let labels = annotate_model(m, &self.params.annotation)?;
        let dir = self.root.join("grasp_label");
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        // written beside and renamed: shards writing the same model never expose half a file
        let tmp = dir.join(format!(".{model_id:03}_labels.npz.{}", std::process::id()));
        labels.write(&tmp)?;
        std::fs::rename(&tmp, &path).map_err(|e| Error::io(&path, e))?;
        write_model_files(&model_dir, &m.shape, u64::from(model_id))?;
        if let Ok(mut set) = self.written_models.lock() {
            set.insert(model_id);
        }
        Ok((labels, true))
    }

    /// Generates and writes one scene; `stage` is told what is being done.
    #[tracing::instrument(name = "scene", skip(self, stage))]
    pub fn write_scene(&self, scene_id: u32, stage: &mut dyn FnMut(&str)) -> Result<SceneReport> {
        let split = SceneSplit::of_scene(scene_id).ok_or_else(|| {
            Error::invalid_argument(
                "scene_id",
                format!("GraspNet scene ids run from 0 to 189, got {scene_id}"),
            )
        })?;
        let p = &self.params;
        let mut report = SceneReport {
            scene_id,
            views: p.views,
            ..SceneReport::default()
        };
        let seed = scene_seed(self.seed, scene_id);

        stage("settling");
        let t = Instant::now();
        let clutter = ClutterParams {
            split: object_split(split),
            ..p.clutter
        };
        let (scene, _) = generate_settled(seed, &clutter)?;
        report.settle_s = t.elapsed().as_secs_f64();
        report.objects = scene.objects.len();
        let model_ids: Vec<u16> = scene
            .objects
            .iter()
            .map(|o| {
                o.model.ok_or_else(|| {
                    Error::invalid_argument("scene", "every object must be a library model")
                })
            })
            .collect::<Result<_>>()?;

        let dir = self.scene_dir(scene_id);
        let cam_dir = dir.join(&p.camera);
        for sub in ["rgb", "depth", "label", "meta", "annotations"] {
            let d = cam_dir.join(sub);
            std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
        }
        let list: String = model_ids.iter().map(|id| format!("{id}\n")).collect();
        write_file(&dir.join("object_id_list.txt"), list.as_bytes())?;
        let info: Vec<ObjectInfo> = model_ids
            .iter()
            .map(|&id| {
                let m = model(id)?;
                Ok(ObjectInfo {
                    obj_id: u32::from(id),
                    name: m.name.clone(),
                    category: m.category.clone(),
                    color_name: m.color_name.clone(),
                    color: m.color,
                    split: m.split.as_str().to_string(),
                })
            })
            .collect::<Result<_>>()?;
        let json = serde_json::to_string_pretty(&info)
            .map_err(|e| Error::invalid_argument("objects", e.to_string()))?;
        write_file(&dir.join("objects.json"), json.as_bytes())?;

        stage("annotating models");
        let t = Instant::now();
        // models in parallel: their serial parts (sampling, compression) overlap
        let results: Vec<(GraspLabels, bool)> = model_ids
            .par_iter()
            .map(|&id| self.model_labels(id))
            .collect::<Result<_>>()?;
        let mut labels = Vec::with_capacity(results.len());
        for (l, fresh) in results {
            report.models_annotated += usize::from(fresh);
            labels.push(l);
        }
        report.annotate_s = t.elapsed().as_secs_f64();

        stage("collision labels");
        let t = Instant::now();
        let refs: Vec<&GraspLabels> = labels.iter().collect();
        let collisions = collision_labels(&scene, &refs, &p.gripper)?;
        drop(labels);
        let coll_dir = self
            .root
            .join("collision_label")
            .join(format!("scene_{scene_id:04}"));
        std::fs::create_dir_all(&coll_dir).map_err(|e| Error::io(&coll_dir, e))?;
        write_collision_labels(&coll_dir.join("collision_labels.npz"), &collisions)?;
        drop(collisions);
        report.collision_s = t.elapsed().as_secs_f64();

        // cameras: T_table←cam_i, written as cam0_wrt_table and T_cam0←cam_i
        let poses = cap_views(p.views, &p.cap);
        let cam0 = poses[0].to_homogeneous();
        let cam0_inv = poses[0].inverse().to_homogeneous();
        let k = &p.intrinsics;
        let k_rows = [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0];
        write_npy_f64(&cam_dir.join("camK.npy"), &[3, 3], &k_rows)?;
        let mut cam_rows = Vec::with_capacity(16 * p.views);
        for pose in &poses {
            let m: Matrix4<f64> = cam0_inv * pose.to_homogeneous();
            cam_rows.extend(m.transpose().iter().copied());
        }
        write_npy_f64(
            &cam_dir.join("camera_poses.npy"),
            &[p.views, 4, 4],
            &cam_rows,
        )?;
        write_npy_f64(
            &cam_dir.join("cam0_wrt_table.npy"),
            &[4, 4],
            cam0.transpose().as_slice(),
        )?;

        for (ann, pose) in poses.iter().enumerate() {
            stage(&format!("view {}/{}", ann + 1, p.views));
            let t = Instant::now();
            let out = render(&scene, k, pose)?;
            let frame = p.sensor.apply(
                &out.frame,
                seed ^ (ann as u64).wrapping_mul(0x51_7cc1_b727_220a),
            )?;
            report.render_s += t.elapsed().as_secs_f64();

            let t = Instant::now();
            let (w, h) = frame.size();
            let name = format!("{ann:04}");
            save_png(
                &cam_dir.join("rgb").join(format!("{name}.png")),
                image::DynamicImage::ImageRgb8(
                    image::RgbImage::from_raw(w, h, frame.rgb().as_bytes().to_vec())
                        .ok_or_else(|| Error::invalid_argument("rgb", "wrong buffer size"))?,
                ),
            )?;
            save_png(
                &cam_dir.join("depth").join(format!("{name}.png")),
                image::DynamicImage::ImageLuma16(
                    image::ImageBuffer::from_raw(w, h, frame.depth().to_units(0.001))
                        .ok_or_else(|| Error::invalid_argument("depth", "wrong buffer size"))?,
                ),
            )?;
            // scene index + 1 → model id + 1, as GraspNet's label images
            let label: Vec<u8> = out
                .labels
                .as_slice()
                .iter()
                .map(|&l| match l {
                    0 => 0,
                    l => (model_ids[usize::from(l - 1)] + 1).min(255) as u8,
                })
                .collect();
            save_png(
                &cam_dir.join("label").join(format!("{name}.png")),
                image::DynamicImage::ImageLuma8(
                    image::GrayImage::from_raw(w, h, label)
                        .ok_or_else(|| Error::invalid_argument("label", "wrong buffer size"))?,
                ),
            )?;
            let cam_inv = pose.inverse();
            let objects: Vec<ObjectPose> = scene
                .objects
                .iter()
                .zip(&model_ids)
                .map(|(o, &id)| ObjectPose {
                    obj_id: u32::from(id),
                    name: format!("{id:03}.ply"),
                    path: format!("models/{id:03}/nontextured.ply"),
                    pose: cam_inv * o.pose,
                })
                .collect();
            write_annotation(
                &cam_dir.join("annotations").join(format!("{name}.xml")),
                &objects,
            )?;
            SceneMeta {
                poses: objects.iter().map(|o| o.pose.to_homogeneous()).collect(),
                intrinsic_matrix: nalgebra::Matrix3::from_row_slice(&k_rows),
                factor_depth: 1000.0,
                cls_indexes: model_ids.iter().map(|&id| u32::from(id) + 1).collect(),
            }
            .write(&cam_dir.join("meta").join(format!("{name}.mat")))?;
            report.write_s += t.elapsed().as_secs_f64();
        }
        // evaluation targets, chosen from the label images as written
        let written = GraspNetDataset::open(&self.root)?.scene(scene_id, &p.camera)?;
        written.write_targets(&choose_targets(&written, seed)?)?;
        report.scene_bytes = dir_size(&dir) + dir_size(&coll_dir);
        tracing::info!(
            scene_id,
            objects = report.objects,
            settle_s = report.settle_s,
            annotate_s = report.annotate_s,
            collision_s = report.collision_s,
            render_s = report.render_s,
            "scene written"
        );
        Ok(report)
    }
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}

fn save_png(path: &Path, img: image::DynamicImage) -> Result<()> {
    img.save_with_format(path, image::ImageFormat::Png)
        .map_err(|e| match e {
            image::ImageError::IoError(io) => Error::io(path, io),
            other => Error::format(path, other.to_string()),
        })
}

/// Total size of the files under `dir`, bytes.
pub fn dir_size(dir: &Path) -> u64 {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .flatten()
        .map(|e| match e.metadata() {
            Ok(m) if m.is_dir() => dir_size(&e.path()),
            Ok(m) => m.len(),
            Err(_) => 0,
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_spread_is_refused_before_anything_is_written() {
        let root = tempfile::tempdir().expect("tempdir");
        let dir = root.path().join("dataset");
        for spread in [0.0, -0.05, f64::NAN] {
            let params = DatasetParams {
                clutter: ClutterParams {
                    spread,
                    ..ClutterParams::default()
                },
                ..DatasetParams::default()
            };
            let Err(err) = DatasetWriter::new(&dir, 0, params) else {
                panic!("spread {spread} was accepted");
            };
            assert!(err.to_string().contains("spread"), "{spread}: {err}");
        }
        assert!(!dir.exists());
    }
}
