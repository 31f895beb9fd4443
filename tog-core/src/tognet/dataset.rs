//! The region-focal dataset (the paper's Sec. "Region-focal Dataset Generation"): from one
//! view of a scene and its 6-DoF labels, region centres are drawn from the graspable-area
//! heatmap ([`super::centers`]), a 64 × 64 × 6 patch is cropped around each
//! ([`crate::patch`]), and the labels within `radius` (2 cm) of the centre are kept in the
//! region's local frame ([`super::representation`]).
//!
//! Labels are first moved to one grasp depth, [`GRASP_DEPTH`]: graspnet's depth slides the
//! gripper along its approach with the contact line fixed at `t + depth·approach`, so a
//! label of depth `d` becomes the same contact with `t' = t + (d − 0.02)·approach`. The
//! network then predicts one grasp point per (θ, γ, β), not four depths of it.
//!
//! [`HeadTargets::encode`] turns a region's labels into the heads' targets with the
//! model's (γ, β) anchors; it runs when a shard is loaded for training, so the anchors,
//! which belong to the model and are refined from the training labels, are not baked into
//! the shards. [`RegionShard`] is the on-disk form (one numpy `.npz` per scene).

use std::path::Path;

use nalgebra::{Point3, Rotation3, Vector3};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::centers::{CenterParams, graspable_heatmap, sample_centers};
use super::representation::{
    ANCHORS_PER_AXIS, LocalGrasp, OrientationAnchors, THETA_BINS, encode, rotation_of, theta_to_bin,
};
use crate::error::{Error, Result};
use crate::frame::RgbdFrame;
use crate::grasp::{Grasp, GraspSet};
use crate::io::npz::{NpyArray, NpyData, read_npz_arrays, write_npz};
use crate::patch::{PATCH_CHANNELS, PatchParams, crop_patches};

/// The graspnet depth every label is moved to, and every prediction decoded with, metres.
pub const GRASP_DEPTH: f64 = 0.02;
/// Number of (γ, β) anchors.
pub const NUM_ANCHORS: usize = ANCHORS_PER_AXIS * ANCHORS_PER_AXIS;
/// Width of the regression targets, metres: `ln(w / WIDTH_SCALE)` is regressed.
pub const WIDTH_SCALE: f64 = 0.06;
/// Values per label row of a shard: `dx, dy, dz, θ, β, γ, width, score`.
pub const LABEL_COLS: usize = 8;

/// The same grasp (same contact line) at graspnet depth [`GRASP_DEPTH`].
pub fn at_grasp_depth(g: &Grasp) -> Grasp {
    at_depth(g, GRASP_DEPTH)
}

/// The same grasp (same contact line, `t + depth · approach`: the fingertips stay where
/// they are) at graspnet depth `depth`. The grasp point moves back along the approach by
/// the change of depth; for graspnet's gripper model, whose palm is 2 cm behind the grasp
/// point, the fingers grow by as much.
pub fn at_depth(g: &Grasp, depth: f64) -> Grasp {
    let mut out = *g;
    out.translation += (g.depth - depth) * g.approach();
    out.depth = depth;
    out
}

/// How regions are drawn from a view.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RegionParams {
    /// Labels farther than this from the centre are dropped, metres (the paper's `r`).
    pub radius: f64,
    /// At most this many regions per view (a seeded random subset of the grid centres).
    pub max_per_view: usize,
    /// The heatmap and its grid sampling.
    pub centers: CenterParams,
    /// The patch crop.
    pub patch: PatchParams,
}

impl Default for RegionParams {
    fn default() -> Self {
        Self {
            radius: 0.02,
            max_per_view: 128,
            centers: CenterParams::default(),
            patch: PatchParams::default(),
        }
    }
}

/// A label in a region's frame, with its quality (`1.1 − μ`, higher is better).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegionLabel {
    /// The grasp relative to the region centre.
    pub grasp: LocalGrasp,
    /// `1.1 − μ` of the label.
    pub score: f64,
}

impl RegionLabel {
    fn to_row(self) -> [f32; LABEL_COLS] {
        let g = self.grasp;
        [
            g.offset.x as f32,
            g.offset.y as f32,
            g.offset.z as f32,
            g.theta as f32,
            g.beta as f32,
            g.gamma as f32,
            g.width as f32,
            self.score as f32,
        ]
    }

    fn from_row(r: &[f32]) -> Self {
        let v = |i: usize| f64::from(r[i]);
        Self {
            grasp: LocalGrasp {
                offset: Vector3::new(v(0), v(1), v(2)),
                theta: v(3),
                beta: v(4),
                gamma: v(5),
                width: v(6),
            },
            score: v(7),
        }
    }
}

/// The labels (already at [`GRASP_DEPTH`]) whose grasp point is within `radius` of
/// `center`, in the region frame (so every offset is within ±`radius` per axis, the
/// network's largest offset). Labels that have no representation (approach towards the
/// camera) are skipped.
pub fn region_labels(labels: &[Grasp], center: &Point3<f64>, radius: f64) -> Vec<RegionLabel> {
    let r2 = radius * radius;
    labels
        .iter()
        .filter(|g| (g.translation - center.coords).norm_squared() <= r2)
        .filter_map(|g| {
            encode(g, center, radius).map(|grasp| RegionLabel {
                grasp,
                score: g.score,
            })
        })
        .collect()
}

/// The regions of one view: patches and, per patch, its labels.
#[derive(Clone, Debug)]
pub struct RegionView {
    /// `[K, 6, S, S]` patches (see [`crate::patch::PatchBatch`]).
    pub patches: crate::patch::PatchBatch,
    /// Labels of each patch, same order as the patches.
    pub labels: Vec<Vec<RegionLabel>>,
}

/// Draws the regions of one view: heatmap of `labels` (camera frame, any depth), grid
/// centres, a random subset of at most `max_per_view` of them (seeded), patches and
/// region labels. A view without labels gives no region.
pub fn region_view(
    frame: &RgbdFrame,
    labels: &GraspSet,
    params: &RegionParams,
    seed: u64,
) -> Result<RegionView> {
    if !(params.radius > 0.0 && params.radius.is_finite()) {
        return Err(Error::invalid_argument(
            "region params",
            format!("radius must be > 0 m, got {}", params.radius),
        ));
    }
    let moved: Vec<Grasp> = labels.iter().map(at_grasp_depth).collect();
    let moved_set = GraspSet::from(moved.clone());
    let heat = graspable_heatmap(frame, &moved_set, &params.centers)?;
    let mut centers = sample_centers(frame, &heat, &params.centers)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    centers.shuffle(&mut rng);
    centers.truncate(params.max_per_view);
    let patches = crop_patches(frame, &centers, &params.patch)?;
    let labels = centers
        .iter()
        .map(|c| region_labels(&moved, c, params.radius))
        .collect();
    Ok(RegionView { patches, labels })
}

