//! TOGNet as a [`GraspDetector`]: K region centres on the target (the guidance's seeds,
//! topped up by farthest-point sampling over the target's points), one batched forward
//! pass over their patches, decoding of the best (θ bin, anchor) cells of every region,
//! each opening narrowed to the target's observed points between the jaws
//! ([`fit_width`], not in the paper), then the gripper collision filter against the scene
//! around the target (optionally keeping each grasp's deepest free variant,
//! [`TogNetDetectorConfig::push_deeper`], not in the paper), NMS, each kept grasp moved
//! deeper where its fingertips stop short of the target's widest section
//! ([`TogNetDetectorConfig::fit_depth`], not in the paper), and the top N.

use std::ops::ControlFlow;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::dataset::{GRASP_DEPTH, NUM_ANCHORS, WIDTH_SCALE, at_depth};
use super::net::TogNetConfig;
use super::representation::{LocalGrasp, THETA_BINS, bin_to_theta, decode};
use super::weights::{RegionPredictions, TogNet};
use crate::cloud::PointCloud;
use crate::collision::{CollisionFilter, CollisionParams};
use crate::detector::GraspDetector;
use crate::error::{Error, Result};
use crate::frame::RgbdFrame;
use crate::grasp::{Grasp, GraspSet};
use crate::gripper::{GripperBox, GripperModel};
use crate::nms::{NmsParams, nms_indices};
use crate::patch::crop_patches;
use crate::plane::{PlaneParams, fit_dominant_plane};
use crate::sampling::sample_region_centres;
use crate::target::Target;
use crate::voxel::{SpatialHash, voxel_downsample};

/// Settings of [`TogNetDetector`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TogNetDetectorConfig {
    /// Region centres per target (the paper's K).
    pub num_regions: usize,
    /// Grasps decoded per region: its best (θ bin, anchor) cells (at most the 6 × 49 the
    /// heads score; the paper keeps "those with the highest scores" of a region's 49).
    /// 100 was chosen on held-out training scenes: more candidates leave more distinct
    /// collision-free grasps after the filter and NMS (the AP scores a target's 10 best
    /// and counts missing ones as failures); past 100 the gain is small and the filter's
    /// time grows (tog-core's README).
    pub per_region: usize,
    /// Decoded grasps scoring below this are dropped.
    pub min_score: f64,
    /// Non-maximum suppression.
    pub nms: NmsParams,
    /// Gripper collision filter against the scene; `None` turns it off.
    pub collision: Option<CollisionParams>,
    /// Scene points farther than this from the target's bounding box are left out of the
    /// collision check, metres (the gripper is at most ~15 cm from its grasp point).
    pub context: f64,
    /// At most this many grasps are returned.
    pub max_grasps: usize,
    /// Narrows each grasp's opening to the target's observed points between its jaws,
    /// `2 · max |y| + fit_width` (y along the closing axis from the grasp centre; the
    /// training labels' convention is a 1 cm margin), never wider than predicted, before
    /// the collision filter; `None` keeps the predicted widths. Not in the paper; see
    /// [`fit_width`].
    pub fit_width: Option<f64>,
    /// With the collision filter (ignored without it): each decoded grasp is also tried
    /// moved up to this much farther along its approach, in [`PUSH_STEP`] steps, and the
    /// deepest collision-free of its variants is kept, metres (0 keeps the decoded depth;
    /// at most 5 cm). The network decodes one depth ([`GRASP_DEPTH`]) where graspnet's
    /// labels have four, and its training targets keep the first of equally scored
    /// labels in graspnet's order, where the depth runs fastest: a grasp's shallowest.
    /// Not in the paper.
    pub push_deeper: f64,
    /// After NMS, moves each kept grasp along its approach until its fingertips reach this
    /// far past the target's widest section across its jaws (from its observed points;
    /// see [`FIT_SLICE`]), in [`PUSH_STEP`] steps and at most [`MAX_FIT_PUSH`], its width
    /// fitted again there (`fit_width`); with the collision filter the deepest free of
    /// its variants from there back to its kept pose is returned (where
    /// [`Self::push_deeper`] pushes every candidate as far as it is free, needed or not);
    /// without the filter it moves all the way. `None` keeps the decoded depth.
    ///
    /// Default `Some(0.01)`: on the pick benchmark's 303 episodes (ground-truth masks)
    /// it turned 234 picks into 246 (misses 47 → 34), for −0.11 test AP (55.31 → 55.20)
    /// and ~1 ms a target. Not in the paper.
    pub fit_depth: Option<f64>,
    /// The graspnet depth the returned grasps are written with, their contact lines kept
    /// (see [`at_depth`]), metres in `[0.005, 0.05]`. The network decodes every grasp at
    /// [`GRASP_DEPTH`] (its training labels were moved there with their fingertips
    /// kept), and TOGNet's filter, fit and NMS work there. Only a consumer of graspnet's
    /// gripper model (fingers from 2 cm behind the grasp point to `depth` past it: the AP
    /// evaluation) sees the difference; [`GripperModel`], the planner and the simulator
    /// place the fingertips at `t + depth · approach` and the rest of the hand by them.
    /// Not in the paper.
    pub output_depth: f64,
}

/// Step of [`TogNetDetectorConfig::push_deeper`], metres.
pub const PUSH_STEP: f64 = 0.005;

/// The farthest [`TogNetDetectorConfig::fit_depth`] moves a grasp, metres.
pub const MAX_FIT_PUSH: f64 = 0.03;

impl Default for TogNetDetectorConfig {
    fn default() -> Self {
        Self {
            num_regions: 16,
            per_region: 100,
            min_score: 0.0,
            nms: NmsParams::default(),
            collision: Some(CollisionParams::default()),
            context: 0.15,
            max_grasps: 50,
            fit_width: Some(0.01),
            push_deeper: 0.0,
            fit_depth: Some(0.01),
            output_depth: GRASP_DEPTH,
        }
    }
}

