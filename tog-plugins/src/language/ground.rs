//! Grounding a parsed [`Instruction`] in the [`Instance`]s of a frame, and the
//! [`LanguageGuidance`] plugin built on it.
//!
//! Every instance gets a score in `[0, 1]`, a product of soft terms:
//! 1. **what it is**: colour (the named colour's likelihood, [`super::colour`]; a negated
//!    colour multiplies by one minus it), category and shape words (the likelihood of
//!    the category's [`ShapeClass`] from the instance's geometry, normalised over the
//!    classes and tempered, because shape alone tells categories apart only roughly);
//! 2. **where it is relative to an anchor** ("next to the green ball"): the anchor is the
//!    best other instance for the anchor's own words; the term is a Gaussian of the
//!    surface gap (next to, near) or a logistic of the image/depth offset (left of,
//!    right of, in front of, behind);
//! 3. **which one of them** (size and spatial words, superlatives and ordinals): among
//!    the instances that score at least half the best on 1–2, the ones ranked by the
//!    size or position key; the selected rank keeps its score and each rank away from
//!    it costs a factor [`LanguageConfig::rank_decay`].
//!
//! The best instance is the target. When the runner-up scores within
//! [`LanguageConfig::ambiguity_margin`] of it the instruction is ambiguous: [`ground`]
//! reports both, [`LanguageGuidance::locate`] returns [`Error::Ambiguous`] naming them. An
//! instruction with no usable word, or whose best instance scores below
//! [`LanguageConfig::min_score`], is [`Error::NotGrounded`] saying what was not
//! understood or not found.

use serde::{Deserialize, Serialize};
use tog_core::{Error, Mask, Result, RgbdFrame, Target};
use tog_guidance::{
    Cue, CueKind, DEFAULT_REGION_CENTRES, Guidance, sample_region_centres, unsupported,
};

use super::colour::{ColourEstimate, ColourName, name_pixels};
use super::instances::{Instance, InstanceParams, segment_instances};
use super::parse::{Instruction, NounPhrase, RelationKind, ShapeClass, Side, SizeWord};

/// Configuration of [`LanguageGuidance`] (TOML keys = field names; all optional).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LanguageConfig {
    /// Instance segmentation.
    pub instances: InstanceParams,
    /// The runner-up within this fraction of the best score makes it ambiguous.
    pub ambiguity_margin: f64,
    /// A best score below this grounds nothing.
    pub min_score: f64,
    /// Score factor per rank away from the selected one (size and spatial words).
    pub rank_decay: f64,
    /// Exponent tempering the shape-class term (0 ignores shape, 1 trusts it fully).
    pub shape_weight: f64,
    /// σ of the surface gap for "next to" / "near", metres.
    pub near_sigma: f64,
    /// Region centres to sample on the target.
    pub num_seeds: usize,
}

impl Default for LanguageConfig {
    fn default() -> Self {
        Self {
            instances: InstanceParams::default(),
            ambiguity_margin: 0.2,
            min_score: 0.05,
            rank_decay: 0.25,
            shape_weight: 0.5,
            near_sigma: 0.05,
            num_seeds: DEFAULT_REGION_CENTRES,
        }
    }
}

/// One scored instance.
#[derive(Clone, Debug)]
pub struct Candidate {
    /// The instance.
    pub instance: Instance,
    /// Its score in `[0, 1]`.
    pub score: f64,
    /// "the red ball at (412, 300)"-style description, for messages.
    pub description: String,
}

/// What [`ground`] found: every instance scored, best first.
#[derive(Clone, Debug)]
pub struct Grounding {
    /// The parsed instruction.
    pub instruction: Instruction,
    /// Scored instances, best first.
    pub candidates: Vec<Candidate>,
    /// The runner-up scores within the ambiguity margin of the best.
    pub ambiguous: bool,
}

impl Grounding {
    /// The best candidate.
    pub fn best(&self) -> Option<&Candidate> {
        self.candidates.first()
    }

