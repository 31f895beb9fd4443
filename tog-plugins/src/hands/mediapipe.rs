//! [`MediaPipeHands`]: Google's MediaPipe Hands (palm detector + hand-landmark model,
//! Apache-2.0) on the pure-Rust `tract` ONNX runtime.
//!
//! # The pipeline
//! It follows MediaPipe's `hand_landmark_tracking_cpu` graph for one image, exactly as
//! `scripts/mediapipe/reference.py` does (whose outputs the tests compare against):
//! 1. letterbox the image, centred, into a square of side `max(W, H)` with a zero border,
//!    resampled bilinearly to 192×192;
//! 2. the palm model: 2016 SSD anchors (24×24×2 at stride 8, 12×12×6 at stride 16),
//!    box and 7 keypoints as offsets from the anchor in 192-pixel units, score
//!    `sigmoid(clip(logit, ±100))`, kept from [`MediaPipeConfig::min_palm_score`];
//! 3. weighted non-maximum suppression (IoU > 0.3): the best detection absorbs its
//!    overlaps, its box and keypoints becoming their score-weighted mean;
//! 4. for each of the first [`MediaPipeConfig::max_hands`] palms, the region of interest:
//!    rotation from keypoint 0 (wrist) to keypoint 2 (middle-finger knuckle) so that the
//!    fingers point up, shifted by half a box height towards the fingers, the square on
//!    the long side scaled by 2.6 ([`PalmDetection::roi`]);
//! 5. the rotated square resampled bilinearly to 224×224 with a replicate border, the
//!    landmark model on it, and the 21 points mapped back into the image; hands below
//!    [`MediaPipeConfig::min_presence`] are dropped.
//!
//! Resampling: output pixel `(u, v)` (spanning `[u, u+1) × [v, v+1)`) takes the source
//! at the image of its centre, bilinearly between the four nearest pixel centres. The
//! model inputs are `f32` RGB `pixel/255`, NHWC, computed from the `u8` image without
//! rounding to `u8` in between (as the reference's float warps).
//!
//! # Model files
//! `palm_detection_{lite,full}.onnx` and `hand_landmark_{lite,full}.onnx`, converted
//! from the `mediapipe==0.10.21` wheel by `scripts/mediapipe/convert.py` of the TOG
//! repository (see `models/mediapipe/README.md`; the lite pair is committed there).
//! The folder is [`MediaPipeConfig::model_dir`], else the environment variable
//! `TOG_MEDIAPIPE_DIR`, else `models/mediapipe` of the TOG workspace this crate was
//! built in. That last default only exists in a checkout: **users of the crates.io
//! package must run `convert.py` (or copy the files) and set `model_dir` or
//! `TOG_MEDIAPIPE_DIR`.**
//!
//! Models are loaded and optimised once, in [`MediaPipeHands::new`]; inference takes
//! `&self` and may run on several threads at once.

use std::io;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use nalgebra::{Point2, Point3, Vector2};
use serde::{Deserialize, Serialize};
use tog_core::{Error, Result, RgbImage};
use tract_onnx::prelude::{
    DatumExt, DatumType, Framework, InferenceModelExt, IntoRunnable, IntoTValue, Tensor,
    TractError, TypedRunnableModel, tvec,
};
use tract_onnx::tract_hir::infer::Factoid;

use super::{Hand, HandLandmarker, NUM_LANDMARKS, Roi};

/// Side of the palm model's square input, pixels.
pub const PALM_INPUT_SIZE: usize = 192;
/// Side of the landmark model's square input, pixels.
pub const LANDMARK_INPUT_SIZE: usize = 224;
/// Number of SSD anchors of the palm model.
pub const NUM_ANCHORS: usize = 2016;
/// Numbers per anchor in the palm model's regressor output: box (4) + 7 keypoints × 2.
pub const PALM_REGRESSORS: usize = 18;
/// Number of palm keypoints (wrist, index/middle/ring/little knuckles, thumb CMC, MCP).
pub const NUM_PALM_KEYPOINTS: usize = 7;

/// Environment variable naming the model folder when the config does not.
pub const MODEL_DIR_ENV: &str = "TOG_MEDIAPIPE_DIR";

// MediaPipe's palm_detection_cpu and hand_landmark_cpu graph options (read from the
// graph configs embedded in the wheel; see models/mediapipe/README.md).
const SCORE_CLIP: f64 = 100.0;
const NMS_IOU: f64 = 0.3;
const ROI_SCALE: f64 = 2.6;
const ROI_SHIFT_Y: f64 = -0.5;
const NORMALIZE_Z: f64 = 0.4;

const HOW_TO_GET: &str = "the MediaPipe Hands ONNX files are made by \
     scripts/mediapipe/convert.py of the TOG repository (see models/mediapipe/README.md); \
     point `model_dir` in the config or the TOG_MEDIAPIPE_DIR environment variable at the \
     folder that holds them";

/// Which pair of MediaPipe models to run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MediaPipeVariant {
    /// The small models (about 8 MB of ONNX in all), committed to the repository.
    #[default]
    Lite,
    /// The larger, somewhat more accurate models (about 15 MB); made by `convert.py`.
    Full,
}

