//! Several cues about one target at once ([`Cue::Fused`]): "the red one" while pointing.
//!
//! The frame's object instances are segmented once (the language plugin's geometric
//! segmenter, [`segment_instances`]); every cue is handed to the first inner plugin that
//! accepts it, which scores every instance in `[0, 1]`
//! ([`Guidance::score_candidates`]); an instance's fused score is the product of its
//! scores (independent evidence), and the best instance is the target. A runner-up
//! within `ambiguity_margin` of it is [`Error::Ambiguous`] naming both, as for one cue.
//!
//! So a cue that is ambiguous alone ranks the instances all the same, and the other cue
//! breaks the tie: two red objects and a pointing ray between them resolve to the red one
//! nearer the ray.
//!
//! From TOML (the inner plugins are built from [`crate::registry`]):
//!
//! ```toml
//! [[plugin]]
//! name = "fusion"
//! [plugin.config]
//! ambiguity_margin = 0.2
//! [[plugin.config.plugins]]
//! name = "language"
//! [[plugin.config.plugins]]
//! name = "pointing"
//! [plugin.config.plugins.config]
//! landmarker = "none"
//! ```

use serde::{Deserialize, Serialize};
use tog_core::{Error, Mask, Result, RgbdFrame, Target};
use tog_guidance::{
    Cue, CueKind, DEFAULT_REGION_CENTRES, Guidance, GuidanceModule, sample_region_centres,
    unsupported,
};

use crate::language::{Instance, InstanceParams, segment_instances};

/// Configuration of [`FusionGuidance`] (TOML keys = field names; all optional).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// Instance segmentation.
    pub instances: InstanceParams,
    /// The runner-up within this fraction of the best fused score makes it ambiguous.
    pub ambiguity_margin: f64,
    /// A best fused score below this designates nothing.
    pub min_score: f64,
    /// Region centres to sample on the target.
    pub num_seeds: usize,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            instances: InstanceParams::default(),
            ambiguity_margin: 0.2,
            min_score: 1e-4,
            num_seeds: DEFAULT_REGION_CENTRES,
        }
    }
}

/// Every instance's score under every cue, and fused.
#[derive(Clone, Debug)]
pub struct FusedScores {
    /// The instances, in segmentation order.
    pub instances: Vec<Instance>,
    /// `per_cue[k][i]`: cue `k`'s score of instance `i`.
    pub per_cue: Vec<Vec<f64>>,
    /// The product over the cues, per instance.
    pub fused: Vec<f64>,
}

impl FusedScores {
    /// Instance indices, best fused score first (ties: segmentation order).
    pub fn ranking(&self) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.fused.len()).collect();
        order.sort_by(|&a, &b| self.fused[b].total_cmp(&self.fused[a]).then(a.cmp(&b)));
        order
    }
}

/// Accepts [`Cue::Fused`] and hands its cues to inner plugins (see the [module docs](self)).
pub struct FusionGuidance {
    config: FusionConfig,
    plugins: GuidanceModule,
}

impl std::fmt::Debug for FusionGuidance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FusionGuidance")
            .field("config", &self.config)
            .field("plugins", &self.plugins.plugin_names())
            .finish()
    }
}

impl FusionGuidance {
    /// Fuses cues with `plugins` (each cue goes to the first that accepts it).
    pub fn new(config: FusionConfig, plugins: GuidanceModule) -> Result<Self> {
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        if !(unit(config.ambiguity_margin) && unit(config.min_score) && config.num_seeds > 0) {
            return Err(Error::Config {
                plugin: "fusion".into(),
                reason: format!(
                    "ambiguity_margin and min_score must be in [0, 1] and num_seeds >= 1; got {config:?}"
                ),
            });
        }
        Ok(Self { config, plugins })
    }

    /// The configuration.
    pub fn config(&self) -> &FusionConfig {
        &self.config
    }