/// The heads' targets of one region (see the crate README for the losses that use them).
///
/// Orientation and position targets are per θ bin and anchor, `cell = bin · 49 + anchor`
/// with `anchor = γ_index + 7 · β_index`: the fine heads are conditioned on θ's bin.
#[derive(Clone, Debug, PartialEq)]
pub struct HeadTargets {
    /// Share of the labels' quality in each θ bin (sums to 1; all 0 without labels).
    pub theta_dist: [f32; THETA_BINS],
    /// Quality-weighted mean residual of each bin's labels, bin widths.
    pub theta_residual: [f32; THETA_BINS],
    /// 1 where the bin holds a label.
    pub theta_mask: [f32; THETA_BINS],
    /// Soft multi-label target per cell: `max exp(−d²/2σ²)` over the bin's labels, `d`
    /// the angle between the anchor's and the label's `Rz(γ)·Ry(β)`.
    pub anchor_soft: Vec<f32>,
    /// Per cell: `Δx, Δy, Δz` ÷ 2 cm and `ln(w / 6 cm)` of the best label nearest to the
    /// cell's anchor.
    pub anchor_reg: Vec<f32>,
    /// 1 where a label's nearest anchor is the cell's.
    pub anchor_mask: Vec<f32>,
}

/// Which of a cell's equally scored labels gives the cell's position target.
///
/// The shards keep graspnet's label order, in which the depth runs fastest, so the first
/// of a grasp point's equally scored labels is its shallowest: after the move to
/// [`GRASP_DEPTH`] its grasp point lies farthest back along the approach, and the fingers
/// overlap the object least. Not in the paper.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelTies {
    /// The first in the shard's order (the shipped weights were trained so).
    #[default]
    First,
    /// The one whose grasp point lies farthest along its own approach from the region
    /// centre (`Δt · approach` largest): the fingertips deepest.
    Deepest,
}

impl std::fmt::Display for LabelTies {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::First => "first",
            Self::Deepest => "deepest",
        })
    }
}

impl std::str::FromStr for LabelTies {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "first" => Ok(Self::First),
            "deepest" => Ok(Self::Deepest),
            other => Err(Error::invalid_argument(
                "label ties",
                format!("expected `first` or `deepest`, got `{other}`"),
            )),
        }
    }
}

/// Scores closer than this are equal for [`LabelTies`] (the shards store them as f32;
/// graspnet's scores are `1.1 − μ` with μ in steps of 0.1).
const SCORE_TIE: f64 = 1e-6;

/// σ of the anchors' soft labels, radians (half the initial anchor spacing, 12.9°).
pub const ANCHOR_SIGMA: f64 = std::f64::consts::PI / 14.0;

fn orientation(gamma: f64, beta: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), gamma)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), beta)
}

