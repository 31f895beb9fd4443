//! Object instances of a tabletop RGB-D frame, without any learned model: the table is
//! the dominant plane (RANSAC), the objects are the connected surfaces above it.
//!
//! Connectivity is in the image: two neighbouring pixels above the table belong to the
//! same instance when their 3D points are closer than `join_distance + join_per_metre ·
//! z` (depth noise grows with depth), so objects that occlude each other separate at the
//! depth edge between them. Objects that touch at the same depth merge: a limit of every
//! geometric segmenter, said in the plugin docs.
//!
//! Each instance carries what language grounding scores: its pixels and colours, the 3D
//! centroid, its extents in the table frame (height above the table and the footprint's
//! principal axes) and simple shape features.

use nalgebra::{Matrix2, Point3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use tog_core::{Mask, Plane, PlaneParams, PointCloud, RgbdFrame, fit_dominant_plane};

use super::parse::ShapeClass;

/// Settings of [`segment_instances`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InstanceParams {
    /// Table-plane fit.
    pub plane: PlaneParams,
    /// Points less than this above the table are the table, metres.
    pub min_height: f64,
    /// Points more than this above the table are not tabletop objects, metres.
    pub max_height: f64,
    /// Neighbouring pixels join when their points are closer than this, metres ...
    pub join_distance: f64,
    /// ... plus this per metre of depth.
    pub join_per_metre: f64,
    /// Instances with fewer pixels are dropped (noise, slivers).
    pub min_pixels: usize,
}

impl Default for InstanceParams {
    fn default() -> Self {
        Self {
            plane: PlaneParams {
                threshold: 0.006,
                ..PlaneParams::default()
            },
            min_height: 0.008,
            max_height: 0.4,
            join_distance: 0.006,
            join_per_metre: 0.01,
            min_pixels: 120,
        }
    }
}

/// One object above the table.
#[derive(Clone, Debug)]
pub struct Instance {
    /// Pixels of the instance.
    pub mask: Mask,
    /// Its cloud points, camera frame, metres.
    pub points: Vec<Point3<f64>>,
    /// The observed colours of those points.
    pub colors: Vec<[u8; 3]>,
    /// Mean image position, pixels.
    pub pixel_centroid: Vector2<f64>,
    /// Mean 3D position, camera frame, metres.
    pub centroid: Point3<f64>,
    /// Height of the top above the table (99th percentile of the points), metres.
    pub height: f64,
    /// Extents of the footprint along its principal axes (long, short), metres (2σ·2).
    pub footprint: (f64, f64),
    /// Shape features.
    pub shape: ShapeFeatures,
}

/// Geometric features of an instance, for shape words and categories.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShapeFeatures {
    /// Footprint long ÷ short extent (1 = round or square).
    pub aspect: f64,
    /// Height ÷ long footprint extent.
    pub slenderness: f64,
    /// Fraction of points within 4 mm of the top (a flat top facing the camera is high,
    /// about 0.4 and more; a ball's cap about 0.2).
    pub flat_top: f64,
    /// How much lower the footprint's middle is than its rim, metres (a cavity > 0).
    pub cavity: f64,
    /// Fill of the footprint's bounding rectangle by the points seen from above
    /// (a box ≈ 1, a disc ≈ π/4, an L or T shape lower).
    pub fill: f64,
    /// Area of the footprint's convex hull ÷ its bounding rectangle's (a box ≈ 1, a
    /// disc π/4 ≈ 0.785; unlike `fill`, not lowered by the grid's edge cells).
    pub hull_fill: f64,
}

