//! Frame folders, the way data from a real camera enters TOG:
//!
//! ```text
//! frame/
//!   rgb.png       8-bit RGB (RGBA and grey are accepted and converted)
//!   depth.png     16-bit grey, depth along the optical axis in units of `depth_scale`
//!   camera.json   {"fx", "fy", "cx", "cy", "width", "height", "depth_scale", "camera_to_base"?}
//!   mask.png      optional, 8-bit grey, non-zero = target
//! ```
//!
//! `depth_scale` is metres per depth unit (RealSense's convention: 0.001 for millimetres).
//! `camera_to_base`, when present, is the 4×4 row-major `T_base←camera`.

use std::path::Path;

use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::camera::CameraIntrinsics;
use crate::error::{Error, Result};
use crate::frame::RgbdFrame;
use crate::images::{DepthImage, Mask, RgbImage};

/// Contents of `camera.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraJson {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Metres per unit of `depth.png`.
    pub depth_scale: f64,
    /// Optional `T_base←camera`, 4×4 row-major.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_to_base: Option<[[f64; 4]; 4]>,
}

impl CameraJson {
    /// The intrinsics this file describes.
    pub fn intrinsics(&self) -> Result<CameraIntrinsics> {
        CameraIntrinsics::new(self.fx, self.fy, self.cx, self.cy, self.width, self.height)
    }
}

/// Writes `rgb.png`, `depth.png` (uint16 millimetres), `camera.json` and, if given,
/// `mask.png` into `dir` (created if missing).
pub fn write_frame_folder(dir: &Path, frame: &RgbdFrame, mask: Option<&Mask>) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let (w, h) = frame.size();
    let rgb_path = dir.join("rgb.png");
    image::RgbImage::from_raw(w, h, frame.rgb().as_bytes().to_vec())
        .expect("frame rgb has width * height * 3 bytes")
        .save(&rgb_path)
        .map_err(|e| image_error(&rgb_path, e))?;
    let depth_path = dir.join("depth.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w, h, frame.depth().to_units(0.001))
        .expect("frame depth has width * height values")
        .save(&depth_path)
        .map_err(|e| image_error(&depth_path, e))?;
    if let Some(mask) = mask {
        if mask.size() != frame.size() {
            return Err(Error::SizeMismatch {
                what: "mask",
                expected: frame.size(),
                got: mask.size(),
            });
        }
        let mask_path = dir.join("mask.png");
        let bytes = mask
            .as_slice()
            .iter()
            .map(|&b| if b { 255 } else { 0 })
            .collect();
        image::GrayImage::from_raw(w, h, bytes)
            .expect("mask has width * height values")
            .save(&mask_path)
            .map_err(|e| image_error(&mask_path, e))?;
    }
    let k = frame.intrinsics();
    let json = CameraJson {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        width: k.width,
        height: k.height,
        depth_scale: 0.001,
        camera_to_base: frame.camera_to_base().map(|t| {
            let m = t.to_homogeneous();
            std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
        }),
    };
    let json_path = dir.join("camera.json");
    let text = serde_json::to_string_pretty(&json).expect("CameraJson serialises");
    std::fs::write(&json_path, text).map_err(|e| Error::io(&json_path, e))
}

/// Reads a frame folder; returns the frame and `mask.png` when present.
pub fn read_frame_folder(dir: &Path) -> Result<(RgbdFrame, Option<Mask>)> {
    let json_path = dir.join("camera.json");
    let text = std::fs::read_to_string(&json_path).map_err(|e| Error::io(&json_path, e))?;
    let cam: CameraJson = serde_json::from_str(&text)
        .map_err(|e| Error::format(&json_path, format!("invalid camera.json: {e}")))?;
    let k = cam.intrinsics()?;
    if !(cam.depth_scale.is_finite() && cam.depth_scale > 0.0) {
        return Err(Error::format(
            &json_path,
            format!(
                "depth_scale must be finite and > 0 (metres per unit), got {}",
                cam.depth_scale
            ),
        ));
    }

    let rgb_path = dir.join("rgb.png");
    let rgb = open_image(&rgb_path)?.to_rgb8();
    let rgb = RgbImage::new(rgb.width(), rgb.height(), rgb.into_raw())?;

    let depth_path = dir.join("depth.png");
    let depth_img = open_image(&depth_path)?;
    let depth_img = match depth_img {
        image::DynamicImage::ImageLuma16(d) => d,
        other => {
            return Err(Error::format(
                &depth_path,
                format!(
                    "depth.png must be 16-bit greyscale (uint16 depth units), got {:?}",
                    other.color()
                ),
            ));
        }
    };
    let depth = DepthImage::from_units(
        depth_img.width(),
        depth_img.height(),
        depth_img.as_raw(),
        cam.depth_scale,
    )?;
    let mut frame = RgbdFrame::new(rgb, depth, k)?;
    if let Some(m) = cam.camera_to_base {
        frame = frame.with_camera_to_base(isometry_from_rows(&m, &json_path)?);
    }

    let mask_path = dir.join("mask.png");
    let mask = if mask_path.exists() {
        let m = open_image(&mask_path)?.to_luma8();
        let mask = Mask::new(
            m.width(),
            m.height(),
            m.as_raw().iter().map(|&b| b > 0).collect(),
        )?;
        if mask.size() != frame.size() {
            return Err(Error::SizeMismatch {
                what: "mask",
                expected: frame.size(),
                got: mask.size(),
            });
        }
        Some(mask)
    } else {
        None
    };
    Ok((frame, mask))
}