/// `a.angle_to(b)` from the trace of `b · aᵀ` alone, its diagonal summed in the order
/// nalgebra's product sums it: the same value bit for bit, at a third of the
/// multiplications, and 0 where rounding puts the cosine past 1 (`angle_to` gives NaN
/// there, which the soft labels' `max` would skip).
fn angle_between(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    let (a, b) = (a.matrix(), b.matrix());
    let diag = |i: usize| b[(i, 0)] * a[(i, 0)] + b[(i, 1)] * a[(i, 1)] + b[(i, 2)] * a[(i, 2)];
    ((diag(0) + diag(1) + diag(2) - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
}

impl HeadTargets {
    /// Cells of the orientation and position targets.
    pub const CELLS: usize = THETA_BINS * NUM_ANCHORS;

    /// The targets of a region with `labels`, for the model's `anchors` and largest
    /// offset `max_offset` (metres; the offsets are regressed as `Δt / max_offset`); ties
    /// between a cell's best labels go to the first ([`LabelTies::First`]).
    pub fn encode(labels: &[RegionLabel], anchors: &OrientationAnchors, max_offset: f64) -> Self {
        Self::encode_with(labels, anchors, max_offset, LabelTies::First)
    }

    /// [`HeadTargets::encode`] with the choice between a cell's equally scored labels.
    pub fn encode_with(
        labels: &[RegionLabel],
        anchors: &OrientationAnchors,
        max_offset: f64,
        ties: LabelTies,
    ) -> Self {
        let mut t = Self {
            theta_dist: [0.0; THETA_BINS],
            theta_residual: [0.0; THETA_BINS],
            theta_mask: [0.0; THETA_BINS],
            anchor_soft: vec![0.0; Self::CELLS],
            anchor_reg: vec![0.0; Self::CELLS * 4],
            anchor_mask: vec![0.0; Self::CELLS],
        };
        if labels.is_empty() {
            return t;
        }
        let anchor_rot: Vec<Rotation3<f64>> = (0..NUM_ANCHORS)
            .map(|a| {
                let (g, b) = anchors.angles(a).expect("anchor index < 49");
                orientation(g, b)
            })
            .collect();
        let mut weight = [0.0f64; THETA_BINS];
        let mut residual = [0.0f64; THETA_BINS];
        let mut best_score = vec![f64::NEG_INFINITY; Self::CELLS];
        let mut best_reach = vec![f64::NEG_INFINITY; Self::CELLS];
        let two_s2 = 2.0 * ANCHOR_SIGMA * ANCHOR_SIGMA;
        for l in labels {
            let g = &l.grasp;
            let (bin, res) = theta_to_bin(g.theta);
            let w = l.score.max(1e-3);
            weight[bin] += w;
            residual[bin] += w * res;
            let rot = orientation(g.gamma, g.beta);
            for (a, ra) in anchor_rot.iter().enumerate() {
                let d = angle_between(ra, &rot);
                let soft = (-(d * d) / two_s2).exp() as f32;
                let cell = bin * NUM_ANCHORS + a;
                t.anchor_soft[cell] = t.anchor_soft[cell].max(soft);
            }
            let cell = bin * NUM_ANCHORS + anchors.index_of(g.gamma, g.beta);
            let (better, reach) = match ties {
                LabelTies::First => (l.score > best_score[cell], 0.0),
                LabelTies::Deepest => {
                    let approach = rotation_of(g.theta, g.beta, g.gamma).column(0).into_owned();
                    let reach = g.offset.dot(&approach);
                    let best = best_score[cell];
                    let better = l.score > best + SCORE_TIE
                        || (l.score >= best - SCORE_TIE && reach > best_reach[cell]);
                    (better, reach)
                }
            };
            if better {
                best_score[cell] = best_score[cell].max(l.score);
                best_reach[cell] = reach;
                let o = g.offset / max_offset;
                let width = g.width.max(1e-3) / WIDTH_SCALE;
                t.anchor_reg[cell * 4..cell * 4 + 4].copy_from_slice(&[
                    o.x as f32,
                    o.y as f32,
                    o.z as f32,
                    width.ln() as f32,
                ]);
                t.anchor_mask[cell] = 1.0;
            }
        }
        let total: f64 = weight.iter().sum();
        for b in 0..THETA_BINS {
            if weight[b] > 0.0 {
                t.theta_dist[b] = (weight[b] / total) as f32;
                t.theta_residual[b] = (residual[b] / weight[b]) as f32;
                t.theta_mask[b] = 1.0;
            }
        }
        t
    }
}

/// Regions of many views as stored on disk: one numpy `.npz` with
/// - `rgb` `[N, 3, S, S]` u8, `xyz` `[N, 3, S, S]` f32 (the patch channels, see
///   [`crate::patch`]), `valid` `[N, S, S]` bool;
/// - `centers` `[N, 3]` f64, camera frame; `source` `[N, 2]` i32: scene id, view;
/// - `labels` `[M, 8]` f32 rows `dx, dy, dz, θ, β, γ, width, score` and `label_start`
///   `[N + 1]` i64: patch `i` owns rows `label_start[i]..label_start[i + 1]`;
/// - `params` `[1]` u8 array holding the [`RegionParams`] as JSON bytes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RegionShard {
    /// Patch side `S`.
    pub size: usize,
    /// `[N, 6, S, S]` patch values (RGB in `[0, 1]`, centred XYZ ÷ `xyz_scale`).
    pub data: Vec<f32>,
    /// `[N, S, S]` depth validity.
    pub valid: Vec<bool>,
    /// Region centres.
    pub centers: Vec<Point3<f64>>,
    /// `(scene id, view)` of each patch.
    pub source: Vec<(u32, u32)>,
    /// Labels of each patch.
    pub labels: Vec<Vec<RegionLabel>>,
    /// How the regions were drawn.
    pub params: RegionParams,
}

impl RegionShard {
    /// An empty shard for patches drawn with `params`.
    pub fn new(params: RegionParams) -> Self {
        Self {
            size: params.patch.size,
            params,
            ..Self::default()
        }
    }

    /// Number of patches.
    pub fn len(&self) -> usize {
        self.centers.len()
    }

    /// True without patches.
    pub fn is_empty(&self) -> bool {
        self.centers.is_empty()
    }

    /// Values of one patch, `[6, S, S]`.
    pub fn patch(&self, i: usize) -> &[f32] {
        let n = PATCH_CHANNELS * self.size * self.size;
        &self.data[i * n..(i + 1) * n]
    }

    /// Appends the regions of one view.
    pub fn push_view(&mut self, scene: u32, view: u32, regions: RegionView) -> Result<()> {
        if regions.patches.params.size != self.size {
            return Err(Error::invalid_argument(
                "regions",
                format!(
                    "patch size {} does not match the shard's {}",
                    regions.patches.params.size, self.size
                ),
            ));
        }
        self.data.extend_from_slice(&regions.patches.data);
        self.valid.extend_from_slice(&regions.patches.valid);
        self.source
            .extend(std::iter::repeat_n((scene, view), regions.patches.len()));
        self.centers.extend(regions.patches.centers);
        self.labels.extend(regions.labels);
        Ok(())
    }

    /// Appends another shard (same patch geometry and region-focal radius).
    pub fn append(&mut self, other: RegionShard) -> Result<()> {
        if self.is_empty() && self.data.is_empty() {
            self.size = other.size;
            self.params = other.params;
        }
        if other.size != self.size {
            return Err(Error::invalid_argument(
                "shard",
                format!(
                    "patches of side {} do not match the shard's {}",
                    other.size, self.size
                ),
            ));
        }
        check_same_regions(&self.params, &other.params)?;
        self.data.extend(other.data);
        self.valid.extend(other.valid);
        self.centers.extend(other.centers);
        self.source.extend(other.source);
        self.labels.extend(other.labels);
        Ok(())
    }

    /// Writes the shard (deflated `.npz`).
    pub fn write(&self, path: &Path) -> Result<()> {
        let n = self.len();
        let s = self.size;
        let plane = s * s;
        let mut rgb = Vec::with_capacity(n * 3 * plane);
        let mut xyz = Vec::with_capacity(n * 3 * plane);
        for i in 0..n {
            let p = self.patch(i);
            rgb.extend(p[..3 * plane].iter().map(|&v| rgb_byte(v)));
            xyz.extend_from_slice(&p[3 * plane..]);
        }
        let mut rows = Vec::new();
        let mut start = vec![0i64];
        for l in &self.labels {
            for r in l {
                rows.extend_from_slice(&r.to_row());
            }
            start.push((rows.len() / LABEL_COLS) as i64);
        }
        let centers: Vec<f64> = self.centers.iter().flat_map(|c| [c.x, c.y, c.z]).collect();
        let source: Vec<i32> = self
            .source
            .iter()
            .flat_map(|&(a, b)| [a as i32, b as i32])
            .collect();
        let params = serde_json::to_vec(&self.params).map_err(|e| {
            Error::invalid_argument("shard params", format!("cannot serialise: {e}"))
        })?;
        let m = rows.len() / LABEL_COLS;
        let arrays = [
            ("rgb", NpyArray::u8(vec![n, 3, s, s], rgb)?),
            ("xyz", NpyArray::f32(vec![n, 3, s, s], xyz)?),
            ("valid", NpyArray::bool(vec![n, s, s], self.valid.clone())?),
            ("centers", NpyArray::f64(vec![n, 3], centers)?),
            ("source", NpyArray::i32(vec![n, 2], source)?),
            ("labels", NpyArray::f32(vec![m, LABEL_COLS], rows)?),
            ("label_start", NpyArray::i64(vec![n + 1], start)?),
            ("params", NpyArray::u8(vec![params.len()], params)?),
        ];
        let refs: Vec<(&str, &NpyArray)> = arrays.iter().map(|(k, v)| (*k, v)).collect();
        write_npz(path, &refs, true)
    }

    /// Reads a shard written by [`RegionShard::write`] (or by any tool that writes the
    /// same arrays).
    pub fn read(path: &Path) -> Result<Self> {
        let raw = RawShard::read(path, true, true)?;
        let plane = raw.size * raw.size;
        let mut data = Vec::with_capacity(raw.len() * PATCH_CHANNELS * plane);
        for i in 0..raw.len() {
            data.extend(
                raw.rgb[i * 3 * plane..(i + 1) * 3 * plane]
                    .iter()
                    .map(|&v| rgb_value(v)),
            );
            data.extend_from_slice(&raw.xyz[i * 3 * plane..(i + 1) * 3 * plane]);
        }
        Ok(Self {
            size: raw.size,
            data,
            valid: raw.valid,
            centers: raw.centers,
            source: raw.source,
            labels: raw.labels,
            params: raw.params,
        })
    }
}

/// A stored RGB byte as the patch value the network reads.
fn rgb_value(v: u8) -> f32 {
    f32::from(v) / 255.0
}

/// A patch's RGB value as the byte [`RegionShard::write`] stores.
fn rgb_byte(v: f32) -> u8 {
    (v * 255.0).round() as u8
}

/// Whether shards drawn with `b` may follow shards drawn with `a` in one training set.
pub(super) fn check_same_regions(a: &RegionParams, b: &RegionParams) -> Result<()> {
    if b.patch != a.patch {
        return Err(Error::invalid_argument(
            "shard",
            format!("patch geometry {:?} does not match {:?}", b.patch, a.patch),
        ));
    }
    if b.radius != a.radius {
        return Err(Error::invalid_argument(
            "shard",
            format!(
                "its labels were kept within {} m of the centre, the shards before it within {} m; \
                 train on shards of one region-focal radius",
                b.radius, a.radius
            ),
        ));
    }
    Ok(())
}

/// A shard file's arrays, checked against each other, in their stored types.
struct RawShard {
    size: usize,
    /// `[N, 3, S, S]`.
    rgb: Vec<u8>,
    /// `[N, 3, S, S]`.
    xyz: Vec<f32>,
    valid: Vec<bool>,
    centers: Vec<Point3<f64>>,
    source: Vec<(u32, u32)>,
    labels: Vec<Vec<RegionLabel>>,
    params: RegionParams,
}

impl RawShard {
    fn len(&self) -> usize {
        self.source.len()
    }

    /// The arrays of a shard file: `rgb` only when asked for, `valid` and `centers`
    /// only with `everything` (the others stay compressed; unread arrays are empty).
    fn read(path: &Path, rgb: bool, everything: bool) -> Result<Self> {
        let mut names = vec!["xyz", "source", "labels", "label_start", "params"];
        if rgb || everything {
            names.push("rgb");
        }
        if everything {
            names.extend(["valid", "centers"]);
        }
        let mut arrays = read_npz_arrays(path, &names)?;
        let bad = |reason: String| Error::format(path, reason);
        let mut maybe = |name: &str| {
            names
                .contains(&name)
                .then(|| take_array(&mut arrays, path, name))
                .transpose()
        };
        let rgb = maybe("rgb")?;
        let valid = maybe("valid")?;
        let centers = maybe("centers")?;
        let mut take = |name: &str| take_array(&mut arrays, path, name);
        let xyz = take("xyz")?;
        let source = take("source")?;
        let labels = take("labels")?;
        let start = take("label_start")?;
        let params = parse_params(path, take("params")?)?;
        let shape = xyz.shape.clone();
        if shape.len() != 4 || shape[1] != 3 || shape[2] != shape[3] {
            return Err(bad(format!("`xyz` must be [N, 3, S, S], got {shape:?}")));
        }
        let (n, s) = (shape[0], shape[2]);
        if s != params.patch.size {
            return Err(bad(format!(
                "its patches are {s} × {s} pixels but its `params` say {}",
                params.patch.size
            )));
        }
        let expect = |a: &NpyArray, want: &[usize], name: &str| {
            if a.shape == want {
                Ok(())
            } else {
                Err(bad(format!(
                    "`{name}` must be {want:?} for {n} patches, got {:?}",
                    a.shape
                )))
            }
        };
        if let Some(rgb) = &rgb {
            expect(rgb, &[n, 3, s, s], "rgb")?;
        }
        if let Some(valid) = &valid {
            expect(valid, &[n, s, s], "valid")?;
        }
        if let Some(centers) = &centers {
            expect(centers, &[n, 3], "centers")?;
        }
        expect(&source, &[n, 2], "source")?;
        let labels = parse_labels(path, &labels, &start, Some(n))?;
        let xyz = match xyz.data {
            NpyData::F32(v) => v,
            _ => xyz.to_f32(),
        };
        let src = source.to_f64();
        Ok(Self {
            size: s,
            rgb: rgb.map_or(Ok(Vec::new()), |a| u8_data(path, a, "rgb"))?,
            xyz,
            valid: valid.map_or_else(Vec::new, |a| a.to_bool()),
            centers: centers.map_or_else(Vec::new, |a| {
                a.to_f64()
                    .chunks(3)
                    .map(|v| Point3::new(v[0], v[1], v[2]))
                    .collect()
            }),
            source: src.chunks(2).map(|v| (v[0] as u32, v[1] as u32)).collect(),
            labels,
            params,
        })
    }
}

/// A shard's labels and how its regions were drawn, read without inflating its patches
/// (a few percent of the file): what a [`super::stream::ShardStream`] scans.
///
/// # Errors
/// As [`RegionShard::read`] for the `labels`, `label_start` and `params` arrays.
pub fn read_shard_labels(path: &Path) -> Result<(RegionParams, Vec<Vec<RegionLabel>>)> {
    let mut arrays = read_npz_arrays(path, &["labels", "label_start", "params"])?;
    let labels = take_array(&mut arrays, path, "labels")?;
    let start = take_array(&mut arrays, path, "label_start")?;
    let params = parse_params(path, take_array(&mut arrays, path, "params")?)?;
    Ok((params, parse_labels(path, &labels, &start, None)?))
}

/// Removes array `name` from a shard file's arrays.
fn take_array(
    arrays: &mut std::collections::BTreeMap<String, NpyArray>,
    path: &Path,
    name: &str,
) -> Result<NpyArray> {
    arrays
        .remove(name)
        .ok_or_else(|| Error::format(path, format!("region shard has no `{name}` array")))
}

/// A u8 array's bytes.
fn u8_data(path: &Path, a: NpyArray, name: &str) -> Result<Vec<u8>> {
    match a.data {
        NpyData::U8(v) => Ok(v),
        other => Err(Error::format(
            path,
            format!("`{name}` must be u8, got {}", other.descr()),
        )),
    }
}

/// A shard's `params` array: [`RegionParams`] as JSON bytes.
fn parse_params(path: &Path, params: NpyArray) -> Result<RegionParams> {
    serde_json::from_slice(&u8_data(path, params, "params")?)
        .map_err(|e| Error::format(path, format!("`params` is not RegionParams JSON: {e}")))
}

/// A shard's labels per patch from its `labels` rows and `label_start` offsets, for `n`
/// patches when the count is known from the other arrays.
fn parse_labels(
    path: &Path,
    labels: &NpyArray,
    start: &NpyArray,
    n: Option<usize>,
) -> Result<Vec<Vec<RegionLabel>>> {
    let bad = |reason: String| Error::format(path, reason);
    if start.shape.len() != 1 || start.shape[0] == 0 || n.is_some_and(|n| start.shape[0] != n + 1) {
        return Err(bad(format!(
            "`label_start` must be [N + 1]{}, got {:?}",
            n.map(|n| format!(" = [{}]", n + 1)).unwrap_or_default(),
            start.shape
        )));
    }
    let n = start.shape[0] - 1;
    if labels.shape.len() != 2 || labels.shape[1] != LABEL_COLS {
        return Err(bad(format!(
            "`labels` must be [M, {LABEL_COLS}], got {:?}",
            labels.shape
        )));
    }
    let rows = labels.to_f32();
    let m = labels.shape[0];
    let start: Vec<i64> = start.to_f64().iter().map(|&v| v as i64).collect();
    if start[0] != 0 || start[n] as usize != m || start.windows(2).any(|w| w[1] < w[0]) {
        return Err(bad(format!(
            "`label_start` must rise from 0 to the {m} label rows"
        )));
    }
    Ok(start
        .windows(2)
        .map(|w| {
            rows[w[0] as usize * LABEL_COLS..w[1] as usize * LABEL_COLS]
                .chunks(LABEL_COLS)
                .map(RegionLabel::from_row)
                .collect()
        })
        .collect())
}

/// The channel groups of a patch a network reads: R, G, B (channels 0-2) and X, Y
/// (3-4); Z (5) is always read. [`TrainingPatches`] holds only these.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PatchChannels {
    /// R, G, B.
    pub rgb: bool,
    /// X, Y.
    pub xy: bool,
}

