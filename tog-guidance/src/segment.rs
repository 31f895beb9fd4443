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
//!
//! Two touching objects whose surfaces meet flush or at a convex edge pass both tests;
//! a colour edge tells them apart. With [`SegmentParams::color_edge_deg`], neighbours
//! whose colours, taken as RGB vectors, lie more than that angle apart are not
//! connected. The angle ignores brightness: shading scales an albedo's RGB (in sRGB
//! too, which is a power of linear light), so the faces of one box under different
//! light stay a few degrees apart while, for example, tog-sim's yellow and orange lie
//! 14.6° apart and red and pink 27.9°. Pixels darker than
//! [`SegmentParams::color_min_norm`] skip the test: the sensor's noise swamps their
//! hue. Two objects of the same colour, or of two greys, are still told apart only by
//! depth and creases; and a textured object's printed edges cut it as well (set
//! `color_edge_deg` to `None` for such scenes).

use std::collections::VecDeque;

use nalgebra::{Unit, Vector3};
use serde::{Deserialize, Serialize};
use tog_core::{Error, Mask, PointCloud, Result};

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
    /// Neighbours whose RGB vectors lie more than this apart are not connected (a colour
    /// edge), degrees; `None` turns the test off.
    pub color_edge_deg: Option<f64>,
    /// Pixels whose RGB vector is shorter than this (0-255 per channel) skip the colour
    /// test.
    pub color_min_norm: f64,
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
            color_edge_deg: Some(10.0),
            color_min_norm: 50.0,
        }
    }
}

impl SegmentParams {
    /// Checks the parameters: finite distances (`max_radius` and `normal_radius` > 0,
    /// the depth-jump terms, `concave_tolerance` and `color_min_norm` >= 0) and a colour
    /// edge in `(0°, 180°]` when it is on.
    pub fn validate(&self) -> Result<()> {
        let checks = [
            ("max_radius", self.max_radius, false),
            ("normal_radius", self.normal_radius, false),
            ("depth_jump", self.depth_jump, true),
            ("depth_jump_per_metre", self.depth_jump_per_metre, true),
            ("concave_tolerance", self.concave_tolerance, true),
            ("color_min_norm", self.color_min_norm, true),
        ];
        for (name, v, zero_ok) in checks {
            if !(v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0))) {
                let bound = if zero_ok { ">= 0" } else { "> 0" };
                return Err(Error::invalid_argument(
                    "segment params",
                    format!("{name} must be finite and {bound}, got {v}"),
                ));
            }
        }
        if let Some(deg) = self.color_edge_deg
            && !(deg > 0.0 && deg <= 180.0)
        {
            return Err(Error::invalid_argument(
                "segment params",
                format!(
                    "color_edge_deg must be in (0, 180] degrees or absent (no colour test), got {deg}"
                ),
            ));
        }
        Ok(())
    }
}

/// Indices of the cloud points connected to `seed` (included), in visiting order; empty
/// when `seed` is not a point of the cloud. Points flagged in `blocked` (e.g. the support
/// plane's inliers; one flag per cloud point) are never entered. `Err` when `blocked`
/// does not hold exactly one flag per point.
pub fn grow_surface(
    cloud: &PointCloud,
    seed: usize,
    params: &SegmentParams,
    blocked: Option<&[bool]>,
) -> Result<Vec<usize>> {
    let n = cloud.len();
    if let Some(b) = blocked
        && b.len() != n
    {
        return Err(Error::invalid_argument(
            "blocked",
            format!(
                "blocked has {} flags for a cloud of {n} points; pass one flag per point of \
                 this cloud, or None",
                b.len()
            ),
        ));
    }
    if seed >= n {
        return Ok(Vec::new());
    }
    let pts = cloud.points();
    let mut normals: Vec<Option<Option<Unit<Vector3<f64>>>>> = vec![None; n];
    let mut normal = |i: usize| -> Option<Unit<Vector3<f64>>> {
        *normals[i]
            .get_or_insert_with(|| cloud.normal_at(i, params.normal_window, params.normal_radius))
    };
    // the colour test on cos: |a||b| cos θ_max < a · b, for pixels bright enough
    let colors = cloud.colors();
    let cos_edge = params
        .color_edge_deg
        .map(|d| d.to_radians().cos())
        .filter(|_| colors.len() == n);
    let color_edge = |i: usize, j: usize| -> bool {
        let Some(cos_edge) = cos_edge else {
            return false;
        };
        let (a, b) = (colors[i].map(f64::from), colors[j].map(f64::from));
        let norm = |c: [f64; 3]| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        let (na, nb) = (norm(a), norm(b));
        na >= params.color_min_norm
            && nb >= params.color_min_norm
            && a[0] * b[0] + a[1] * b[1] + a[2] * b[2] < cos_edge * na * nb
    };
    let mut visited = vec![false; n];
    let mut order = vec![seed];
    let mut queue = VecDeque::from([seed]);
    visited[seed] = true;
    let origin = pts[seed];
    while let Some(i) = queue.pop_front() {
        let ni = normal(i);
        for j in cloud.adjacent(i) {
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
            if color_edge(i, j) {
                continue;
            }
            visited[j] = true;
            order.push(j);
            queue.push_back(j);
        }
    }
    Ok(order)
}