impl ShapeFeatures {
    /// Soft likelihood of each shape class in `[0, 1]` (not normalised).
    pub fn likelihood(&self, class: ShapeClass) -> f64 {
        let gauss = |x: f64, mu: f64, sigma: f64| (-(x - mu).powi(2) / (2.0 * sigma * sigma)).exp();
        let round = gauss(self.aspect, 1.0, 0.15);
        let concave = (self.cavity / 0.01).clamp(0.0, 1.0);
        let solid = 1.0 - concave;
        // a flat top: smooth step of `flat_top` between 0.2 (a ball's cap) and 0.35
        // (floored: one feature off under noise must not rule a class out)
        let flat = ((self.flat_top - 0.2) / 0.15).clamp(0.05, 0.95);
        // rectangular (1) against round (π/4) footprints
        let rectangular = ((self.hull_fill - 0.785) / 0.15).clamp(0.05, 0.95);
        match class {
            ShapeClass::Box => {
                solid * flat * (0.1 + 0.9 * rectangular) * gauss(self.aspect, 1.2, 0.8)
            }
            // standing (a round flat top) or lying (an elongated footprint)
            ShapeClass::Cylinder => (solid * flat * round * (1.0 - 0.9 * rectangular))
                .max(0.5 * solid * (1.0 - gauss(self.aspect, 1.0, 0.8))),
            ShapeClass::Sphere => solid * (1.0 - flat) * round * gauss(self.slenderness, 0.9, 0.3),
            ShapeClass::Elongated => solid * (1.0 - gauss(self.aspect, 1.0, 0.8)),
            ShapeClass::Concave => concave,
            ShapeClass::Irregular => solid * (1.0 - gauss(self.fill, 1.0, 0.25)).max(0.2),
        }
    }
}

/// The table plane of `frame`'s cloud and the objects above it, largest first.
pub fn segment_instances(
    frame: &RgbdFrame,
    params: &InstanceParams,
) -> Option<(Plane, Vec<Instance>)> {
    let cloud = PointCloud::from_frame(frame);
    let plane = fit_dominant_plane(cloud.points(), &params.plane)?;
    let (w, h) = frame.size();
    let (w, h) = (w as usize, h as usize);
    // cloud index per pixel, for points that are objects
    let mut at = vec![usize::MAX; w * h];
    for (i, (p, &(u, v))) in cloud.points().iter().zip(cloud.pixels()).enumerate() {
        let d = plane.signed_distance(p);
        if d >= params.min_height && d <= params.max_height {
            at[v as usize * w + u as usize] = i;
        }
    }
    let mut label = vec![u32::MAX; w * h];
    let mut instances = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if at[start] == usize::MAX || label[start] != u32::MAX {
            continue;
        }
        let id = instances.len() as u32;
        label[start] = id;
        stack.push(start);
        let mut members = Vec::new();
        while let Some(q) = stack.pop() {
            members.push(at[q]);
            let p = cloud.points()[at[q]];
            let tol = params.join_distance + params.join_per_metre * p.z;
            let (u, v) = (q % w, q / w);
            let mut visit = |n: usize| {
                if at[n] != usize::MAX
                    && label[n] == u32::MAX
                    && (cloud.points()[at[n]] - p).norm() <= tol
                {
                    label[n] = id;
                    stack.push(n);
                }
            };
            if u > 0 {
                visit(q - 1);
            }
            if u + 1 < w {
                visit(q + 1);
            }
            if v > 0 {
                visit(q - w);
            }
            if v + 1 < h {
                visit(q + w);
            }
        }
        instances.push(members);
    }
    let mut out: Vec<Instance> = instances
        .into_iter()
        .filter(|m| m.len() >= params.min_pixels)
        .map(|m| describe(&cloud, &plane, &m, frame.size()))
        .collect();
    out.sort_by_key(|i| std::cmp::Reverse(i.points.len()));
    Some((plane, out))
}

/// Orthonormal axes `(e1, e2)` of the plane.
fn plane_axes(plane: &Plane) -> (Vector3<f64>, Vector3<f64>) {
    let n = plane.normal.into_inner();
    let e1 = n
        .cross(&Vector3::y())
        .try_normalize(1e-6)
        .unwrap_or_else(|| n.cross(&Vector3::x()).normalize());
    (e1, n.cross(&e1))
}