impl PatchChannels {
    /// All six channels.
    pub const ALL: Self = Self {
        rgb: true,
        xy: true,
    };

    /// Channels held per pixel.
    pub fn count(self) -> usize {
        1 + 3 * usize::from(self.rgb) + 2 * usize::from(self.xy)
    }

    /// Bytes a [`TrainingPatches`] holds per pixel: RGB as bytes, X, Y and Z as `f32`.
    pub fn bytes_per_pixel(self) -> usize {
        3 * usize::from(self.rgb) + std::mem::size_of::<f32>() * (1 + 2 * usize::from(self.xy))
    }
}

impl Default for PatchChannels {
    fn default() -> Self {
        Self::ALL
    }
}

/// Patches and their labels, as training batches read them: a [`RegionShard`] or the
/// leaner [`TrainingPatches`].
pub trait PatchSource {
    /// Patch side `S`.
    fn patch_size(&self) -> usize;
    /// Number of patches.
    fn num_patches(&self) -> usize;
    /// Appends patch `i`, `[6, S, S]` (R, G, B, X, Y, Z), to `out`; a channel the source
    /// does not hold is appended as zeros.
    ///
    /// # Panics
    /// When `i` is not below [`PatchSource::num_patches`].
    fn extend_patch(&self, i: usize, out: &mut Vec<f32>);
    /// The labels of patch `i`.
    fn labels_of(&self, i: usize) -> &[RegionLabel];
}