pub(crate) fn open_image(path: &Path) -> Result<image::DynamicImage> {
    let reader = image::ImageReader::open(path).map_err(|e| Error::io(path, e))?;
    let reader = reader
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    reader.decode().map_err(|e| image_error(path, e))
}

pub(crate) fn image_error(path: &Path, e: image::ImageError) -> Error {
    match e {
        image::ImageError::IoError(io) => Error::io(path, io),
        other => Error::format(path, other.to_string()),
    }
}

pub(crate) fn isometry_from_rows(m: &[[f64; 4]; 4], path: &Path) -> Result<Isometry3<f64>> {
    let mat = Matrix4::from_fn(|r, c| m[r][c]);
    let rot = mat.fixed_view::<3, 3>(0, 0).into_owned();
    let err = (rot.transpose() * rot - nalgebra::Matrix3::identity()).amax();
    let bottom_ok = (mat[(3, 0)], mat[(3, 1)], mat[(3, 2)], mat[(3, 3)]) == (0.0, 0.0, 0.0, 1.0);
    if !mat.iter().all(|x| x.is_finite()) || err > 1e-6 || rot.determinant() <= 0.0 || !bottom_ok {
        return Err(Error::format(
            path,
            "camera_to_base must be a rigid 4x4 transform (rotation orthonormal, last row 0 0 0 1)",
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(mat[(0, 3)], mat[(1, 3)], mat[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rot)),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> RgbdFrame {
        let k = CameraIntrinsics::new(50.0, 50.0, 4.5, 3.5, 10, 8).expect("valid");
        let rgb = RgbImage::new(10, 8, (0..240).map(|i| i as u8).collect()).expect("valid");
        let depth: Vec<f32> = (0..80)
            .map(|i| {
                if i % 7 == 0 {
                    0.0
                } else {
                    0.3 + 0.001 * i as f32
                }
            })
            .collect();
        RgbdFrame::new(rgb, DepthImage::new(10, 8, depth).expect("valid"), k)
            .expect("valid")
            .with_camera_to_base(Isometry3::translation(0.1, 0.2, 0.3))
    }

    #[test]
    fn round_trip_keeps_everything_to_a_millimetre() {
        let dir = tempfile::tempdir().expect("tempdir");
        let f = frame();
        let mask = Mask::from_fn(10, 8, |u, v| u > v);
        write_frame_folder(dir.path(), &f, Some(&mask)).expect("write");
        let (g, m) = read_frame_folder(dir.path()).expect("read");
        assert_eq!(g.rgb(), f.rgb());
        assert_eq!(g.intrinsics(), f.intrinsics());
        assert_eq!(m.as_ref(), Some(&mask));
        for (a, b) in g.depth().as_slice().iter().zip(f.depth().as_slice()) {
            assert!((a - b).abs() <= 0.0005 + 1e-6, "{a} vs {b}");
        }
        let t = g.camera_to_base().expect("extrinsics kept");
        assert!(
            (t.translation.vector - f.camera_to_base().expect("set").translation.vector).norm()
                < 1e-12
        );
    }

    #[test]
    fn unreadable_files_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let err = read_frame_folder(dir.path()).expect_err("empty dir");
        assert!(
            matches!(err, Error::Io { .. }) && err.to_string().contains("camera.json"),
            "{err}"
        );

        write_frame_folder(dir.path(), &frame(), None).expect("write");
        std::fs::write(dir.path().join("depth.png"), b"\x89PNG broken").expect("write");
        let err = read_frame_folder(dir.path()).expect_err("corrupt depth");
        assert!(err.to_string().contains("depth.png"), "{err}");

        write_frame_folder(dir.path(), &frame(), None).expect("write");
        // an 8-bit depth image is refused: it cannot hold millimetres
        image::GrayImage::new(10, 8)
            .save(dir.path().join("depth.png"))
            .expect("write");
        let err = read_frame_folder(dir.path()).expect_err("8-bit depth");
        assert!(err.to_string().contains("16-bit"), "{err}");

        write_frame_folder(dir.path(), &frame(), None).expect("write");
        image::GrayImage::new(5, 5)
            .save(dir.path().join("mask.png"))
            .expect("write");
        assert!(matches!(
            read_frame_folder(dir.path()),
            Err(Error::SizeMismatch { what: "mask", .. })
        ));

        std::fs::write(dir.path().join("camera.json"), "{\"fx\": 1}").expect("write");
        let err = read_frame_folder(dir.path()).expect_err("bad json");
        assert!(matches!(err, Error::Format { .. }), "{err}");
    }
}
