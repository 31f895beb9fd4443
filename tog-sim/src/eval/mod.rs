//! Grasp evaluation on the GraspNet-1Billion layout: graspnetAPI's scene-level AP and the
//! paper's target-oriented AP, computed with graspnetAPI's own recipe (`eval_grasp` and
//! `GraspNetEval.eval_scene` in graspnetAPI 1.2.11):
//!
//! 1. widths clipped to `[0, 0.1]`, grasp NMS (3 cm, 30°, no flip symmetry);
//! 2. each grasp assigned to the object owning the nearest point of the posed models
//!    (the models' `nontextured.ply` vertices, voxel-sampled at 8 mm like Open3D);
//! 3. per object the 10 best grasps; at scene level only those scoring at least the 50th
//!    best of the view;
//! 4. collision with graspnetAPI's evaluation gripper against the sampled models and a
//!    1 × 1 × 0.05 m table of 8 mm points, "empty" (fewer than 10 points between the
//!    fingers) counting as a collision;
//! 5. dex-net force closure on the model's SDF ([`dexnet`]): the quality of a grasp is the
//!    smallest μ ∈ {0.2, …, 1.2} at which it holds, −1 if none or colliding;
//! 6. precision@k for every μ: successes (quality in `(0, μ]`) among the first k grasps by
//!    detector score, divided by k even when fewer grasps came back.
//!
//! **Scene AP** ([`eval_view`] + [`precision_table`] with k = 1..50) is graspnetAPI's
//! number. **Target-oriented AP** ([`eval_target`], k = 1..10) keeps only the grasps
//! assigned to the target, as the paper evaluates one target per image. Both average
//! over k, μ and images and are reported in percent ([`ApSummary`]).

pub mod baselines;
pub mod cgn;
pub mod dexnet;

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use nalgebra::{Matrix3, Matrix4, Point3, Vector3, Vector4};
use serde::{Deserialize, Serialize};
use tog_core::io::graspnet::{GraspNetDataset, GraspNetScene};
use tog_core::io::model::{SdfGrid, read_ply_points};
use tog_core::voxel::voxel_downsample_open3d;
use tog_core::{Error, Grasp, GraspSet, NmsParams, Result};

use crate::collision_labels::EvalGripper;
use dexnet::DexSdf;

/// The friction coefficients of the AP, in graspnetAPI's order (`list_coe_of_friction`).
pub const FRICTIONS: [f64; 6] = [0.2, 0.4, 0.6, 0.8, 1.0, 1.2];

/// Parameters of the evaluation; the defaults are graspnetAPI's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalParams {
    /// Widths are clipped to `[0, max_width]` first, metres.
    pub max_width: f64,
    /// NMS translation threshold, metres.
    pub nms_translation: f64,
    /// NMS rotation threshold, degrees.
    pub nms_rotation_deg: f64,
    /// Grasps kept per object.
    pub per_object: usize,
    /// k of the scene-level precision@k.
    pub scene_top_k: usize,
    /// k of the target-oriented precision@k.
    pub target_top_k: usize,
    /// Obstacles are taken within the object's box grown by this much, metres.
    pub outlier: f64,
    /// Voxel size of the model clouds and spacing of the table points, metres.
    pub voxel_size: f64,
    /// The evaluation gripper.
    pub gripper: EvalGripper,
}

impl Default for EvalParams {
    fn default() -> Self {
        Self {
            max_width: 0.1,
            nms_translation: 0.03,
            nms_rotation_deg: 30.0,
            per_object: 10,
            scene_top_k: 50,
            target_top_k: 10,
            outlier: 0.05,
            voxel_size: 0.008,
            gripper: EvalGripper::default(),
        }
    }
}

/// The finest voxel size the evaluation takes, metres: the table alone has
/// `(1 / voxel)² · (0.05 / voxel)` points (50 million, 1.2 GB, at 1 mm; 94 thousand at
/// graspnetAPI's 8 mm).
pub const MIN_EVAL_VOXEL: f64 = 0.001;