/// Decodes the best `per_region` (θ bin, anchor) cells of every region into camera-frame
/// grasps (score = P(θ bin) · P(anchor | bin); depth [`GRASP_DEPTH`]; offsets clipped to
/// ±`config.max_offset`, widths to `[0, max_width]`) with the `config`'s anchors. Cells
/// with `|γ| ≥ 60°` are dropped.
pub fn decode_regions(
    preds: &RegionPredictions,
    centers: &[Point3<f64>],
    config: &TogNetConfig,
    per_region: usize,
    max_width: f64,
) -> Result<GraspSet> {
    if centers.len() != preds.len {
        return Err(Error::invalid_argument(
            "centers",
            format!(
                "{} centres for {} predicted regions",
                centers.len(),
                preds.len
            ),
        ));
    }
    let cells = THETA_BINS * NUM_ANCHORS;
    let k = preds.len;
    for (name, got, want) in [
        ("theta_prob", preds.theta_prob.len(), k * THETA_BINS),
        ("theta_residual", preds.theta_residual.len(), k * THETA_BINS),
        ("anchor_prob", preds.anchor_prob.len(), k * cells),
        ("anchor_reg", preds.anchor_reg.len(), k * cells * 4),
    ] {
        if got != want {
            return Err(Error::invalid_argument(
                "preds",
                format!("`{name}` holds {got} values; {k} regions need {want}"),
            ));
        }
    }
    if !(max_width.is_finite() && max_width > 0.0) {
        return Err(Error::invalid_argument(
            "max_width",
            format!("must be a positive number of metres (the gripper's opening), got {max_width}"),
        ));
    }
    config.validate()?;
    let mut out = GraspSet::new();
    for (k, c) in centers.iter().enumerate() {
        let mut scored: Vec<(f64, usize)> = (0..cells)
            .map(|cell| {
                let bin = cell / NUM_ANCHORS;
                let p = f64::from(preds.theta_prob[k * THETA_BINS + bin])
                    * f64::from(preds.anchor_prob[k * cells + cell]);
                (p, cell)
            })
            .collect();
        scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        for &(score, cell) in scored.iter().take(per_region) {
            let (bin, anchor) = (cell / NUM_ANCHORS, cell % NUM_ANCHORS);
            let (gamma, beta) = config.anchors.angles(anchor).expect("anchor < 49");
            let residual = f64::from(preds.theta_residual[k * THETA_BINS + bin]).clamp(-0.5, 0.5);
            let reg = &preds.anchor_reg[(k * cells + cell) * 4..(k * cells + cell) * 4 + 4];
            let local = LocalGrasp {
                offset: nalgebra::Vector3::new(
                    f64::from(reg[0]).clamp(-1.0, 1.0) * config.max_offset,
                    f64::from(reg[1]).clamp(-1.0, 1.0) * config.max_offset,
                    f64::from(reg[2]).clamp(-1.0, 1.0) * config.max_offset,
                ),
                theta: bin_to_theta(bin, residual),
                beta,
                gamma,
                width: (WIDTH_SCALE * f64::from(reg[3]).clamp(-10.0, 10.0).exp())
                    .clamp(0.0, max_width),
            };
            if let Some(g) = decode(&local, c, GRASP_DEPTH, score, config.max_offset) {
                out.push(g);
            }
        }
    }
    out.sort_by_score();
    Ok(out)
}

/// Narrows each grasp's opening to what `points` (the target's, camera frame, downsampled
/// to [`FIT_VOXEL`] voxels first) need: of the points inside the grasp's closing region
/// (between the jaws at its width), the farthest from the grasp centre along the closing
/// axis sets `width = 2 · max |y| + margin`, the annotation's convention. A grasp is
/// never widened, and one with fewer than `min_points` points (voxels) between its jaws
/// keeps its width.
///
/// TOGNet's width head tends to the gripper's full opening (on the pick benchmark most
/// executed grasps were decoded at 80-85 mm around objects 40-60 mm across); a camera
/// looking down at the target sees its extent across the jaws directly, and an opening
/// no wider than needed keeps the fingers off the neighbours.
pub fn fit_width(
    grasps: &GraspSet,
    points: &[Point3<f64>],
    gripper: &GripperModel,
    margin: f64,
    min_points: usize,
) -> GraspSet {
    let index = fit_index(points);
    grasps
        .iter()
        .map(|g| fit_width_of(g, &index, gripper, margin, min_points))
        .collect()
}

/// Cell edge of the index [`fit_width`] queries, metres: smaller than a closing region,
/// so the cells its tilted box misses are skipped whole.
const FIT_CELL: f64 = 0.02;

/// Voxel edge the target's points are downsampled to before [`fit_width`] indexes them,
/// metres. A camera ~0.5 m away sees the target ~1 mm between pixels, so each grasp's fit
/// visits ~4× fewer points; a voxel's mean stands for its points, so the farthest point
/// between the jaws moves by at most a voxel's diagonal (3.5 mm), against the 1 cm margin.
pub const FIT_VOXEL: f64 = 0.002;

/// The index [`fit_width`] queries: `points` downsampled to [`FIT_VOXEL`] voxels.
fn fit_index(points: &[Point3<f64>]) -> SpatialHash {
    SpatialHash::new(voxel_downsample(points, FIT_VOXEL), FIT_CELL)
}

