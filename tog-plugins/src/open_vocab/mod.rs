//! [`OpenVocabGuidance`]: language guidance with real models. An open-vocabulary
//! detector (Grounding DINO) finds the box the instruction names, a promptable
//! segmenter (MobileSAM, encoder + decoder) turns the box into a mask. The three ONNX
//! files and the detector's `vocab.txt` are the user's ([`OpenVocabConfig`]); no weights
//! ship with TOG. Models run on the pure-Rust `tract` runtime, loaded and optimised once
//! in [`OpenVocabGuidance::new`]; `locate` takes `&self` and may run on several threads.
//!
//! # What `locate` does
//! 1. **Prompt**: the instruction, trimmed and lower-cased, with `" ."` appended unless
//!    it ends with `.` (Grounding DINO's `preprocess_caption`), tokenised with BERT
//!    WordPiece ([`tokenizer`]) to `[CLS] … [SEP]`, padded with `[PAD]` (attention mask 0)
//!    to the detector's text length `T`. An empty instruction, one without a word, or
//!    one longer than `T` tokens is [`Error::NotGrounded`].
//! 2. **Detect**: the image stretched to `detector_size²` (bilinear), `pixel / 255`
//!    normalised with the ImageNet mean `(0.485, 0.456, 0.406)` and std `(0.229, 0.224,
//!    0.225)`. A query's score is the largest `sigmoid(logit)` over the prompt's word
//!    tokens (not `[CLS]`, `[SEP]`, `[PAD]`, `.` or `?`, Grounding DINO's special
//!    tokens). Queries scoring above `box_threshold` are the candidates; none is
//!    [`Error::NotGrounded`] (the message gives the best score). The candidate's
//!    *phrase* (in its label) is its tokens above `text_threshold`, as in Grounding
//!    DINO's `get_phrases_from_posmap`.
//! 3. **Decide**: candidates overlapping a better one with IoU ≥ 0.5 are duplicates and
//!    dropped. When the runner-up scores less than `min_margin` below the best, the
//!    instruction is [`Error::Ambiguous`], naming every candidate within the margin
//!    (`"box at (u0, v0)-(u1, v1), score 0.61"`, pixels).
//! 4. **Segment**: SAM's encoder on the image resized so its long side is 1024
//!    (`int(side · 1024 / long + 0.5)`, bilinear), normalised with SAM's
//!    `pixel_mean (123.675, 116.28, 103.53)` / `pixel_std (58.395, 57.12, 57.375)` on
//!    0–255 and zero-padded bottom-right to 1024 × 1024; the decoder with the box's two
//!    corners in that 1024 frame as `point_coords`, labels `[2, 3]`, no mask prompt and
//!    `orig_im_size = [H, W]`. The mask with the best `iou_predictions` is thresholded at
//!    0 (SAM's `mask_threshold`).
//! 5. **Target**: the mask (frame-sized), seeds sampled by farthest-point sampling over
//!    its pixels with depth ([`tog_guidance::sampling`]), confidence = the detector score,
//!    label `"<instruction>": <phrase> box at …`. An empty mask, or one with no depth
//!    reading under it, is [`Error::EmptyTarget`].
//!
//! Box coordinates are continuous pixel coordinates with pixel `i` spanning `[i, i+1)`
//! (the models' convention), so `cx · W` is used as is.
//!
//! # Model files and their signatures
//! Inputs and outputs are matched **by name**. Dimensions written as names may be
//! symbolic in the file; they are fixed when the model is loaded.
//!
//! **Detector** ([`OpenVocabConfig::detector`]), the Hugging Face
//! `GroundingDinoForObjectDetection` signature:
//!
//! | name | dtype | shape | notes |
//! |---|---|---|---|
//! | in `pixel_values` | f32 | `[1, 3, S, S]` | `S` = `detector_size` (800); a file with a fixed other size is an error asking to set `detector_size` |
//! | in `input_ids` | i64 | `[1, T]` | `T`: the file's if fixed, else `max_text_len` (256) |
//! | in `attention_mask` | i64 | `[1, T]` | 1 on the prompt's tokens, 0 on padding |
//! | in `token_type_ids` | i64 | `[1, T]` | optional; zeros |
//! | in `pixel_mask` | i64 | `[1, S, S]` | optional; ones |
//! | out `logits` | f32 | `[1, Q, T']` | token logits per query (Q = 900, T' = 256 for the usual export); positions `≥ min(T, T')` are ignored |
//! | out `pred_boxes` | f32 | `[1, Q, 4]` | `(cx, cy, w, h)` normalised to the image |
//!
//! Any other input is an error. IDEA-Research's own export (inputs `img`,
//! `position_ids`, `text_token_mask`, output `boxes`) is not this signature; re-export
//! from Hugging Face. A sketch of the export (PyTorch, `transformers`):
//!
//! ```text
//! from transformers import AutoProcessor, GroundingDinoForObjectDetection
//! mid = "IDEA-Research/grounding-dino-tiny"
//! model = GroundingDinoForObjectDetection.from_pretrained(mid).eval()
//! class Wrap(torch.nn.Module):
//!     def __init__(self, m): super().__init__(); self.m = m
//!     def forward(self, pixel_values, input_ids, attention_mask, token_type_ids):
//!         o = self.m(pixel_values=pixel_values, input_ids=input_ids,
//!                    attention_mask=attention_mask, token_type_ids=token_type_ids)
//!         return o.logits, o.pred_boxes
//! T = 256
//! args = (torch.zeros(1, 3, 800, 800), torch.zeros(1, T, dtype=torch.long),
//!         torch.ones(1, T, dtype=torch.long), torch.zeros(1, T, dtype=torch.long))
//! torch.onnx.export(Wrap(model), args, "grounding_dino.onnx", opset_version=17,
//!     input_names=["pixel_values", "input_ids", "attention_mask", "token_type_ids"],
//!     output_names=["logits", "pred_boxes"])
//! AutoProcessor.from_pretrained(mid).tokenizer.save_vocabulary(".")  # vocab.txt
//! ```
//!
//! **SAM encoder** ([`OpenVocabConfig::sam_encoder`]): one input (named `image` in the
//! usual export; the name is not checked), f32 `[1, 3, 1024, 1024]`, the preprocessed
//! image of step 4; output `image_embeddings` (or the only output) f32
//! `[1, 256, 64, 64]`. Encoders that take the raw `[H, W, 3]` image and preprocess
//! inside are not supported. For MobileSAM:
//! `torch.onnx.export(sam.image_encoder, torch.zeros(1, 3, 1024, 1024),
//! "mobile_sam_encoder.onnx", input_names=["image"], output_names=["image_embeddings"],
//! opset_version=17)` with `sam = sam_model_registry["vit_t"](checkpoint="mobile_sam.pt")`.
//!
//! **SAM decoder** ([`OpenVocabConfig::sam_decoder`]), the signature of
//! `scripts/export_onnx_model.py` in the SAM and MobileSAM repositories
//! (`python scripts/export_onnx_model.py --checkpoint mobile_sam.pt --model-type vit_t
//! --output mobile_sam_decoder.onnx`, with or without `--return-single-mask`):
//!
//! | name | dtype | shape | fed with |
//! |---|---|---|---|
//! | in `image_embeddings` | f32 | `[1, 256, 64, 64]` | the encoder's output |
//! | in `point_coords` | f32 | `[1, N, 2]` | `N = 2`: the box's top-left and bottom-right corners, `(x, y)` in the 1024 frame |
//! | in `point_labels` | f32 | `[1, N]` | `[2, 3]` (box corners) |
//! | in `mask_input` | f32 | `[1, 1, 256, 256]` | zeros |
//! | in `has_mask_input` | f32 | `[1]` | `[0]` |
//! | in `orig_im_size` | f32 | `[2]` | `[H, W]` of the frame |
//! | out `masks` | f32 | `[1, K, H, W]` | mask logits at the frame's size; K = 1 or 4 |
//! | out `iou_predictions` | f32 | `[1, K]` | the best one's mask is used |
//! | out `low_res_masks` | f32 | `[1, K, 256, 256]` | not used |
//!
//! Because the mask size follows the *value* of `orig_im_size`, the decoder is optimised
//! once per frame size (on the first frame of that size), with that value fixed.
//!
//! **Vocabulary** ([`OpenVocabConfig::vocab`]): the text encoder's WordPiece
//! `vocab.txt` (`bert-base-uncased` for Grounding DINO), one token a line.
//!
//! # Errors
//! A missing file is [`Error::Io`] naming it and saying how to get it; a file that is
//! not ONNX, or whose inputs, outputs, types or shapes differ from the tables, is
//! [`Error::Format`]; bad config values are [`Error::Config`]; a model failing at
//! inference (or returning shapes other than the tables') is [`Error::Backend`].