impl EvalParams {
    /// Checks the parameters: `max_width` finite and > 0; `nms_translation`,
    /// `nms_rotation_deg` and `outlier` finite and >= 0; `voxel_size` finite and >=
    /// [`MIN_EVAL_VOXEL`]; the gripper ([`EvalGripper::validate`]).
    pub fn validate(&self) -> Result<()> {
        let w = self.max_width;
        if !(w.is_finite() && w > 0.0) {
            return Err(Error::invalid_argument(
                "eval params",
                format!(
                    "max_width must be finite and > 0 m (widths are clipped to [0, max_width]; \
                     graspnetAPI uses 0.1), got {w}"
                ),
            ));
        }
        let non_negative = [
            ("nms_translation", self.nms_translation),
            ("nms_rotation_deg", self.nms_rotation_deg),
            ("outlier", self.outlier),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid_argument(
                    "eval params",
                    format!("{name} must be finite and >= 0, got {v}"),
                ));
            }
        }
        check_voxel("voxel_size", self.voxel_size)?;
        self.gripper.validate()
    }
}

/// `Err` naming `name` unless `voxel` is finite and at least [`MIN_EVAL_VOXEL`].
fn check_voxel(name: &'static str, voxel: f64) -> Result<()> {
    if voxel.is_finite() && voxel >= MIN_EVAL_VOXEL {
        Ok(())
    } else {
        Err(Error::invalid_argument(
            name,
            format!(
                "{name} must be finite and >= {MIN_EVAL_VOXEL} m (graspnetAPI uses 0.008), got \
                 {voxel}"
            ),
        ))
    }
}

/// An object model as the evaluation sees it: its voxel-sampled vertices and its SDF.
#[derive(Clone, Debug)]
pub struct EvalModel {
    /// Model id.
    pub obj_id: u32,
    /// `nontextured.ply` vertices voxel-sampled like Open3D, object frame.
    pub points: Vec<Point3<f64>>,
    /// `textured.sdf`.
    pub sdf: DexSdf,
}

impl EvalModel {
    /// Reads `models/%03d/{nontextured.ply, textured.sdf}` under `root`; `voxel_size`
    /// must be finite and >= [`MIN_EVAL_VOXEL`].
    pub fn load(root: &Path, obj_id: u32, voxel_size: f64) -> Result<Self> {
        check_voxel("voxel_size", voxel_size)?;
        let dir = root.join("models").join(format!("{obj_id:03}"));
        let ply = dir.join("nontextured.ply");
        let raw = read_ply_points(&ply)?;
        if raw.is_empty() {
            return Err(Error::format(&ply, "the model has no vertices"));
        }
        let sdf = SdfGrid::read(&dir.join("textured.sdf"))?;
        Ok(Self {
            obj_id,
            points: voxel_downsample_open3d(&raw, voxel_size),
            sdf: DexSdf::new(sdf),
        })
    }
}

/// Loads each model once.
#[derive(Debug)]
pub struct ModelCache {
    root: std::path::PathBuf,
    voxel_size: f64,
    models: BTreeMap<u32, Arc<EvalModel>>,
}

impl ModelCache {
    /// A cache over a dataset's `models/`.
    pub fn new(dataset: &GraspNetDataset, params: &EvalParams) -> Self {
        Self {
            root: dataset.root().to_path_buf(),
            voxel_size: params.voxel_size,
            models: BTreeMap::new(),
        }
    }

    /// The model `obj_id`, read on first use.
    pub fn get(&mut self, obj_id: u32) -> Result<Arc<EvalModel>> {
        if let Some(m) = self.models.get(&obj_id) {
            return Ok(m.clone());
        }
        let m = Arc::new(EvalModel::load(&self.root, obj_id, self.voxel_size)?);
        self.models.insert(obj_id, m.clone());
        Ok(m)
    }
}

/// One view of a scene, prepared for evaluation: the models posed in the camera frame
/// and the table.
#[derive(Clone, Debug)]
pub struct EvalView {
    models: Vec<Arc<EvalModel>>,
    /// `T_cam←obj` as graspnetAPI holds it (float32 entries).
    poses: Vec<Matrix4<f64>>,
    posed: Vec<Vec<Point3<f64>>>,
    table: Vec<Point3<f64>>,
}