impl MediaPipeVariant {
    /// `"lite"` or `"full"`, as in the file names.
    pub fn as_str(self) -> &'static str {
        match self {
            MediaPipeVariant::Lite => "lite",
            MediaPipeVariant::Full => "full",
        }
    }
}

/// Configuration of [`MediaPipeHands`] (TOML: unknown keys are errors, every key is
/// optional).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MediaPipeConfig {
    /// Folder with the `.onnx` files; `None`: `TOG_MEDIAPIPE_DIR`, else the workspace's
    /// `models/mediapipe` (see the [module docs](self)).
    pub model_dir: Option<PathBuf>,
    /// Which models to load.
    pub variant: MediaPipeVariant,
    /// Palm detections scoring below this are dropped, `[0, 1]` (MediaPipe: 0.5).
    pub min_palm_score: f64,
    /// Hands whose landmark-model presence is below this are dropped, `[0, 1]`
    /// (MediaPipe: 0.5).
    pub min_presence: f64,
    /// At most this many hands (the best palms) go through the landmark model, ≥ 1.
    pub max_hands: usize,
    /// Besides the whole letterboxed image, run the palm detector on an `n × n` grid of
    /// overlapping square tiles (side `1.2 · max(W, H) / n`), merged by the same
    /// weighted NMS: small hands (a person pointing from across the table) become large
    /// enough for its 192² input. 0 or 1: the whole image only, as MediaPipe.
    pub palm_tiles: u32,
    /// Run the landmark model a second time, on the region MediaPipe's tracking derives
    /// from the first pass' landmarks (`hand_landmarks_to_rect`: rotation wrist →
    /// middle knuckle, the box of the palm and finger-base landmarks, scale 2, shift
    /// −0.1), and keep the second result when it is at least as present. MediaPipe
    /// does this between video frames; here on the same image.
    pub refine: bool,
}

impl Default for MediaPipeConfig {
    fn default() -> Self {
        Self {
            model_dir: None,
            variant: MediaPipeVariant::Lite,
            min_palm_score: 0.5,
            min_presence: 0.5,
            max_hands: 2,
            palm_tiles: 0,
            refine: false,
        }
    }
}

/// The largest [`MediaPipeConfig::palm_tiles`].
pub const MAX_PALM_TILES: u32 = 8;

impl MediaPipeConfig {
    /// For a camera looking at a table from a robot (hands small in the image): palm
    /// detection also on a 2 × 2 grid of tiles and one refinement pass of the landmarks
    /// ([`MediaPipeConfig::palm_tiles`], [`MediaPipeConfig::refine`]); otherwise the
    /// defaults. On our rendered pointing hands (24 scenes, 640 × 480) it finds 22 hands
    /// instead of 16 and halves the index finger's median landmark error (31 → 13 px),
    /// at about 4× the time (150 ms instead of 40 ms on 2 cores).
    pub fn for_tabletop() -> Self {
        Self {
            palm_tiles: 2,
            refine: true,
            ..Self::default()
        }
    }

    /// Checks the values' ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| Error::Config {
            plugin: "mediapipe".to_string(),
            reason,
        };
        for (name, v) in [
            ("min_palm_score", self.min_palm_score),
            ("min_presence", self.min_presence),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(bad(format!("`{name}` is {v}; it must be in [0, 1]")));
            }
        }
        if self.max_hands == 0 {
            return Err(bad("`max_hands` is 0; it must be at least 1".to_string()));
        }
        // each tile is a pass of the palm model: past 8 × 8 a tile is smaller than the
        // model's 192² input on any camera image
        if self.palm_tiles > MAX_PALM_TILES {
            return Err(bad(format!(
                "`palm_tiles` is {}; it must be at most {MAX_PALM_TILES} (an n × n grid)",
                self.palm_tiles
            )));
        }
        Ok(())
    }

    /// The model folder this config resolves to: `model_dir`, else `TOG_MEDIAPIPE_DIR`,
    /// else the workspace's `models/mediapipe`.
    pub fn resolved_model_dir(&self) -> PathBuf {
        if let Some(dir) = &self.model_dir {
            return dir.clone();
        }
        match std::env::var_os(MODEL_DIR_ENV) {
            Some(dir) if !dir.is_empty() => PathBuf::from(dir),
            _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/mediapipe"),
        }
    }

    /// Path of the palm-detection model.
    pub fn palm_model_path(&self) -> PathBuf {
        self.resolved_model_dir()
            .join(format!("palm_detection_{}.onnx", self.variant.as_str()))
    }

    /// Path of the hand-landmark model.
    pub fn landmark_model_path(&self) -> PathBuf {
        self.resolved_model_dir()
            .join(format!("hand_landmark_{}.onnx", self.variant.as_str()))
    }
}

/// A palm found by the palm detector, in image pixels (integer = pixel centre).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PalmDetection {
    /// Score of the best anchor of the merged cluster, `[0, 1]`.
    pub score: f64,
    /// Index of that anchor, `0..2016` (for comparisons with MediaPipe).
    pub anchor: usize,
    /// Centre of the (axis-aligned) palm box.
    pub center: Point2<f64>,
    /// Width and height of the box, pixels.
    pub size: Vector2<f64>,
    /// Wrist, index/middle/ring/little knuckles, thumb CMC and MCP.
    pub keypoints: [Point2<f64>; NUM_PALM_KEYPOINTS],
}