pub mod tokenizer;

mod models;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use tog_core::{Error, Mask, Result, RgbImage, RgbdFrame, Target};
use tog_guidance::sampling::masked_points;
use tog_guidance::{
    Cue, CueKind, DEFAULT_REGION_CENTRES, Guidance, sample_region_centres, unsupported,
};

use models::{Detector, SamDecoder, SamEncoder, detector_input, sam_input};
pub use models::{SAM_EMBEDDING_SHAPE, SAM_INPUT_SIZE, SAM_LOW_RES};
pub use tokenizer::{Encoding, WordPiece};

/// Candidates overlapping a better one at least this much are duplicates of it.
pub const DUPLICATE_IOU: f64 = 0.5;

const PLUGIN: &str = "open-vocab";

/// Configuration of [`OpenVocabGuidance`] (TOML: unknown keys are errors; the four
/// paths are required, the rest optional).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenVocabConfig {
    /// The Grounding DINO ONNX file (signature in the [module docs](self)).
    pub detector: PathBuf,
    /// The SAM / MobileSAM image-encoder ONNX file.
    pub sam_encoder: PathBuf,
    /// The SAM / MobileSAM prompt-decoder ONNX file.
    pub sam_decoder: PathBuf,
    /// The detector's BERT WordPiece `vocab.txt`.
    pub vocab: PathBuf,
    /// Boxes whose score is above this are candidates, `[0, 1]` (Grounding DINO: 0.35).
    #[serde(default = "defaults::box_threshold")]
    pub box_threshold: f32,
    /// Tokens above this make up a box's phrase (its label), `[0, 1]` (Grounding DINO:
    /// 0.25).
    #[serde(default = "defaults::text_threshold")]
    pub text_threshold: f32,
    /// Side of the square the image is resized to for the detector, pixels (800).
    #[serde(default = "defaults::detector_size")]
    pub detector_size: u32,
    /// Token sequence length `T` for detectors exported with a symbolic one (256,
    /// Grounding DINO's `max_text_len`); prompts are padded to it.
    #[serde(default = "defaults::max_text_len")]
    pub max_text_len: usize,
    /// A runner-up scoring less than this below the best makes the instruction
    /// ambiguous, score units in `[0, 1]` (0.1; 0 turns the check off).
    #[serde(default = "defaults::min_margin")]
    pub min_margin: f32,
    /// Region centres to sample on the target.
    #[serde(default = "defaults::num_seeds")]
    pub num_seeds: usize,
}

