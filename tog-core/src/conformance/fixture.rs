//! A small analytic tabletop, rendered by ray casting, that conformance checks run on.
//!
//! A 60 × 45 × 40 mm box (the target, object 0) and a cylinder (object 1) stand on a
//! table; the camera looks down at them from 0.6 m at 30° from vertical. Ground truth
//! (shapes, poses, masks) comes along so checks can tell whether a grasp is on the
//! target.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::query::Ray;
use parry3d_f64::shape::{Cuboid, Cylinder, Shape};

use crate::camera::CameraIntrinsics;
use crate::frame::RgbdFrame;
use crate::geometry::{look_at, to_parry_point, to_parry_pose, to_parry_vector};
use crate::images::{DepthImage, LabelImage, Mask, RgbImage};
use crate::target::Target;

/// One shape of the fixture, posed in the camera frame.
pub struct FixtureObject {
    /// The shape.
    pub shape: Box<dyn Shape>,
    /// `T_camera←object`.
    pub pose: Isometry3<f64>,
    /// Colour.
    pub color: [u8; 3],
}

/// The fixture scene: a frame, its ground truth and a ready target.
pub struct FixtureScene {
    /// The rendered frame (320 × 240 unless made by [`fixture_scene_with`]).
    pub frame: RgbdFrame,
    /// Instance labels (`id + 1`, 0 = table or background).
    pub labels: LabelImage,
    /// Objects (index = id), camera frame; the table is not among them.
    pub objects: Vec<FixtureObject>,
    /// The target: object 0, ground-truth mask, seeds at the visible mask points
    /// nearest the mask's centre.
    pub target: Target,
}

impl FixtureScene {
    /// Distance from a camera-frame point to the surface of object `id`, metres.
    pub fn distance_to_object(&self, id: usize, p: &Point3<f64>) -> f64 {
        let o = &self.objects[id];
        let proj = o
            .shape
            .project_point(&to_parry_pose(&o.pose), to_parry_point(p), false);
        (proj.point - to_parry_point(p)).length()
    }
}

/// Builds the fixture scene (deterministic), 320 × 240.
pub fn fixture_scene() -> FixtureScene {
    fixture_scene_with(
        CameraIntrinsics::d435_640x480()
            .scaled(320, 240)
            .expect("valid scaling"),
    )
}

/// The fixture scene seen through another camera (same pose), e.g.
/// [`CameraIntrinsics::graspnet_realsense`] for a full-size 1280 × 720 frame in benchmarks.
pub fn fixture_scene_with(k: CameraIntrinsics) -> FixtureScene {
    let tilt = 30f64.to_radians();
    let eye = Point3::new(0.0, -0.6 * tilt.sin(), 0.6 * tilt.cos());
    let cam_in_table = look_at(&eye, &Point3::new(0.0, 0.0, 0.0));
    let table_to_cam = cam_in_table.inverse();

    let in_cam = |x: f64, y: f64, z: f64, yaw: f64| {
        table_to_cam * Isometry3::new(Vector3::new(x, y, z), Vector3::z() * yaw)
    };
    let objects = vec![
        FixtureObject {
            shape: Box::new(Cuboid::new(to_parry_vector(&Vector3::new(
                0.03, 0.0225, 0.02,
            )))),
            pose: in_cam(-0.02, 0.0, 0.02, 0.4),
            color: [200, 40, 40],
        },
        FixtureObject {
            // parry cylinders stand along their local y axis
            shape: Box::new(Cylinder::new(0.04, 0.025)),
            pose: table_to_cam
                * Isometry3::new(
                    Vector3::new(0.08, 0.03, 0.04),
                    Vector3::x() * std::f64::consts::FRAC_PI_2,
                ),
            color: [40, 60, 200],
        },
    ];
    let table = Cuboid::new(to_parry_vector(&Vector3::new(0.5, 0.5, 0.025)));
    let table_pose = table_to_cam * Isometry3::translation(0.0, 0.0, -0.025);

    let (w, h) = (k.width, k.height);
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    let mut depth = Vec::with_capacity((w * h) as usize);
    let mut labels = Vec::with_capacity((w * h) as usize);
    let light = Vector3::new(0.3, -0.5, -1.0).normalize();
    for v in 0..h {
        for u in 0..w {
            let dir = k.deproject(f64::from(u), f64::from(v), 1.0).coords;
            let ray = Ray::new(to_parry_vector(&Vector3::zeros()), to_parry_vector(&dir));
            let mut best: Option<(f64, Vector3<f64>, [u8; 3], u16)> = None;
            let mut consider =
                |shape: &dyn Shape, pose: &Isometry3<f64>, color: [u8; 3], label: u16| {
                    if let Some(hit) =
                        shape.cast_ray_and_get_normal(&to_parry_pose(pose), &ray, 5.0, true)
                        && best.is_none_or(|b| hit.time_of_impact < b.0)
                    {
                        let n = Vector3::new(hit.normal.x, hit.normal.y, hit.normal.z);
                        best = Some((hit.time_of_impact, n, color, label));
                    }
                };
            consider(&table, &table_pose, [170, 150, 120], 0);
            for (i, o) in objects.iter().enumerate() {
                consider(o.shape.as_ref(), &o.pose, o.color, i as u16 + 1);
            }
            match best {
                Some((z, n, color, label)) => {
                    let shade = 0.35 + 0.65 * (-n.dot(&light)).max(0.0);
                    rgb.extend(color.map(|c| (f64::from(c) * shade).min(255.0) as u8));
                    depth.push(z as f32);
                    labels.push(label);
                }
                None => {
                    rgb.extend([0, 0, 0]);
                    depth.push(0.0);
                    labels.push(0);
                }
            }
        }
    }
    let frame = RgbdFrame::new(
        RgbImage::new(w, h, rgb).expect("w * h * 3 bytes"),
        DepthImage::new(w, h, depth).expect("ray-cast depth is finite"),
        k,
    )
    .expect("sizes agree")
    .with_camera_to_base(cam_in_table);
    let labels = LabelImage::new(w, h, labels).expect("w * h labels");
    let mask: Mask = labels.mask_of(0);
    let (cu, cv) = mask.centroid().expect("the target is visible");
    let mut pix: Vec<(u32, u32)> = mask.pixels().collect();
    pix.sort_by(|a, b| {
        let da = (f64::from(a.0) - cu).powi(2) + (f64::from(a.1) - cv).powi(2);
        let db = (f64::from(b.0) - cu).powi(2) + (f64::from(b.1) - cv).powi(2);
        da.total_cmp(&db)
    });
    let seeds = pix
        .iter()
        .step_by(7)
        .take(8)
        .filter_map(|&(u, v)| frame.point_at(u, v))
        .collect();
    let target = Target::new(mask, seeds)
        .with_label("red box")
        .with_object_id(0);
    FixtureScene {
        frame,
        labels,
        objects,
        target,
    }
}