    /// Every instance of `frame` scored by every cue, without deciding.
    pub fn scores(&self, frame: &RgbdFrame, cues: &[Cue]) -> Result<FusedScores> {
        if cues.is_empty() {
            return Err(Error::invalid_argument(
                "cue",
                "a fused cue needs at least one cue inside",
            ));
        }
        if let Some(c) = cues.iter().find(|c| matches!(c, Cue::Fused(_))) {
            return Err(Error::invalid_argument(
                "cue",
                format!("fused cues do not nest; flatten {c:?} into the outer list"),
            ));
        }
        let (_, instances) =
            segment_instances(frame, &self.config.instances).ok_or_else(|| Error::NotGrounded {
                instruction: format!("{cues:?}"),
                reason: "no table plane in the frame, so no objects could be segmented".into(),
            })?;
        if instances.is_empty() {
            return Err(Error::NotGrounded {
                instruction: format!("{cues:?}"),
                reason: "no object stands on the table in this frame".into(),
            });
        }
        let masks: Vec<Mask> = instances.iter().map(|i| i.mask.clone()).collect();
        let per_cue = cues
            .iter()
            .map(|c| {
                let s = self.plugins.score_candidates(frame, c, &masks)?;
                if s.len() != masks.len() || s.iter().any(|v| !v.is_finite()) {
                    return Err(Error::invalid_argument(
                        "candidate scores",
                        format!(
                            "a plugin scored {} of {} candidates, or not finitely, for {c:?}",
                            s.len(),
                            masks.len()
                        ),
                    ));
                }
                Ok(s.into_iter()
                    .map(|v| v.clamp(0.0, 1.0))
                    .collect::<Vec<f64>>())
            })
            .collect::<Result<Vec<_>>>()?;
        let fused = (0..instances.len())
            .map(|i| per_cue.iter().map(|s| s[i]).product())
            .collect();
        Ok(FusedScores {
            instances,
            per_cue,
            fused,
        })
    }
}

fn describe(i: &Instance) -> String {
    format!(
        "the object at ({:.0}, {:.0}) px",
        i.pixel_centroid.x, i.pixel_centroid.y
    )
}

impl Guidance for FusionGuidance {
    fn name(&self) -> &str {
        "fusion"
    }

    fn accepts(&self, cue: &Cue) -> bool {
        cue.kind() == CueKind::Fused
    }

    #[tracing::instrument(name = "fusion_locate", skip_all)]
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        let Cue::Fused(cues) = cue else {
            return Err(unsupported(self.name(), cue, &[CueKind::Fused]));
        };
        let s = self.scores(frame, cues)?;
        let order = s.ranking();
        let best = order[0];
        let top = s.fused[best];
        if top < self.config.min_score {
            return Err(Error::NotGrounded {
                instruction: format!("{cues:?}"),
                reason: format!(
                    "no object fits every cue (best fused score {top:.2e}); the cues may disagree"
                ),
            });
        }
        let runner_up = order.get(1).map_or(0.0, |&i| s.fused[i]);
        let margin = (top - runner_up) / top;
        if order.len() > 1 && margin < self.config.ambiguity_margin {
            return Err(Error::Ambiguous {
                cue: format!("{cues:?}"),
                candidates: order
                    .iter()
                    .take_while(|&&i| s.fused[i] >= top * (1.0 - self.config.ambiguity_margin))
                    .map(|&i| {
                        format!(
                            "{} (fused score {:.3})",
                            describe(&s.instances[i]),
                            s.fused[i]
                        )
                    })
                    .collect(),
            });
        }
        let scores: Vec<String> = s
            .per_cue
            .iter()
            .map(|c| format!("{:.2}", c[best]))
            .collect();
        // geometric mean of the cues' scores, discounted by the margin
        let mean = top.powf(1.0 / cues.len() as f64);
        let i = &s.instances[best];
        Ok(Target::new(
            i.mask.clone(),
            sample_region_centres(&i.points, self.config.num_seeds, Some(&i.centroid)),
        )
        .with_label(format!(
            "{} cues fused: {}, scores [{}]",
            cues.len(),
            describe(i),
            scores.join(", ")
        ))
        .with_confidence((mean * margin).sqrt().clamp(0.0, 1.0)))
    }
}
