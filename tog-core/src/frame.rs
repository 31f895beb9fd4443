//! One RGB-D observation: colour, depth, the camera that took it and, optionally, where
//! that camera was relative to the robot base.

use nalgebra::{Isometry3, Point3};

use crate::camera::CameraIntrinsics;
use crate::error::{Error, Result};
use crate::images::{DepthImage, RgbImage};

/// An RGB-D frame whose images agree with each other and with the intrinsics.
///
/// Invariants (checked by [`RgbdFrame::new`]): the RGB and depth images have the size
/// the intrinsics describe; depth is finite and ≥ 0 everywhere, 0 meaning no reading
/// (enforced by [`DepthImage`]).
#[derive(Clone, Debug)]
pub struct RgbdFrame {
    rgb: RgbImage,
    depth: DepthImage,
    intrinsics: CameraIntrinsics,
    camera_to_base: Option<Isometry3<f64>>,
}

impl RgbdFrame {
    /// Builds a frame, checking that every image matches the intrinsics.
    pub fn new(rgb: RgbImage, depth: DepthImage, intrinsics: CameraIntrinsics) -> Result<Self> {
        intrinsics.validate()?;
        let expected = (intrinsics.width, intrinsics.height);
        if rgb.size() != expected {
            return Err(Error::SizeMismatch {
                what: "rgb",
                expected,
                got: rgb.size(),
            });
        }
        if depth.size() != expected {
            return Err(Error::SizeMismatch {
                what: "depth",
                expected,
                got: depth.size(),
            });
        }
        Ok(Self {
            rgb,
            depth,
            intrinsics,
            camera_to_base: None,
        })
    }

    /// Attaches the camera pose in the robot base frame (`T_base←camera`).
    pub fn with_camera_to_base(mut self, camera_to_base: Isometry3<f64>) -> Self {
        self.camera_to_base = Some(camera_to_base);
        self
    }

    /// The colour image.
    pub fn rgb(&self) -> &RgbImage {
        &self.rgb
    }
    /// The depth image (metres, 0 = no reading).
    pub fn depth(&self) -> &DepthImage {
        &self.depth
    }
    /// The camera intrinsics.
    pub fn intrinsics(&self) -> &CameraIntrinsics {
        &self.intrinsics
    }
    /// `T_base←camera`, when known.
    pub fn camera_to_base(&self) -> Option<&Isometry3<f64>> {
        self.camera_to_base.as_ref()
    }
    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.intrinsics.width, self.intrinsics.height)
    }

    /// The 3D point seen at integer pixel `(u, v)`, `None` without a depth reading.
    pub fn point_at(&self, u: u32, v: u32) -> Option<Point3<f64>> {
        let z = self.depth.get(u, v)?;
        Some(
            self.intrinsics
                .deproject(f64::from(u), f64::from(v), f64::from(z)),
        )
    }

    /// The 3D point for a continuous pixel: the pixel it falls in, or the nearest pixel
    /// with a reading within `radius` pixels. Errors say whether the pixel was outside
    /// the image or had no depth around it.
    pub fn point_near(&self, u: f64, v: f64, radius: u32) -> Result<((u32, u32), Point3<f64>)> {
        let (pu, pv) = self.intrinsics.checked_pixel(u, v)?;
        let (qu, qv) = self
            .depth
            .nearest_valid(pu, pv, radius)
            .ok_or(Error::NoValidDepth { u, v, radius })?;
        let p = self
            .point_at(qu, qv)
            .expect("nearest_valid returns a pixel with a reading");
        Ok(((qu, qv), p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> CameraIntrinsics {
        CameraIntrinsics::new(100.0, 100.0, 7.5, 5.5, 16, 12).expect("valid")
    }

    #[test]
    fn mismatched_sizes_are_rejected() {
        let rgb = RgbImage::filled(16, 12, [0, 0, 0]).expect("valid");
        let depth = DepthImage::new(16, 11, vec![1.0; 16 * 11]).expect("valid");
        match RgbdFrame::new(rgb.clone(), depth, k()) {
            Err(Error::SizeMismatch {
                what: "depth",
                expected: (16, 12),
                got: (16, 11),
            }) => {}
            other => panic!("expected depth size mismatch, got {other:?}"),
        }
        let small = RgbImage::filled(8, 12, [0, 0, 0]).expect("valid");
        let depth = DepthImage::new(16, 12, vec![1.0; 16 * 12]).expect("valid");
        assert!(matches!(
            RgbdFrame::new(small, depth, k()),
            Err(Error::SizeMismatch { what: "rgb", .. })
        ));
    }

    #[test]
    fn point_near_reports_out_of_bounds_and_holes() {
        let rgb = RgbImage::filled(16, 12, [0, 0, 0]).expect("valid");
        let mut d = vec![0.0; 16 * 12];
        d[3 * 16 + 3] = 0.8;
        let frame =
            RgbdFrame::new(rgb, DepthImage::new(16, 12, d).expect("valid"), k()).expect("valid");
        assert!(matches!(
            frame.point_near(-3.0, 2.0, 2),
            Err(Error::PixelOutOfBounds { .. })
        ));
        assert!(matches!(
            frame.point_near(12.0, 10.0, 2),
            Err(Error::NoValidDepth { .. })
        ));
        let ((u, v), p) = frame.point_near(4.0, 4.0, 2).expect("found");
        assert_eq!((u, v), (3, 3));
        assert!((p.z - 0.8).abs() < 1e-6);
    }
}
