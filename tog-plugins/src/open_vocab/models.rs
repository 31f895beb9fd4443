//! The three ONNX models on tract: loading with signature checks, the image
//! preprocessing each one expects, and inference. The signatures are documented in the
//! [parent module](super).

use std::collections::HashMap;
use std::io;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

use tog_core::{Error, Result, RgbImage};
use tract_onnx::prelude::{
    DatumExt, DatumType, Framework, InferenceFact, InferenceModel, InferenceModelExt, IntoRunnable,
    IntoTValue, TValue, Tensor, TractError, TypedModel, TypedRunnableModel, tensor1,
};
use tract_onnx::tract_hir::infer::Factoid;

/// Side of SAM's square input, pixels (the long side of the image is resized to it).
pub const SAM_INPUT_SIZE: usize = 1024;
/// Shape of SAM's image embeddings.
pub const SAM_EMBEDDING_SHAPE: [usize; 4] = [1, 256, 64, 64];
/// Side of SAM's low-resolution mask (the `mask_input` prompt).
pub const SAM_LOW_RES: usize = 256;

/// ImageNet mean and standard deviation (RGB, of `pixel / 255`): Grounding DINO's
/// normalisation.
const IMAGENET_MEAN: [f64; 3] = [0.485, 0.456, 0.406];
const IMAGENET_STD: [f64; 3] = [0.229, 0.224, 0.225];
/// SAM's `pixel_mean` / `pixel_std` (RGB, of the 0–255 pixel).
const SAM_MEAN: [f64; 3] = [123.675, 116.28, 103.53];
const SAM_STD: [f64; 3] = [58.395, 57.12, 57.375];

/// Decoder plans kept per frame size (one camera usually needs one).
const MAX_DECODER_PLANS: usize = 8;

const HOW_TO_GET: &str = "no weights ship with TOG: export Grounding DINO and MobileSAM to \
     ONNX as described in the tog_plugins::open_vocab module docs, and set `detector`, \
     `sam_encoder` and `sam_decoder` in the config to the files";

fn backend(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Backend {
        name: "open-vocab".to_string(),
        source: format!("running {}: {e}", path.display()).into(),
    }
}

/// Runs `f` (third-party code fed a user's file), turning a panic into [`Error::Format`].
fn guarded<T>(path: &Path, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    catch_unwind(AssertUnwindSafe(f))
        .map_err(|_| Error::format(path, format!("the ONNX runtime panicked while {what}")))?
}

/// Reads and parses an ONNX file.
fn read_model(path: &Path) -> Result<InferenceModel> {
    let bytes = std::fs::read(path)
        .map_err(|e| Error::io(path, io::Error::new(e.kind(), format!("{e}; {HOW_TO_GET}"))))?;
    guarded(path, "parsing the file", || {
        tract_onnx::onnx()
            .model_for_read(&mut &bytes[..])
            .map_err(|e| Error::format(path, format!("not a loadable ONNX model: {e:#}")))
    })
}

/// The model's input names, in order.
fn input_names(model: &InferenceModel) -> Vec<String> {
    model
        .input_outlets()
        .map(|o| o.iter().map(|o| model.node(o.node).name.clone()).collect())
        .unwrap_or_default()
}

/// The model's output names, in order.
fn output_names(model: &InferenceModel) -> Vec<String> {
    model
        .output_outlets()
        .map(|o| {
            o.iter()
                .map(|&o| {
                    model
                        .outlet_label(o)
                        .map_or_else(|| model.node(o.node).name.clone(), str::to_string)
                })
                .collect()
        })
        .unwrap_or_default()
}

fn position(names: &[String], name: &str, path: &Path, kind: &str) -> Result<usize> {
    names.iter().position(|n| n == name).ok_or_else(|| {
        Error::format(
            path,
            format!("the model has no {kind} named `{name}` (its {kind}s: {names:?}); see the open_vocab module docs for the expected signature"),
        )
    })
}

