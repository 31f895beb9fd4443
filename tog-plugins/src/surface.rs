//! The object under a 3D surface point, shared by the plugins that end in one (a click,
//! the hit of a pointing ray): the surface segment grown from the point
//! ([`tog_guidance::segment`]), kept off the table, and region-centre seeds near the
//! point.
//!
//! The support plane's points (signed distance below its inlier distance, or under it)
//! block the growth, so the crease where an object stands is cut. A point that is itself
//! on the plane is one of three things:
//! - a level surface of an object cut off from the table in the image (a cup's or
//!   bowl's floor, as close to the plane): its image-connected component of plane
//!   points holds under [`TABLE_COMPONENT_FRACTION`] of all of them, and is unblocked;
//! - the foot of an object (a face standing on the table, within the inlier distance
//!   of it): a point off the plane lies within [`FOOT_RADIUS_PX`] pixels, and the
//!   segment grows from the nearest such point;
//! - the table itself: the segment grows over it unblocked (the table is the target).

use std::collections::VecDeque;

use nalgebra::Point3;
use tog_core::{Mask, Plane, PlaneParams, PointCloud, Result, fit_dominant_plane};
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
    /// The support plane and its inlier distance: the table's points on it block the
    /// growth (see the [module docs](self) and [`support_plane`]).
    pub support_plane: Option<(Plane, f64)>,
}

/// A point on the support plane whose image-connected component of plane points holds
/// less than this fraction of all of them is on a level surface of an object (a cup's
/// floor), not on the table.
pub(crate) const TABLE_COMPONENT_FRACTION: f64 = 0.05;
/// A point on the table this close (pixels) to a point off it is taken for the foot of
/// an object, and the segment grows from that point.
pub(crate) const FOOT_RADIUS_PX: i64 = 6;
/// A segment grown from the foot of an object needs at least this many points;
/// otherwise the start was a stray off-table point (depth noise) and the table is meant.
const MIN_FOOT_SEGMENT: usize = 30;

/// The support plane's points: below `threshold` of signed distance (under the plane
/// too).
fn plane_points(cloud: &PointCloud, plane: &Plane, threshold: f64) -> Vec<bool> {
    cloud
        .points()
        .iter()
        .map(|p| plane.signed_distance(p) < threshold)
        .collect()
}

/// The image-connected component of `near` points holding `seed`, or `None` once it
/// grows past `limit` points.
fn small_component(
    cloud: &PointCloud,
    near: &[bool],
    seed: usize,
    limit: usize,
) -> Option<Vec<usize>> {
    let mut seen = vec![false; near.len()];
    let mut members = vec![seed];
    let mut queue = VecDeque::from([seed]);
    seen[seed] = true;
    while let Some(i) = queue.pop_front() {
        for j in cloud.adjacent(i) {
            if near[j] && !seen[j] {
                if members.len() >= limit {
                    return None;
                }
                seen[j] = true;
                members.push(j);
                queue.push_back(j);
            }
        }
    }
    Some(members)
}

