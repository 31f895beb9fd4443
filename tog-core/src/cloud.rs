//! Organised point clouds: one 3D point per valid depth pixel, with the pixel it came
//! from, so image-space neighbourhoods (normals, region growing, masks) stay cheap.

use std::sync::OnceLock;

use nalgebra::{Matrix3, Point3, SymmetricEigen, Unit, Vector3};

use crate::error::{Error, Result};
use crate::frame::RgbdFrame;
use crate::images::Mask;

const NO_POINT: u32 = u32::MAX;

/// Points in the camera frame (metres) for the valid depth pixels of a frame,
/// optionally restricted to a mask.
#[derive(Clone, Debug)]
pub struct PointCloud {
    width: u32,
    height: u32,
    points: Vec<Point3<f64>>,
    colors: Vec<[u8; 3]>,
    pixels: Vec<(u32, u32)>,
    /// Pixel → point index ([`NO_POINT`] where none), built on the first
    /// [`PointCloud::index_at`]: a detector that only reads the points does not pay for
    /// a frame-sized table.
    lookup: OnceLock<Vec<u32>>,
}

impl PointCloud {
    /// Every pixel with a depth reading.
    pub fn from_frame(frame: &RgbdFrame) -> Self {
        let (width, height) = frame.size();
        Self::build(
            frame,
            (0..height).flat_map(|v| (0..width).map(move |u| (u, v))),
        )
    }

    /// The pixels with a depth reading that the mask selects. The mask must have the
    /// frame's size.
    pub fn from_frame_masked(frame: &RgbdFrame, mask: &Mask) -> Result<Self> {
        if mask.size() != frame.size() {
            return Err(Error::SizeMismatch {
                what: "mask",
                expected: frame.size(),
                got: mask.size(),
            });
        }
        Ok(Self::build(frame, mask.pixels()))
    }

    /// The points of `pixels` (row-major, so that the points are too) that have depth.
    fn build(frame: &RgbdFrame, pixels: impl Iterator<Item = (u32, u32)>) -> Self {
        let (width, height) = frame.size();
        let mut cloud = Self {
            width,
            height,
            points: Vec::new(),
            colors: Vec::new(),
            pixels: Vec::new(),
            lookup: OnceLock::new(),
        };
        for (u, v) in pixels {
            if let Some(p) = frame.point_at(u, v) {
                cloud.points.push(p);
                cloud
                    .colors
                    .push(frame.rgb().get(u, v).expect("pixel inside the frame"));
                cloud.pixels.push((u, v));
            }
        }
        cloud
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }
    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    /// The points, camera frame, metres.
    pub fn points(&self) -> &[Point3<f64>] {
        &self.points
    }
    /// RGB colour of each point.
    pub fn colors(&self) -> &[[u8; 3]] {
        &self.colors
    }
    /// Source pixel `(u, v)` of each point.
    pub fn pixels(&self) -> &[(u32, u32)] {
        &self.pixels
    }
    /// Image size the cloud is organised on.
    pub fn image_size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Index of the point at pixel `(u, v)`, if it has one.
    pub fn index_at(&self, u: u32, v: u32) -> Option<usize> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let lookup = self.lookup.get_or_init(|| {
            let mut lookup = vec![NO_POINT; self.width as usize * self.height as usize];
            for (i, &(pu, pv)) in self.pixels.iter().enumerate() {
                lookup[pv as usize * self.width as usize + pu as usize] = i as u32;
            }
            lookup
        });
        let i = lookup[v as usize * self.width as usize + u as usize];
        (i != NO_POINT).then_some(i as usize)
    }

    /// Indices of the points at the 8 pixels around point `i`'s pixel, where the cloud
    /// has points: the 4 that share an edge with it first, then the 4 diagonals. The
    /// walk that region growing over the organised cloud takes.
    pub fn adjacent(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        const STEPS: [(i32, i32); 8] = [
            (-1, 0),
            (1, 0),
            (0, -1),
            (0, 1),
            (-1, -1),
            (1, 1),
            (-1, 1),
            (1, -1),
        ];
        let (u, v) = self.pixels[i];
        STEPS.iter().filter_map(move |&(du, dv)| {
            self.index_at(u.checked_add_signed(du)?, v.checked_add_signed(dv)?)
        })
    }

    /// Indices of the points in the `(2 r + 1)²` pixel window around point `i` that lie
    /// within `max_dist` metres of it (including `i`).
    pub fn neighbours(&self, i: usize, r: u32, max_dist: f64) -> Vec<usize> {
        let (u, v) = self.pixels[i];
        let p = self.points[i];
        let (u0, u1) = (u.saturating_sub(r), u.saturating_add(r).min(self.width - 1));
        let (v0, v1) = (
            v.saturating_sub(r),
            v.saturating_add(r).min(self.height - 1),
        );
        let mut out = Vec::with_capacity((u1 - u0 + 1) as usize * (v1 - v0 + 1) as usize);
        let max2 = max_dist * max_dist;
        for vv in v0..=v1 {
            for uu in u0..=u1 {
                if let Some(j) = self.index_at(uu, vv)
                    && (self.points[j] - p).norm_squared() <= max2
                {
                    out.push(j);
                }
            }
        }
        out
    }

    /// Surface normal at point `i` by PCA over its organised neighbourhood (window
    /// radius `r` pixels, neighbours within `max_dist` m), oriented towards the camera.
    /// `None` when fewer than 5 neighbours support a plane.
    pub fn normal_at(&self, i: usize, r: u32, max_dist: f64) -> Option<Unit<Vector3<f64>>> {
        let nb = self.neighbours(i, r, max_dist);
        let p = self.points[i];
        normal_from_points(nb.iter().map(|&j| self.points[j]), &p)
    }
}