fn f32_matrix(m: &Matrix4<f64>) -> Matrix4<f64> {
    m.map(|v| f64::from(v as f32))
}

fn transform(m: &Matrix4<f64>, p: &Point3<f64>) -> Point3<f64> {
    let h = m * Vector4::new(p.x, p.y, p.z, 1.0);
    Point3::new(h.x, h.y, h.z)
}

/// graspnetAPI's `create_table_points(1.0, 1.0, 0.05, dx=-0.5, dy=-0.5, dz=-0.05,
/// grid_size)`: the table slab below z = 0 in the table frame. `grid` must be finite and
/// >= [`MIN_EVAL_VOXEL`].
pub fn table_points(grid: f64) -> Result<Vec<Point3<f64>>> {
    check_voxel("grid", grid)?;
    let linspace = |l: f64| -> Vec<f64> {
        let n = (l / grid) as usize;
        let step = l / (n.max(2) - 1) as f64;
        (0..n)
            .map(|i| if i + 1 == n { l } else { i as f64 * step })
            .collect()
    };
    let (xs, ys, zs) = (linspace(1.0), linspace(1.0), linspace(0.05));
    let mut out = Vec::with_capacity(xs.len() * ys.len() * zs.len());
    for &y in &ys {
        for &x in &xs {
            for &z in &zs {
                out.push(Point3::new(x - 0.5, y - 0.5, z - 0.05));
            }
        }
    }
    Ok(out)
}

impl EvalView {
    /// The view `ann` of `scene`: poses from `annotations/%04d.xml`, table from
    /// `cam0_wrt_table · camera_poses[ann]`. `Err` for params that fail
    /// [`EvalParams::validate`].
    pub fn new(
        scene: &GraspNetScene,
        ann: usize,
        cache: &mut ModelCache,
        params: &EvalParams,
    ) -> Result<Self> {
        params.validate()?;
        let objects = scene.annotation(ann)?;
        let mut models = Vec::with_capacity(objects.len());
        let mut poses = Vec::with_capacity(objects.len());
        let mut posed = Vec::with_capacity(objects.len());
        for o in &objects {
            let m = cache.get(o.obj_id)?;
            let pose = f32_matrix(&o.pose.to_homogeneous());
            posed.push(m.points.iter().map(|p| transform(&pose, p)).collect());
            poses.push(pose);
            models.push(m);
        }
        let to_table = scene.camera_to_table(ann)?;
        let from_table = to_table.try_inverse().ok_or_else(|| {
            Error::invalid_argument(
                "camera pose",
                format!(
                    "scene {} view {ann}: cam0_wrt_table · camera_poses is singular",
                    scene.scene_id()
                ),
            )
        })?;
        let table = table_points(params.voxel_size)?
            .iter()
            .map(|p| transform(&from_table, p))
            .collect();
        Ok(Self {
            models,
            poses,
            posed,
            table,
        })
    }

    /// Model ids in annotation order.
    pub fn object_ids(&self) -> Vec<u32> {
        self.models.iter().map(|m| m.obj_id).collect()
    }

    /// Index of the object owning the nearest posed model point of each grasp point.
    fn assign(&self, grasps: &[Grasp]) -> Vec<usize> {
        grasps
            .iter()
            .map(|g| {
                let t = Point3::from(g.translation);
                let mut best = (f64::INFINITY, 0);
                for (i, pts) in self.posed.iter().enumerate() {
                    for p in pts {
                        let d = (p - t).norm();
                        if d < best.0 {
                            best = (d, i);
                        }
                    }
                }
                best.1
            })
            .collect()
    }