mod defaults {
    pub fn box_threshold() -> f32 {
        0.35
    }
    pub fn text_threshold() -> f32 {
        0.25
    }
    pub fn detector_size() -> u32 {
        800
    }
    pub fn max_text_len() -> usize {
        256
    }
    pub fn min_margin() -> f32 {
        0.1
    }
    pub fn num_seeds() -> usize {
        tog_guidance::DEFAULT_REGION_CENTRES
    }
}

impl OpenVocabConfig {
    /// A configuration with the given files and every other value at its default.
    pub fn new(
        detector: impl Into<PathBuf>,
        sam_encoder: impl Into<PathBuf>,
        sam_decoder: impl Into<PathBuf>,
        vocab: impl Into<PathBuf>,
    ) -> Self {
        Self {
            detector: detector.into(),
            sam_encoder: sam_encoder.into(),
            sam_decoder: sam_decoder.into(),
            vocab: vocab.into(),
            box_threshold: defaults::box_threshold(),
            text_threshold: defaults::text_threshold(),
            detector_size: defaults::detector_size(),
            max_text_len: defaults::max_text_len(),
            min_margin: defaults::min_margin(),
            num_seeds: DEFAULT_REGION_CENTRES,
        }
    }

    /// Checks the values' ranges (not the files; [`OpenVocabGuidance::new`] does).
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| Error::Config {
            plugin: PLUGIN.to_string(),
            reason,
        };
        for (name, p) in [
            ("detector", &self.detector),
            ("sam_encoder", &self.sam_encoder),
            ("sam_decoder", &self.sam_decoder),
            ("vocab", &self.vocab),
        ] {
            if p.as_os_str().is_empty() {
                return Err(bad(format!("`{name}` is empty; set it to the file's path")));
            }
        }
        for (name, v) in [
            ("box_threshold", self.box_threshold),
            ("text_threshold", self.text_threshold),
            ("min_margin", self.min_margin),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(bad(format!("`{name}` is {v}; it must be in [0, 1]")));
            }
        }
        if !(32..=4096).contains(&self.detector_size) {
            return Err(bad(format!(
                "`detector_size` is {}; it must be in 32..=4096 pixels (Grounding DINO: 800)",
                self.detector_size
            )));
        }
        if !(3..=4096).contains(&self.max_text_len) {
            return Err(bad(format!(
                "`max_text_len` is {}; it must be in 3..=4096 tokens (Grounding DINO: 256)",
                self.max_text_len
            )));
        }
        if self.num_seeds == 0 {
            return Err(bad("`num_seeds` is 0; it must be at least 1".to_string()));
        }
        Ok(())
    }
}

