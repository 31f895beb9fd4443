//! Surface segments: grow a region over an organised cloud from one point, across
//! depth-continuous neighbours, stopping at concave creases.
//!
//! Objects meet the table and each other at concave creases (the normals turn towards
//! each other), while an object's own edges are convex. An edge between neighbouring
//! points `i`, `j` is crossed when `‖pᵢ − pⱼ‖` is below the depth-jump bound and the
//! connection is not concave: `(nᵢ − nⱼ) · (pᵢ − pⱼ) / ‖pᵢ − pⱼ‖ ≥ −concave_tolerance`
//! (the local convexity test of Stein et al.'s LCCP segmentation). The region also stays
//! within `max_radius` of the seed, and out of points the caller blocks (the support
//! plane's inliers, so the crease where an object stands is cut even where normals
//! blur across it).

use std::collections::VecDeque;

use nalgebra::{Unit, Vector3};
use serde::{Deserialize, Serialize};
use tog_core::{Mask, PointCloud};

/// Parameters of surface region growing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SegmentParams {
    /// The region stays within this distance of the seed point, metres.
    pub max_radius: f64,
    /// Neighbours farther apart than `depth_jump + depth_jump_per_metre · z` are not
    /// connected (a depth edge), metres.
    pub depth_jump: f64,
    /// Growth of the depth-jump bound with depth (noise grows with z).
    pub depth_jump_per_metre: f64,
    /// Tolerance of the concavity test (a sine; 0.1 ≈ 6°).
    pub concave_tolerance: f64,
    /// Half-size of the pixel window for normals.
    pub normal_window: u32,
    /// Neighbours within this distance enter a normal, metres.
    pub normal_radius: f64,
}

impl Default for SegmentParams {
    fn default() -> Self {
        Self {
            max_radius: 0.15,
            depth_jump: 0.004,
            depth_jump_per_metre: 0.01,
            concave_tolerance: 0.1,
            normal_window: 2,
            normal_radius: 0.01,
        }
    }
}

/// Indices of the cloud points connected to `seed` (included), in visiting order.
/// Points flagged in `blocked` (e.g. the support plane's inliers) are never entered.
pub fn grow_surface(
    cloud: &PointCloud,
    seed: usize,
    params: &SegmentParams,
    blocked: Option<&[bool]>,
) -> Vec<usize> {
    let n = cloud.len();
    if seed >= n {
        return Vec::new();
    }
    let pts = cloud.points();
    let mut normals: Vec<Option<Option<Unit<Vector3<f64>>>>> = vec![None; n];
    let mut normal = |i: usize| -> Option<Unit<Vector3<f64>>> {
        *normals[i]
            .get_or_insert_with(|| cloud.normal_at(i, params.normal_window, params.normal_radius))
    };
    let mut visited = vec![false; n];
    let mut order = vec![seed];
    let mut queue = VecDeque::from([seed]);
    visited[seed] = true;
    let origin = pts[seed];
    let (w, h) = cloud.image_size();
    while let Some(i) = queue.pop_front() {
        let (u, v) = cloud.pixels()[i];
        let ni = normal(i);
        for (du, dv) in [
            (-1i64, 0i64),
            (1, 0),
            (0, -1),
            (0, 1),
            (-1, -1),
            (1, 1),
            (-1, 1),
            (1, -1),
        ] {
            let (uu, vv) = (i64::from(u) + du, i64::from(v) + dv);
            if uu < 0 || vv < 0 || uu >= i64::from(w) || vv >= i64::from(h) {
                continue;
            }
            let Some(j) = cloud.index_at(uu as u32, vv as u32) else {
                continue;
            };
            if visited[j]
                || blocked.is_some_and(|b| b[j])
                || (pts[j] - origin).norm() > params.max_radius
            {
                continue;
            }
            let d = pts[i] - pts[j];
            let dist = d.norm();
            if dist > params.depth_jump + params.depth_jump_per_metre * pts[i].z {
                continue;
            }
            if let (Some(a), Some(b)) = (ni, normal(j))
                && dist > 0.0
                && (a.into_inner() - b.into_inner()).dot(&d) / dist < -params.concave_tolerance
            {
                continue;
            }
            visited[j] = true;
            order.push(j);
            queue.push_back(j);
        }
    }
    order
}

/// A frame-sized mask of cloud points.
pub fn mask_of(cloud: &PointCloud, indices: &[usize]) -> Mask {
    let (w, h) = cloud.image_size();
    let mut m = Mask::empty(w, h);
    for &i in indices {
        let (u, v) = cloud.pixels()[i];
        m.set(u, v, true);
    }
    m
}
