//! Mask guidance: the target is given as a segmentation mask (the paper's protocol for
//! evaluation, where the ground-truth mask guides every detector), or by any segmenter
//! the app already runs.

use serde::{Deserialize, Serialize};
use tog_core::{Error, Result, RgbdFrame, Target};

use crate::cue::{Cue, CueKind};
use crate::guidance::{Guidance, unsupported};
use crate::sampling::{DEFAULT_REGION_CENTRES, masked_points, sample_region_centres};

/// Configuration of [`MaskGuidance`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MaskConfig {
    /// Region centres to sample on the mask.
    pub num_seeds: usize,
}

impl Default for MaskConfig {
    fn default() -> Self {
        Self {
            num_seeds: DEFAULT_REGION_CENTRES,
        }
    }
}

/// Accepts [`Cue::Mask`]; seeds are farthest-point samples of the mask's 3D points,
/// starting nearest their centroid.
#[derive(Clone, Debug, Default)]
pub struct MaskGuidance {
    config: MaskConfig,
}

impl MaskGuidance {
    /// A mask plugin with the given configuration.
    pub fn new(config: MaskConfig) -> Result<Self> {
        if config.num_seeds == 0 {
            return Err(Error::Config {
                plugin: "mask".into(),
                reason: "num_seeds must be at least 1".into(),
            });
        }
        Ok(Self { config })
    }
}

impl Guidance for MaskGuidance {
    fn name(&self) -> &str {
        "mask"
    }

    fn accepts(&self, cue: &Cue) -> bool {
        cue.kind() == CueKind::Mask
    }

    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        let Cue::Mask(mask) = cue else {
            return Err(unsupported(self.name(), cue, &[CueKind::Mask]));
        };
        let points = masked_points(frame, mask)?;
        if points.is_empty() {
            return Err(Error::empty_target(if mask.is_empty() {
                "the mask cue selects no pixel".to_string()
            } else {
                format!(
                    "none of the {} mask pixels has a depth reading",
                    mask.count()
                )
            }));
        }
        let seeds = sample_region_centres(&points, self.config.num_seeds, None);
        Ok(Target::new(mask.clone(), seeds).with_label("mask"))
    }
}
