//! The click plugin: a pixel on the camera image designates the object under it.
//!
//! 1. The click must fall inside the image ([`Error::PixelOutOfBounds`] otherwise); its
//!    depth is that of the nearest pixel with a reading within `search_radius_px`
//!    ([`Error::NoValidDepth`] when there is none), which gives the 3D click point.
//! 2. The target mask is the surface segment grown from that point
//!    ([`tog_guidance::segment`]): depth-continuous, stopping at the concave creases
//!    where the object meets its neighbours and at colour edges (where two touching
//!    objects meet flush), and kept off the support plane (the dominant plane of the
//!    cloud, found by RANSAC). A click within the plane's inlier distance is taken to
//!    be on a level floor of an object when its image-connected patch of plane points
//!    is small (under 5 % of them: a cup's or bowl's floor, cut off from the table by
//!    the wall), which is then grown over; at an object's foot when a point off the
//!    plane lies within 6 pixels, from which the segment then grows; and on the table
//!    otherwise, whose segment is then the target.
//! 3. Seeds are farthest-point samples of the segment's points within `seed_radius` of
//!    the click point, the click point first, so TOGNet's patches stay near where the
//!    person clicked.
//!
//! Confidence is 1 when the clicked pixel itself has depth and falls linearly to 0.5 at
//! the edge of the search window.

use serde::{Deserialize, Serialize};
use tog_core::{Error, PlaneParams, PointCloud, Result, RgbdFrame, Target};
use tog_guidance::segment::SegmentParams;
use tog_guidance::{Cue, CueKind, DEFAULT_REGION_CENTRES, Guidance, unsupported};

use crate::surface::{SurfaceTarget, support_plane};

/// Configuration of [`ClickGuidance`] (TOML keys = field names; all optional).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClickConfig {
    /// Search window for the nearest pixel with depth, pixels.
    pub search_radius_px: u32,
    /// Region centres to sample.
    pub num_seeds: usize,
    /// Seeds lie within this distance of the click point, metres.
    pub seed_radius: f64,
    /// Surface segmentation.
    pub segment: SegmentParams,
    /// Keep the segment off the dominant (support) plane.
    pub exclude_support_plane: bool,
    /// Support-plane fitting.
    pub plane: PlaneParams,
}

impl Default for ClickConfig {
    fn default() -> Self {
        Self {
            search_radius_px: 4,
            num_seeds: DEFAULT_REGION_CENTRES,
            seed_radius: 0.03,
            segment: SegmentParams::default(),
            exclude_support_plane: true,
            plane: PlaneParams {
                threshold: 0.006,
                ..PlaneParams::default()
            },
        }
    }
}

/// Accepts [`Cue::Pixel`] (see the [module docs](self)).
#[derive(Clone, Debug, Default)]
pub struct ClickGuidance {
    config: ClickConfig,
}

impl ClickGuidance {
    /// A click plugin with a validated configuration.
    pub fn new(config: ClickConfig) -> Result<Self> {
        let config_error = |reason: String| Error::Config {
            plugin: "click".into(),
            reason,
        };
        if config.num_seeds == 0 || !(config.seed_radius > 0.0 && config.seed_radius.is_finite()) {
            return Err(config_error(
                "num_seeds must be >= 1 and seed_radius finite and > 0".into(),
            ));
        }
        config
            .segment
            .validate()
            .map_err(|e| config_error(format!("segment: {e}")))?;
        if config.exclude_support_plane {
            config
                .plane
                .validate()
                .map_err(|e| config_error(format!("plane: {e}")))?;
        }
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &ClickConfig {
        &self.config
    }
}

impl Guidance for ClickGuidance {
    fn name(&self) -> &str {
        "click"
    }

    fn accepts(&self, cue: &Cue) -> bool {
        cue.kind() == CueKind::Pixel
    }

    #[tracing::instrument(name = "click_locate", skip_all)]
    fn locate(&self, frame: &RgbdFrame, cue: &Cue) -> Result<Target> {
        let &Cue::Pixel { u, v } = cue else {
            return Err(unsupported(self.name(), cue, &[CueKind::Pixel]));
        };
        let c = &self.config;
        let ((pu, pv), click) = frame.point_near(u, v, c.search_radius_px)?;
        let cloud = PointCloud::from_frame(frame);
        let seed = cloud
            .index_at(pu, pv)
            .expect("point_near returns a pixel with depth, which the cloud holds");
        let hit = SurfaceTarget {
            num_seeds: c.num_seeds,
            seed_radius: c.seed_radius,
            segment: &c.segment,
            support_plane: support_plane(&cloud, c.exclude_support_plane.then_some(&c.plane)),
        }
        .locate(&cloud, seed, &click)?;
        let offset = ((f64::from(pu) - u).powi(2) + (f64::from(pv) - v).powi(2)).sqrt();
        let confidence = 1.0 - 0.5 * (offset / f64::from(c.search_radius_px.max(1))).min(1.0);
        tracing::debug!(
            segment = hit.segment.len(),
            seeds = hit.seeds.len(),
            "click target"
        );
        Ok(Target::new(hit.mask, hit.seeds)
            .with_label(format!("click at ({u:.0}, {v:.0})"))
            .with_confidence(confidence))
    }
}