impl PalmDetection {
    /// The rotated square the landmark model looks at (MediaPipe's
    /// `palm_detection_detection_to_roi`).
    pub fn roi(&self) -> Roi {
        let (k0, k2) = (self.keypoints[0], self.keypoints[2]);
        let rotation =
            normalize_radians(std::f64::consts::FRAC_PI_2 - (-(k2.y - k0.y)).atan2(k2.x - k0.x));
        let (s, c) = rotation.sin_cos();
        let h = self.size.y;
        let center = self.center + Vector2::new(-h * ROI_SHIFT_Y * s, h * ROI_SHIFT_Y * c);
        Roi {
            center,
            size: self.size.x.max(self.size.y) * ROI_SCALE,
            rotation,
        }
    }
}

/// The palm model's raw outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct PalmTensors {
    /// Per anchor: box `dx, dy, w, h`, then 7 keypoints `(dx, dy)`, in pixels of the 192
    /// input, offsets from the anchor centre.
    pub regressors: Vec<[f32; PALM_REGRESSORS]>,
    /// Per anchor: the score logit.
    pub logits: Vec<f32>,
}

/// The landmark model's raw outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct LandmarkTensors {
    /// 21 × `(x, y, z)`: x, y in pixels of the 224 crop (pixel `i` spans `[i, i+1)`), z
    /// relative depth in the same scale.
    pub landmarks: [[f32; 3]; NUM_LANDMARKS],
    /// Hand presence, a probability.
    pub presence: f32,
    /// MediaPipe's handedness score (of "Left" on a mirrored image = of a right hand on
    /// an unmirrored one).
    pub handedness: f32,
    /// 21 × `(x, y, z)` in metres, in the crop's axes.
    pub world: [[f32; 3]; NUM_LANDMARKS],
}

/// One optimised ONNX model and the file it came from.
struct OnnxModel {
    plan: Arc<TypedRunnableModel>,
    path: PathBuf,
    input_size: usize,
}

impl OnnxModel {
    /// Loads `path`, checking that it takes `[1, size, size, 3]` f32 and gives outputs of
    /// the `outputs` shapes.
    fn load(path: &Path, input_size: usize, outputs: &[&[usize]]) -> Result<Self> {
        let bytes = std::fs::read(path)
            .map_err(|e| Error::io(path, io::Error::new(e.kind(), format!("{e}; {HOW_TO_GET}"))))?;
        // A corrupt file must give an error, not abort the caller: guard the parser and
        // the optimiser, which are third-party code fed untrusted bytes.
        let plan = catch_unwind(AssertUnwindSafe(|| {
            Self::prepare(path, &bytes, input_size, outputs)
        }))
        .map_err(|_| Error::format(path, "the ONNX loader panicked on this file"))??;
        Ok(Self {
            plan,
            path: path.to_path_buf(),
            input_size,
        })
    }

    fn prepare(
        path: &Path,
        bytes: &[u8],
        input_size: usize,
        outputs: &[&[usize]],
    ) -> Result<Arc<TypedRunnableModel>> {
        let format = |what: &str, e: TractError| Error::format(path, format!("{what}: {e:#}"));
        let model = tract_onnx::onnx()
            .model_for_read(&mut &bytes[..])
            .map_err(|e| format("not a loadable ONNX model", e))?;
        let expected_input = [1, input_size, input_size, 3];
        let n_inputs = model.input_outlets().map_or(0, <[_]>::len);
        if n_inputs != 1 {
            let reason = format!("{n_inputs} inputs, expected 1 of shape {expected_input:?}");
            return Err(Error::format(path, reason));
        }
        let fact = model
            .input_fact(0)
            .map_err(|e| format("cannot read the input", e))?;
        if let Ok(Some(shape)) = fact.shape.as_concrete_finite()
            && shape.as_slice() != expected_input
        {
            let reason = format!(
                "the input has shape {:?}, expected {expected_input:?} (NHWC RGB); \
                 is this the right model, converted by convert.py?",
                shape.as_slice()
            );
            return Err(Error::format(path, reason));
        }
        if let Some(dt) = fact.datum_type.concretize()
            && dt != DatumType::F32
        {
            let reason = format!("the input is {dt:?}, expected F32");
            return Err(Error::format(path, reason));
        }
        let typed = model
            .with_input_fact(0, f32::fact(expected_input).into())
            .and_then(|m| m.into_optimized())
            .map_err(|e| format("cannot analyse and optimise the model", e))?;
        let got: Vec<Option<Vec<usize>>> = (0..typed.outputs.len())
            .map(|i| {
                let fact = typed.output_fact(i).ok()?;
                fact.shape.as_concrete().map(<[usize]>::to_vec)
            })
            .collect();
        let want: Vec<Option<Vec<usize>>> = outputs.iter().map(|s| Some(s.to_vec())).collect();
        if got != want {
            let reason = format!("the outputs have shapes {got:?}, expected {outputs:?}");
            return Err(Error::format(path, reason));
        }
        typed
            .into_runnable()
            .map_err(|e| format("cannot plan the model", e))
    }

