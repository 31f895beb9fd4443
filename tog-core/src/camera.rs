//! Pinhole camera intrinsics: projection, deprojection and the presets TOG uses.
//!
//! Frame convention: OpenCV (x right, y down, z forward), metres. Pixel convention:
//! integer pixel coordinates are pixel centres, as graspnetAPI back-projects
//! `x = (u - cx) * z / fx` with integer `u`; a continuous coordinate `u` belongs to
//! pixel `round(u)`.

use nalgebra::{Matrix3, Point2, Point3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Intrinsics of a pinhole camera, for one image size.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    /// Focal length along x, in pixels.
    pub fx: f64,
    /// Focal length along y, in pixels.
    pub fy: f64,
    /// Principal point column, in pixels.
    pub cx: f64,
    /// Principal point row, in pixels.
    pub cy: f64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
}

impl CameraIntrinsics {
    /// Validated constructor: focal lengths finite and positive, principal point finite,
    /// image non-empty.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Result<Self> {
        let k = Self {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        };
        k.validate()?;
        Ok(k)
    }

    /// Checks the invariants [`CameraIntrinsics::new`] enforces (useful after deserialising).
    pub fn validate(&self) -> Result<()> {
        let bad = |reason: String| Err(Error::InvalidIntrinsics { reason });
        if !(self.fx.is_finite() && self.fx > 0.0 && self.fy.is_finite() && self.fy > 0.0) {
            return bad(format!(
                "focal lengths must be finite and > 0, got fx={} fy={}",
                self.fx, self.fy
            ));
        }
        if !(self.cx.is_finite() && self.cy.is_finite()) {
            return bad(format!(
                "principal point must be finite, got cx={} cy={}",
                self.cx, self.cy
            ));
        }
        if self.width == 0 || self.height == 0 {
            return bad(format!(
                "image size must be non-zero, got {}x{}",
                self.width, self.height
            ));
        }
        Ok(())
    }

    /// GraspNet-1Billion's Intel RealSense D435 at 1280×720 (graspnetAPI / HGGD values).
    pub fn graspnet_realsense() -> Self {
        Self {
            fx: 927.17,
            fy: 927.37,
            cx: 651.32,
            cy: 349.62,
            width: 1280,
            height: 720,
        }
    }

    /// GraspNet-1Billion's Azure Kinect at 1280×720 (graspnetAPI / HGGD values).
    pub fn graspnet_kinect() -> Self {
        Self {
            fx: 631.55,
            fy: 631.21,
            cx: 638.43,
            cy: 366.50,
            width: 1280,
            height: 720,
        }
    }

    /// A nominal Intel RealSense D435 colour stream at 640×480 (69° × 42° field of view
    /// at 1280×720, scaled; fx = fy = 615 px, principal point at the image centre).
    pub fn d435_640x480() -> Self {
        Self {
            fx: 615.0,
            fy: 615.0,
            cx: 319.5,
            cy: 239.5,
            width: 640,
            height: 480,
        }
    }

    /// The same camera at another resolution: focal lengths and principal point scale
    /// with the image (GraspNet's 1280×720 intrinsics at 640×360 halve every value,
    /// as HGGD does).
    pub fn scaled(&self, width: u32, height: u32) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::InvalidIntrinsics {
                reason: format!("cannot rescale to an empty image {width}x{height}"),
            });
        }
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Self::new(
            self.fx * sx,
            self.fy * sy,
            self.cx * sx,
            self.cy * sy,
            width,
            height,
        )
    }

    /// The same camera for the sub-image `[u0, u0 + width) × [v0, v0 + height)`.
    pub fn cropped(&self, u0: u32, v0: u32, width: u32, height: u32) -> Result<Self> {
        Self::new(
            self.fx,
            self.fy,
            self.cx - f64::from(u0),
            self.cy - f64::from(v0),
            width,
            height,
        )
    }

    /// The 3×3 camera matrix `K`.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Projects a point in the camera frame to continuous pixel coordinates.
    /// `None` when the point is not in front of the camera (z ≤ 0 or not finite).
    pub fn project(&self, p: &Point3<f64>) -> Option<Point2<f64>> {
        if !(p.z > 0.0 && p.coords.iter().all(|c| c.is_finite())) {
            return None;
        }
        Some(Point2::new(
            self.fx * p.x / p.z + self.cx,
            self.fy * p.y / p.z + self.cy,
        ))
    }

    /// Back-projects pixel `(u, v)` with depth `z` (metres along the optical axis, not
    /// along the ray) to a point in the camera frame.
    pub fn deproject(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        Point3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// Unit direction of the viewing ray through pixel `(u, v)`.
    pub fn ray(&self, u: f64, v: f64) -> Unit<Vector3<f64>> {
        Unit::new_normalize(self.deproject(u, v, 1.0).coords)
    }

    /// The integer pixel a continuous coordinate falls in, if it is inside the image.
    pub fn pixel(&self, u: f64, v: f64) -> Option<(u32, u32)> {
        Some((self.column(u)?, self.row(v)?))
    }

    /// The integer column a continuous `u` falls in, if it is inside the image: the
    /// column part of [`CameraIntrinsics::pixel`], for loops that walk a grid of pixels.
    pub fn column(&self, u: f64) -> Option<u32> {
        nearest_index(u, self.width)
    }

    /// The integer row a continuous `v` falls in, if it is inside the image (see
    /// [`CameraIntrinsics::column`]).
    pub fn row(&self, v: f64) -> Option<u32> {
        nearest_index(v, self.height)
    }

    /// Like [`CameraIntrinsics::pixel`], with an error that names the image size.
    pub fn checked_pixel(&self, u: f64, v: f64) -> Result<(u32, u32)> {
        self.pixel(u, v).ok_or(Error::PixelOutOfBounds {
            u,
            v,
            width: self.width,
            height: self.height,
        })
    }

    /// Pixels spanned by a metric length `metres` at depth `z`, along x.
    pub fn metres_to_pixels(&self, metres: f64, z: f64) -> f64 {
        metres * self.fx / z
    }
}

