//! The `Guidance` trait: a cue in an RGB-D frame in, a located [`Target`] out.
//!
//! # For plugin authors
//! - `accepts` says, cheaply and without touching a frame, whether the plugin handles a
//!   cue (usually by its [`CueKind`]). It must agree with `locate`: a cue that
//!   `accepts` refuses makes `locate` return [`Error::UnsupportedCue`] (use
//!   [`unsupported`]).
//! - `locate` returns a [`Target`] whose mask has the frame's size and selects the
//!   target's visible pixels as far as the plugin knows them, and whose seeds (region
//!   centres for the detector) are points of the frame's cloud on the target, best
//!   first (sample them with [`crate::sampling`]).
//! - Bad cues are errors, never panics: a pixel outside the image, no depth near the
//!   click, an empty or wrongly sized mask, a ray that hits nothing, an instruction that
//!   names nothing present. Say in the error what was wrong and what to do.
//! - Be deterministic for the same frame and cue.
//! - Run the kit in [`crate::conformance`] (feature `conformance`) on your plugin.
//!
//! # For callers
//! - Plugins are `Send + Sync` and object-safe; `&T`, `Box<T>` and `Arc<T>` are
//!   plugins too. [`crate::GuidanceModule`] dispatches a cue to the first registered
//!   plugin that accepts it.
//! - `Target::confidence` is the plugin's own certainty in `[0, 1]`.

use std::sync::Arc;

use tog_core::{Error, Mask, Result, RgbdFrame, Target};

use crate::cue::{Cue, CueKind};

/// Turns a cue into a target (see the [module docs](self) for the contract).
pub trait Guidance: Send + Sync {
    /// A short stable name ("click", "mask", "language").
    fn name(&self) -> &str;
    /// Whether this plugin handles `cue`.
    fn accepts(&self, cue: &Cue) -> bool;
    /// The target the cue designates in `frame`.
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target>;

    /// How well each of `candidates` (the masks of the object instances of `frame`, from
    /// whatever segmenter the caller chose) fits `cue`, each in `[0, 1]`: the soft
    /// evidence a fusing plugin multiplies across cues ([`Cue::Fused`]).
    ///
    /// The default locates the target and scores each candidate by the fraction of its
    /// pixels inside the target's mask, times the target's confidence. Plugins with
    /// graded evidence (language scores, ray angles) override it so that a cue that is
    /// ambiguous alone still ranks the candidates.
    fn score_candidates(
        &self,
        frame: &RgbdFrame,
        cue: &Cue,
        candidates: &[Mask],
    ) -> Result<Vec<f64>> {
        let target = self.locate(frame, cue)?;
        candidates
            .iter()
            .map(|c| Ok(overlap(c, &target.mask)? * target.confidence))
            .collect()
    }
}

/// The fraction of `candidate`'s pixels that `mask` also selects (0 for an empty
/// candidate); [`Error::SizeMismatch`] when the sizes differ.
pub fn overlap(candidate: &Mask, mask: &Mask) -> Result<f64> {
    if candidate.size() != mask.size() {
        return Err(Error::SizeMismatch {
            what: "candidate mask",
            expected: mask.size(),
            got: candidate.size(),
        });
    }
    let n = candidate.count();
    if n == 0 {
        return Ok(0.0);
    }
    let both = candidate.pixels().filter(|&(u, v)| mask.get(u, v)).count();
    Ok(both as f64 / n as f64)
}

/// The error a plugin returns for a cue it does not accept.
pub fn unsupported(plugin: &str, cue: &Cue, accepted: &[CueKind]) -> Error {
    Error::UnsupportedCue {
        plugin: plugin.to_string(),
        cue: cue.kind().to_string(),
        accepted: if accepted.is_empty() {
            "nothing".to_string()
        } else {
            accepted
                .iter()
                .map(|k| k.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        },
    }
}

/// The no-op guidance: accepts no cue (useful as a placeholder in pipelines and tests).
impl Guidance for () {
    fn name(&self) -> &str {
        "none"
    }
    fn accepts(&self, _cue: &Cue) -> bool {
        false
    }
    fn locate(&self, _frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        Err(unsupported("none", cue, &[]))
    }
}

impl<T: Guidance + ?Sized> Guidance for &T {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn accepts(&self, cue: &Cue) -> bool {
        (**self).accepts(cue)
    }
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        (**self).locate(frame, cue)
    }
    fn score_candidates(
        &self,
        frame: &RgbdFrame,
        cue: &Cue,
        candidates: &[Mask],
    ) -> Result<Vec<f64>> {
        (**self).score_candidates(frame, cue, candidates)
    }
}

impl<T: Guidance + ?Sized> Guidance for Box<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn accepts(&self, cue: &Cue) -> bool {
        (**self).accepts(cue)
    }
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        (**self).locate(frame, cue)
    }
    fn score_candidates(
        &self,
        frame: &RgbdFrame,
        cue: &Cue,
        candidates: &[Mask],
    ) -> Result<Vec<f64>> {
        (**self).score_candidates(frame, cue, candidates)
    }
}

impl<T: Guidance + ?Sized> Guidance for Arc<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn accepts(&self, cue: &Cue) -> bool {
        (**self).accepts(cue)
    }
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        (**self).locate(frame, cue)
    }
    fn score_candidates(
        &self,
        frame: &RgbdFrame,
        cue: &Cue,
        candidates: &[Mask],
    ) -> Result<Vec<f64>> {
        (**self).score_candidates(frame, cue, candidates)
    }
}
