//! Baseline detectors of the evaluation, each a [`GraspDetector`]:
//!
//! - [`OracleDetector`]: the ground-truth labels of the view (an upper bound);
//! - [`RandomDetector`]: random poses around the target's points (a lower bound);
//! - [`SceneMasked`]: any detector run on the whole scene, its grasps then kept where the
//!   target mask is, the paper's protocol for scene-level detectors (GSNet, HGGD,
//!   AnyGrasp).

use std::collections::BTreeMap;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tog_core::io::graspnet::{GraspLabels, GraspNetScene};
use tog_core::{
    Error, Grasp, GraspDetector, GraspSet, Mask, NmsParams, PlaneParams, PointCloud, Result,
    RgbdFrame, Target, fit_dominant_plane,
};

/// The view's ground-truth grasps (graspnetAPI's `loadGrasp` at μ ≤ `fric_coef_thresh`,
/// collision labels applied), returned for the target's object id.
///
/// Scores are the labels' `1.1 − μ`; the many exact ties this leaves are broken by a
/// seeded jitter below 0.01 (a tenth of the labels' μ step), so that every evaluator
/// sorts the dump the same way. The detector returns the NMS'd best `max_grasps`.
#[derive(Clone, Debug)]
pub struct OracleDetector {
    by_object: BTreeMap<i32, GraspSet>,
}

impl OracleDetector {
    /// The oracle of view `ann`.
    pub fn for_view(
        scene: &GraspNetScene,
        ann: usize,
        labels: &BTreeMap<u32, GraspLabels>,
        collisions: &[Vec<bool>],
        fric_coef_thresh: f64,
        max_grasps: usize,
        seed: u64,
    ) -> Result<Self> {
        let all = scene.grasps(ann, labels, collisions, fric_coef_thresh)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut by_object: BTreeMap<i32, GraspSet> = BTreeMap::new();
        for g in all.iter() {
            let mut g = *g;
            g.score += rng.random_range(0.0..0.01);
            by_object.entry(g.object_id).or_default().push(g);
        }
        for set in by_object.values_mut() {
            *set = set.nms(&NmsParams::graspnet()).top_k(max_grasps);
        }
        Ok(Self { by_object })
    }
}

impl GraspDetector for OracleDetector {
    fn name(&self) -> &str {
        "oracle"
    }

    fn detect(&self, frame: &RgbdFrame, target: &Target) -> Result<GraspSet> {
        target.validate_for(frame)?;
        let id = target.object_id.ok_or_else(|| {
            Error::invalid_argument(
                "target.object_id",
                "the oracle looks grasps up by object id; set it with Target::with_object_id",
            )
        })?;
        Ok(self.by_object.get(&id).cloned().unwrap_or_default())
    }
}

/// Uniformly random grasps near the target: grasp points on the target's observed points
/// moved by up to `jitter`, uniformly random rotations, widths in `[0.01, 0.1]`, depths
/// in `[0.01, 0.04]`, random scores.
#[derive(Clone, Debug, PartialEq)]
pub struct RandomDetector {
    /// Grasps per target.
    pub count: usize,
    /// Largest offset from an observed target point, metres (per axis).
    pub jitter: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for RandomDetector {
    fn default() -> Self {
        Self {
            count: 50,
            jitter: 0.01,
            seed: 0,
        }
    }
}

impl GraspDetector for RandomDetector {
    fn name(&self) -> &str {
        "random"
    }

    fn detect(&self, frame: &RgbdFrame, target: &Target) -> Result<GraspSet> {
        let j = self.jitter;
        if !(j.is_finite() && j >= 0.0) {
            return Err(Error::invalid_argument(
                "random detector",
                format!("jitter must be finite and >= 0 m (0 keeps the observed points), got {j}"),
            ));
        }
        target.validate_for(frame)?;
        let cloud = PointCloud::from_frame_masked(frame, &target.mask)?;
        let pts = cloud.points();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut out = GraspSet::new();
        for _ in 0..self.count {
            let p = pts[rng.random_range(0..pts.len())];
            let t = p + Vector3::new(
                rng.random_range(-j..=j),
                rng.random_range(-j..=j),
                rng.random_range(-j..=j),
            );
            // uniform on SO(3): a normalised 4-D Gaussian
            let q = loop {
                let v = nalgebra::Vector4::from_fn(|_, _| {
                    let (a, b): (f64, f64) = (rng.random(), rng.random());
                    (-2.0 * (1.0 - a).ln()).sqrt() * (std::f64::consts::TAU * b).cos()
                });
                if v.norm() > 1e-6 {
                    break UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(v));
                }
            };
            let pose = nalgebra::Isometry3::from_parts(t.coords.into(), q);
            let width = rng.random_range(0.01..=0.1);
            let depth = rng.random_range(0.01..=0.04);
            let mut g = Grasp::from_pose(&pose, width, depth, rng.random());
            g.object_id = target.object_id.unwrap_or(-1);
            out.push(g);
        }
        out.sort_by_score();
        Ok(out)
    }
}