    /// `collision_detection` + `get_grasp_score` for grasps assigned to object `obj`.
    fn score(&self, obj: usize, grasps: &[Grasp], params: &EvalParams) -> ObjectResult {
        let model = &self.posed[obj];
        let (mut lo, mut hi) = (
            Vector3::repeat(f64::INFINITY),
            Vector3::repeat(f64::NEG_INFINITY),
        );
        for p in model {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        let o = params.outlier;
        let workspace: Vec<Vector3<f64>> = self
            .posed
            .iter()
            .flatten()
            .chain(&self.table)
            .filter(|p| (0..3).all(|a| p[a] > lo[a] - o && p[a] < hi[a] + o))
            .map(|p| p.coords)
            .collect();
        let gr = &params.gripper;
        let pose = &self.poses[obj];
        let rot_t: Matrix3<f64> = pose.fixed_view::<3, 3>(0, 0).transpose();
        let inv_pose = f32_matrix(&pose.try_inverse().unwrap_or_else(Matrix4::identity));
        let sdf = &self.models[obj].sdf;
        let mut out = ObjectResult::default();
        for g in grasps {
            let (w, d) = (g.width, g.depth);
            let r = &g.rotation;
            let (mut collide, mut inner) = (false, 0usize);
            for p in &workspace {
                let q = r.tr_mul(&(p - g.translation));
                let m1 = q.z > -gr.height / 2.0 && q.z < gr.height / 2.0;
                if !m1 {
                    continue;
                }
                let m2 = q.x > -gr.depth_base && q.x < d;
                let m3 = q.y > -(w / 2.0 + gr.finger_width);
                let m4 = q.y < -w / 2.0;
                let m5 = q.y < w / 2.0 + gr.finger_width;
                let m6 = q.y > w / 2.0;
                let m7 = q.x > -(gr.depth_base + gr.finger_width) && q.x < -gr.depth_base;
                if (m2 && m3 && m4) || (m2 && m5 && m6) || (m3 && m5 && m7) {
                    collide = true;
                }
                if m2 && !m4 && !m6 {
                    inner += 1;
                }
            }
            let empty = inner < gr.empty_thresh;
            let collision = collide || empty;
            let quality = if collision {
                -1.0
            } else {
                let center = g.translation + g.rotation.column(0) * d;
                let c = transform(&inv_pose, &Point3::from(center)).coords;
                let axis = (rot_t * g.rotation).column(1).into_owned();
                let contacts = sdf.close_fingers(&c, &axis, w);
                dexnet::grasp_quality(contacts.as_ref())
            };
            out.grasps.push(*g);
            out.quality.push(quality);
            out.collision.push(collision);
        }
        out
    }

    /// Steps 1–3: clipped, NMS'd grasps split by assigned object, each list best first
    /// and cut to `per_object`.
    fn per_object(&self, grasps: &GraspSet, params: &EvalParams) -> Result<Vec<Vec<Grasp>>> {
        let mut set = grasps.clone();
        set.clip_widths(0.0, params.max_width)?;
        let set = set.nms(&NmsParams {
            translation: params.nms_translation,
            rotation: params.nms_rotation_deg.to_radians(),
            symmetric: false,
        });
        let owner = self.assign(set.as_slice());
        let mut lists = vec![Vec::new(); self.posed.len()];
        for (g, &o) in set.iter().zip(&owner) {
            lists[o].push(*g);
        }
        for l in &mut lists {
            l.sort_by(|a, b| b.score.total_cmp(&a.score));
            l.truncate(params.per_object);
        }
        Ok(lists)
    }
}

/// The evaluated grasps of one object, best first by detector score.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObjectResult {
    /// The grasps (widths clipped).
    pub grasps: Vec<Grasp>,
    /// dex-net quality: the smallest μ of closure, −1 when colliding or not in closure.
    pub quality: Vec<f64>,
    /// Collision or empty grasp.
    pub collision: Vec<bool>,
}

/// graspnetAPI's `eval_grasp` on one view: per object (annotation order) the grasps that
/// enter the scene-level AP and their qualities. No grasps is an outcome (empty results);
/// `Err` for a view without objects or params that fail [`EvalParams::validate`].
#[tracing::instrument(name = "eval_view", skip_all, fields(grasps = grasps.len()))]
pub fn eval_view(
    view: &EvalView,
    grasps: &GraspSet,
    params: &EvalParams,
) -> Result<Vec<ObjectResult>> {
    params.validate()?;
    if view.models.is_empty() {
        return Err(Error::invalid_argument(
            "view",
            "the view holds no objects (its annotation lists none), so no grasp can be \
             assigned to one; evaluate views that show at least one model",
        ));
    }
    let lists = view.per_object(grasps, params)?;
    let mut scores: Vec<f64> = lists.iter().flatten().map(|g| g.score).collect();
    if scores.is_empty() {
        return Ok(vec![ObjectResult::default(); lists.len()]);
    }
    scores.sort_by(|a, b| b.total_cmp(a));
    let min_score = scores[params.scene_top_k.saturating_sub(1).min(scores.len() - 1)];
    Ok(lists
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let kept: Vec<Grasp> = l.iter().filter(|g| g.score >= min_score).copied().collect();
            view.score(i, &kept, params)
        })
        .collect())
}