/// [`fit_width`] of one grasp.
fn fit_width_of(
    g: &Grasp,
    points: &SpatialHash,
    gripper: &GripperModel,
    margin: f64,
    min_points: usize,
) -> Grasp {
    let closing = gripper.boxes(g.width, g.depth).closing;
    let (mut n, mut reach) = (0usize, 0.0f64);
    for_each_between_jaws(g, &closing, points, |q| {
        n += 1;
        reach = reach.max(q.y.abs());
    });
    let mut out = *g;
    if n >= min_points.max(1) {
        out.width = (2.0 * reach + margin).min(g.width);
    }
    out
}

/// How far `g` must move along its approach for its fingertips to reach `margin` past the
/// target's widest section across its jaws, rounded up to [`PUSH_STEP`] and at most
/// [`MAX_FIT_PUSH`], metres; 0 when they already do or when fewer than `min_points` of
/// `points` (the target's, indexed by [`fit_index`]) lie in the jaws' band.
///
/// The band is the space between the jaws at the grasp's width, from the fingers' base
/// to [`MAX_FIT_PUSH`] past the fingertips, cut into [`FIT_SLICE`] slices along the
/// approach; a slice's extent is the spread of its points across the jaws, and the
/// widest section is the first slice reaching 90 % of the largest extent (the target's
/// near face for a box, about its middle for a ball or a lying cylinder).
///
/// The network decodes every grasp at one depth, and its position targets took the
/// shallowest of equally scored labels; on the pick benchmark the grasps that closed on
/// nothing were shallow ones (their fingertips a median 21 mm past the target's near
/// face against 28 mm for the successes): closing above a rounded object's widest
/// section squeezes it out.
fn fit_depth_push(
    g: &Grasp,
    points: &SpatialHash,
    gripper: &GripperModel,
    margin: f64,
    min_points: usize,
) -> f64 {
    let closing = gripper.boxes(g.width, g.depth).closing;
    let lo = closing.center.x - closing.half_extents.x;
    let hi = g.depth + MAX_FIT_PUSH;
    let band = GripperBox {
        center: Point3::new((lo + hi) / 2.0, 0.0, 0.0),
        half_extents: nalgebra::Vector3::new(
            (hi - lo) / 2.0,
            closing.half_extents.y,
            closing.half_extents.z,
        ),
    };
    let slices = ((hi - lo) / FIT_SLICE).ceil() as usize;
    // per slice: least and greatest y, and the count
    let mut spread = vec![(f64::INFINITY, f64::NEG_INFINITY, 0usize); slices];
    let mut n = 0usize;
    for_each_between_jaws(g, &band, points, |q| {
        n += 1;
        let s = &mut spread[(((q.x - lo) / FIT_SLICE) as usize).min(slices - 1)];
        *s = (s.0.min(q.y), s.1.max(q.y), s.2 + 1);
    });
    if n < min_points.max(1) {
        return 0.0;
    }
    let extent: Vec<f64> = spread
        .iter()
        .map(|&(a, b, k)| if k >= 2 { b - a } else { 0.0 })
        .collect();
    let widest = extent.iter().copied().fold(0.0, f64::max);
    let Some(k) = extent.iter().position(|&e| e > 0.0 && e >= 0.9 * widest) else {
        return 0.0;
    };
    let need = lo + (k as f64 + 0.5) * FIT_SLICE + margin - g.depth;
    if need <= 0.0 {
        return 0.0;
    }
    ((need / PUSH_STEP - 1e-9).ceil() * PUSH_STEP).min(MAX_FIT_PUSH)
}

/// Slice thickness of [`TogNetDetectorConfig::fit_depth`]'s sections, metres: the fit's
/// voxel ([`FIT_VOXEL`]).
pub const FIT_SLICE: f64 = FIT_VOXEL;

/// Calls `f(q)` with the grasp-frame position `q` of every point of `points` inside
/// `closing` placed by `g`, visiting only the index cells the placed box overlaps.
fn for_each_between_jaws(
    g: &Grasp,
    closing: &GripperBox,
    points: &SpatialHash,
    mut f: impl FnMut(&Point3<f64>),
) {
    let rt = g.rotation.transpose();
    let t = g.point();
    let (lo, hi) = closing.camera_aabb(g);
    // a cell the placed box does not reach holds no point it contains
    let _ = points.try_for_each_in_box_cells::<()>(
        &lo,
        &hi,
        |c0, c1| closing.overlaps_camera_aabb(g, c0, c1),
        |_, p| {
            let q = Point3::from(rt * (p - t));
            if closing.contains(&q) {
                f(&q);
            }
            ControlFlow::Continue(())
        },
    );
}

/// Whole [`PUSH_STEP`]s in `push`: [`push_variants`] yields one more (`g` itself, last).
fn push_steps(push: f64) -> usize {
    (push / PUSH_STEP + 1e-9).floor() as usize
}

/// `g` moved `push`, then less in [`PUSH_STEP`] steps, down to `g` itself, along its
/// approach: the variants [`TogNetDetectorConfig::push_deeper`] tries, deepest first.
fn push_variants(g: Grasp, push: f64) -> impl Iterator<Item = Grasp> {
    (0..=push_steps(push)).rev().map(move |k| {
        let mut v = g;
        v.translation += (k as f64 * PUSH_STEP) * g.approach();
        v
    })
}