    /// Runs the model on an NHWC `[1, size, size, 3]` input; every output flattened.
    fn run(&self, input: &[f32]) -> Result<Vec<Vec<f32>>> {
        let s = self.input_size;
        let failed = |e: TractError| Error::Backend {
            name: "mediapipe".to_string(),
            source: format!("running {}: {e:#}", self.path.display()).into(),
        };
        let tensor = Tensor::from_shape(&[1, s, s, 3], input).map_err(failed)?;
        let outputs = self.plan.run(tvec![tensor.into_tvalue()]).map_err(failed)?;
        outputs
            .iter()
            .map(|t| {
                t.to_plain_array_view::<f32>()
                    .map(|a| a.iter().copied().collect())
                    .map_err(failed)
            })
            .collect()
    }
}

/// MediaPipe Hands: palm detection, then 21 landmarks per hand (see the
/// [module docs](self)).
pub struct MediaPipeHands {
    config: MediaPipeConfig,
    palm: OnnxModel,
    landmark: OnnxModel,
    anchors: Vec<Point2<f64>>,
}

impl std::fmt::Debug for MediaPipeHands {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MediaPipeHands")
            .field("config", &self.config)
            .field("palm_model", &self.palm.path)
            .field("landmark_model", &self.landmark.path)
            .finish_non_exhaustive()
    }
}

