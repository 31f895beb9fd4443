//! Grasps drawn on the camera image: each gripper's outline (two fingers, palm and the
//! wrist stub) projected with the frame's intrinsics and coloured by score, from red
//! (worst of the set) to green (best), the best drawn last and thicker; the target
//! mask, if given, as its outline.

use std::path::Path;

use nalgebra::Point3;

use crate::camera::CameraIntrinsics;
use crate::error::{Error, Result};
use crate::grasp::{Grasp, GraspSet};
use crate::gripper::GripperModel;
use crate::images::{Mask, RgbImage};

/// How to draw grasps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlayStyle {
    /// Gripper whose finger length and thickness the outline uses.
    pub gripper: GripperModel,
    /// Line thickness, pixels (the best grasp gets two more).
    pub thickness: u32,
    /// Draw at most this many grasps (best first); the best is drawn last, on top.
    pub max_grasps: usize,
    /// Colour of the target mask's outline, if one is drawn.
    pub mask_color: [u8; 3],
}

impl Default for OverlayStyle {
    fn default() -> Self {
        Self {
            gripper: GripperModel::robotiq_2f85(),
            thickness: 1,
            max_grasps: 30,
            mask_color: [0, 255, 255],
        }
    }
}

/// Red → yellow → green for `t` in `[0, 1]`.
pub fn score_color(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    if t < 0.5 {
        [255, (510.0 * t) as u8, 0]
    } else {
        [(510.0 * (1.0 - t)) as u8, 255, 0]
    }
}

/// The image with grasps (and optionally a target mask's outline) drawn over it.
pub fn draw_grasps(
    image: &RgbImage,
    intrinsics: &CameraIntrinsics,
    grasps: &GraspSet,
    mask: Option<&Mask>,
    style: &OverlayStyle,
) -> RgbImage {
    let top = grasps.top_k(style.max_grasps);
    let (lo, hi) = top
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), g| {
            (lo.min(g.score), hi.max(g.score))
        });
    let colors: Vec<[u8; 3]> = top
        .iter()
        .map(|g| {
            score_color(if hi > lo {
                (g.score - lo) / (hi - lo)
            } else {
                1.0
            })
        })
        .collect();
    draw_grasps_colored(image, intrinsics, &top, &colors, mask, style)
}

/// The image with each grasp drawn in its own colour (`colors[i]` for `grasps[i]`, e.g.
/// an evaluation outcome), the first grasp on top, and optionally a mask's outline.
/// Grasps without a colour are not drawn.
pub fn draw_grasps_colored(
    image: &RgbImage,
    intrinsics: &CameraIntrinsics,
    grasps: &GraspSet,
    colors: &[[u8; 3]],
    mask: Option<&Mask>,
    style: &OverlayStyle,
) -> RgbImage {
    let mut out = image.clone();
    if let Some(mask) = mask {
        for (u, v) in mask.boundary().pixels() {
            out.put(i64::from(u), i64::from(v), style.mask_color);
        }
    }
    for (g, c) in grasps.iter().zip(colors).rev() {
        draw_gripper(&mut out, intrinsics, g, &style.gripper, *c, style.thickness);
    }
    out
}

fn draw_gripper(
    img: &mut RgbImage,
    k: &CameraIntrinsics,
    g: &Grasp,
    gm: &GripperModel,
    color: [u8; 3],
    th: u32,
) {
    let hw = g.width / 2.0;
    let (d, l) = (g.depth, gm.finger_length);
    let p = |x: f64, y: f64| -> Point3<f64> {
        Point3::from(g.translation + g.rotation * nalgebra::Vector3::new(x, y, 0.0))
    };
    let segments = [
        (p(d, -hw), p(d - l, -hw)),
        (p(d, hw), p(d - l, hw)),
        (p(d - l, -hw), p(d - l, hw)),
        (p(d - l, 0.0), p(d - l - gm.approach_distance, 0.0)),
    ];
    for (a, b) in segments {
        if let (Some(a), Some(b)) = (k.project(&a), k.project(&b)) {
            draw_line(img, (a.x, a.y), (b.x, b.y), color, th);
        }
    }
}

/// Draws a line of `thickness` pixels, clipped to the image.
pub fn draw_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), color: [u8; 3], thickness: u32) {
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    if !len.is_finite() || len > 1e5 {
        return;
    }
    let steps = len.ceil().max(1.0) as usize;
    let r = i64::from(thickness / 2);
    for s in 0..=steps {
        let t = s as f64 / steps as f64;
        let (x, y) = (
            (a.0 + t * (b.0 - a.0)).round() as i64,
            (a.1 + t * (b.1 - a.1)).round() as i64,
        );
        for dy in -r..=r {
            for dx in -r..=r {
                img.put(x + dx, y + dy, color);
            }
        }
    }
}

/// Writes an RGB image as PNG.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    image::RgbImage::from_raw(img.width(), img.height(), img.as_bytes().to_vec())
        .expect("RgbImage holds width * height * 3 bytes")
        .save(path)
        .map_err(|e| match e {
            image::ImageError::IoError(io) => Error::io(path, io),
            other => Error::format(path, other.to_string()),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn a_grasp_in_view_changes_pixels_and_one_behind_does_not() {
        let k = CameraIntrinsics::d435_640x480();
        let img = RgbImage::filled(640, 480, [0, 0, 0]).expect("valid");
        let front = Grasp::from_axes(
            &Point3::new(0.0, 0.0, 0.5),
            &Vector3::z(),
            &Vector3::x(),
            0.06,
            0.02,
            1.0,
        )
        .expect("valid");
        let behind = Grasp {
            translation: Vector3::new(0.0, 0.0, -0.5),
            ..front
        };
        let out = draw_grasps(
            &img,
            &k,
            &vec![front].into(),
            None,
            &OverlayStyle::default(),
        );
        assert!(out.as_bytes().iter().any(|&b| b > 0));
        let out = draw_grasps(
            &img,
            &k,
            &vec![behind].into(),
            None,
            &OverlayStyle::default(),
        );
        assert!(out.as_bytes().iter().all(|&b| b == 0));
        assert_eq!(score_color(1.0), [0, 255, 0]);
        assert_eq!(score_color(0.0), [255, 0, 0]);
    }
}