/// The target-oriented evaluation of one view: the best `target_top_k` grasps assigned to
/// object `target` and their qualities. `Err` for a target the view does not hold or
/// params that fail [`EvalParams::validate`].
#[tracing::instrument(name = "eval_target", skip_all, fields(grasps = grasps.len(), target))]
pub fn eval_target(
    view: &EvalView,
    grasps: &GraspSet,
    target: u32,
    params: &EvalParams,
) -> Result<ObjectResult> {
    params.validate()?;
    let idx = view
        .models
        .iter()
        .position(|m| m.obj_id == target)
        .ok_or_else(|| {
            Error::invalid_argument(
                "target",
                format!(
                    "model {target} is not in the view ({:?})",
                    view.object_ids()
                ),
            )
        })?;
    let mut lists = view.per_object(grasps, params)?;
    let mut list = std::mem::take(&mut lists[idx]);
    list.truncate(params.target_top_k);
    Ok(view.score(idx, &list, params))
}

/// precision@k for k = 1..`top_k` (rows) and every μ of [`FRICTIONS`] (columns) over the
/// grasps of `results` merged and sorted by detector score, as `eval_scene` computes
/// it: successes among the first k divided by k, also when fewer than k grasps exist.
pub fn precision_table(results: &[ObjectResult], top_k: usize) -> Vec<[f64; 6]> {
    let mut merged: Vec<(f64, f64)> = results
        .iter()
        .flat_map(|r| r.grasps.iter().zip(&r.quality).map(|(g, &q)| (g.score, q)))
        .collect();
    merged.sort_by(|a, b| b.0.total_cmp(&a.0));
    (0..top_k)
        .map(|k| {
            std::array::from_fn(|f| {
                let mu = FRICTIONS[f];
                let hits = merged
                    .iter()
                    .take(k + 1)
                    .filter(|(_, q)| *q <= mu && *q > 0.0)
                    .count();
                hits as f64 / (k + 1) as f64
            })
        })
        .collect()
}

/// Running means of precision tables over images.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ApAccumulator {
    sum: f64,
    sum_04: f64,
    sum_08: f64,
    images: usize,
}

/// AP in percent over the images added.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ApSummary {
    /// Mean over k, μ and images.
    pub ap: f64,
    /// Mean over k and images at μ = 0.4.
    pub ap_04: f64,
    /// Mean over k and images at μ = 0.8.
    pub ap_08: f64,
    /// Images averaged.
    pub images: usize,
}

impl ApAccumulator {
    /// Adds one image's precision table.
    pub fn add(&mut self, table: &[[f64; 6]]) {
        let n = table.len().max(1) as f64;
        self.sum += table.iter().flatten().sum::<f64>() / (n * 6.0);
        self.sum_04 += table.iter().map(|r| r[1]).sum::<f64>() / n;
        self.sum_08 += table.iter().map(|r| r[3]).sum::<f64>() / n;
        self.images += 1;
    }

    /// Merges another accumulator (splits into a mean).
    pub fn merge(&mut self, other: &Self) {
        self.sum += other.sum;
        self.sum_04 += other.sum_04;
        self.sum_08 += other.sum_08;
        self.images += other.images;
    }