/// Checks the declared type and shape of input `ix` against `want` (`None` = any size);
/// symbolic dimensions pass.
fn check_input(
    model: &InferenceModel,
    path: &Path,
    ix: usize,
    dt: DatumType,
    want: &[Option<usize>],
) -> Result<()> {
    let name = &model
        .node(model.input_outlets().map_err(|e| fmt_err(path, e))?[ix].node)
        .name;
    let fact = model.input_fact(ix).map_err(|e| fmt_err(path, e))?;
    if let Some(got) = fact.datum_type.concretize()
        && got != dt
    {
        return Err(Error::format(
            path,
            format!("input `{name}` is {got:?}, expected {dt:?}"),
        ));
    }
    if fact.shape.is_open() {
        return Ok(());
    }
    let got: Vec<Option<usize>> = fact
        .shape
        .dims()
        .map(|d| {
            d.concretize()
                .and_then(|d| d.as_i64())
                .and_then(|d| usize::try_from(d).ok())
        })
        .collect();
    let show = |s: &[Option<usize>]| {
        let d: Vec<String> = s
            .iter()
            .map(|d| d.map_or("?".to_string(), |d| d.to_string()))
            .collect();
        format!("[{}]", d.join(", "))
    };
    let fits = got.len() == want.len()
        && got
            .iter()
            .zip(want)
            .all(|(g, w)| !matches!((g, w), (Some(g), Some(w)) if g != w));
    if !fits {
        return Err(Error::format(
            path,
            format!(
                "input `{name}` has shape {}, expected {}",
                show(&got),
                show(want)
            ),
        ));
    }
    Ok(())
}

fn fmt_err(path: &Path, e: TractError) -> Error {
    Error::format(path, format!("{e:#}"))
}

/// Optimises a model whose inputs are all fixed, checks the concrete output shapes
/// with `check`, and plans it.
fn plan(
    path: &Path,
    model: InferenceModel,
    check: impl FnOnce(&TypedModel) -> Result<()>,
) -> Result<Arc<TypedRunnableModel>> {
    guarded(path, "analysing and optimising the model", || {
        let typed = model.into_optimized().map_err(|e| {
            Error::format(
                path,
                format!("cannot analyse and optimise the model with the inputs fixed as documented: {e:#}"),
            )
        })?;
        check(&typed)?;
        typed
            .into_runnable()
            .map_err(|e| Error::format(path, format!("cannot plan the model: {e:#}")))
    })
}

/// The concrete shape of output `ix`, if the analysis knows it.
fn output_shape(model: &TypedModel, ix: usize) -> Option<Vec<usize>> {
    model
        .output_fact(ix)
        .ok()?
        .shape
        .as_concrete()
        .map(<[usize]>::to_vec)
}

/// An output as a flat `f32` vector and its shape.
fn take_f32(path: &Path, outputs: &[TValue], ix: usize) -> Result<(Vec<f32>, Vec<usize>)> {
    let t = outputs
        .get(ix)
        .ok_or_else(|| backend(path, format!("output {ix} is missing")))?;
    let t = t
        .cast_to::<f32>()
        .map_err(|e| backend(path, format!("output {ix}: {e:#}")))?;
    let view = t
        .to_plain_array_view::<f32>()
        .map_err(|e| backend(path, format!("output {ix}: {e:#}")))?;
    Ok((view.iter().copied().collect(), t.shape().to_vec()))
}