    /// `(best − runner-up) / best`, 1 with a single candidate.
    pub fn margin(&self) -> f64 {
        match self.candidates.as_slice() {
            [] => 0.0,
            [_] => 1.0,
            [a, b, ..] => (a.score - b.score) / a.score.max(1e-12),
        }
    }
}

fn colour_of(instance: &Instance) -> ColourEstimate {
    name_pixels(&instance.colors)
}

fn shape_probability(instance: &Instance, class: ShapeClass) -> f64 {
    const CLASSES: [ShapeClass; 6] = [
        ShapeClass::Box,
        ShapeClass::Cylinder,
        ShapeClass::Sphere,
        ShapeClass::Elongated,
        ShapeClass::Concave,
        ShapeClass::Irregular,
    ];
    let total: f64 = CLASSES
        .iter()
        .map(|&c| instance.shape.likelihood(c))
        .sum::<f64>()
        .max(1e-9);
    instance.shape.likelihood(class) / total
}

/// Score of `phrase`'s colour, category and shape words on `instance` (1 with none).
fn what_score(
    phrase: &NounPhrase,
    instance: &Instance,
    colour: &ColourEstimate,
    cfg: &LanguageConfig,
) -> f64 {
    let mut s = 1.0;
    if let Some(c) = phrase.colour {
        s *= colour.likelihood(c);
    }
    if let Some(c) = phrase.negated_colour {
        s *= 1.0 - colour.likelihood(c);
    }
    let class = phrase.category.map(|c| c.shape_class()).or(phrase.shape);
    if let Some(class) = class {
        s *= shape_probability(instance, class).powf(cfg.shape_weight);
    }
    if let Some(c) = phrase.negated_category {
        s *= 1.0 - shape_probability(instance, c.shape_class()).powf(cfg.shape_weight) * 0.5;
    }
    s
}

fn surface_gap(a: &Instance, b: &Instance) -> f64 {
    // nearest pair on subsamples: cheap and good to a few millimetres
    let step = |n: usize| (n / 300).max(1);
    let mut best = f64::INFINITY;
    for p in a.points.iter().step_by(step(a.points.len())) {
        for q in b.points.iter().step_by(step(b.points.len())) {
            best = best.min((p - q).norm_squared());
        }
    }
    best.sqrt()
}

fn relation_score(
    kind: RelationKind,
    target: &Instance,
    anchor: &Instance,
    cfg: &LanguageConfig,
) -> f64 {
    let logistic = |x: f64| 1.0 / (1.0 + (-x).exp());
    let du = target.pixel_centroid.x - anchor.pixel_centroid.x;
    let dz = target.centroid.coords.norm() - anchor.centroid.coords.norm();
    match kind {
        RelationKind::NextTo | RelationKind::Near => {
            let g = surface_gap(target, anchor);
            (-(g * g) / (2.0 * cfg.near_sigma * cfg.near_sigma)).exp()
        }
        RelationKind::LeftOf => logistic(-du / 20.0),
        RelationKind::RightOf => logistic(du / 20.0),
        RelationKind::InFrontOf => logistic(-dz / 0.02),
        RelationKind::Behind => logistic(dz / 0.02),
    }
}

fn size_key(word: SizeWord, i: &Instance) -> f64 {
    let (long, short) = i.footprint;
    match word {
        SizeWord::Big => long * short * i.height,
        SizeWord::Small => -(long * short * i.height),
        SizeWord::Tall => i.height,
        SizeWord::Short => -i.height,
        SizeWord::Wide => long,
        SizeWord::Thin => -short,
    }
}

fn side_key(side: Side, i: &Instance, width: f64) -> f64 {
    match side {
        Side::Left => i.pixel_centroid.x,
        Side::Right => -i.pixel_centroid.x,
        Side::Front => i.centroid.coords.norm(),
        Side::Back => -i.centroid.coords.norm(),
        Side::Middle => (i.pixel_centroid.x - width / 2.0).abs(),
    }
}