/// One box the detector found for an instruction.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// `(u0, v0, u1, v1)`: the box's corners in image pixels (pixel `i` spans
    /// `[i, i+1)`), clamped to the image.
    pub bbox: [f64; 4],
    /// The detector's score, `[0, 1]`: the largest token probability over the prompt's
    /// words.
    pub score: f64,
    /// The prompt's words whose probability is above `text_threshold`.
    pub phrase: String,
}

impl Detection {
    /// `"box at (u0, v0)-(u1, v1), score 0.61"`.
    pub fn describe(&self) -> String {
        let [u0, v0, u1, v1] = self.bbox;
        format!(
            "box at ({u0:.0}, {v0:.0})-({u1:.0}, {v1:.0}), score {:.2}",
            self.score
        )
    }

    /// Intersection over union with `other`.
    pub fn iou(&self, other: &Detection) -> f64 {
        let [a0, a1, a2, a3] = self.bbox;
        let [b0, b1, b2, b3] = other.bbox;
        let iw = (a2.min(b2) - a0.max(b0)).max(0.0);
        let ih = (a3.min(b3) - a1.max(b1)).max(0.0);
        let inter = iw * ih;
        let union = (a2 - a0) * (a3 - a1) + (b2 - b0) * (b3 - b1) - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }
}

/// Grounding DINO + MobileSAM language guidance (see the [module docs](self)).
pub struct OpenVocabGuidance {
    config: OpenVocabConfig,
    tokenizer: WordPiece,
    detector: Detector,
    encoder: SamEncoder,
    decoder: SamDecoder,
}