fn tensor(
    path: &Path,
    shape: &[usize],
    data: &[impl tract_onnx::prelude::Datum + Copy],
) -> Result<TValue> {
    Tensor::from_shape(shape, data)
        .map(IntoTValue::into_tvalue)
        .map_err(|e| backend(path, format!("{e:#}")))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum DetectorInput {
    PixelValues,
    PixelMask,
    InputIds,
    AttentionMask,
    TokenTypeIds,
}

/// What the detector returned for one prompt.
#[derive(Clone, Debug)]
pub(crate) struct DetectorOutput {
    /// `[Q, logit_len]` token logits, row-major.
    pub logits: Vec<f32>,
    /// `[Q, 4]` boxes `(cx, cy, w, h)`, normalised to the image.
    pub boxes: Vec<f32>,
    /// Number of queries `Q`.
    pub queries: usize,
    /// Length of a query's logit row (`T'`).
    pub logit_len: usize,
}

/// The open-vocabulary detector (Grounding DINO), its inputs fixed at load.
pub(crate) struct Detector {
    plan: Arc<TypedRunnableModel>,
    path: PathBuf,
    order: Vec<DetectorInput>,
    logits_ix: usize,
    boxes_ix: usize,
    /// Side of the square `pixel_values`.
    pub size: usize,
    /// Token sequence length `T` the model runs with.
    pub text_len: usize,
}

impl Detector {
    /// Loads the detector with `pixel_values` fixed to `[1, 3, size, size]` and the
    /// token inputs to `[1, T]`: `T` is the model's own when it declares one, else
    /// `text_len`.
    pub fn load(path: &Path, size: usize, text_len: usize) -> Result<Self> {
        let mut model = read_model(path)?;
        let inputs = input_names(&model);
        let outputs = output_names(&model);
        let mut order = Vec::with_capacity(inputs.len());
        for name in &inputs {
            order.push(match name.as_str() {
                "pixel_values" => DetectorInput::PixelValues,
                "pixel_mask" => DetectorInput::PixelMask,
                "input_ids" => DetectorInput::InputIds,
                "attention_mask" => DetectorInput::AttentionMask,
                "token_type_ids" => DetectorInput::TokenTypeIds,
                other => {
                    return Err(Error::format(
                        path,
                        format!(
                            "unexpected detector input `{other}` (inputs: {inputs:?}); expected pixel_values, input_ids, attention_mask and optionally token_type_ids, pixel_mask"
                        ),
                    ));
                }
            });
        }
        for required in ["pixel_values", "input_ids", "attention_mask"] {
            position(&inputs, required, path, "input")?;
        }
        let logits_ix = position(&outputs, "logits", path, "output")?;
        let boxes_ix = position(&outputs, "pred_boxes", path, "output")?;
        // A model exported with a fixed text length keeps it.
        let ids_ix = position(&inputs, "input_ids", path, "input")?;
        let declared_len = model
            .input_fact(ids_ix)
            .ok()
            .filter(|f| !f.shape.is_open())
            .and_then(|f| f.shape.dim(1))
            .and_then(|d| d.concretize())
            .and_then(|d| d.as_i64())
            .and_then(|d| usize::try_from(d).ok());
        let text_len = declared_len.unwrap_or(text_len);
        for (ix, input) in order.iter().enumerate() {
            let (dt, shape): (DatumType, Vec<usize>) = match input {
                DetectorInput::PixelValues => (DatumType::F32, vec![1, 3, size, size]),
                DetectorInput::PixelMask => (DatumType::I64, vec![1, size, size]),
                _ => (DatumType::I64, vec![1, text_len]),
            };
            let want: Vec<Option<usize>> = shape.iter().copied().map(Some).collect();
            check_input(&model, path, ix, dt, &want).map_err(|e| match (input, e) {
                (DetectorInput::PixelValues, Error::Format { path, reason }) => Error::Format {
                    path,
                    reason: format!(
                        "{reason}; set `detector_size` to the size the model was exported for"
                    ),
                },
                (_, e) => e,
            })?;
            let fact: InferenceFact = if dt == DatumType::F32 {
                f32::fact(&shape).into()
            } else {
                i64::fact(&shape).into()
            };
            model
                .set_input_fact(ix, fact)
                .map_err(|e| fmt_err(path, e))?;
        }
        let plan = plan(path, model, |typed| {
            let logits = output_shape(typed, logits_ix);
            let boxes = output_shape(typed, boxes_ix);
            match (&logits, &boxes) {
                (Some(l), Some(b))
                    if l.len() == 3
                        && b.len() == 3
                        && l[0] == 1
                        && b[0] == 1
                        && b[2] == 4
                        && l[1] == b[1] =>
                {
                    Ok(())
                }
                (None, _) | (_, None) => Ok(()), // checked again on every run
                _ => Err(Error::format(
                    path,
                    format!(
                        "outputs `logits` {logits:?} and `pred_boxes` {boxes:?}; expected [1, Q, T'] and [1, Q, 4]"
                    ),
                )),
            }
        })?;
        tracing::debug!(path = %path.display(), size, text_len, "open-vocab detector loaded");
        Ok(Self {
            plan,
            path: path.to_path_buf(),
            order,
            logits_ix,
            boxes_ix,
            size,
            text_len,
        })
    }

    /// Runs the detector on `pixel_values` (`[1, 3, size, size]`, from
    /// [`detector_input`]) and token ids and mask of length `text_len`.
    pub fn run(&self, pixels: &[f32], ids: &[i64], mask: &[i64]) -> Result<DetectorOutput> {
        let (s, t) = (self.size, self.text_len);
        let p = &self.path;
        let inputs = self
            .order
            .iter()
            .map(|input| match input {
                DetectorInput::PixelValues => tensor(p, &[1, 3, s, s], pixels),
                DetectorInput::PixelMask => tensor(p, &[1, s, s], &vec![1i64; s * s]),
                DetectorInput::InputIds => tensor(p, &[1, t], ids),
                DetectorInput::AttentionMask => tensor(p, &[1, t], mask),
                DetectorInput::TokenTypeIds => tensor(p, &[1, t], &vec![0i64; t]),
            })
            .collect::<Result<_>>()?;
        let outputs = self
            .plan
            .run(inputs)
            .map_err(|e| backend(p, format!("{e:#}")))?;
        let (logits, ls) = take_f32(p, &outputs, self.logits_ix)?;
        let (boxes, bs) = take_f32(p, &outputs, self.boxes_ix)?;
        if !(ls.len() == 3
            && bs.len() == 3
            && ls[0] == 1
            && bs[0] == 1
            && bs[2] == 4
            && ls[1] == bs[1])
        {
            return Err(backend(
                p,
                format!(
                    "outputs `logits` {ls:?} and `pred_boxes` {bs:?}; expected [1, Q, T'] and [1, Q, 4]"
                ),
            ));
        }
        Ok(DetectorOutput {
            logits,
            boxes,
            queries: bs[1],
            logit_len: ls[2],
        })
    }
}

/// SAM's image encoder, its input fixed to `[1, 3, 1024, 1024]`.
pub(crate) struct SamEncoder {
    plan: Arc<TypedRunnableModel>,
    path: PathBuf,
    out_ix: usize,
}

impl SamEncoder {
    /// Loads the encoder: one `f32` input, an output `image_embeddings` (or a single
    /// output) of [`SAM_EMBEDDING_SHAPE`].
    pub fn load(path: &Path) -> Result<Self> {
        let mut model = read_model(path)?;
        let inputs = input_names(&model);
        let outputs = output_names(&model);
        if inputs.len() != 1 {
            return Err(Error::format(
                path,
                format!(
                    "the encoder has inputs {inputs:?}; expected one, `image` f32 [1, 3, 1024, 1024]"
                ),
            ));
        }
        let out_ix = match outputs.iter().position(|n| n == "image_embeddings") {
            Some(ix) => ix,
            None if outputs.len() == 1 => 0,
            None => {
                return Err(Error::format(
                    path,
                    format!("the encoder has outputs {outputs:?}; expected `image_embeddings`"),
                ));
            }
        };
        let shape = [1, 3, SAM_INPUT_SIZE, SAM_INPUT_SIZE];
        check_input(&model, path, 0, DatumType::F32, &shape.map(Some))?;
        model
            .set_input_fact(0, f32::fact(shape).into())
            .map_err(|e| fmt_err(path, e))?;
        let plan = plan(path, model, |typed| match output_shape(typed, out_ix) {
            Some(s) if s != SAM_EMBEDDING_SHAPE => Err(Error::format(
                path,
                format!("`image_embeddings` has shape {s:?}, expected {SAM_EMBEDDING_SHAPE:?}"),
            )),
            _ => Ok(()),
        })?;
        Ok(Self {
            plan,
            path: path.to_path_buf(),
            out_ix,
        })
    }

    /// The image embeddings of a SAM input (from [`sam_input`]).
    pub fn run(&self, image: &[f32]) -> Result<Vec<f32>> {
        let p = &self.path;
        let x = tensor(p, &[1, 3, SAM_INPUT_SIZE, SAM_INPUT_SIZE], image)?;
        let outputs = self
            .plan
            .run(std::iter::once(x).collect())
            .map_err(|e| backend(p, format!("{e:#}")))?;
        let (emb, shape) = take_f32(p, &outputs, self.out_ix)?;
        if shape != SAM_EMBEDDING_SHAPE {
            return Err(backend(
                p,
                format!("`image_embeddings` has shape {shape:?}, expected {SAM_EMBEDDING_SHAPE:?}"),
            ));
        }
        Ok(emb)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum DecoderInput {
    ImageEmbeddings,
    PointCoords,
    PointLabels,
    MaskInput,
    HasMaskInput,
    OrigImSize,
}

const DECODER_INPUTS: [(&str, DecoderInput); 6] = [
    ("image_embeddings", DecoderInput::ImageEmbeddings),
    ("point_coords", DecoderInput::PointCoords),
    ("point_labels", DecoderInput::PointLabels),
    ("mask_input", DecoderInput::MaskInput),
    ("has_mask_input", DecoderInput::HasMaskInput),
    ("orig_im_size", DecoderInput::OrigImSize),
];

/// What the decoder returned for one box prompt.
#[derive(Clone, Debug)]
pub(crate) struct DecoderOutput {
    /// `[K, H, W]` mask logits, row-major.
    pub masks: Vec<f32>,
    /// `[K]` predicted IoUs.
    pub ious: Vec<f32>,
}

/// SAM's prompt decoder. Its output size follows the *value* of `orig_im_size`, so it
/// is planned once per frame size, with that value known to the analysis.
pub(crate) struct SamDecoder {
    model: InferenceModel,
    path: PathBuf,
    order: Vec<DecoderInput>,
    masks_ix: usize,
    iou_ix: usize,
    plans: Mutex<HashMap<(usize, usize), Arc<TypedRunnableModel>>>,
}

impl SamDecoder {
    /// Parses the decoder and checks its signature; plans are made on first use.
    pub fn load(path: &Path) -> Result<Self> {
        let model = read_model(path)?;
        let inputs = input_names(&model);
        let outputs = output_names(&model);
        let mut order = Vec::with_capacity(inputs.len());
        for name in &inputs {
            let Some(&(_, input)) = DECODER_INPUTS.iter().find(|(n, _)| n == name) else {
                return Err(Error::format(
                    path,
                    format!(
                        "unexpected decoder input `{name}` (inputs: {inputs:?}); expected those of SAM's scripts/export_onnx_model.py"
                    ),
                ));
            };
            order.push(input);
        }
        for (name, _) in DECODER_INPUTS {
            position(&inputs, name, path, "input")?;
        }
        for (ix, input) in order.iter().enumerate() {
            let want: Vec<Option<usize>> = match input {
                DecoderInput::ImageEmbeddings => SAM_EMBEDDING_SHAPE.map(Some).to_vec(),
                DecoderInput::PointCoords => vec![Some(1), None, Some(2)],
                DecoderInput::PointLabels => vec![Some(1), None],
                DecoderInput::MaskInput => {
                    vec![Some(1), Some(1), Some(SAM_LOW_RES), Some(SAM_LOW_RES)]
                }
                DecoderInput::HasMaskInput => vec![Some(1)],
                DecoderInput::OrigImSize => vec![Some(2)],
            };
            check_input(&model, path, ix, DatumType::F32, &want)?;
        }
        let masks_ix = position(&outputs, "masks", path, "output")?;
        let iou_ix = position(&outputs, "iou_predictions", path, "output")?;
        let decoder = Self {
            model,
            path: path.to_path_buf(),
            order,
            masks_ix,
            iou_ix,
            plans: Mutex::new(HashMap::new()),
        };
        Ok(decoder)
    }

    fn plan_for(&self, width: usize, height: usize) -> Result<Arc<TypedRunnableModel>> {
        let key = (width, height);
        if let Some(p) = self
            .plans
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .get(&key)
        {
            return Ok(Arc::clone(p));
        }
        let path = &self.path;
        let mut model = self.model.clone();
        for (ix, input) in self.order.iter().enumerate() {
            let fact: InferenceFact = match input {
                DecoderInput::ImageEmbeddings => f32::fact(SAM_EMBEDDING_SHAPE).into(),
                DecoderInput::PointCoords => f32::fact([1, 2, 2]).into(),
                DecoderInput::PointLabels => f32::fact([1, 2]).into(),
                DecoderInput::MaskInput => f32::fact([1, 1, SAM_LOW_RES, SAM_LOW_RES]).into(),
                DecoderInput::HasMaskInput => f32::fact([1]).into(),
                // The value, not only the shape: the mask upsampling depends on it.
                DecoderInput::OrigImSize => {
                    InferenceFact::from(tensor1(&[height as f32, width as f32]))
                }
            };
            model
                .set_input_fact(ix, fact)
                .map_err(|e| fmt_err(path, e))?;
        }
        let (masks_ix, iou_ix) = (self.masks_ix, self.iou_ix);
        let plan = plan(path, model, |typed| {
            let masks = output_shape(typed, masks_ix);
            let ious = output_shape(typed, iou_ix);
            match (&masks, &ious) {
                (Some(m), Some(i))
                    if !(m.len() == 4
                        && m[0] == 1
                        && m[2] == height
                        && m[3] == width
                        && i == &[1, m[1]]) =>
                {
                    Err(Error::format(
                        path,
                        format!(
                            "outputs `masks` {m:?} and `iou_predictions` {i:?}; expected [1, K, {height}, {width}] and [1, K]"
                        ),
                    ))
                }
                _ => Ok(()),
            }
        })?;
        let mut plans = self.plans.lock().unwrap_or_else(PoisonError::into_inner);
        if plans.len() >= MAX_DECODER_PLANS {
            plans.clear();
        }
        plans.insert(key, Arc::clone(&plan));
        Ok(plan)
    }

    /// Masks for the box with corners `corners` (in the 1024 frame of [`sam_input`]) on
    /// a `width × height` image whose embeddings are `embeddings`.
    pub fn run(
        &self,
        embeddings: &[f32],
        corners: [[f32; 2]; 2],
        width: usize,
        height: usize,
    ) -> Result<DecoderOutput> {
        let plan = self.plan_for(width, height)?;
        let p = &self.path;
        let coords = [corners[0][0], corners[0][1], corners[1][0], corners[1][1]];
        let inputs = self
            .order
            .iter()
            .map(|input| match input {
                DecoderInput::ImageEmbeddings => tensor(p, &SAM_EMBEDDING_SHAPE, embeddings),
                DecoderInput::PointCoords => tensor(p, &[1, 2, 2], &coords),
                // SAM's labels for a box's top-left and bottom-right corners.
                DecoderInput::PointLabels => tensor(p, &[1, 2], &[2.0f32, 3.0]),
                DecoderInput::MaskInput => tensor(
                    p,
                    &[1, 1, SAM_LOW_RES, SAM_LOW_RES],
                    &vec![0.0f32; SAM_LOW_RES * SAM_LOW_RES],
                ),
                DecoderInput::HasMaskInput => tensor(p, &[1], &[0.0f32]),
                DecoderInput::OrigImSize => tensor(p, &[2], &[height as f32, width as f32]),
            })
            .collect::<Result<_>>()?;
        let outputs = plan.run(inputs).map_err(|e| backend(p, format!("{e:#}")))?;
        let (masks, ms) = take_f32(p, &outputs, self.masks_ix)?;
        let (ious, is) = take_f32(p, &outputs, self.iou_ix)?;
        if !(ms.len() == 4
            && ms[0] == 1
            && ms[1] >= 1
            && ms[2] == height
            && ms[3] == width
            && is == [1, ms[1]])
        {
            return Err(backend(
                p,
                format!(
                    "outputs `masks` {ms:?} and `iou_predictions` {is:?}; expected [1, K, {height}, {width}] and [1, K]"
                ),
            ));
        }
        Ok(DecoderOutput { masks, ious })
    }
}

/// Bilinear resampling (pixel centres aligned, edges replicated) of `rgb` to
/// `out_w × out_h`, written planar (NCHW) into a `canvas × canvas` zero tensor at its
/// top-left, each value through `f(channel, value in 0..=255)`.
fn resize_planar(
    rgb: &RgbImage,
    out_w: usize,
    out_h: usize,
    canvas: usize,
    f: impl Fn(usize, f64) -> f32,
) -> Vec<f32> {
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    let data = rgb.as_bytes();
    let plane = canvas * canvas;
    let mut out = vec![0.0f32; 3 * plane];
    let (sx, sy) = (w as f64 / out_w as f64, h as f64 / out_h as f64);
    let axis = |i: usize, s: f64, n: usize| {
        let x = ((i as f64 + 0.5) * s - 0.5).clamp(0.0, (n - 1) as f64);
        let x0 = x.floor() as usize;
        (x0, (x0 + 1).min(n - 1), x - x0 as f64)
    };
    for y in 0..out_h.min(canvas) {
        let (y0, y1, fy) = axis(y, sy, h);
        for x in 0..out_w.min(canvas) {
            let (x0, x1, fx) = axis(x, sx, w);
            for ch in 0..3 {
                let at = |u: usize, v: usize| f64::from(data[3 * (v * w + u) + ch]);
                let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
                let bot = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
                out[ch * plane + y * canvas + x] = f(ch, top * (1.0 - fy) + bot * fy);
            }
        }
    }
    out
}

/// Grounding DINO's `pixel_values`: `rgb` stretched to `size × size`, `pixel / 255`
/// normalised with the ImageNet mean and std, NCHW.
pub(crate) fn detector_input(rgb: &RgbImage, size: usize) -> Vec<f32> {
    resize_planar(rgb, size, size, size, |ch, v| {
        ((v / 255.0 - IMAGENET_MEAN[ch]) / IMAGENET_STD[ch]) as f32
    })
}

/// SAM's preprocessing (`ResizeLongestSide(1024)`, `(pixel − mean) / std`, zero padding
/// at the bottom and right), and the factors `(sx, sy)` that take image pixel
/// coordinates into that 1024 frame.
pub(crate) fn sam_input(rgb: &RgbImage) -> (Vec<f32>, [f64; 2]) {
    let (w, h) = (f64::from(rgb.width()), f64::from(rgb.height()));
    let scale = SAM_INPUT_SIZE as f64 / w.max(h);
    // SAM's `get_preprocess_shape`: int(side * scale + 0.5)
    let new_w = ((w * scale + 0.5) as usize).clamp(1, SAM_INPUT_SIZE);
    let new_h = ((h * scale + 0.5) as usize).clamp(1, SAM_INPUT_SIZE);
    let x = resize_planar(rgb, new_w, new_h, SAM_INPUT_SIZE, |ch, v| {
        ((v - SAM_MEAN[ch]) / SAM_STD[ch]) as f32
    });
    (x, [new_w as f64 / w, new_h as f64 / h])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resize_keeps_a_uniform_image_uniform_and_pads_with_zero() {
        let img = RgbImage::filled(10, 4, [255, 0, 128]).expect("valid");
        let x = detector_input(&img, 8);
        assert_eq!(x.len(), 3 * 64);
        let r = ((1.0 - 0.485) / 0.229) as f32;
        assert!(x[..64].iter().all(|v| (v - r).abs() < 1e-5));
        let (s, [sx, sy]) = sam_input(&img);
        assert_eq!(s.len(), 3 * SAM_INPUT_SIZE * SAM_INPUT_SIZE);
        // 10 × 4 → 1024 × 410 (4 · 102.4 + 0.5 = 410.1)
        assert!((sx - 102.4).abs() < 1e-9);
        assert!((sy - 102.5).abs() < 1e-9);
        let g = ((0.0 - 116.28) / 57.12) as f32;
        let plane = SAM_INPUT_SIZE * SAM_INPUT_SIZE;
        assert!((s[plane + 409 * SAM_INPUT_SIZE + 1023] - g).abs() < 1e-5);
        assert_eq!(s[plane + 410 * SAM_INPUT_SIZE], 0.0);
    }

    #[test]
    fn resize_interpolates_between_pixel_centres() {
        let img = RgbImage::new(2, 1, vec![0, 0, 0, 255, 255, 255]).expect("valid");
        // 2 → 4: output centres at source x = -0.25, 0.25, 0.75, 1.25
        let x = resize_planar(&img, 4, 1, 4, |_, v| v as f32);
        assert_eq!(&x[..4], &[0.0, 63.75, 191.25, 255.0]);
    }
}