/// The cloud point nearest (in pixels) to point `i` within [`FOOT_RADIUS_PX`] that is
/// not on the plane.
fn nearest_off_plane(cloud: &PointCloud, i: usize, near: &[bool]) -> Option<usize> {
    let (u, v) = cloud.pixels()[i];
    let r = FOOT_RADIUS_PX;
    let mut best: Option<(i64, usize)> = None;
    for dv in -r..=r {
        for du in -r..=r {
            let d2 = du * du + dv * dv;
            if d2 > r * r || best.is_some_and(|(b, _)| b <= d2) {
                continue;
            }
            let (uu, vv) = (i64::from(u) + du, i64::from(v) + dv);
            if uu < 0 || vv < 0 {
                continue;
            }
            if let Some(j) = cloud.index_at(uu as u32, vv as u32)
                && !near[j]
            {
                best = Some((d2, j));
            }
        }
    }
    best.map(|(_, j)| j)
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
    pub fn locate(
        &self,
        cloud: &PointCloud,
        seed: usize,
        anchor: &Point3<f64>,
    ) -> Result<SurfaceHit> {
        let Some((plane, threshold)) = self.support_plane else {
            let segment = grow_surface(cloud, seed, self.segment, None)?;
            return self.hit(cloud, segment, anchor);
        };
        let mut blocked = plane_points(cloud, &plane, threshold);
        if !blocked[seed] {
            let segment = grow_surface(cloud, seed, self.segment, Some(&blocked))?;
            return self.hit(cloud, segment, anchor);
        }
        let on_plane = blocked.iter().filter(|&&b| b).count();
        let limit = (TABLE_COMPONENT_FRACTION * on_plane as f64).ceil() as usize;
        if let Some(level) = small_component(cloud, &blocked, seed, limit) {
            tracing::debug!(
                point = ?cloud.points()[seed],
                points = level.len(),
                "the point is on a level surface cut off from the table (a floor)"
            );
            for i in level {
                blocked[i] = false;
            }
            let segment = grow_surface(cloud, seed, self.segment, Some(&blocked))?;
            return self.hit(cloud, segment, anchor);
        }
        let foot = nearest_off_plane(cloud, seed, &blocked)
            .map(|start| grow_surface(cloud, start, self.segment, Some(&blocked)))
            .transpose()?
            .filter(|s| s.len() >= MIN_FOOT_SEGMENT);
        let segment = match foot {
            Some(s) => {
                tracing::debug!(
                    point = ?cloud.points()[seed],
                    "the point is at the foot of an object: the segment starts on it"
                );
                s
            }
            None => {
                tracing::debug!(
                    point = ?cloud.points()[seed],
                    "the point is on the table: the segment is the table's"
                );
                grow_surface(cloud, seed, self.segment, None)?
            }
        };
        self.hit(cloud, segment, anchor)
    }

    fn hit(
        &self,
        cloud: &PointCloud,
        segment: Vec<usize>,
        anchor: &Point3<f64>,
    ) -> Result<SurfaceHit> {
        let near: Vec<_> = segment
            .iter()
            .map(|&i| cloud.points()[i])
            .filter(|p| (p - anchor).norm() <= self.seed_radius)
            .collect();
        let seeds = sample_region_centres(&near, self.num_seeds, Some(anchor));
        Ok(SurfaceHit {
            mask: mask_of(cloud, &segment)?,
            seeds,
            segment,
        })
    }
}

#[cfg(test)]
mod tests {
    use tog_core::conformance::fixture::fixture_scene;
    use tog_core::{CameraIntrinsics, DepthImage, RgbImage, RgbdFrame};

    use super::*;

    /// Depth and colour alone: no crease or colour test, so only the support plane can
    /// keep a segment off the table.
    fn plane_only() -> SegmentParams {
        SegmentParams {
            concave_tolerance: 2.0,
            color_edge_deg: None,
            ..SegmentParams::default()
        }
    }