/// Multiplies the scores of the `pool` by their rank distance from `selected` (0-based)
/// under `key` (ascending).
fn apply_rank(
    scores: &mut [f64],
    pool: &[usize],
    key: impl Fn(usize) -> f64,
    selected: usize,
    decay: f64,
) {
    let mut order = pool.to_vec();
    order.sort_by(|&a, &b| key(a).total_cmp(&key(b)).then(a.cmp(&b)));
    let selected = selected.min(order.len().saturating_sub(1));
    for (rank, &i) in order.iter().enumerate() {
        scores[i] *= decay.powi(rank.abs_diff(selected) as i32);
    }
}

fn describe(i: &Instance, colour: &ColourEstimate) -> String {
    format!(
        "the {} object at ({:.0}, {:.0}) px, {:.0} mm tall",
        colour.best().map_or("uncoloured", ColourName::as_str),
        i.pixel_centroid.x,
        i.pixel_centroid.y,
        i.height * 1e3
    )
}

/// Scores every instance of `frame` for `text` (see the [module docs](self)).
pub fn ground(frame: &RgbdFrame, text: &str, cfg: &LanguageConfig) -> Result<Grounding> {
    let not_grounded = |reason: String| Error::NotGrounded {
        instruction: text.to_string(),
        reason,
    };
    let instruction = Instruction::parse(text);
    if instruction.is_empty() && !super::parse::has_generic_noun(text) {
        return Err(not_grounded(if instruction.unknown.is_empty() {
            "it names no object; say its colour, what it is or where it is (\"the red mug on the left\")".into()
        } else {
            format!(
                "none of its words were understood ({}); use colour, object, size or position words",
                instruction.unknown.join(", ")
            )
        }));
    }
    let (_, instances) = segment_instances(frame, &cfg.instances).ok_or_else(|| {
        not_grounded("no table plane in the frame, so no objects could be segmented".into())
    })?;
    if instances.is_empty() {
        return Err(not_grounded(
            "no object stands on the table in this frame".into(),
        ));
    }
    let colours: Vec<ColourEstimate> = instances.iter().map(colour_of).collect();
    let mut scores: Vec<f64> = instances
        .iter()
        .zip(&colours)
        .map(|(i, c)| what_score(&instruction.target, i, c, cfg))
        .collect();
    if let Some(rel) = &instruction.relation {
        let anchor_scores: Vec<f64> = instances
            .iter()
            .zip(&colours)
            .map(|(i, c)| what_score(&rel.anchor, i, c, cfg))
            .collect();
        for (t, score) in scores.iter_mut().enumerate() {
            // the anchor is the best other instance for the anchor's words
            let anchor = (0..instances.len()).filter(|&a| a != t).max_by(|&a, &b| {
                anchor_scores[a]
                    .total_cmp(&anchor_scores[b])
                    .then(b.cmp(&a))
            });
            *score *= anchor.map_or(0.0, |a| {
                anchor_scores[a] * relation_score(rel.kind, &instances[t], &instances[a], cfg)
            });
        }
    }
    let best = scores.iter().copied().fold(0.0, f64::max);
    let pool: Vec<usize> = (0..instances.len())
        .filter(|&i| scores[i] >= 0.5 * best && best > 0.0)
        .collect();
    if let Some(word) = instruction.target.size {
        apply_rank(
            &mut scores,
            &pool,
            |i| -size_key(word, &instances[i]),
            0,
            cfg.rank_decay,
        );
    }
    if let Some(sp) = instruction.spatial {
        let width = f64::from(frame.size().0);
        apply_rank(
            &mut scores,
            &pool,
            |i| side_key(sp.side, &instances[i], width),
            sp.ordinal.saturating_sub(1),
            cfg.rank_decay,
        );
    }
    let mut candidates: Vec<Candidate> = instances
        .into_iter()
        .zip(&colours)
        .zip(&scores)
        .map(|((instance, colour), &score)| Candidate {
            description: describe(&instance, colour),
            instance,
            score,
        })
        .collect();
    candidates.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut g = Grounding {
        instruction,
        candidates,
        ambiguous: false,
    };
    let top = g.best().map_or(0.0, |c| c.score);
    if top < cfg.min_score {
        let seen: Vec<&str> = {
            let mut v: Vec<&str> = colours
                .iter()
                .filter_map(|c| c.best())
                .map(ColourName::as_str)
                .collect();
            v.sort_unstable();
            v.dedup();
            v
        };
        return Err(not_grounded(format!(
            "no object fits it (best score {top:.3}); the frame has {} objects, coloured {}",
            g.candidates.len(),
            seen.join(", ")
        )));
    }
    g.ambiguous = g.candidates.len() > 1 && g.margin() < cfg.ambiguity_margin;
    Ok(g)
}