impl PatchSource for RegionShard {
    fn patch_size(&self) -> usize {
        self.size
    }

    fn num_patches(&self) -> usize {
        self.len()
    }

    fn extend_patch(&self, i: usize, out: &mut Vec<f32>) {
        out.extend_from_slice(self.patch(i));
    }

    fn labels_of(&self, i: usize) -> &[RegionLabel] {
        &self.labels[i]
    }
}

/// Region patches held for training in less memory than [`RegionShard`]s: only the
/// [`PatchChannels`] the network reads, RGB as the bytes the shard file stores, and no
/// validity mask or region centres (training reads neither). A 64 × 64 patch takes
/// 60 KiB with every channel, 48 KiB without RGB and 16 KiB with Z alone, against a
/// `RegionShard`'s 100 KiB.
///
/// The values [`PatchSource::extend_patch`] gives are those of the same patch read as a
/// `RegionShard` from the same file, bit for bit, with the channels not held as zeros.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainingPatches {
    size: usize,
    channels: PatchChannels,
    /// `[N, 3, S, S]` when `channels.rgb`, else empty.
    rgb: Vec<u8>,
    /// `[N, 3, S, S]` (X, Y, Z) when `channels.xy`, else `[N, S, S]` (Z).
    xyz: Vec<f32>,
    /// `(scene id, view)` of each patch.
    pub source: Vec<(u32, u32)>,
    /// Labels of each patch.
    pub labels: Vec<Vec<RegionLabel>>,
    /// How the regions were drawn.
    pub params: RegionParams,
}