fn describe(cloud: &PointCloud, plane: &Plane, members: &[usize], size: (u32, u32)) -> Instance {
    let n = members.len() as f64;
    let points: Vec<Point3<f64>> = members.iter().map(|&i| cloud.points()[i]).collect();
    let colors = members.iter().map(|&i| cloud.colors()[i]).collect();
    let mut mask = Mask::empty(size.0, size.1);
    let mut pix = Vector2::zeros();
    for &i in members {
        let (u, v) = cloud.pixels()[i];
        mask.set(u, v, true);
        pix += Vector2::new(f64::from(u), f64::from(v));
    }
    let centroid = Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n);
    let heights: Vec<f64> = points.iter().map(|p| plane.signed_distance(p)).collect();
    let sorted_heights = {
        let mut h = heights.clone();
        h.sort_by(f64::total_cmp);
        h
    };
    let last = sorted_heights.len() - 1;
    // robust top: the 99th percentile, not the maximum (depth noise)
    let height = sorted_heights[((sorted_heights.len() as f64 * 0.99) as usize).min(last)].max(0.0);
    // footprint: the points projected on the plane, principal axes
    let (e1, e2) = plane_axes(plane);
    let flat: Vec<Vector2<f64>> = points
        .iter()
        .map(|p| Vector2::new(p.coords.dot(&e1), p.coords.dot(&e2)))
        .collect();
    let mean = flat.iter().sum::<Vector2<f64>>() / n;
    let mut cov = Matrix2::zeros();
    for f in &flat {
        let d = f - mean;
        cov += d * d.transpose();
    }
    cov /= n;
    let eig = cov.symmetric_eigen();
    let (major, minor) = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let axis = eig.eigenvectors.column(major).into_owned();
    let other = eig.eigenvectors.column(minor).into_owned();
    let (mut lo, mut hi) = (
        Vector2::repeat(f64::INFINITY),
        Vector2::repeat(f64::NEG_INFINITY),
    );
    for f in &flat {
        let d = f - mean;
        let c = Vector2::new(d.dot(&axis), d.dot(&other));
        lo = lo.inf(&c);
        hi = hi.sup(&c);
    }
    let long = (hi.x - lo.x).max(1e-4);
    let short = (hi.y - lo.y).max(1e-4);
    // fill of the bounding rectangle, on a 4 mm grid
    const CELL: f64 = 0.004;
    let (gx, gy) = (
        (long / CELL).ceil() as usize + 1,
        (short / CELL).ceil() as usize + 1,
    );
    let mut grid = vec![f64::NEG_INFINITY; gx * gy];
    for (f, h) in flat.iter().zip(&heights) {
        let d = f - mean;
        let i = (((d.dot(&axis) - lo.x) / CELL) as usize).min(gx - 1);
        let j = (((d.dot(&other) - lo.y) / CELL) as usize).min(gy - 1);
        let g = &mut grid[j * gx + i];
        *g = g.max(*h);
    }
    let filled = grid.iter().filter(|g| g.is_finite()).count();
    let fill = filled as f64 / (gx * gy) as f64;
    // cavity: the rim's height (90th percentile) minus the middle's (cells within 30 %
    // of the centre)
    let rim_h = sorted_heights[(sorted_heights.len() * 9 / 10).min(last)];
    let mut middle: Vec<f64> = Vec::new();
    for j in 0..gy {
        for i in 0..gx {
            let x = (i as f64 + 0.5) / gx as f64 - 0.5;
            let y = (j as f64 + 0.5) / gy as f64 - 0.5;
            if x.abs() < 0.15 && y.abs() < 0.15 && grid[j * gx + i].is_finite() {
                middle.push(grid[j * gx + i]);
            }
        }
    }
    middle.sort_by(f64::total_cmp);
    let cavity = if middle.is_empty() {
        0.0
    } else {
        (rim_h - middle[middle.len() / 2]).max(0.0)
    };
    let flat_top = heights.iter().filter(|&&h| h >= height - 0.004).count() as f64 / n;
    let hull_fill = {
        let step = (flat.len() / 3000).max(1);
        let pts: Vec<Vector2<f64>> = flat.iter().step_by(step).copied().collect();
        (hull_area(&pts) / (long * short)).clamp(0.0, 1.0)
    };
    Instance {
        mask,
        colors,
        pixel_centroid: pix / n,
        centroid,
        height,
        footprint: (long, short),
        shape: ShapeFeatures {
            aspect: long / short,
            slenderness: height / long,
            flat_top,
            cavity,
            fill,
            hull_fill,
        },
        points,
    }
}

/// Area of the convex hull of `points` (Andrew's monotone chain).
fn hull_area(points: &[Vector2<f64>]) -> f64 {
    let mut p: Vec<Vector2<f64>> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return 0.0;
    }
    let cross = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Vector2<f64>> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for q in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    let n = hull.len();
    (0..n)
        .map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        .abs()
        / 2.0
}
