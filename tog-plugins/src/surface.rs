//! The object under a 3D surface point, shared by the plugins that end in one (a click,
//! the hit of a pointing ray): the surface segment grown from the point
//! ([`tog_guidance::segment`]), kept off the support plane unless the point is on it, and
//! region-centre seeds near the point.

use nalgebra::Point3;
use tog_core::{Mask, Plane, PlaneParams, PointCloud, fit_dominant_plane};
use tog_guidance::sample_region_centres;
use tog_guidance::segment::{SegmentParams, grow_surface, mask_of};

/// How a surface point becomes a target.
#[derive(Clone, Debug)]
pub(crate) struct SurfaceTarget<'a> {
    /// Region centres to sample.
    pub num_seeds: usize,
    /// Seeds lie within this distance of the point, metres.
    pub seed_radius: f64,
    /// Surface segmentation.
    pub segment: &'a SegmentParams,
    /// The support plane and its inlier distance: its points block the growth (unless
    /// the point is on the plane). See [`support_plane`].
    pub support_plane: Option<(Plane, f64)>,
}

/// The dominant plane of the cloud (the table), when `params` are given and one is found.
pub(crate) fn support_plane(
    cloud: &PointCloud,
    params: Option<&PlaneParams>,
) -> Option<(Plane, f64)> {
    let params = params?;
    fit_dominant_plane(cloud.points(), params).map(|plane| (plane, params.threshold))
}

/// What [`SurfaceTarget::locate`] found.
pub(crate) struct SurfaceHit {
    /// The segment's pixels.
    pub mask: Mask,
    /// Region centres, `anchor` first.
    pub seeds: Vec<Point3<f64>>,
    /// Cloud indices of the segment.
    pub segment: Vec<usize>,
}

impl SurfaceTarget<'_> {
    /// The segment grown from cloud point `seed`, seeds around `anchor` (the 3D point the
    /// cue designates; usually the seed point itself).
    pub fn locate(&self, cloud: &PointCloud, seed: usize, anchor: &Point3<f64>) -> SurfaceHit {
        let blocked: Option<Vec<bool>> = self
            .support_plane
            .map(|(plane, threshold)| {
                cloud
                    .points()
                    .iter()
                    .map(|p| plane.signed_distance(p) < threshold)
                    .collect()
            })
            .filter(|b: &Vec<bool>| !b[seed]);
        let segment = grow_surface(cloud, seed, self.segment, blocked.as_deref());
        let near: Vec<_> = segment
            .iter()
            .map(|&i| cloud.points()[i])
            .filter(|p| (p - anchor).norm() <= self.seed_radius)
            .collect();
        let seeds = sample_region_centres(&near, self.num_seeds, Some(anchor));
        SurfaceHit {
            mask: mask_of(cloud, &segment),
            seeds,
            segment,
        }
    }
}