/// PCA normal of a set of points (smallest-eigenvalue eigenvector of the covariance),
/// oriented so that it faces a camera at the origin as seen from `at`.
/// `None` for fewer than 5 points or a degenerate spread.
pub fn normal_from_points(
    points: impl Iterator<Item = Point3<f64>>,
    at: &Point3<f64>,
) -> Option<Unit<Vector3<f64>>> {
    let pts: Vec<Point3<f64>> = points.collect();
    if pts.len() < 5 {
        return None;
    }
    let n = pts.len() as f64;
    let mean = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / n;
    let mut cov = Matrix3::zeros();
    for p in &pts {
        let d = p.coords - mean;
        cov += d * d.transpose();
    }
    cov /= n;
    if cov.trace() <= 1e-14 {
        return None;
    }
    let eig = SymmetricEigen::new(cov);
    let (imin, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut normal: Vector3<f64> = eig.eigenvectors.column(imin).into_owned();
    if normal.dot(&at.coords) > 0.0 {
        normal = -normal;
    }
    Unit::try_new(normal, 1e-12)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraIntrinsics;
    use crate::images::{DepthImage, RgbImage};

    fn plane_frame() -> RgbdFrame {
        let k = CameraIntrinsics::new(200.0, 200.0, 15.5, 11.5, 32, 24).expect("valid");
        let mut d = vec![0.6f32; 32 * 24];
        d[0] = 0.0;
        RgbdFrame::new(
            RgbImage::filled(32, 24, [10, 20, 30]).expect("valid"),
            DepthImage::new(32, 24, d).expect("valid"),
            k,
        )
        .expect("valid")
    }

    #[test]
    fn organised_indices_round_trip() {
        let f = plane_frame();
        let c = PointCloud::from_frame(&f);
        assert_eq!(c.len(), 32 * 24 - 1);
        assert_eq!(c.index_at(0, 0), None);
        for (i, &(u, v)) in c.pixels().iter().enumerate() {
            assert_eq!(c.index_at(u, v), Some(i));
        }
    }

    #[test]
    fn adjacent_points_are_the_eight_pixels_around_that_hold_points() {
        let c = PointCloud::from_frame(&plane_frame());
        let at = |u, v| c.index_at(u, v).expect("a point");
        let around = |u, v| {
            let mut pixels: Vec<(u32, u32)> = c.adjacent(at(u, v)).map(|j| c.pixels()[j]).collect();
            pixels.sort_unstable();
            pixels
        };
        let mut inside: Vec<(u32, u32)> = (9..=11)
            .flat_map(|v| (4..=6).map(move |u| (u, v)))
            .filter(|&p| p != (5, 10))
            .collect();
        inside.sort_unstable();
        assert_eq!(around(5, 10), inside);
        // The edge-sharing four come first.
        let first: Vec<(u32, u32)> = c
            .adjacent(at(5, 10))
            .take(4)
            .map(|j| c.pixels()[j])
            .collect();
        assert_eq!(first, vec![(4, 10), (6, 10), (5, 9), (5, 11)]);
        // The image's corners and edges, and the pixel (0, 0) without depth.
        assert_eq!(around(1, 0), vec![(0, 1), (1, 1), (2, 0), (2, 1)]);
        assert_eq!(around(31, 23), vec![(30, 22), (30, 23), (31, 22)]);
    }

    #[test]
    fn plane_normal_faces_the_camera() {
        let f = plane_frame();
        let c = PointCloud::from_frame(&f);
        let i = c.index_at(16, 12).expect("valid");
        let n = c.normal_at(i, 2, 0.05).expect("plane");
        assert!((n.z + 1.0).abs() < 1e-9, "normal {n:?}");
    }

    #[test]
    fn masked_cloud_checks_size() {
        let f = plane_frame();
        assert!(PointCloud::from_frame_masked(&f, &Mask::empty(3, 3)).is_err());
        let m = Mask::from_fn(32, 24, |u, _| u < 4);
        assert_eq!(
            PointCloud::from_frame_masked(&f, &m).expect("ok").len(),
            4 * 24 - 1
        );
    }
}