impl std::fmt::Debug for OpenVocabGuidance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenVocabGuidance")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl OpenVocabGuidance {
    /// Validates the config, reads the vocabulary and loads, checks and optimises the
    /// three models (errors in the [module docs](self#errors)).
    #[tracing::instrument(name = "open_vocab_new", skip_all)]
    pub fn new(config: OpenVocabConfig) -> Result<Self> {
        config.validate()?;
        let tokenizer = WordPiece::from_file(&config.vocab)?;
        let detector = Detector::load(
            &config.detector,
            config.detector_size as usize,
            config.max_text_len,
        )?;
        let encoder = SamEncoder::load(&config.sam_encoder)?;
        let decoder = SamDecoder::load(&config.sam_decoder)?;
        Ok(Self {
            config,
            tokenizer,
            detector,
            encoder,
            decoder,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &OpenVocabConfig {
        &self.config
    }

    /// The tokenizer.
    pub fn tokenizer(&self) -> &WordPiece {
        &self.tokenizer
    }

    /// Grounding DINO's prompt for an instruction: trimmed, lower-cased, ending in `.`.
    pub fn prompt(instruction: &str) -> String {
        let p = instruction.trim().to_lowercase();
        if p.ends_with('.') {
            p
        } else {
            format!("{p} .")
        }
    }

    /// Every box scoring above `box_threshold` for `instruction`, best first, duplicates
    /// included. An instruction without words, or too long for the detector, is
    /// [`Error::NotGrounded`].
    #[tracing::instrument(skip_all)]
    pub fn detect(&self, rgb: &RgbImage, instruction: &str) -> Result<Vec<Detection>> {
        Ok(self.detect_all(rgb, instruction)?.0)
    }

    /// The candidates and the best score over all boxes (for messages).
    fn detect_all(&self, rgb: &RgbImage, instruction: &str) -> Result<(Vec<Detection>, f64)> {
        let not_grounded = |reason: String| Error::NotGrounded {
            instruction: instruction.to_string(),
            reason,
        };
        if instruction.trim().is_empty() {
            return Err(not_grounded(
                "it is empty; name the object (\"the red mug\")".to_string(),
            ));
        }
        let enc = self.tokenizer.encode(&Self::prompt(instruction));
        let t = self.detector.text_len;
        if enc.ids.len() > t {
            return Err(not_grounded(format!(
                "it is {} tokens long and the detector takes at most {t}; shorten it",
                enc.ids.len()
            )));
        }
        let special: Vec<i64> = [
            Some(self.tokenizer.cls_id()),
            Some(self.tokenizer.sep_id()),
            Some(self.tokenizer.pad_id()),
            self.tokenizer.id("."),
            self.tokenizer.id("?"),
        ]
        .into_iter()
        .flatten()
        .collect();
        let words: Vec<usize> = (0..enc.ids.len())
            .filter(|&i| !special.contains(&enc.ids[i]))
            .collect();
        if words.is_empty() {
            return Err(not_grounded(
                "it has no word the detector can look for; name the object (\"the red mug\")"
                    .to_string(),
            ));
        }
        let mut ids = enc.ids.clone();
        ids.resize(t, self.tokenizer.pad_id());
        let mut mask = vec![1i64; enc.ids.len()];
        mask.resize(t, 0);
        let pixels = detector_input(rgb, self.detector.size);
        let out = self.detector.run(&pixels, &ids, &mask)?;
        let (w, h) = (f64::from(rgb.width()), f64::from(rgb.height()));
        let words: Vec<usize> = words.into_iter().filter(|&i| i < out.logit_len).collect();
        let mut best_score = 0.0f64;
        let mut found = Vec::new();
        for q in 0..out.queries {
            let row = &out.logits[q * out.logit_len..(q + 1) * out.logit_len];
            let probs: Vec<(usize, f64)> = words
                .iter()
                .map(|&i| (i, sigmoid(f64::from(row[i]))))
                .filter(|(_, p)| p.is_finite())
                .collect();
            let Some(score) = probs.iter().map(|&(_, p)| p).reduce(f64::max) else {
                continue;
            };
            let b: Vec<f64> = out.boxes[4 * q..4 * q + 4]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            let bbox = [
                ((b[0] - b[2] / 2.0) * w).clamp(0.0, w),
                ((b[1] - b[3] / 2.0) * h).clamp(0.0, h),
                ((b[0] + b[2] / 2.0) * w).clamp(0.0, w),
                ((b[1] + b[3] / 2.0) * h).clamp(0.0, h),
            ];
            if !(bbox.iter().all(|v| v.is_finite()) && bbox[2] > bbox[0] && bbox[3] > bbox[1]) {
                continue;
            }
            best_score = best_score.max(score);
            if score <= f64::from(self.config.box_threshold) {
                continue;
            }
            let text_threshold = f64::from(self.config.text_threshold);
            let phrase = probs
                .iter()
                .filter(|&&(_, p)| p > text_threshold)
                .map(|&(i, _)| enc.tokens[i].as_str())
                .fold(String::new(), |mut s, tok| {
                    match tok.strip_prefix("##") {
                        Some(rest) => s.push_str(rest),
                        None => {
                            if !s.is_empty() {
                                s.push(' ');
                            }
                            s.push_str(tok);
                        }
                    }
                    s
                });
            found.push(Detection {
                bbox,
                score,
                phrase,
            });
        }
        found.sort_by(|a, b| b.score.total_cmp(&a.score));
        tracing::debug!(
            candidates = found.len(),
            best_score,
            "open-vocab detections"
        );
        Ok((found, best_score))
    }

    /// SAM's mask (frame-sized) for a box `(u0, v0, u1, v1)` in image pixels (pixel `i`
    /// spans `[i, i+1)`).
    #[tracing::instrument(skip_all)]
    pub fn segment(&self, rgb: &RgbImage, bbox: [f64; 4]) -> Result<Mask> {
        let (x, [sx, sy]) = sam_input(rgb);
        let embeddings = self.encoder.run(&x)?;
        let corners = [
            [(bbox[0] * sx) as f32, (bbox[1] * sy) as f32],
            [(bbox[2] * sx) as f32, (bbox[3] * sy) as f32],
        ];
        let (w, h) = (rgb.width() as usize, rgb.height() as usize);
        let out = self.decoder.run(&embeddings, corners, w, h)?;
        let best = out
            .ious
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(k, _)| k);
        let plane = &out.masks[best * w * h..(best + 1) * w * h];
        Ok(Mask::from_fn(rgb.width(), rgb.height(), |u, v| {
            plane[v as usize * w + u as usize] > 0.0
        }))
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Drops candidates overlapping a better one by [`DUPLICATE_IOU`] or more (input best
/// first).
fn distinct(candidates: Vec<Detection>) -> Vec<Detection> {
    let mut kept: Vec<Detection> = Vec::new();
    for c in candidates {
        if kept.iter().all(|k| k.iou(&c) < DUPLICATE_IOU) {
            kept.push(c);
        }
    }
    kept
}

impl Guidance for OpenVocabGuidance {
    fn name(&self) -> &str {
        PLUGIN
    }

    fn accepts(&self, cue: &Cue) -> bool {
        cue.kind() == CueKind::Text
    }

    #[tracing::instrument(name = "open_vocab_locate", skip_all)]
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        let Cue::Text(text) = cue else {
            return Err(unsupported(self.name(), cue, &[CueKind::Text]));
        };
        let (found, best_score) = self.detect_all(frame.rgb(), text)?;
        let kept = distinct(found);
        let Some(best) = kept.first() else {
            return Err(Error::NotGrounded {
                instruction: text.clone(),
                reason: format!(
                    "the detector finds no box above box_threshold {:.2} (best score {best_score:.2}); \
                     name the object differently or lower box_threshold",
                    self.config.box_threshold
                ),
            });
        };
        let margin = f64::from(self.config.min_margin);
        if kept.len() > 1 && best.score - kept[1].score < margin {
            return Err(Error::Ambiguous {
                cue: text.clone(),
                candidates: kept
                    .iter()
                    .take_while(|c| best.score - c.score < margin)
                    .map(Detection::describe)
                    .collect(),
            });
        }
        let mask = self.segment(frame.rgb(), best.bbox)?;
        if mask.is_empty() {
            return Err(Error::empty_target(format!(
                "the segmenter selects no pixel in the {} found for \"{text}\"",
                best.describe()
            )));
        }
        let points = masked_points(frame, &mask)?;
        if points.is_empty() {
            return Err(Error::empty_target(format!(
                "none of the {} pixels segmented in the {} has a depth reading",
                mask.count(),
                best.describe()
            )));
        }
        let seeds = sample_region_centres(&points, self.config.num_seeds, None);
        let phrase = if best.phrase.is_empty() {
            String::new()
        } else {
            format!("{} ", best.phrase)
        };
        Ok(Target::new(mask, seeds)
            .with_label(format!("\"{text}\": {phrase}{}", best.describe()))
            .with_confidence(best.score))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(bbox: [f64; 4], score: f64) -> Detection {
        Detection {
            bbox,
            score,
            phrase: String::new(),
        }
    }

    #[test]
    fn config_toml_defaults_and_validation() {
        let c: OpenVocabConfig = toml::from_str(
            "detector = \"d.onnx\"\nsam_encoder = \"e.onnx\"\nsam_decoder = \"m.onnx\"\nvocab = \"v.txt\"\nmin_margin = 0.05",
        )
        .expect("parses");
        assert_eq!(c.box_threshold, 0.35);
        assert_eq!(c.text_threshold, 0.25);
        assert_eq!(c.detector_size, 800);
        assert_eq!(c.min_margin, 0.05);
        assert_eq!(
            c,
            OpenVocabConfig {
                min_margin: 0.05,
                ..OpenVocabConfig::new("d.onnx", "e.onnx", "m.onnx", "v.txt")
            }
        );
        c.validate().expect("valid");
        assert!(toml::from_str::<OpenVocabConfig>("detector = \"d.onnx\"").is_err());
        let unknown = "detector = \"d\"\nsam_encoder = \"e\"\nsam_decoder = \"m\"\nvocab = \"v\"\nbox_treshold = 0.3";
        assert!(toml::from_str::<OpenVocabConfig>(unknown).is_err());
        for bad in [
            OpenVocabConfig {
                box_threshold: 1.5,
                ..c.clone()
            },
            OpenVocabConfig {
                text_threshold: f32::NAN,
                ..c.clone()
            },
            OpenVocabConfig {
                detector_size: 0,
                ..c.clone()
            },
            OpenVocabConfig {
                max_text_len: 2,
                ..c.clone()
            },
            OpenVocabConfig {
                num_seeds: 0,
                ..c.clone()
            },
            OpenVocabConfig {
                vocab: PathBuf::new(),
                ..c.clone()
            },
        ] {
            assert!(
                matches!(bad.validate(), Err(Error::Config { .. })),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn prompt_follows_grounding_dino() {
        assert_eq!(OpenVocabGuidance::prompt("  The Red Box "), "the red box .");
        assert_eq!(OpenVocabGuidance::prompt("a mug."), "a mug.");
    }

    #[test]
    fn duplicates_are_dropped_but_distinct_boxes_kept() {
        let a = det([0.0, 0.0, 10.0, 10.0], 0.9);
        let dup = det([1.0, 0.0, 11.0, 10.0], 0.85); // IoU 9/11
        let other = det([20.0, 0.0, 30.0, 10.0], 0.8);
        assert!((a.iou(&dup) - 90.0 / 110.0).abs() < 1e-12);
        assert_eq!(a.iou(&other), 0.0);
        let kept = distinct(vec![a.clone(), dup, other.clone()]);
        assert_eq!(kept, vec![a.clone(), other]);
        assert_eq!(a.describe(), "box at (0, 0)-(10, 10), score 0.90");
    }
}