impl MediaPipeHands {
    /// Loads and optimises both models. A missing file is [`Error::Io`] naming it; a file
    /// that is not the expected ONNX model is [`Error::Format`]; bad values are
    /// [`Error::Config`].
    #[tracing::instrument(skip_all, fields(variant = config.variant.as_str()))]
    pub fn new(config: MediaPipeConfig) -> Result<Self> {
        config.validate()?;
        let palm = OnnxModel::load(
            &config.palm_model_path(),
            PALM_INPUT_SIZE,
            &[&[1, NUM_ANCHORS, PALM_REGRESSORS], &[1, NUM_ANCHORS, 1]],
        )?;
        let landmark = OnnxModel::load(
            &config.landmark_model_path(),
            LANDMARK_INPUT_SIZE,
            &[&[1, 63], &[1, 1], &[1, 1], &[1, 63]],
        )?;
        let anchors = ssd_anchors();
        assert_eq!(anchors.len(), NUM_ANCHORS, "palm SSD anchor layout");
        Ok(Self {
            config,
            palm,
            landmark,
            anchors,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &MediaPipeConfig {
        &self.config
    }

    /// The palm model alone, on an image that is already its 192×192 input (letterboxed
    /// and resized): for checks against other runtimes. Other sizes are
    /// [`Error::SizeMismatch`].
    #[tracing::instrument(skip_all)]
    pub fn run_palm_model(&self, input: &RgbImage) -> Result<PalmTensors> {
        let x = model_input(input, PALM_INPUT_SIZE, "palm model input")?;
        self.palm_tensors(&x)
    }

    /// The landmark model alone, on an image that is already its 224×224 input (the
    /// upright hand crop). Other sizes are [`Error::SizeMismatch`].
    #[tracing::instrument(skip_all)]
    pub fn run_landmark_model(&self, crop: &RgbImage) -> Result<LandmarkTensors> {
        let x = model_input(crop, LANDMARK_INPUT_SIZE, "landmark model input")?;
        self.landmark_tensors(&x)
    }

    /// The palms in `rgb` after non-maximum suppression, best first (all of them, not
    /// only the first `max_hands`).
    #[tracing::instrument(skip_all, fields(width = rgb.width(), height = rgb.height()))]
    pub fn detect_palms(&self, rgb: &RgbImage) -> Result<Vec<PalmDetection>> {
        let (w, h) = (f64::from(rgb.width()), f64::from(rgb.height()));
        let side = w.max(h);
        // (left, top, side) of each square window, image pixels; the first is the
        // centred letterbox
        let mut windows = vec![(-(side - w) / 2.0, -(side - h) / 2.0, side)];
        let n = self.config.palm_tiles;
        if n >= 2 {
            let t = (1.2 * side / f64::from(n)).min(side);
            let start = |extent: f64, k: u32| {
                if extent <= t {
                    -(t - extent) / 2.0
                } else {
                    (extent - t) * f64::from(k) / f64::from(n - 1)
                }
            };
            for j in 0..n {
                for i in 0..n {
                    windows.push((start(w, i), start(h, j), t));
                }
            }
        }
        // every window's detections in image pixels (pixel i spanning [i, i+1)), merged
        let mut dets = Vec::new();
        for &(x0, y0, t) in &windows {
            let s = t / PALM_INPUT_SIZE as f64;
            // Input pixel centre (u + 0.5) → image: x = s·(u + 0.5) + x0 in MediaPipe's
            // coordinates, − 0.5 in ours.
            let letterbox = Affine([[s, 0.0, x0 - 0.5], [0.0, s, y0 - 0.5]]);
            let x = warp(rgb, &letterbox, PALM_INPUT_SIZE, Border::Zero);
            let raw = self.palm_tensors(&x)?;
            dets.extend(self.decode(&raw).into_iter().map(|d| RawDetection {
                bbox: [
                    d.bbox[0] * t + x0,
                    d.bbox[1] * t + y0,
                    d.bbox[2] * t,
                    d.bbox[3] * t,
                ],
                keypoints: d.keypoints.map(|k| [k[0] * t + x0, k[1] * t + y0]),
                ..d
            }));
        }
        let merged = weighted_nms(&dets);
        let to_px = |p: [f64; 2]| Point2::new(p[0] - 0.5, p[1] - 0.5);
        Ok(merged
            .into_iter()
            .map(|d| PalmDetection {
                score: d.score,
                anchor: d.anchor,
                center: to_px([d.bbox[0], d.bbox[1]]),
                size: Vector2::new(d.bbox[2], d.bbox[3]),
                keypoints: d.keypoints.map(to_px),
            })
            .collect())
    }

    /// The hand the landmark model finds in `roi` (the palm score is copied into the
    /// result), or `None` below the presence threshold or for a degenerate ROI.
    fn hand_in_roi(&self, rgb: &RgbImage, roi: &Roi, palm_score: f64) -> Result<Option<Hand>> {
        if !(roi.size.is_finite()
            && roi.size > 0.0
            && roi.center.x.is_finite()
            && roi.center.y.is_finite()
            && roi.rotation.is_finite())
        {
            tracing::debug!(?roi, "degenerate palm ROI skipped");
            return Ok(None);
        }
        let (s, c) = roi.rotation.sin_cos();
        let k = roi.size / LANDMARK_INPUT_SIZE as f64;
        let half = roi.size / 2.0;
        let crop = Affine([
            [c * k, -s * k, roi.center.x - (c - s) * half],
            [s * k, c * k, roi.center.y - (s + c) * half],
        ]);
        let x = warp(rgb, &crop, LANDMARK_INPUT_SIZE, Border::Replicate);
        let t = self.landmark_tensors(&x)?;
        let presence = f64::from(t.presence);
        if presence.is_nan() || presence < self.config.min_presence {
            tracing::debug!(presence, "landmarks below the presence threshold");
            return Ok(None);
        }
        let n = LANDMARK_INPUT_SIZE as f64;
        let landmarks = t
            .landmarks
            .map(|[x, y, _]| roi.to_image(Point2::new(f64::from(x) / n, f64::from(y) / n)));
        let depth_rel = t
            .landmarks
            .map(|[_, _, z]| f64::from(z) / n / NORMALIZE_Z * roi.size);
        let world = t.world.map(|[x, y, z]| {
            let (x, y) = (f64::from(x), f64::from(y));
            Point3::new(c * x - s * y, s * x + c * y, f64::from(z))
        });
        let finite = landmarks.iter().all(|p| p.x.is_finite() && p.y.is_finite())
            && depth_rel.iter().all(|z| z.is_finite())
            && world.iter().all(|p| p.coords.iter().all(|v| v.is_finite()));
        if !finite {
            tracing::warn!("the landmark model returned non-finite values; hand dropped");
            return Ok(None);
        }
        Ok(Some(Hand {
            landmarks,
            depth_rel,
            world,
            presence,
            right_handed: f64::from(t.handedness),
            palm_score,
            roi: *roi,
        }))
    }

    fn palm_tensors(&self, x: &[f32]) -> Result<PalmTensors> {
        let out = self.palm.run(x)?;
        let (raw, logits) = (&out[0], &out[1]);
        let regressors = raw
            .chunks_exact(PALM_REGRESSORS)
            .map(|c| {
                let mut r = [0.0; PALM_REGRESSORS];
                r.copy_from_slice(c);
                r
            })
            .collect();
        Ok(PalmTensors {
            regressors,
            logits: logits.clone(),
        })
    }

    fn landmark_tensors(&self, x: &[f32]) -> Result<LandmarkTensors> {
        let out = self.landmark.run(x)?;
        let triples = |v: &[f32]| std::array::from_fn(|i| [v[3 * i], v[3 * i + 1], v[3 * i + 2]]);
        Ok(LandmarkTensors {
            landmarks: triples(&out[0]),
            presence: out[1][0],
            handedness: out[2][0],
            world: triples(&out[3]),
        })
    }

    /// Anchor decoding and the score threshold; boxes and keypoints normalised to the
    /// 192 input.
    fn decode(&self, raw: &PalmTensors) -> Vec<RawDetection> {
        let n = PALM_INPUT_SIZE as f64;
        let mut out = Vec::new();
        for (i, (r, &logit)) in raw.regressors.iter().zip(&raw.logits).enumerate() {
            let score = sigmoid(f64::from(logit).clamp(-SCORE_CLIP, SCORE_CLIP));
            if score.is_nan() || score < self.config.min_palm_score {
                continue;
            }
            let a = self.anchors[i];
            let r = r.map(f64::from);
            out.push(RawDetection {
                anchor: i,
                score,
                bbox: [r[0] / n + a.x, r[1] / n + a.y, r[2] / n, r[3] / n],
                keypoints: std::array::from_fn(|k| {
                    [r[4 + 2 * k] / n + a.x, r[5 + 2 * k] / n + a.y]
                }),
            });
        }
        out
    }
}

impl HandLandmarker for MediaPipeHands {
    #[tracing::instrument(skip_all, fields(width = rgb.width(), height = rgb.height()))]
    fn landmarks(&self, rgb: &RgbImage) -> Result<Vec<Hand>> {
        let palms = self.detect_palms(rgb)?;
        let mut hands = Vec::new();
        for palm in palms.iter().take(self.config.max_hands) {
            let Some(mut hand) = self.hand_in_roi(rgb, &palm.roi(), palm.score)? else {
                continue;
            };
            if self.config.refine
                && let Some(second) =
                    self.hand_in_roi(rgb, &roi_from_landmarks(&hand.landmarks), palm.score)?
                && second.presence >= hand.presence
            {
                hand = second;
            }
            hands.push(hand);
        }
        tracing::debug!(palms = palms.len(), hands = hands.len(), "mediapipe hands");
        Ok(hands)
    }
}

/// A palm candidate, normalised to the 192 input.
#[derive(Clone, Copy, Debug)]
struct RawDetection {
    anchor: usize,
    score: f64,
    /// cx, cy, w, h.
    bbox: [f64; 4],
    keypoints: [[f64; 2]; NUM_PALM_KEYPOINTS],
}

/// MediaPipe's `SsdAnchorsCalculator` for palm detection: strides [8, 16, 16, 16], two
/// anchors per layer and cell, layers of equal stride sharing a grid, centres
/// `((x + 0.5)/g, (y + 0.5)/g)`, fixed size 1 (so only the centres matter).
fn ssd_anchors() -> Vec<Point2<f64>> {
    const STRIDES: [usize; 4] = [8, 16, 16, 16];
    let mut out = Vec::with_capacity(NUM_ANCHORS);
    let mut layer = 0;
    while layer < STRIDES.len() {
        let same = STRIDES[layer..]
            .iter()
            .take_while(|&&s| s == STRIDES[layer])
            .count();
        let per_cell = 2 * same;
        let g = PALM_INPUT_SIZE.div_ceil(STRIDES[layer]);
        for y in 0..g {
            for x in 0..g {
                let c = Point2::new((x as f64 + 0.5) / g as f64, (y as f64 + 0.5) / g as f64);
                out.extend(std::iter::repeat_n(c, per_cell));
            }
        }
        layer += same;
    }
    out
}

/// MediaPipe's `hand_landmark_landmarks_to_roi` (`HandLandmarksToRectCalculator` and
/// `RectTransformationCalculator`: scale 2, shift_y −0.1, square on the long side): the
/// region the next frame's landmark model looks at.
pub fn roi_from_landmarks(lm: &[Point2<f64>; 21]) -> Roi {
    const PALM_AND_BASES: [usize; 12] = [0, 1, 2, 3, 5, 6, 9, 10, 13, 14, 17, 18];
    let (w0, m9) = (lm[0], lm[9]);
    let rotation =
        normalize_radians(std::f64::consts::FRAC_PI_2 - (-(m9.y - w0.y)).atan2(m9.x - w0.x));
    let (s, c) = rotation.sin_cos();
    // the points in the hand-aligned frame (image = R(rotation) · local)
    let local = |p: &Point2<f64>| Vector2::new(c * p.x + s * p.y, -s * p.x + c * p.y);
    let (mut lo, mut hi) = (
        Vector2::repeat(f64::INFINITY),
        Vector2::repeat(f64::NEG_INFINITY),
    );
    for &i in &PALM_AND_BASES {
        let q = local(&lm[i]);
        lo = lo.inf(&q);
        hi = hi.sup(&q);
    }
    let mid = (lo + hi) / 2.0;
    let (bw, bh) = (hi.x - lo.x, hi.y - lo.y);
    let center = Point2::new(c * mid.x - s * mid.y, s * mid.x + c * mid.y);
    const SHIFT_Y: f64 = -0.1;
    Roi {
        center: center + Vector2::new(-bh * SHIFT_Y * s, bh * SHIFT_Y * c),
        size: bw.max(bh) * 2.0,
        rotation,
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

fn normalize_radians(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    a - TAU * ((a + PI) / TAU).floor()
}

/// IoU of two `(cx, cy, w, h)` boxes.
fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let (ax0, ay0, ax1, ay1) = (
        a[0] - a[2] / 2.0,
        a[1] - a[3] / 2.0,
        a[0] + a[2] / 2.0,
        a[1] + a[3] / 2.0,
    );
    let (bx0, by0, bx1, by1) = (
        b[0] - b[2] / 2.0,
        b[1] - b[3] / 2.0,
        b[0] + b[2] / 2.0,
        b[1] + b[3] / 2.0,
    );
    let iw = (ax1.min(bx1) - ax0.max(bx0)).max(0.0);
    let ih = (ay1.min(by1) - ay0.max(by0)).max(0.0);
    let inter = iw * ih;
    let union = a[2] * a[3] + b[2] * b[3] - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// MediaPipe's `NonMaxSuppressionCalculator` (WEIGHTED, IoU): the best remaining
/// detection absorbs every remaining one with IoU > 0.3 and itself; its box corners and
/// keypoints become the score-weighted means, its score and anchor stay its own.
fn weighted_nms(dets: &[RawDetection]) -> Vec<RawDetection> {
    let mut order: Vec<usize> = (0..dets.len()).collect();
    // Stable, so ties keep the anchor order (as numpy's stable argsort).
    order.sort_by(|&a, &b| dets[b].score.total_cmp(&dets[a].score));
    let mut out = Vec::new();
    while let Some(&top) = order.first() {
        let tb = dets[top].bbox;
        // The top one always belongs to its own cluster, even with a degenerate box.
        let (cluster, rest): (Vec<usize>, Vec<usize>) = order
            .iter()
            .partition(|&&i| i == top || iou(&tb, &dets[i].bbox) > NMS_IOU);
        order = rest;
        let total: f64 = cluster.iter().map(|&i| dets[i].score).sum();
        let mut corners = [0.0; 4];
        let mut keypoints = [[0.0; 2]; NUM_PALM_KEYPOINTS];
        for &i in &cluster {
            let (d, w) = (&dets[i], dets[i].score / total);
            let b = d.bbox;
            corners[0] += w * (b[0] - b[2] / 2.0);
            corners[1] += w * (b[1] - b[3] / 2.0);
            corners[2] += w * (b[0] + b[2] / 2.0);
            corners[3] += w * (b[1] + b[3] / 2.0);
            for (acc, kp) in keypoints.iter_mut().zip(&d.keypoints) {
                acc[0] += w * kp[0];
                acc[1] += w * kp[1];
            }
        }
        let [x0, y0, x1, y1] = corners;
        out.push(RawDetection {
            anchor: dets[top].anchor,
            score: dets[top].score,
            bbox: [(x0 + x1) / 2.0, (y0 + y1) / 2.0, x1 - x0, y1 - y0],
            keypoints,
        });
    }
    out
}

/// Output pixel centre (u + 0.5, v + 0.5) → source point in image pixels (integer =
/// pixel centre).
#[derive(Clone, Copy, Debug)]
struct Affine([[f64; 3]; 2]);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Border {
    Zero,
    Replicate,
}

/// Bilinear affine resampling of `src` to a `size`×`size` NHWC `f32` tensor of
/// `pixel/255`.
fn warp(src: &RgbImage, m: &Affine, size: usize, border: Border) -> Vec<f32> {
    let (w, h) = (src.width() as i64, src.height() as i64);
    let data = src.as_bytes();
    let tap = |x: i64, y: i64, ch: usize| -> f64 {
        let inside = (0..w).contains(&x) && (0..h).contains(&y);
        if border == Border::Zero && !inside {
            return 0.0;
        }
        let (x, y) = (x.clamp(0, w - 1), y.clamp(0, h - 1));
        f64::from(data[3 * (y * w + x) as usize + ch])
    };
    let [r0, r1] = m.0;
    let mut out = Vec::with_capacity(size * size * 3);
    for v in 0..size {
        let vc = v as f64 + 0.5;
        for u in 0..size {
            let uc = u as f64 + 0.5;
            // Clamping to just outside the image changes no tap's value (outside is zero
            // or the edge either way) and keeps the integer casts in range.
            let x = (r0[0] * uc + r0[1] * vc + r0[2]).clamp(-2.0, (w + 1) as f64);
            let y = (r1[0] * uc + r1[1] * vc + r1[2]).clamp(-2.0, (h + 1) as f64);
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            let (x0, y0) = (x0 as i64, y0 as i64);
            for ch in 0..3 {
                let top = tap(x0, y0, ch) * (1.0 - fx) + tap(x0 + 1, y0, ch) * fx;
                let bot = tap(x0, y0 + 1, ch) * (1.0 - fx) + tap(x0 + 1, y0 + 1, ch) * fx;
                out.push(((top * (1.0 - fy) + bot * fy) / 255.0) as f32);
            }
        }
    }
    out
}

/// An image that is already a model input, as `pixel/255` NHWC.
fn model_input(img: &RgbImage, size: usize, what: &'static str) -> Result<Vec<f32>> {
    let s = size as u32;
    if img.size() != (s, s) {
        return Err(Error::SizeMismatch {
            what,
            expected: (s, s),
            got: img.size(),
        });
    }
    Ok(img
        .as_bytes()
        .iter()
        .map(|&b| (f64::from(b) / 255.0) as f32)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchors_follow_mediapipe_layout() {
        let a = ssd_anchors();
        assert_eq!(a.len(), NUM_ANCHORS);
        // stride 8: (y·24 + x)·2 + k; stride 16: 1152 + (y·12 + x)·6 + k
        assert_eq!(a[0], Point2::new(0.5 / 24.0, 0.5 / 24.0));
        assert_eq!(
            a[(13 * 24 + 11) * 2 + 1],
            Point2::new(11.5 / 24.0, 13.5 / 24.0)
        );
        assert_eq!(
            a[1152 + (8 * 12 + 5) * 6 + 5],
            Point2::new(5.5 / 12.0, 8.5 / 12.0)
        );
        // reference.json: anchor 788 has centre (0.4375, 0.6875)
        assert_eq!(a[788], Point2::new(0.4375, 0.6875));
    }

    #[test]
    fn nms_merges_overlaps_and_keeps_the_top_score() {
        let d = |anchor, score, cx: f64| RawDetection {
            anchor,
            score,
            bbox: [cx, 0.5, 0.2, 0.2],
            keypoints: [[cx, 0.5]; NUM_PALM_KEYPOINTS],
        };
        let dets = [d(0, 0.6, 0.52), d(1, 0.9, 0.5), d(2, 0.7, 0.9)];
        let out = weighted_nms(&dets);
        assert_eq!(out.len(), 2);
        assert_eq!((out[0].anchor, out[0].score), (1, 0.9));
        let want = (0.9 * 0.5 + 0.6 * 0.52) / 1.5;
        assert!((out[0].bbox[0] - want).abs() < 1e-12);
        assert!((out[0].keypoints[3][0] - want).abs() < 1e-12);
        assert_eq!(out[1].anchor, 2);
        // a zero-area box must still terminate and come out
        let z = [RawDetection {
            bbox: [0.5, 0.5, 0.0, 0.0],
            ..d(7, 0.8, 0.5)
        }];
        assert_eq!(weighted_nms(&z).len(), 1);
    }

    #[test]
    fn warp_identity_and_borders() {
        let img = RgbImage::new(2, 1, vec![0, 0, 0, 255, 255, 255]).expect("valid");
        // identity: output pixel centre (u + 0.5) → source u
        let id = Affine([[1.0, 0.0, -0.5], [0.0, 1.0, -0.5]]);
        let out = warp(&img, &id, 2, Border::Zero);
        assert_eq!(out[0], 0.0);
        assert_eq!(out[3], 1.0);
        // row 1 lies outside: zero border gives 0, replicate gives the row above
        assert_eq!(out[2 * 3 + 3], 0.0);
        let out = warp(&img, &id, 2, Border::Replicate);
        assert_eq!(out[2 * 3 + 3], 1.0);
        // half-way between the two pixel centres
        let half = Affine([[1.0, 0.0, 0.0], [0.0, 1.0, -0.5]]);
        let out = warp(&img, &half, 1, Border::Replicate);
        assert!((out[0] - 0.5).abs() < 1e-6);
        // far outside stays finite and in range
        let far = Affine([[1e300, 0.0, -1e300], [0.0, 1.0, f64::MAX]]);
        assert!(
            warp(&img, &far, 3, Border::Replicate)
                .iter()
                .all(|v| (0.0..=1.0).contains(v))
        );
    }

    #[test]
    fn roi_follows_the_wrist_to_knuckle_direction() {
        // fingers straight up: rotation 0, centre shifted up by half the box height
        let mut kp = [Point2::new(100.0, 100.0); NUM_PALM_KEYPOINTS];
        kp[0] = Point2::new(100.0, 120.0);
        kp[2] = Point2::new(100.0, 80.0);
        let palm = PalmDetection {
            score: 0.9,
            anchor: 0,
            center: Point2::new(100.0, 100.0),
            size: Vector2::new(40.0, 50.0),
            keypoints: kp,
        };
        let roi = palm.roi();
        assert!(roi.rotation.abs() < 1e-12);
        assert!((roi.center - Point2::new(100.0, 75.0)).norm() < 1e-9);
        assert!((roi.size - 130.0).abs() < 1e-9);
        // fingers pointing right: +90° (clockwise on screen)
        kp[0] = Point2::new(80.0, 100.0);
        kp[2] = Point2::new(120.0, 100.0);
        let roi = PalmDetection {
            keypoints: kp,
            ..palm
        }
        .roi();
        assert!((roi.rotation - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((roi.center - Point2::new(125.0, 100.0)).norm() < 1e-9);
        // the crop's top centre lies towards the fingers
        let top = roi.to_image(Point2::new(0.5, 0.0));
        assert!(top.x > roi.center.x + 60.0);
    }

    #[test]
    fn config_validation_and_toml() {
        let c: MediaPipeConfig =
            toml::from_str("variant = \"full\"\nmax_hands = 1").expect("parses");
        assert_eq!(c.variant, MediaPipeVariant::Full);
        assert_eq!(c.max_hands, 1);
        assert_eq!(c.min_presence, 0.5);
        assert!(toml::from_str::<MediaPipeConfig>("max_hand = 1").is_err());
        let bad = MediaPipeConfig {
            min_presence: 1.5,
            ..MediaPipeConfig::default()
        };
        assert!(matches!(bad.validate(), Err(Error::Config { .. })));
        let zero = MediaPipeConfig {
            max_hands: 0,
            ..MediaPipeConfig::default()
        };
        assert!(matches!(zero.validate(), Err(Error::Config { .. })));
        let tiles = MediaPipeConfig {
            palm_tiles: 100_000,
            ..MediaPipeConfig::default()
        };
        let err = tiles.validate().expect_err("10^10 tiles");
        assert!(err.to_string().contains("palm_tiles"), "{err}");
        let dir = MediaPipeConfig {
            model_dir: Some("/x".into()),
            ..MediaPipeConfig::default()
        };
        assert_eq!(
            dir.palm_model_path(),
            Path::new("/x/palm_detection_lite.onnx")
        );
    }
}