impl TrainingPatches {
    /// Reads the `channels` of a shard file written by [`RegionShard::write`]; the arrays
    /// training does not read (the validity mask, the centres, and RGB unless asked for)
    /// are not inflated.
    ///
    /// # Errors
    /// As [`RegionShard::read`], for the arrays read.
    pub fn read(path: &Path, channels: PatchChannels) -> Result<Self> {
        let raw = RawShard::read(path, channels.rgb, false)?;
        let plane = raw.size * raw.size;
        let xyz = if channels.xy {
            raw.xyz
        } else {
            raw.xyz
                .chunks_exact(3 * plane)
                .flat_map(|p| &p[2 * plane..])
                .copied()
                .collect()
        };
        Ok(Self {
            size: raw.size,
            channels,
            rgb: if channels.rgb { raw.rgb } else { Vec::new() },
            xyz,
            source: raw.source,
            labels: raw.labels,
            params: raw.params,
        })
    }

    /// The `channels` of an in-memory shard, its RGB rounded to the bytes and its labels
    /// to the `f32` rows [`RegionShard::write`] stores: the same as writing `shard` and
    /// reading the file with [`TrainingPatches::read`].
    pub fn from_shard(shard: &RegionShard, channels: PatchChannels) -> Self {
        let plane = shard.size * shard.size;
        let mut rgb = Vec::new();
        let mut xyz = Vec::new();
        for i in 0..shard.len() {
            let p = shard.patch(i);
            if channels.rgb {
                rgb.extend(p[..3 * plane].iter().map(|&v| rgb_byte(v)));
            }
            let from = if channels.xy { 3 } else { 5 };
            xyz.extend_from_slice(&p[from * plane..]);
        }
        Self {
            size: shard.size,
            channels,
            rgb,
            xyz,
            source: shard.source.clone(),
            labels: shard
                .labels
                .iter()
                .map(|l| {
                    l.iter()
                        .map(|r| RegionLabel::from_row(&r.to_row()))
                        .collect()
                })
                .collect(),
            params: shard.params,
        }
    }

    /// Appends another set (same patch geometry, region-focal radius and channels).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when they differ; nothing is appended then.
    pub fn append(&mut self, other: TrainingPatches) -> Result<()> {
        if self.is_empty() && self.xyz.is_empty() {
            *self = other;
            return Ok(());
        }
        check_same_regions(&self.params, &other.params)?;
        if other.channels != self.channels {
            return Err(Error::invalid_argument(
                "patches",
                format!(
                    "they hold the channels {:?}, the patches before them {:?}",
                    other.channels, self.channels
                ),
            ));
        }
        self.rgb.extend(other.rgb);
        self.xyz.extend(other.xyz);
        self.source.extend(other.source);
        self.labels.extend(other.labels);
        Ok(())
    }

    /// Number of patches.
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// True without patches.
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }

    /// The channels held.
    pub fn channels(&self) -> PatchChannels {
        self.channels
    }

    /// Bytes of patch values held (the labels not counted).
    pub fn patch_bytes(&self) -> usize {
        self.rgb.len() + self.xyz.len() * std::mem::size_of::<f32>()
    }
}

impl PatchSource for TrainingPatches {
    fn patch_size(&self) -> usize {
        self.size
    }

    fn num_patches(&self) -> usize {
        self.len()
    }

    fn extend_patch(&self, i: usize, out: &mut Vec<f32>) {
        let plane = self.size * self.size;
        if self.channels.rgb {
            out.extend(
                self.rgb[i * 3 * plane..(i + 1) * 3 * plane]
                    .iter()
                    .map(|&v| rgb_value(v)),
            );
        } else {
            out.extend(std::iter::repeat_n(0.0, 3 * plane));
        }
        if self.channels.xy {
            out.extend_from_slice(&self.xyz[i * 3 * plane..(i + 1) * 3 * plane]);
        } else {
            out.extend(std::iter::repeat_n(0.0, 2 * plane));
            out.extend_from_slice(&self.xyz[i * plane..(i + 1) * plane]);
        }
    }