/// What filtering `candidates` and then running greedy NMS keeps, at most `max` grasps,
/// best first, each with its candidate's index: each candidate `g` is replaced by
/// `free(v)` for the first of its `variants(g)` for which `free` gives one (dropped when
/// none does), where `free` keeps the variant's pose (it may change the width). Cheaper
/// than filtering everything first: in score order, a variant is not tested while every
/// variant from it on is suppressed by a grasp already kept (whichever of them is free
/// would be), so a candidate whose every variant is suppressed costs no test.
fn free_nms(
    candidates: &[Grasp],
    nms: &NmsParams,
    max: usize,
    variants: impl Fn(&Grasp) -> Vec<Grasp>,
    free: impl Fn(Grasp) -> Option<Grasp>,
) -> Vec<(usize, Grasp)> {
    let mut order: Vec<usize> = (0..candidates.len()).collect();
    order.sort_by(|&i, &j| candidates[j].score.total_cmp(&candidates[i].score));
    let suppressed =
        |kept: &[(usize, Grasp)], g: &Grasp| kept.iter().any(|(_, k)| nms.suppresses(k, g));
    let mut kept = Vec::new();
    for i in order {
        if kept.len() == max {
            break;
        }
        let vs = variants(&candidates[i]);
        // from[k]: some variant from k on is not suppressed
        let mut from = vec![false; vs.len() + 1];
        for k in (0..vs.len()).rev() {
            from[k] = from[k + 1] || !suppressed(&kept, &vs[k]);
        }
        let first_free = vs
            .iter()
            .enumerate()
            .take_while(|&(k, _)| from[k])
            .find_map(|(_, v)| free(*v));
        if let Some(v) = first_free
            && !suppressed(&kept, &v)
        {
            kept.push((i, v));
        }
    }
    kept
}

/// `tracing` target of the collision filter's per-detection report (DEBUG): how many
/// candidates were free, collided, were empty, reached below the support or into hidden
/// space. `RUST_LOG=tognet_filter=debug` turns it on; it runs the filter's full check on
/// every candidate once more.
pub const FILTER_REPORT: &str = "tognet_filter";

/// TOGNet as a grasp detector.
#[derive(Debug, Clone)]
pub struct TogNetDetector {
    net: TogNet,
    config: TogNetDetectorConfig,
}

impl TogNetDetector {
    /// A detector running `net`.
    pub fn new(net: TogNet, config: TogNetDetectorConfig) -> Result<Self> {
        if config.num_regions == 0 || config.per_region == 0 || config.max_grasps == 0 {
            return Err(Error::invalid_argument(
                "tognet detector config",
                format!("num_regions, per_region and max_grasps must be > 0, got {config:?}"),
            ));
        }
        if config
            .fit_width
            .is_some_and(|m| !(m.is_finite() && m >= 0.0))
        {
            return Err(Error::invalid_argument(
                "tognet detector config",
                format!(
                    "fit_width must be a margin >= 0 m or None, got {:?}",
                    config.fit_width
                ),
            ));
        }
        let in_range = |name: &str, value: f64, lo: f64, hi: f64| {
            if value.is_finite() && (lo..=hi).contains(&value) {
                Ok(())
            } else {
                Err(Error::invalid_argument(
                    "tognet detector config",
                    format!("{name} must be in [{lo}, {hi}] m, got {value}"),
                ))
            }
        };
        in_range("push_deeper", config.push_deeper, 0.0, 0.05)?;
        if let Some(reach) = config.fit_depth {
            in_range("fit_depth", reach, 0.0, 0.05)?;
        }
        in_range("output_depth", config.output_depth, 0.005, 0.05)?;
        if !(config.context.is_finite() && config.context >= 0.0) {
            return Err(Error::invalid_argument(
                "tognet detector config",
                format!("context must be >= 0 m, got {}", config.context),
            ));
        }
        Ok(Self { net, config })
    }

    /// The shipped network ([`TogNet::pretrained`]) with the default settings.
    pub fn pretrained() -> Result<Self> {
        Self::new(TogNet::pretrained()?, TogNetDetectorConfig::default())
    }

    /// The network.
    pub fn net(&self) -> &TogNet {
        &self.net
    }

    /// The settings.
    pub fn config(&self) -> &TogNetDetectorConfig {
        &self.config
    }

    /// The K region centres for `target`: its seeds first, then farthest-point samples of
    /// its points (starting nearest to the first seed, or the centroid).
    pub fn region_centres(&self, frame: &RgbdFrame, target: &Target) -> Result<Vec<Point3<f64>>> {
        if target.seeds.len() >= self.config.num_regions {
            return Ok(self.region_centres_from(target, &[]));
        }
        let cloud = PointCloud::from_frame_masked(frame, &target.mask)?;
        Ok(self.region_centres_from(target, cloud.points()))
    }

    /// [`Self::region_centres`] over the target's already-lifted `points`.
    fn region_centres_from(&self, target: &Target, points: &[Point3<f64>]) -> Vec<Point3<f64>> {
        let k = self.config.num_regions;
        let mut centres: Vec<Point3<f64>> = target.seeds.iter().take(k).copied().collect();
        if centres.len() < k {
            let extra = sample_region_centres(points, k, centres.first());
            for p in extra {
                if centres.len() == k {
                    break;
                }
                if !centres.contains(&p) {
                    centres.push(p);
                }
            }
        }
        centres
    }

    /// The filter over the scene around `centres` ([`TogNetDetectorConfig::context`]).
    fn collision_filter(
        frame: &RgbdFrame,
        centres: &[Point3<f64>],
        params: CollisionParams,
        context: f64,
    ) -> Result<CollisionFilter> {
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = -lo;
        for c in centres {
            lo = lo.inf(c);
            hi = hi.sup(c);
        }
        let m = context;
        // Every STRIDE-th pixel of the rectangle that can see the box (the centres'
        // footprint grown by the margin at the box's nearest depth): at TOGNet's working
        // distances that is ~2 mm between points, finer than the filter's 4 mm voxels.
        const STRIDE: usize = 3;
        let k = frame.intrinsics();
        let (w, h) = frame.size();
        let grow = m * k.fx.max(k.fy) / (lo.z - m).max(0.05);
        let (mut u0, mut v0) = (f64::INFINITY, f64::INFINITY);
        let (mut u1, mut v1) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for px in centres.iter().filter_map(|c| k.project(c)) {
            (u0, v0) = (u0.min(px.x), v0.min(px.y));
            (u1, v1) = (u1.max(px.x), v1.max(px.y));
        }
        let mut near = Vec::new();
        if u0.is_finite() {
            let span = |a: f64, b: f64, n: u32| {
                let top = f64::from(n - 1);
                (a.clamp(0.0, top) as u32)..=(b.clamp(0.0, top) as u32)
            };
            for v in span(v0 - grow, v1 + grow, h).step_by(STRIDE) {
                for u in span(u0 - grow, u1 + grow, w).step_by(STRIDE) {
                    if let Some(p) = frame.point_at(u, v)
                        && (0..3).all(|i| p[i] >= lo[i] - m && p[i] <= hi[i] + m)
                    {
                        near.push(p);
                    }
                }
            }
        }
        let mut filter = CollisionFilter::new(&near, params)?;
        if let Some(plane) = fit_dominant_plane(&near, &PlaneParams::default()) {
            filter = filter.with_support(plane, &near);
        }
        Ok(filter.with_visibility(frame.depth().clone(), *frame.intrinsics()))
    }
}