/// A scene-level detector made target-oriented the way the paper compares GSNet, HGGD
/// and AnyGrasp: `inner` runs on a target covering the whole scene above the support
/// plane (no instance segmentation: every pixel whose point lies more than
/// `min_height` above the RANSAC table plane, or every pixel with depth when no plane is
/// found), and only the grasps whose contact centre (`t + depth · approach`) projects
/// into the target mask are kept.
#[derive(Clone, Debug)]
pub struct SceneMasked<D> {
    /// The scene-level detector.
    pub inner: D,
    /// Height above the table plane that counts as "object", metres.
    pub min_height: f64,
    /// Table plane fitting.
    pub plane: PlaneParams,
    name: String,
}

impl<D: GraspDetector> SceneMasked<D> {
    /// Wraps `inner`; the name is `scene-<inner name>`.
    pub fn new(inner: D) -> Self {
        let name = format!("scene-{}", inner.name());
        Self {
            inner,
            min_height: 0.005,
            plane: PlaneParams::default(),
            name,
        }
    }

    /// The whole-scene target handed to `inner`.
    pub fn scene_target(&self, frame: &RgbdFrame) -> Target {
        let cloud = PointCloud::from_frame(frame);
        let plane = fit_dominant_plane(cloud.points(), &self.plane);
        let (w, h) = frame.size();
        let mut mask = Mask::empty(w, h);
        for (p, &(u, v)) in cloud.points().iter().zip(cloud.pixels()) {
            if plane
                .as_ref()
                .is_none_or(|pl| pl.signed_distance(p) > self.min_height)
            {
                mask.set(u, v, true);
            }
        }
        Target::new(mask, Vec::new())
    }
}

impl<D: GraspDetector> GraspDetector for SceneMasked<D> {
    fn name(&self) -> &str {
        &self.name
    }

    fn detect(&self, frame: &RgbdFrame, target: &Target) -> Result<GraspSet> {
        target.validate_for(frame)?;
        let scene = self.scene_target(frame);
        if scene.mask.is_empty() {
            return Ok(GraspSet::new());
        }
        let mut grasps = self.inner.detect(frame, &scene)?;
        let k = frame.intrinsics();
        grasps.retain(|g| {
            let c: Point3<f64> = g.contact_center();
            k.project(&c).is_some_and(|px| {
                let (u, v) = (px.x.round(), px.y.round());
                u >= 0.0
                    && v >= 0.0
                    && (u as u32) < target.mask.width()
                    && (v as u32) < target.mask.height()
                    && target.mask.get(u as u32, v as u32)
            })
        });
        let id = target.object_id.unwrap_or(-1);
        Ok(grasps
            .iter()
            .map(|g| Grasp {
                object_id: id,
                ..*g
            })
            .collect::<Vec<_>>()
            .into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tog_core::{CameraIntrinsics, DepthImage, RgbImage};

    #[test]
    fn a_bad_jitter_is_an_error() {
        let (w, h) = (8, 6);
        let k = CameraIntrinsics::new(100.0, 100.0, 4.0, 3.0, w, h).expect("valid intrinsics");
        let frame = RgbdFrame::new(
            RgbImage::filled(w, h, [120, 120, 120]).expect("sizes agree"),
            DepthImage::new(w, h, vec![0.5; (w * h) as usize]).expect("sizes agree"),
            k,
        )
        .expect("sizes agree");
        let target = Target::new(Mask::from_fn(w, h, |_, _| true), Vec::new());
        let ok = RandomDetector::default()
            .detect(&frame, &target)
            .expect("valid jitter");
        assert_eq!(ok.len(), 50);
        for jitter in [-0.01, f64::NAN, f64::INFINITY] {
            let d = RandomDetector {
                jitter,
                ..RandomDetector::default()
            };
            let err = d.detect(&frame, &target).expect_err("bad jitter");
            assert!(err.to_string().contains("jitter"), "{jitter}: {err}");
        }
    }
}