    /// The means so far, in percent (zeros before any image).
    pub fn summary(&self) -> ApSummary {
        let n = self.images.max(1) as f64;
        ApSummary {
            ap: 100.0 * self.sum / n,
            ap_04: 100.0 * self.sum_04 / n,
            ap_08: 100.0 * self.sum_08 / n,
            images: self.images,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(scores: &[f64], quality: &[f64]) -> ObjectResult {
        ObjectResult {
            grasps: scores
                .iter()
                .map(|&s| Grasp {
                    score: s,
                    ..Grasp::from_pose(&nalgebra::Isometry3::identity(), 0.05, 0.02, s)
                })
                .collect(),
            quality: quality.to_vec(),
            collision: quality.iter().map(|&q| q < 0.0).collect(),
        }
    }

    #[test]
    fn precision_divides_by_k_even_with_fewer_grasps() {
        // two grasps: the better needs μ 0.4, the other collides
        let t = precision_table(&[result(&[0.9, 0.5], &[0.4, -1.0])], 10);
        assert_eq!(t.len(), 10);
        assert_eq!(t[0], [0.0, 1.0, 1.0, 1.0, 1.0, 1.0]);
        assert_eq!(t[1][1], 0.5);
        assert_eq!(t[9][5], 0.1);
        let mut acc = ApAccumulator::default();
        acc.add(&t);
        let s = acc.summary();
        // μ = 0.2: 0; μ ≥ 0.4: mean_k 1/k over k = 1..10
        let h10: f64 = (1..=10).map(|k| 1.0 / f64::from(k)).sum::<f64>() / 10.0;
        assert!((s.ap - 100.0 * h10 * 5.0 / 6.0).abs() < 1e-9);
        assert!((s.ap_04 - 100.0 * h10).abs() < 1e-9);
        assert_eq!(s.images, 1);
    }

    #[test]
    fn precision_merges_objects_by_detector_score() {
        let a = result(&[0.9, 0.1], &[0.2, 0.2]);
        let b = result(&[0.5], &[-1.0]);
        let t = precision_table(&[a, b], 3);
        // order 0.9 (ok), 0.5 (fail), 0.1 (ok)
        assert_eq!(t[0][0], 1.0);
        assert_eq!(t[1][0], 0.5);
        assert!((t[2][0] - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn table_matches_graspnetapi_shape() {
        let t = table_points(0.008).expect("valid grid");
        // linspace(0, 1, 125) × linspace(0, 1, 125) × linspace(0, 0.05, 6)
        assert_eq!(t.len(), 125 * 125 * 6);
        let zmin = t.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        let zmax = t.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max);
        assert_eq!((zmin, zmax), (-0.05, 0.0));
    }

    /// A view without objects or files: enough to reach the checks.
    fn empty_view() -> EvalView {
        EvalView {
            models: Vec::new(),
            poses: Vec::new(),
            posed: Vec::new(),
            table: Vec::new(),
        }
    }

    fn one_grasp() -> GraspSet {
        let mut set = GraspSet::new();
        set.push(Grasp::from_pose(
            &nalgebra::Isometry3::identity(),
            0.05,
            0.02,
            0.9,
        ));
        set
    }

    #[test]
    fn bad_eval_params_are_named() {
        assert!(EvalParams::default().validate().is_ok());
        for voxel_size in [0.0, 1e-9, -0.008, f64::NAN] {
            let p = EvalParams {
                voxel_size,
                ..EvalParams::default()
            };
            let err = p.validate().expect_err("bad voxel size");
            assert!(
                err.to_string().contains("voxel_size"),
                "{voxel_size}: {err}"
            );
        }
        let err = table_points(0.0).expect_err("zero grid");
        assert!(err.to_string().contains("grid"), "{err}");
        for max_width in [-0.1, 0.0, f64::NAN] {
            let p = EvalParams {
                max_width,
                ..EvalParams::default()
            };
            let err = eval_target(&empty_view(), &one_grasp(), 0, &p).expect_err("bad width");
            assert!(err.to_string().contains("max_width"), "{max_width}: {err}");
            let err = eval_view(&empty_view(), &one_grasp(), &p).expect_err("bad width");
            assert!(err.to_string().contains("max_width"), "{max_width}: {err}");
        }
    }

    #[test]
    fn a_view_without_objects_is_an_error() {
        let err =
            eval_view(&empty_view(), &one_grasp(), &EvalParams::default()).expect_err("no objects");
        assert!(err.to_string().contains("view"), "{err}");
    }
}