    fn labels_of(&self, i: usize) -> &[RegionLabel] {
        &self.labels[i]
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::tognet::representation::{MAX_OFFSET, bin_to_theta, rotation_of};
    use approx::assert_relative_eq;

    /// A label of width 4 cm (also used by the augment tests).
    pub(crate) fn label(
        offset: Vector3<f64>,
        theta: f64,
        beta: f64,
        gamma: f64,
        score: f64,
    ) -> RegionLabel {
        RegionLabel {
            grasp: LocalGrasp {
                offset,
                theta,
                beta,
                gamma,
                width: 0.04,
            },
            score,
        }
    }

    #[test]
    fn depth_move_keeps_the_contact_line() {
        let r = rotation_of(0.3, 0.2, -0.1);
        let g = Grasp {
            score: 1.0,
            width: 0.05,
            height: 0.02,
            depth: 0.04,
            rotation: r,
            translation: Vector3::new(0.1, 0.0, 0.5),
            object_id: 3,
        };
        let m = at_grasp_depth(&g);
        assert_relative_eq!(m.depth, GRASP_DEPTH);
        assert_relative_eq!(m.contact_center(), g.contact_center(), epsilon = 1e-12);
    }

    #[test]
    fn region_labels_keep_only_the_ball() {
        let c = Point3::new(0.0, 0.0, 0.5);
        let mk = |dx: f64| Grasp {
            score: 0.9,
            width: 0.05,
            height: 0.02,
            depth: GRASP_DEPTH,
            rotation: rotation_of(0.1, 0.0, 0.0),
            translation: c.coords + Vector3::new(dx, 0.0, 0.0),
            object_id: 1,
        };
        let kept = region_labels(&[mk(0.005), mk(0.019), mk(0.021), mk(-0.05)], &c, 0.02);
        assert_eq!(kept.len(), 2);
        assert_relative_eq!(kept[0].grasp.offset.x, 0.005, epsilon = 1e-12);
    }

    #[test]
    fn targets_put_mass_on_the_labels_bin_and_anchor() {
        let anchors = OrientationAnchors::default();
        let (g, b) = anchors.angles(3 + 7 * 4).expect("anchor");
        let theta = bin_to_theta(2, 0.25);
        let l = label(Vector3::new(0.01, -0.005, 0.0), theta, b, g, 0.9);
        let t = HeadTargets::encode(&[l], &anchors, MAX_OFFSET);
        assert_eq!(t.theta_dist, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        assert_relative_eq!(t.theta_residual[2], 0.25, epsilon = 1e-5);
        let cell = 2 * NUM_ANCHORS + 3 + 7 * 4;
        assert_relative_eq!(t.anchor_soft[cell], 1.0, epsilon = 1e-6);
        assert_eq!(t.anchor_mask.iter().sum::<f32>(), 1.0);
        assert_eq!(t.anchor_mask[cell], 1.0);
        let reg = &t.anchor_reg[cell * 4..cell * 4 + 4];
        assert_relative_eq!(reg[0], 0.5, epsilon = 1e-5);
        assert_relative_eq!(reg[1], -0.25, epsilon = 1e-5);
        assert_relative_eq!(f64::from(reg[3]), (0.04f64 / 0.06).ln(), epsilon = 1e-5);
        // a neighbouring anchor (25.7° away) gets a partial soft label, other bins nothing
        let near = t.anchor_soft[cell + 1];
        assert!(
            near > 0.05 && near < 0.3,
            "soft label of the neighbour {near}"
        );
        assert!(t.anchor_soft[..2 * NUM_ANCHORS].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn ties_go_to_the_first_or_the_deepest_label() {
        let anchors = OrientationAnchors::default();
        let (g, b) = anchors.angles(24).expect("anchor");
        let theta = bin_to_theta(1, 0.0);
        let approach = rotation_of(theta, b, g).column(0).into_owned();
        let shallow = label(approach * -0.01, theta, b, g, 0.9);
        let deep = label(approach * 0.01, theta, b, g, 0.9);
        let deeper_but_worse = label(approach * 0.015, theta, b, g, 0.8);
        let labels = [shallow, deep, deeper_but_worse];
        let cell = NUM_ANCHORS + 24;
        let z = |t: &HeadTargets| {
            let r = &t.anchor_reg[cell * 4..cell * 4 + 3];
            Vector3::new(f64::from(r[0]), f64::from(r[1]), f64::from(r[2])) * MAX_OFFSET
        };
        let first = HeadTargets::encode(&labels, &anchors, MAX_OFFSET);
        assert_eq!(
            first,
            HeadTargets::encode_with(&labels, &anchors, MAX_OFFSET, LabelTies::First)
        );
        assert_relative_eq!(z(&first).dot(&approach), -0.01, epsilon = 1e-6);
        let deepest = HeadTargets::encode_with(&labels, &anchors, MAX_OFFSET, LabelTies::Deepest);
        assert_relative_eq!(z(&deepest).dot(&approach), 0.01, epsilon = 1e-6);
        // only the position target differs
        assert_eq!(first.theta_dist, deepest.theta_dist);
        assert_eq!(first.anchor_soft, deepest.anchor_soft);
        assert_eq!(first.anchor_mask, deepest.anchor_mask);
        assert_eq!(
            "deepest".parse::<LabelTies>().expect("parse"),
            LabelTies::Deepest
        );
        assert!("deep".parse::<LabelTies>().is_err());
    }

    #[test]
    fn angle_between_is_angle_to_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        use rand::Rng;
        let mut nan = 0;
        for _ in 0..200_000 {
            let mut angle = || rng.random_range(-3.2..3.2);
            let (a, b) = (orientation(angle(), angle()), orientation(angle(), angle()));
            let want = a.angle_to(&b);
            if want.is_nan() {
                nan += 1;
            } else {
                assert_eq!(
                    angle_between(&a, &b).to_bits(),
                    want.to_bits(),
                    "{a:?} {b:?}"
                );
            }
        }
        assert_eq!(nan, 0);
        // where `angle_to` rounds to NaN: the same rotation, built twice
        let r = orientation(0.3, -0.7);
        let same = Rotation3::from_matrix_unchecked(*r.matrix());
        assert_eq!(angle_between(&r, &same), r.angle_to(&same).max(0.0));
        for (g, b) in [(0.1, 0.2), (-1.3, 0.9), (2.9, -0.4), (0.0, 0.0)] {
            let r = orientation(g, b);
            assert!(angle_between(&r, &r).abs() < 1e-7, "{g} {b}");
        }
    }

    #[test]
    fn no_labels_no_targets() {
        let t = HeadTargets::encode(&[], &OrientationAnchors::default(), MAX_OFFSET);
        assert!(t.theta_mask.iter().all(|&v| v == 0.0));
        assert!(t.anchor_soft.iter().all(|&v| v == 0.0));
    }

    /// A shard of `n` 4 × 4 patches whose value `i` (of the `[N, 6, 4, 4]` array) is
    /// `rgb(i)` in the RGB planes and `xyz(i)` in the others; no labels or centres yet.
    pub(crate) fn four_pixel_shard(
        n: usize,
        rgb: impl Fn(usize) -> f32,
        xyz: impl Fn(usize) -> f32,
    ) -> RegionShard {
        let mut shard = RegionShard::new(RegionParams {
            patch: PatchParams {
                size: 4,
                ..PatchParams::default()
            },
            ..RegionParams::default()
        });
        shard.data = (0..n * PATCH_CHANNELS * 16)
            .map(|i| if i % 96 < 48 { rgb(i) } else { xyz(i) })
            .collect();
        shard
    }

    #[test]
    fn shard_round_trip_and_corrupt_files() {
        let dir = tempfile::tempdir().expect("dir");
        let n = 2;
        let mut shard = four_pixel_shard(n, |i| (i % 256) as f32 / 255.0, |i| i as f32 * 0.01);
        shard.valid = (0..n * 16).map(|i| i % 3 == 0).collect();
        shard.centers = vec![Point3::new(0.1, 0.2, 0.5), Point3::new(-0.1, 0.0, 0.6)];
        shard.source = vec![(7, 0), (7, 3)];
        shard.labels = vec![
            vec![label(Vector3::new(0.01, 0.0, 0.0), 0.2, 0.1, -0.2, 0.8)],
            vec![],
        ];
        let path = dir.path().join("s.npz");
        shard.write(&path).expect("write");
        let back = RegionShard::read(&path).expect("read");
        assert_eq!(back.len(), 2);
        assert_eq!(back.source, shard.source);
        assert_eq!(back.valid, shard.valid);
        assert_eq!(back.labels.len(), 2);
        assert!(back.labels[1].is_empty());
        assert_relative_eq!(back.labels[0][0].grasp.gamma, -0.2, epsilon = 1e-6);
        for (a, b) in back.data.iter().zip(&shard.data) {
            assert_relative_eq!(a, b, epsilon = 1e-6);
        }
        std::fs::write(&path, b"PK\x03\x04 not a zip").expect("write junk");
        let err = RegionShard::read(&path).expect_err("corrupt shard");
        assert!(err.to_string().contains("s.npz"), "{err}");
    }

    /// [`TrainingPatches`] hold only the channels asked for, in 15, 12, 7 or 4 bytes a
    /// pixel against a [`RegionShard`]'s 25, and give the shard's values bit for bit.
    #[test]
    fn training_patches_hold_the_channels_asked_for_and_give_the_shards_values() {
        let dir = tempfile::tempdir().expect("dir");
        let n = 3;
        // RGB off the 1/255 grid, which the file rounds to bytes
        let mut shard = four_pixel_shard(
            n,
            |i| ((i * 5) % 256) as f32 / 255.0 + 0.001,
            |i| (i as f32 * 0.37).sin(),
        );
        shard.valid = vec![true; n * 16];
        shard.centers = vec![Point3::new(0.0, 0.0, 0.5); n];
        shard.source = vec![(4, 0), (4, 1), (4, 2)];
        shard.labels = vec![
            vec![],
            vec![label(Vector3::new(0.01, 0.0, 0.0), 0.2, 0.1, -0.2, 0.8)],
            vec![],
        ];
        let path = dir.path().join("region_0004.npz");
        shard.write(&path).expect("write");
        let back = RegionShard::read(&path).expect("read");
        for (channels, bytes_a_pixel) in [
            (PatchChannels::ALL, 15),
            (
                PatchChannels {
                    rgb: false,
                    xy: true,
                },
                12,
            ),
            (
                PatchChannels {
                    rgb: true,
                    xy: false,
                },
                7,
            ),
            (
                PatchChannels {
                    rgb: false,
                    xy: false,
                },
                4,
            ),
        ] {
            let lean = TrainingPatches::read(&path, channels).expect("read lean");
            assert_eq!(
                lean,
                TrainingPatches::from_shard(&shard, channels),
                "{channels:?}"
            );
            assert_eq!(lean.len(), n);
            assert_eq!(lean.labels, back.labels);
            assert_eq!(lean.source, back.source);
            assert_eq!(lean.patch_bytes(), n * 16 * bytes_a_pixel, "{channels:?}");
            assert_eq!(channels.bytes_per_pixel(), bytes_a_pixel, "{channels:?}");
            for i in 0..n {
                let (mut a, mut b) = (Vec::new(), Vec::new());
                back.extend_patch(i, &mut a);
                lean.extend_patch(i, &mut b);
                assert_eq!(b.len(), PATCH_CHANNELS * 16);
                for (k, (x, y)) in a.iter().zip(&b).enumerate() {
                    let held = match k / 16 {
                        0..=2 => channels.rgb,
                        3 | 4 => channels.xy,
                        _ => true,
                    };
                    let want = if held { *x } else { 0.0 };
                    assert_eq!(
                        y.to_bits(),
                        want.to_bits(),
                        "{channels:?} patch {i} value {k}"
                    );
                }
            }
        }
        // sets append only with the same channels and radius; a refused one adds nothing
        let mut all = TrainingPatches::default();
        all.append(TrainingPatches::read(&path, PatchChannels::ALL).expect("read"))
            .expect("first");
        all.append(TrainingPatches::read(&path, PatchChannels::ALL).expect("read"))
            .expect("same channels");
        assert_eq!(all.len(), 2 * n);
        let no_rgb = PatchChannels {
            rgb: false,
            xy: true,
        };
        let err = all
            .append(TrainingPatches::read(&path, no_rgb).expect("read"))
            .expect_err("other channels");
        assert!(err.to_string().contains("channels"), "{err}");
        let mut wide = TrainingPatches::from_shard(&shard, PatchChannels::ALL);
        wide.params.radius = 0.04;
        assert!(all.append(wide).is_err());
        assert_eq!(all.len(), 2 * n);
        // a file whose patch side contradicts its params is refused by both readers
        let mut odd = shard.clone();
        odd.params.patch.size = 5;
        odd.write(&path).expect("write");
        let err = TrainingPatches::read(&path, PatchChannels::ALL).expect_err("5 against 4");
        assert!(err.to_string().contains("4 × 4"), "{err}");
        assert!(RegionShard::read(&path).is_err());
    }

    #[test]
    fn shards_append_only_with_the_same_geometry_and_radius() {
        let params = RegionParams {
            patch: PatchParams {
                size: 2,
                ..PatchParams::default()
            },
            ..RegionParams::default()
        };
        let one = |params: RegionParams, scene: u32| {
            let mut s = RegionShard::new(params);
            s.data = vec![scene as f32; PATCH_CHANNELS * params.patch.size.pow(2)];
            s.valid = vec![true; params.patch.size.pow(2)];
            s.centers = vec![Point3::new(0.0, 0.0, 0.5)];
            s.source = vec![(scene, 0)];
            s.labels = vec![vec![]];
            s
        };
        let mut all = RegionShard::default();
        all.append(one(params, 1)).expect("first");
        all.append(one(params, 2)).expect("same params");
        assert_eq!(all.len(), 2);
        assert_eq!(all.source, vec![(1, 0), (2, 0)]);
        assert_eq!(all.data.len(), 2 * PATCH_CHANNELS * 4);
        assert_eq!(all.data[PATCH_CHANNELS * 4], 2.0);

        let wide = RegionParams {
            radius: 0.04,
            ..params
        };
        let err = all.append(one(wide, 3)).expect_err("another radius");
        assert!(err.to_string().contains("0.04"), "{err}");
        let bigger = RegionParams {
            patch: PatchParams {
                size: 3,
                ..params.patch
            },
            ..params
        };
        assert!(all.append(one(bigger, 4)).is_err());
        assert_eq!(all.len(), 2, "a refused shard adds nothing");
    }
}