    fn target<'a>(segment: &'a SegmentParams, cloud: &PointCloud) -> SurfaceTarget<'a> {
        let plane = PlaneParams {
            threshold: 0.006,
            ..PlaneParams::default()
        };
        SurfaceTarget {
            num_seeds: 4,
            seed_radius: 0.03,
            segment,
            support_plane: support_plane(cloud, Some(&plane)),
        }
    }

    /// Seen from 0.6 m straight above, one colour throughout: a dish whose floor
    /// (r < 2 cm) lies 3 mm above the table, its rim rising smoothly to 15 mm at 3 cm
    /// and falling back to the table at 4 cm, so depth alone joins floor, rim and table.
    fn dish() -> (RgbdFrame, impl Fn(&Point3<f64>) -> bool) {
        let k = CameraIntrinsics::d435_640x480()
            .scaled(320, 240)
            .expect("valid scaling");
        let (cx, cy) = (160.0, 120.0);
        let height = |r: f64| {
            if r < 0.02 {
                0.003
            } else if r < 0.03 {
                0.003 + 0.012 * (r - 0.02) / 0.01
            } else if r < 0.04 {
                0.015 * (0.04 - r) / 0.01
            } else {
                0.0
            }
        };
        let centre = k.deproject(cx, cy, 0.6);
        let mut depth = Vec::new();
        for v in 0..240 {
            for u in 0..320 {
                let p = k.deproject(f64::from(u), f64::from(v), 0.6);
                let r = ((p.x - centre.x).powi(2) + (p.y - centre.y).powi(2)).sqrt();
                depth.push((0.6 - height(r)) as f32);
            }
        }
        let rgb = [170u8, 150, 120].repeat(320 * 240);
        let frame = RgbdFrame::new(
            RgbImage::new(320, 240, rgb).expect("valid"),
            DepthImage::new(320, 240, depth).expect("valid"),
            k,
        )
        .expect("valid");
        let on_dish = move |p: &Point3<f64>| {
            ((p.x - centre.x).powi(2) + (p.y - centre.y).powi(2)).sqrt() < 0.04 + 0.003
        };
        (frame, on_dish)
    }

    #[test]
    fn a_floor_level_with_the_table_is_the_objects_not_the_tables() {
        let (frame, on_dish) = dish();
        let cloud = PointCloud::from_frame(&frame);
        let params = plane_only();
        let t = target(&params, &cloud);
        let seed = cloud.index_at(160, 120).expect("depth at the centre");
        let (plane, threshold) = t.support_plane.expect("the table is found");
        assert!(
            plane.signed_distance(&cloud.points()[seed]) < threshold,
            "the floor must be within the plane's inlier distance for the test to bite"
        );
        let hit = t
            .locate(&cloud, seed, &cloud.points()[seed])
            .expect("locates");
        let on = hit
            .segment
            .iter()
            .filter(|&&i| on_dish(&cloud.points()[i]))
            .count();
        assert!(hit.segment.len() > 100, "{} points", hit.segment.len());
        assert_eq!(on, hit.segment.len(), "the segment ran onto the table");
    }

    #[test]
    fn a_point_at_an_objects_foot_gives_the_object_and_one_on_the_table_the_table() {
        let scene = fixture_scene();
        let cloud = PointCloud::from_frame(&scene.frame);
        let params = plane_only();
        let t = target(&params, &cloud);
        let (plane, threshold) = t.support_plane.expect("the table is found");
        let to_table = scene
            .frame
            .camera_to_base()
            .expect("the fixture has a pose");
        // the box's (object 0) visible point nearest the table, within the inlier distance
        let foot = (0..cloud.len())
            .filter(|&i| {
                let (u, v) = cloud.pixels()[i];
                scene.labels.get(u, v) == Some(1)
            })
            .min_by(|&a, &b| {
                let z = |i: usize| (to_table * cloud.points()[i]).z;
                z(a).total_cmp(&z(b))
            })
            .expect("the box is visible");
        assert!(plane.signed_distance(&cloud.points()[foot]) < threshold);
        let share_of = |segment: &[usize], id: u16| {
            let n = segment
                .iter()
                .filter(|&&i| {
                    let (u, v) = cloud.pixels()[i];
                    scene.labels.get(u, v) == Some(id)
                })
                .count();
            n as f64 / segment.len().max(1) as f64
        };
        let hit = t
            .locate(&cloud, foot, &cloud.points()[foot])
            .expect("locates");
        assert!(hit.segment.len() > 100, "{} points", hit.segment.len());
        assert!(
            share_of(&hit.segment, 1) > 0.95,
            "{}",
            share_of(&hit.segment, 1)
        );
        // a point on the open table, far from both objects: the table
        let table = cloud.index_at(20, 220).expect("depth");
        assert_eq!(scene.labels.get(20, 220), Some(0));
        let hit = t
            .locate(&cloud, table, &cloud.points()[table])
            .expect("locates");
        assert!(hit.segment.len() > 1000, "{} points", hit.segment.len());
        assert!(share_of(&hit.segment, 0) > 0.95);
    }
}