/// Accepts [`Cue::Text`] (see the [module docs](self)).
#[derive(Clone, Debug, Default)]
pub struct LanguageGuidance {
    config: LanguageConfig,
}

impl LanguageGuidance {
    /// A language plugin with a validated configuration.
    pub fn new(config: LanguageConfig) -> Result<Self> {
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        if !(unit(config.ambiguity_margin)
            && unit(config.min_score)
            && unit(config.rank_decay)
            && unit(config.shape_weight)
            && config.near_sigma.is_finite()
            && config.near_sigma > 0.0
            && config.num_seeds > 0)
        {
            return Err(Error::Config {
                plugin: "language".into(),
                reason: format!(
                    "ambiguity_margin, min_score, rank_decay and shape_weight must be in [0, 1], near_sigma > 0 m and num_seeds >= 1; got {config:?}"
                ),
            });
        }
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &LanguageConfig {
        &self.config
    }

    /// Every instance scored for `text`, without deciding (see [`ground`]).
    pub fn ground(&self, frame: &RgbdFrame, text: &str) -> Result<Grounding> {
        ground(frame, text, &self.config)
    }
}

fn target_of(c: &Candidate, num_seeds: usize, confidence: f64, text: &str) -> Target {
    let i = &c.instance;
    let seeds = sample_region_centres(&i.points, num_seeds, Some(&i.centroid));
    let mask: Mask = i.mask.clone();
    Target::new(mask, seeds)
        .with_label(format!("\"{text}\": {}", c.description))
        .with_confidence(confidence)
}

impl Guidance for LanguageGuidance {
    fn name(&self) -> &str {
        "language"
    }

    fn accepts(&self, cue: &Cue) -> bool {
        cue.kind() == CueKind::Text
    }

    #[tracing::instrument(name = "language_locate", skip_all)]
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        let Cue::Text(text) = cue else {
            return Err(unsupported(self.name(), cue, &[CueKind::Text]));
        };
        let g = self.ground(frame, text)?;
        if g.ambiguous {
            return Err(Error::Ambiguous {
                cue: text.clone(),
                candidates: g
                    .candidates
                    .iter()
                    .take_while(|c| {
                        c.score >= g.candidates[0].score * (1.0 - self.config.ambiguity_margin)
                    })
                    .map(|c| format!("{} (score {:.2})", c.description, c.score))
                    .collect(),
            });
        }
        let best = g
            .best()
            .expect("ground returns at least one candidate or an error");
        let confidence = (best.score * g.margin()).sqrt().clamp(0.0, 1.0);
        Ok(target_of(best, self.config.num_seeds, confidence, text))
    }

    /// Each candidate gets the score of the grounded instance it overlaps most, times the
    /// fraction of it inside that instance: graded even when the instruction alone is
    /// ambiguous ("the red one" with two red objects).
    fn score_candidates(
        &self,
        frame: &RgbdFrame,
        cue: &Cue,
        candidates: &[Mask],
    ) -> Result<Vec<f64>> {
        let Cue::Text(text) = cue else {
            return Err(unsupported(self.name(), cue, &[CueKind::Text]));
        };
        let g = self.ground(frame, text)?;
        candidates
            .iter()
            .map(|m| {
                let mut best = 0.0f64;
                for c in &g.candidates {
                    best = best.max(tog_guidance::overlap(m, &c.instance.mask)? * c.score);
                }
                Ok(best)
            })
            .collect()
    }
}