/// A frame-sized mask of cloud points (`indices` into `cloud`, e.g. from
/// [`grow_surface`]); `Err` for an index past the cloud's points.
pub fn mask_of(cloud: &PointCloud, indices: &[usize]) -> Result<Mask> {
    let (w, h) = cloud.image_size();
    let pixels = cloud.pixels();
    let mut m = Mask::empty(w, h);
    for &i in indices {
        let Some(&(u, v)) = pixels.get(i) else {
            return Err(Error::invalid_argument(
                "indices",
                format!(
                    "index {i} is past the cloud's {} points; pass indices of this cloud (e.g. \
                     from grow_surface on it)",
                    pixels.len()
                ),
            ));
        };
        m.set(u, v, true);
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tog_core::{CameraIntrinsics, DepthImage, RgbImage, RgbdFrame};

    #[test]
    fn bad_params_are_named() {
        assert!(SegmentParams::default().validate().is_ok());
        let off = SegmentParams {
            color_edge_deg: None,
            depth_jump: 0.0,
            ..SegmentParams::default()
        };
        assert!(
            off.validate().is_ok(),
            "no colour test and no depth slack are valid"
        );
        let cases = [
            (
                SegmentParams {
                    max_radius: 0.0,
                    ..SegmentParams::default()
                },
                "max_radius",
            ),
            (
                SegmentParams {
                    normal_radius: f64::NAN,
                    ..SegmentParams::default()
                },
                "normal_radius",
            ),
            (
                SegmentParams {
                    depth_jump: -0.001,
                    ..SegmentParams::default()
                },
                "depth_jump",
            ),
            (
                SegmentParams {
                    color_min_norm: f64::INFINITY,
                    ..SegmentParams::default()
                },
                "color_min_norm",
            ),
            (
                SegmentParams {
                    color_edge_deg: Some(0.0),
                    ..SegmentParams::default()
                },
                "color_edge_deg",
            ),
            (
                SegmentParams {
                    color_edge_deg: Some(f64::NAN),
                    ..SegmentParams::default()
                },
                "color_edge_deg",
            ),
        ];
        for (p, name) in cases {
            let err = p.validate().expect_err("invalid");
            assert!(err.to_string().contains(name), "{name}: {err}");
        }
    }

    /// A flat board 0.5 m in front of the camera, facing it, coloured by `color(u, v)`:
    /// every neighbour is depth-continuous and no crease is concave, so only a colour
    /// edge can split it.
    fn board(color: impl Fn(u32, u32) -> [u8; 3]) -> PointCloud {
        let (w, h) = (64, 48);
        let rgb: Vec<u8> = (0..h)
            .flat_map(|v| (0..w).map(move |u| (u, v)))
            .flat_map(|(u, v)| color(u, v))
            .collect();
        let depth = DepthImage::new(w, h, vec![0.5; (w * h) as usize]).expect("sizes agree");
        let k = CameraIntrinsics::new(600.0, 600.0, 32.0, 24.0, w, h).expect("valid intrinsics");
        let frame = RgbdFrame::new(RgbImage::new(w, h, rgb).expect("sizes agree"), depth, k)
            .expect("sizes agree");
        PointCloud::from_frame(&frame)
    }

    fn grown(cloud: &PointCloud, params: &SegmentParams) -> usize {
        let seed = cloud
            .index_at(10, 24)
            .expect("the board has depth everywhere");
        grow_surface(cloud, seed, params, None)
            .expect("no blocked flags to mismatch")
            .len()
    }

    #[test]
    fn mismatched_blocked_flags_and_foreign_indices_are_errors() {
        let cloud = board(|_, _| [200, 35, 35]);
        let seed = cloud
            .index_at(10, 24)
            .expect("the board has depth everywhere");
        let params = SegmentParams::default();
        let short = vec![false; cloud.len() - 1];
        let err = grow_surface(&cloud, seed, &params, Some(&short)).expect_err("short flags");
        assert!(err.to_string().contains("blocked"), "{err}");
        let fits = vec![false; cloud.len()];
        let segment = grow_surface(&cloud, seed, &params, Some(&fits)).expect("one flag per point");
        assert_eq!(
            mask_of(&cloud, &segment)
                .expect("indices of the cloud")
                .count(),
            segment.len()
        );
        let err = mask_of(&cloud, &[0, cloud.len()]).expect_err("index past the cloud");
        assert!(err.to_string().contains("indices"), "{err}");
    }

    #[test]
    fn a_colour_edge_splits_flush_surfaces_and_shading_does_not() {
        let all = 64 * 48;
        // yellow and orange, tog-sim's closest pair of colours (14.6° apart), meeting
        // flush at u = 32
        let two = board(|u, _| {
            if u < 32 {
                [225, 200, 40]
            } else {
                [235, 120, 25]
            }
        });
        let on = SegmentParams::default();
        assert_eq!(
            grown(&two, &on),
            all / 2,
            "the segment stops at the colour edge"
        );
        let off = SegmentParams {
            color_edge_deg: None,
            ..on
        };
        assert_eq!(
            grown(&two, &off),
            all,
            "without the test the board is one segment"
        );

        // one albedo under shading from 0.35 to 1.1 across the board: one segment
        let shaded = board(|u, _| {
            let k = 0.35 + 0.75 * f64::from(u) / 63.0;
            [200.0, 35.0, 35.0].map(|c: f64| (k * c).min(255.0) as u8)
        });
        assert_eq!(grown(&shaded, &on), all);

        // pixels darker than color_min_norm skip the test (their hue is the sensor's
        // noise): a dark red and a dark blue connect, the same colours lit do not
        let dark = board(|u, _| if u < 32 { [30, 5, 5] } else { [5, 5, 30] });
        assert_eq!(grown(&dark, &on), all);
        let lit = board(|u, _| if u < 32 { [200, 35, 35] } else { [40, 70, 205] });
        assert_eq!(grown(&lit, &on), all / 2);
    }
}