impl GraspDetector for TogNetDetector {
    fn name(&self) -> &str {
        "tognet"
    }

    #[tracing::instrument(name = "tognet_detect", skip_all, fields(mask_pixels = target.mask.count()))]
    fn detect(&self, frame: &RgbdFrame, target: &Target) -> Result<GraspSet> {
        let span = tracing::trace_span!("target_cloud").entered();
        target.validate_for(frame)?;
        // the target's observed points, for the centres and for fit_width
        let cloud = PointCloud::from_frame_masked(frame, &target.mask)?;
        let centres = self.region_centres_from(target, cloud.points());
        drop(span);
        if centres.is_empty() {
            return Ok(GraspSet::new());
        }
        // the filter's scene is built on another thread while the patches are cut and
        // the network runs
        let (preds, filter) = std::thread::scope(|scope| {
            let (centres, context) = (&centres, self.config.context);
            let filter = self.config.collision.map(|params| {
                scope.spawn(move || {
                    let _span = tracing::trace_span!("filter_scene").entered();
                    Self::collision_filter(frame, centres, params, context)
                })
            });
            let preds = tracing::trace_span!("crop")
                .in_scope(|| crop_patches(frame, centres, &self.net.config().patch))
                .and_then(|patches| {
                    tracing::trace_span!("infer").in_scope(|| self.net.infer(&patches))
                });
            let filter = filter.map(|handle| {
                handle
                    .join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
            });
            (preds, filter)
        });
        let preds = preds?;
        let filter = filter.transpose()?;
        let max_width = self
            .config
            .collision
            .map_or(0.1, |c| c.gripper.max_width.min(0.1));
        let mut grasps = decode_regions(
            &preds,
            &centres,
            self.net.config(),
            self.config.per_region,
            max_width,
        )?;
        grasps.retain(|g| g.score >= self.config.min_score);
        let gripper = self
            .config
            .collision
            .map_or_else(GripperModel::robotiq_2f85, |c| c.gripper);
        let index = (self.config.fit_width.is_some() || self.config.fit_depth.is_some())
            .then(|| fit_index(cloud.points()));
        let fit = |g: &Grasp| match (self.config.fit_width, &index) {
            (Some(margin), Some(index)) => fit_width_of(g, index, &gripper, margin, 3),
            _ => *g,
        };
        let push = self.config.push_deeper;
        let candidates: Vec<Grasp> = grasps.iter().copied().collect();
        // a variant that no narrowing can free is ruled out before fit_width runs (the
        // same grasps come out, cheaper)
        let free = |v: Grasp| match &filter {
            Some(filter) if filter.rules_out_narrower(&v) => None,
            Some(filter) => Some(fit(&v)).filter(|f| filter.is_free(f)),
            None => Some(fit(&v)),
        };
        // what NMS keeps, with the index of its candidate; with the filter, collisions
        // before NMS: a cluster whose best member collides keeps its best free one (as
        // the antipodal baselines do)
        let kept: Vec<(usize, Grasp)> = if let Some(filter) = &filter {
            // a second pass over every variant with the full report: its own target, so
            // that tracing the phases' spans does not turn it on (and time it)
            if tracing::enabled!(target: FILTER_REPORT, tracing::Level::DEBUG) {
                let reports: Vec<_> = candidates
                    .iter()
                    .flat_map(|g| push_variants(*g, push).map(|v| fit(&v)))
                    .map(|v| filter.check(&v))
                    .collect();
                let count = |f: fn(&crate::CollisionReport) -> bool| {
                    reports.iter().filter(|r| f(r)).count()
                };
                tracing::debug!(
                    target: FILTER_REPORT,
                    candidates = candidates.len(),
                    variants = reports.len(),
                    free = count(|r| r.is_free()),
                    collides = count(|r| r.collides),
                    empty = count(|r| r.empty),
                    below_support = count(|r| r.below_support),
                    hidden = count(|r| r.hidden),
                    "collision filter"
                );
            }
            // the deepest free variant of each, through NMS (fit_width changes only the
            // width)
            let _span = tracing::trace_span!("free_nms").entered();
            free_nms(
                &candidates,
                &self.config.nms,
                self.config.max_grasps,
                |g| push_variants(*g, push).collect(),
                free,
            )
        } else {
            let fitted: Vec<Grasp> = candidates.iter().map(fit).collect();
            nms_indices(&fitted, &self.config.nms)
                .into_iter()
                .map(|i| (i, fitted[i]))
                .collect()
        };
        // fit_depth on what NMS kept (a few dozen grasps, not every candidate): each
        // moved as far as it needs, or to the deepest free of its variants short of its
        // kept pose, its width fitted again from its decoded one; else its kept pose
        // (free: the last variant, not tested again)
        let mut grasps: GraspSet = kept
            .into_iter()
            .map(|(i, g)| match (self.config.fit_depth, &index) {
                (Some(margin), Some(index)) => {
                    let base = Grasp {
                        width: candidates[i].width,
                        ..g
                    };
                    let need = fit_depth_push(&base, index, &gripper, margin, 3);
                    push_variants(base, need)
                        .take(push_steps(need))
                        .find_map(free)
                        .unwrap_or(g)
                }
                _ => g,
            })
            .collect();
        grasps.sort_by_score();
        // at the default depth this moves nothing
        Ok(grasps
            .top_k(self.config.max_grasps)
            .iter()
            .map(|g| at_depth(g, self.config.output_depth))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Vector3};

    fn grasp(width: f64) -> Grasp {
        // approach +x, closing +y, grasp point at the origin
        Grasp::from_pose(&Isometry3::identity(), width, 0.02, 1.0)
    }

    /// Predictions built by hand (another backend's outputs) are checked before use.
    #[test]
    fn malformed_predictions_are_errors() {
        let cells = THETA_BINS * NUM_ANCHORS;
        let good = RegionPredictions {
            len: 1,
            theta_prob: vec![1.0 / 6.0; THETA_BINS],
            theta_residual: vec![0.0; THETA_BINS],
            anchor_prob: vec![0.5; cells],
            anchor_reg: vec![0.0; 4 * cells],
        };
        let centre = [Point3::new(0.0, 0.0, 0.5)];
        let config = TogNetConfig::default();
        let got = decode_regions(&good, &centre, &config, 5, 0.085).expect("well formed");
        assert!(!got.is_empty());
        let short = RegionPredictions {
            anchor_reg: vec![0.0; 4],
            ..good.clone()
        };
        let err = decode_regions(&short, &centre, &config, 5, 0.085).expect_err("short");
        assert!(err.to_string().contains("anchor_reg"), "{err}");
        for bad in [f64::NAN, -0.01, 0.0] {
            let err = decode_regions(&good, &centre, &config, 5, bad).expect_err("max_width");
            assert!(err.to_string().contains("max_width"), "{err}");
        }
        let wrong = TogNetConfig {
            max_offset: -0.02,
            ..TogNetConfig::default()
        };
        assert!(decode_regions(&good, &centre, &wrong, 5, 0.085).is_err());
    }

    #[test]
    fn free_nms_keeps_what_filtering_then_nms_keeps() {
        use crate::nms::nms_indices;
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let nms = NmsParams::default();
        for round in 0..40 {
            let candidates: Vec<Grasp> = (0..120)
                .filter_map(|_| {
                    let mut g = Grasp::from_axes(
                        &Point3::new(
                            rng.random_range(-0.05..0.05),
                            rng.random_range(-0.05..0.05),
                            0.5,
                        ),
                        &nalgebra::Vector3::new(
                            rng.random_range(-0.5..0.5),
                            rng.random_range(-0.5..0.5),
                            1.0,
                        ),
                        &nalgebra::Vector3::new(
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                            0.0,
                        ),
                        0.05,
                        0.02,
                        // coarse scores, so that ties occur
                        f64::from(rng.random_range(0u8..20)) / 20.0,
                    )?;
                    g.object_id = rng.random_range(0..1000);
                    Some(g)
                })
                .collect();
            // a candidate's variants: itself, or also moved two and four steps along its
            // approach; "free" on a fixed subset of (candidate, depth), narrowing the
            // width
            let moves = round % 2 == 1;
            let variants = |g: &Grasp| -> Vec<Grasp> {
                let steps = if moves { 2 } else { 0 };
                (0..=steps)
                    .rev()
                    .map(|k| {
                        let mut v = *g;
                        v.translation += 2.0 * PUSH_STEP * f64::from(k) * g.approach();
                        v.object_id = g.object_id * 3 + k;
                        v
                    })
                    .collect()
            };
            let free = |v: Grasp| {
                (v.object_id % 7 < 4).then(|| {
                    let mut f = v;
                    f.width = 0.04;
                    f
                })
            };
            let filtered: Vec<Grasp> = candidates
                .iter()
                .filter_map(|g| variants(g).into_iter().find_map(free))
                .collect();
            let mut reference: Vec<Grasp> = nms_indices(&filtered, &nms)
                .into_iter()
                .map(|i| filtered[i])
                .collect();
            reference.truncate(7);
            let got: Vec<Grasp> = free_nms(&candidates, &nms, 7, variants, free)
                .into_iter()
                .map(|(_, g)| g)
                .collect();
            assert_eq!(got, reference, "round {round}");
            assert!(!got.is_empty());
        }
    }

    #[test]
    fn fit_width_narrows_to_the_points_between_the_jaws() {
        let gripper = GripperModel::robotiq_2f85();
        // an object spanning y in [-0.02, 0.015] between the jaws (x from 0 back to
        // -0.04), a neighbour's point beyond the finger at y = 0.06 and one behind the
        // fingers' base
        let mut points: Vec<Point3<f64>> = (0..=35)
            .flat_map(|i| {
                (0..5).map(move |k| Point3::new(-0.01 * k as f64, -0.02 + 0.001 * i as f64, 0.0))
            })
            .collect();
        points.push(Point3::new(0.0, 0.06, 0.0));
        points.push(Point3::new(-0.08, 0.0, 0.0));
        let set: GraspSet = [grasp(0.08), grasp(0.03)].into_iter().collect();
        let out = fit_width(&set, &points, &gripper, 0.01, 3);
        let w: Vec<f64> = out.iter().map(|g| g.width).collect();
        // the points are fitted as FIT_VOXEL voxels: the farthest moves by at most a
        // voxel's diagonal, the width by twice that
        let exact = 2.0 * 0.02 + 0.01;
        let slack = 2.0 * FIT_VOXEL * 3f64.sqrt();
        assert!((w[0] - exact).abs() <= slack && w[0] < 0.08, "{w:?}");
        // never widened: the points reach 1.5 cm inside a 3 cm opening
        assert!((w[1] - 0.03).abs() < 1e-12, "{w:?}");
        // pose, depth and score are untouched
        assert_eq!(out.as_slice()[0].translation, Vector3::zeros());
        assert_eq!(out.as_slice()[0].depth, 0.02);
        assert_eq!(out.as_slice()[0].score, 1.0);
    }

    #[test]
    fn fit_width_skips_only_cells_that_hold_no_closing_point() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
        let gripper = GripperModel::robotiq_2f85();
        // a dense noisy slab with a bump, like the visible side of an object
        let points: Vec<Point3<f64>> = (0..20_000)
            .map(|_| {
                let (x, y) = (rng.random_range(-0.06..0.06), rng.random_range(-0.06..0.06));
                let bump = if x * x + y * y < 0.03 * 0.03 {
                    -0.02
                } else {
                    0.0
                };
                Point3::new(x, y, 0.5 + bump + rng.random_range(-0.004..0.004))
            })
            .collect();
        let index = SpatialHash::new(points.clone(), FIT_CELL);
        let (mut fitted, mut kept) = (0, 0);
        for _ in 0..300 {
            let unit = |rng: &mut rand_chacha::ChaCha8Rng| {
                Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                )
            };
            // some beside the slab or above it, where the jaws hold too few points
            let centre = Point3::new(
                rng.random_range(-0.12..0.12),
                rng.random_range(-0.12..0.12),
                rng.random_range(0.44..0.52),
            );
            let Some(g) = Grasp::from_axes(
                &centre,
                &unit(&mut rng),
                &unit(&mut rng),
                rng.random_range(0.01..0.085),
                rng.random_range(0.0..0.04),
                1.0,
            ) else {
                continue;
            };
            // every point, no index
            let closing = gripper.boxes(g.width, g.depth).closing;
            let inside: Vec<f64> = points
                .iter()
                .map(|p| Point3::from(g.rotation.transpose() * (p - g.point())))
                .filter(|q| closing.contains(q))
                .map(|q| q.y.abs())
                .collect();
            let want = if inside.len() >= 3 {
                let reach = inside.iter().copied().fold(0.0, f64::max);
                (2.0 * reach + 0.01).min(g.width)
            } else {
                g.width
            };
            let got = fit_width_of(&g, &index, &gripper, 0.01, 3);
            assert_eq!(got.width, want, "{g:?}");
            // the same points, not only the same farthest one
            let mut seen = Vec::new();
            for_each_between_jaws(&g, &closing, &index, |q| seen.push(q.y.abs()));
            let mut all = inside.clone();
            all.sort_by(f64::total_cmp);
            seen.sort_by(f64::total_cmp);
            assert_eq!(seen, all, "{g:?}");
            if inside.len() >= 3 {
                fitted += 1;
            } else {
                kept += 1;
            }
        }
        // both outcomes were exercised
        assert!(fitted > 50 && kept > 20, "fitted {fitted}, kept {kept}");
    }

    #[test]
    fn fit_width_keeps_a_grasp_with_too_few_points() {
        let gripper = GripperModel::robotiq_2f85();
        let points = [Point3::new(0.0, 0.001, 0.0), Point3::new(0.0, -0.001, 0.0)];
        let set: GraspSet = std::iter::once(grasp(0.07)).collect();
        let out = fit_width(&set, &points, &gripper, 0.01, 3);
        assert_eq!(out.as_slice()[0], set.as_slice()[0]);
    }

    #[test]
    fn push_variants_run_deepest_first_in_steps() {
        let g = grasp(0.05);
        let xs: Vec<f64> = push_variants(g, 0.012).map(|v| v.translation.x).collect();
        // approach +x: 10, 5 and 0 mm farther (12 mm is not a whole step)
        assert_eq!(xs.len(), 3, "{xs:?}");
        for (x, want) in xs.iter().zip([0.01, 0.005, 0.0]) {
            assert!((x - want).abs() < 1e-12, "{xs:?}");
        }
        let only: Vec<Grasp> = push_variants(g, 0.0).collect();
        assert_eq!(only, vec![g]);
    }

    #[test]
    fn fit_depth_pushes_the_fingertips_past_the_widest_section() {
        let gripper = GripperModel::robotiq_2f85();
        // the grasp point at 0, the fingertips at 0.02 along +x, the jaws 6 cm apart;
        // an object 2 cm across the jaws from x = 0 to `step`, 5 cm across from there
        // to 0.05 (the band ends 3 cm past the fingertips)
        let object = |step: f64| -> SpatialHash {
            let mut points = Vec::new();
            for i in 0..=50 {
                let x = 0.001 * f64::from(i);
                let half = if x < step { 0.01 } else { 0.025 };
                for j in 0..=10 {
                    points.push(Point3::new(
                        x,
                        -half + 2.0 * half * f64::from(j) / 10.0,
                        0.0,
                    ));
                }
            }
            fit_index(&points)
        };
        let g = grasp(0.06);
        let push = |step: f64, margin: f64| fit_depth_push(&g, &object(step), &gripper, margin, 3);
        // widest from 17.5 mm on: 1 cm past it wants 7.5 mm more, a step and a half
        // (the section is found to a slice), rounded up to two steps
        assert!(
            (push(0.0175, 0.01) - 0.01).abs() < 1e-12,
            "{}",
            push(0.0175, 0.01)
        );
        // the fingertips are already 7.5 mm past it
        assert_eq!(push(0.0125, 0.0), 0.0);
        // widest from the near face (a box): nothing to do at 1 cm
        assert_eq!(push(0.0, 0.01), 0.0);
        // widest 4.5 cm out: never more than MAX_FIT_PUSH
        assert_eq!(push(0.045, 0.01), MAX_FIT_PUSH);
        // too few points in the band: left alone
        let sparse = fit_index(&[Point3::new(0.04, 0.02, 0.0), Point3::new(0.04, -0.02, 0.0)]);
        assert_eq!(fit_depth_push(&g, &sparse, &gripper, 0.01, 3), 0.0);
    }

    #[cfg(feature = "conformance")]
    #[test]
    fn fit_depth_only_moves_grasps_along_their_approach_and_refuses_bad_values() {
        let scene = crate::conformance::fixture::fixture_scene();
        // no suppression, so that both runs return the same candidates in the same order
        let nms = NmsParams {
            translation: 0.0,
            rotation: 0.0,
            symmetric: false,
        };
        let detector = |fit_depth: Option<f64>, collision: Option<CollisionParams>| {
            TogNetDetector::new(
                TogNet::pretrained().expect("shipped weights"),
                TogNetDetectorConfig {
                    fit_depth,
                    collision,
                    nms,
                    ..TogNetDetectorConfig::default()
                },
            )
            .expect("detector")
        };
        let run = |fit_depth: Option<f64>, collision: Option<CollisionParams>| {
            detector(fit_depth, collision)
                .detect(&scene.frame, &scene.target)
                .expect("detect")
        };
        // without the filter every grasp keeps its orientation and score and moves only
        // along its approach, never back, by whole steps up to MAX_FIT_PUSH
        let (plain, deep) = (run(None, None), run(Some(0.04), None));
        assert!(!plain.is_empty());
        assert_eq!(plain.len(), deep.len());
        let mut moved = 0;
        for (a, b) in plain.iter().zip(deep.iter()) {
            assert_eq!(
                (a.score, a.rotation, a.depth),
                (b.score, b.rotation, b.depth)
            );
            let along = (b.translation - a.translation).dot(&a.approach());
            let off = (b.translation - a.translation - along * a.approach()).norm();
            assert!(off < 1e-12, "moved off the approach by {off}");
            let steps = along / PUSH_STEP;
            assert!(
                (steps - steps.round()).abs() < 1e-9 && along >= 0.0,
                "{along}"
            );
            assert!(along <= MAX_FIT_PUSH + 1e-12, "{along}");
            moved += usize::from(along > 0.0);
        }
        assert!(
            moved > 0,
            "a 4 cm reach moved none of {} grasps",
            plain.len()
        );
        // with the filter, every returned grasp is free
        let params = CollisionParams::default();
        let filtered = run(Some(0.04), Some(params));
        assert!(!filtered.is_empty());
        let centres = detector(None, None)
            .region_centres(&scene.frame, &scene.target)
            .expect("centres");
        let filter =
            TogNetDetector::collision_filter(&scene.frame, &centres, params, 0.15).expect("filter");
        assert!(filtered.iter().all(|g| filter.is_free(g)));
        for bad in [-0.01, 0.06, f64::NAN] {
            let config = TogNetDetectorConfig {
                fit_depth: Some(bad),
                ..TogNetDetectorConfig::default()
            };
            assert_refused(config, "fit_depth");
        }
    }

    /// `config` must be refused with an error that names `field`.
    fn assert_refused(config: TogNetDetectorConfig, field: &str) {
        let err = TogNetDetector::new(TogNet::pretrained().expect("shipped weights"), config)
            .expect_err("out of range");
        assert!(err.to_string().contains(field), "{err}");
    }

    #[test]
    fn push_deeper_out_of_range_is_refused() {
        for bad in [-0.005, 0.06, f64::NAN] {
            let config = TogNetDetectorConfig {
                push_deeper: bad,
                ..TogNetDetectorConfig::default()
            };
            assert_refused(config, "push_deeper");
        }
    }

    #[cfg(feature = "conformance")]
    #[test]
    fn output_depth_keeps_the_contact_lines_and_refuses_bad_values() {
        use approx::assert_relative_eq;
        let scene = crate::conformance::fixture::fixture_scene();
        let run = |output_depth: f64| {
            TogNetDetector::new(
                TogNet::pretrained().expect("shipped weights"),
                TogNetDetectorConfig {
                    output_depth,
                    ..TogNetDetectorConfig::default()
                },
            )
            .expect("detector")
            .detect(&scene.frame, &scene.target)
            .expect("detect")
        };
        let (at_2, at_4) = (run(GRASP_DEPTH), run(0.04));
        assert!(!at_2.is_empty());
        assert_eq!(at_2.len(), at_4.len());
        for (a, b) in at_2.iter().zip(at_4.iter()) {
            assert_eq!(b.depth, 0.04);
            assert_relative_eq!(a.contact_center(), b.contact_center(), epsilon = 1e-12);
            assert_relative_eq!(
                a.translation - b.translation,
                0.02 * a.approach(),
                epsilon = 1e-12
            );
            assert_eq!(
                (a.score, a.width, a.rotation),
                (b.score, b.width, b.rotation)
            );
        }
        for bad in [0.0, 0.06, f64::NAN] {
            let config = TogNetDetectorConfig {
                output_depth: bad,
                ..TogNetDetectorConfig::default()
            };
            assert_refused(config, "output_depth");
        }
    }

    #[test]
    fn a_negative_fit_width_margin_is_refused() {
        let err = TogNetDetector::new(
            TogNet::pretrained().expect("shipped weights"),
            TogNetDetectorConfig {
                fit_width: Some(-0.01),
                ..TogNetDetectorConfig::default()
            },
        )
        .expect_err("a negative margin");
        assert!(err.to_string().contains("fit_width"), "{err}");
    }
}