/// `x` rounded to the nearest index of `0..n`, if it is finite and falls inside.
fn nearest_index(x: f64, n: u32) -> Option<u32> {
    let r = x.round();
    (x.is_finite() && r >= 0.0 && r < f64::from(n)).then_some(r as u32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    #[test]
    fn presets_are_valid_and_rescale() {
        for k in [
            CameraIntrinsics::graspnet_realsense(),
            CameraIntrinsics::graspnet_kinect(),
            CameraIntrinsics::d435_640x480(),
        ] {
            k.validate().expect("preset must be valid");
        }
        let half = CameraIntrinsics::graspnet_realsense()
            .scaled(640, 360)
            .expect("valid");
        assert_relative_eq!(half.fx, 927.17 / 2.0);
        assert_relative_eq!(half.cy, 349.62 / 2.0);
        assert_eq!((half.width, half.height), (640, 360));
    }

    #[test]
    fn invalid_intrinsics_are_rejected() {
        assert!(CameraIntrinsics::new(0.0, 1.0, 0.0, 0.0, 10, 10).is_err());
        assert!(CameraIntrinsics::new(f64::NAN, 1.0, 0.0, 0.0, 10, 10).is_err());
        assert!(CameraIntrinsics::new(1.0, 1.0, 0.0, 0.0, 0, 10).is_err());
        assert!(CameraIntrinsics::d435_640x480().scaled(0, 10).is_err());
    }

    #[test]
    fn pixel_rounding_and_bounds() {
        let k = CameraIntrinsics::d435_640x480();
        assert_eq!(k.pixel(0.4, 0.4), Some((0, 0)));
        assert_eq!(k.pixel(639.4, 479.4), Some((639, 479)));
        assert_eq!(k.pixel(639.6, 10.0), None);
        assert_eq!(k.pixel(-0.6, 10.0), None);
        assert_eq!(k.pixel(f64::NAN, 10.0), None);
        assert_eq!(k.pixel(10.0, f64::INFINITY), None);
        assert_eq!(k.pixel(-0.4, 479.6), None);
        assert_eq!((k.column(-0.4), k.row(479.6)), (Some(0), None));
        assert_eq!(
            (k.column(639.6), k.row(-0.4), k.row(-0.5)),
            (None, Some(0), None)
        );
        assert!(matches!(
            k.checked_pixel(700.0, 10.0),
            Err(Error::PixelOutOfBounds { width: 640, .. })
        ));
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        let k = CameraIntrinsics::d435_640x480();
        assert!(k.project(&Point3::new(0.1, 0.0, -1.0)).is_none());
        assert!(k.project(&Point3::new(0.1, 0.0, 0.0)).is_none());
    }

    proptest! {
        #[test]
        fn deproject_then_project_is_identity(
            u in 0.0f64..1280.0, v in 0.0f64..720.0, z in 0.05f64..5.0
        ) {
            for k in [CameraIntrinsics::graspnet_realsense(), CameraIntrinsics::graspnet_kinect()] {
                let p = k.deproject(u, v, z);
                let q = k.project(&p).expect("in front");
                prop_assert!((q.x - u).abs() < 1e-9 && (q.y - v).abs() < 1e-9);
                prop_assert!((p.z - z).abs() < 1e-12);
            }
        }

        #[test]
        fn project_then_deproject_is_identity(
            x in -1.0f64..1.0, y in -1.0f64..1.0, z in 0.1f64..3.0
        ) {
            let k = CameraIntrinsics::d435_640x480();
            let p = Point3::new(x, y, z);
            let q = k.project(&p).expect("in front");
            let r = k.deproject(q.x, q.y, z);
            prop_assert!((r - p).norm() < 1e-9);
            // the ray through the projection passes through the point
            let ray = k.ray(q.x, q.y);
            prop_assert!((ray.into_inner() * p.coords.norm() - p.coords).norm() < 1e-9);
        }
    }
}
