//! A CPU ray-casting renderer: RGB with Lambertian shading, depth along the optical axis
//! and an instance label image, from a [`TabletopScene`] and a camera pose.
//!
//! Rays go through integer pixel coordinates (pixel centres, as graspnetAPI
//! back-projects); the shapes sit in a parry BVH; rows are rendered in parallel with
//! rayon. Objects carry a faint procedural texture fixed in their own frame (so it moves
//! with them and differs between views), the table a checkerboard. The output is
//! noise-free; [`crate::sensor::SensorModel`] adds a depth camera's noise.
//!
//! [`render_with_hand`] adds a [`PointingHand`]: its parts are shaded like objects, in
//! plain skin colour, and labelled [`HAND_LABEL`].

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::partitioning::{Bvh, BvhBuildStrategy};
use parry3d_f64::query::Ray;
use parry3d_f64::shape::SharedShape;
use rayon::prelude::*;
use tog_core::geometry::{from_parry_vector, to_parry_point, to_parry_pose, to_parry_vector};
use tog_core::{CameraIntrinsics, DepthImage, LabelImage, Result, RgbImage, RgbdFrame};

use crate::hand::PointingHand;
use crate::scene::{TABLE_COLOR, TabletopScene};

/// What a render produces.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    /// The RGB-D frame, with `camera_to_base` set to `T_table←camera`.
    pub frame: RgbdFrame,
    /// Instance labels: object `id` shows as `id + 1`, table and background as 0, a
    /// pointing hand as [`HAND_LABEL`].
    pub labels: LabelImage,
}

/// Label of a pointing hand's pixels: `u16::MAX`, never an object's (`id + 1` with
/// `id < u16::MAX`). `labels.mask_of(HAND_LABEL - 1)` selects them.
pub const HAND_LABEL: u16 = u16::MAX;

#[derive(Clone, Copy, PartialEq, Eq)]
enum Texture {
    /// [`object_texture`], seeded by the label.
    Object,
    /// [`table_texture`].
    Table,
    /// None: the albedo as it is.
    Plain,
}

struct Body {
    shape: SharedShape,
    pose: parry3d_f64::math::Pose,
    color: [u8; 3],
    label: u16,
    texture: Texture,
}

/// Unit vector towards the light, table frame (from above, slightly in front).
const LIGHT: [f64; 3] = [0.25, -0.35, 0.9];
/// Ambient share of the shading.
const AMBIENT: f64 = 0.35;
/// Rays stop after this distance, metres.
const MAX_RANGE: f64 = 5.0;

/// Renders `scene` seen by a camera with `intrinsics` at `camera_pose` (`T_table←camera`);
/// `Err` for bad intrinsics or a scene that fails [`TabletopScene::validate`].
pub fn render(
    scene: &TabletopScene,
    intrinsics: &CameraIntrinsics,
    camera_pose: &Isometry3<f64>,
) -> Result<RenderOutput> {
    render_with_hand(scene, intrinsics, camera_pose, None)
}

/// Like [`render`], with a pointing `hand` in the scene (labelled [`HAND_LABEL`]).
#[tracing::instrument(name = "render", skip_all, fields(w = intrinsics.width, h = intrinsics.height, hand = hand.is_some()))]
pub fn render_with_hand(
    scene: &TabletopScene,
    intrinsics: &CameraIntrinsics,
    camera_pose: &Isometry3<f64>,
    hand: Option<&PointingHand>,
) -> Result<RenderOutput> {
    intrinsics.validate()?;
    scene.validate()?;
    let mut bodies: Vec<Body> = scene
        .objects
        .iter()
        .map(|o| {
            let (shape, pose) = o.shape_and_pose_unchecked();
            Body {
                shape,
                pose: to_parry_pose(&pose),
                color: o.color,
                label: o.id + 1,
                texture: Texture::Object,
            }
        })
        .collect();
    bodies.extend(hand.into_iter().flat_map(|h| &h.parts).map(|p| Body {
        shape: p.shape.clone(),
        pose: to_parry_pose(&p.pose),
        color: p.color,
        label: HAND_LABEL,
        texture: Texture::Plain,
    }));
    let (table, table_pose) = scene.table();
    bodies.push(Body {
        shape: SharedShape::new(table),
        pose: to_parry_pose(&table_pose),
        color: TABLE_COLOR,
        label: 0,
        texture: Texture::Table,
    });
    let aabbs: Vec<Aabb> = bodies
        .iter()
        .map(|b| b.shape.compute_aabb(&b.pose))
        .collect();
    let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);

    let rot = camera_pose.rotation;
    let eye = to_parry_point(&Point3::from(camera_pose.translation.vector));
    let light = Vector3::from(LIGHT).normalize();
    let (w, h) = (intrinsics.width, intrinsics.height);

    let rows: Vec<(Vec<u8>, Vec<f32>, Vec<u16>)> = (0..h)
        .into_par_iter()
        .map(|v| {
            let mut rgb = Vec::with_capacity(3 * w as usize);
            let mut depth = Vec::with_capacity(w as usize);
            let mut labels = Vec::with_capacity(w as usize);
            for u in 0..w {
                // direction with unit z in the camera frame: time of impact = depth
                let dir_cam = intrinsics.deproject(f64::from(u), f64::from(v), 1.0).coords;
                let ray = Ray::new(eye, to_parry_vector(&(rot * dir_cam)));
                let hit = bvh.cast_ray(&ray, MAX_RANGE, |i, best| {
                    let b = &bodies[i as usize];
                    b.shape.cast_ray(&b.pose, &ray, best, true)
                });
                match hit {
                    Some((i, toi)) => {
                        let b = &bodies[i as usize];
                        let normal = b
                            .shape
                            .cast_ray_and_get_normal(&b.pose, &ray, toi + 1e-6, true)
                            .map(|x| from_parry_vector(x.normal))
                            .unwrap_or_else(|| -(rot * dir_cam).normalize());
                        let p = from_parry_vector(ray.point_at(toi));
                        let albedo = match b.texture {
                            Texture::Table => table_texture(b.color, &p),
                            Texture::Object => {
                                let local = from_parry_vector(
                                    b.pose.inverse_transform_point(to_parry_vector(&p)),
                                );
                                object_texture(b.color, &local, b.label)
                            }
                            Texture::Plain => b.color,
                        };
                        let shade = AMBIENT + (1.0 - AMBIENT) * normal.dot(&light).max(0.0);
                        rgb.extend(albedo.map(|c| (f64::from(c) * shade).round().min(255.0) as u8));
                        depth.push(toi as f32);
                        labels.push(b.label);
                    }
                    None => {
                        rgb.extend([20, 20, 24]);
                        depth.push(0.0);
                        labels.push(0);
                    }
                }
            }
            (rgb, depth, labels)
        })
        .collect();
    let mut rgb = Vec::with_capacity(3 * (w * h) as usize);
    let mut depth = Vec::with_capacity((w * h) as usize);
    let mut labels = Vec::with_capacity((w * h) as usize);
    for (r, d, l) in rows {
        rgb.extend(r);
        depth.extend(d);
        labels.extend(l);
    }
    let frame = RgbdFrame::new(
        RgbImage::new(w, h, rgb)?,
        DepthImage::new(w, h, depth)?,
        *intrinsics,
    )?
    .with_camera_to_base(*camera_pose);
    Ok(RenderOutput {
        frame,
        labels: LabelImage::new(w, h, labels)?,
    })
}

/// ±8 % brightness from smooth value noise at a 1 cm scale, seeded by the label.
fn object_texture(color: [u8; 3], p: &Vector3<f64>, label: u16) -> [u8; 3] {
    let n = value_noise(&(p / 0.01), u64::from(label));
    let k = 1.0 + 0.16 * (n - 0.5);
    color.map(|c| (f64::from(c) * k).round().clamp(0.0, 255.0) as u8)
}

/// Trilinear value noise in [0, 1] from a hash of the integer lattice.
fn value_noise(p: &Vector3<f64>, seed: u64) -> f64 {
    let hash = |x: i64, y: i64, z: i64| -> f64 {
        let mut h = seed ^ 0x9e37_79b9_7f4a_7c15;
        for c in [x, y, z] {
            h = (h ^ c as u64).wrapping_mul(0x100_0000_01b3).rotate_left(29);
        }
        (h >> 11) as f64 / (1u64 << 53) as f64
    };
    let (fx, fy, fz) = (p.x.floor(), p.y.floor(), p.z.floor());
    let (tx, ty, tz) = (p.x - fx, p.y - fy, p.z - fz);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy, sz) = (s(tx), s(ty), s(tz));
    let (ix, iy, iz) = (fx as i64, fy as i64, fz as i64);
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let c = |dx, dy, dz| hash(ix + dx, iy + dy, iz + dz);
    lerp(
        lerp(
            lerp(c(0, 0, 0), c(1, 0, 0), sx),
            lerp(c(0, 1, 0), c(1, 1, 0), sx),
            sy,
        ),
        lerp(
            lerp(c(0, 0, 1), c(1, 0, 1), sx),
            lerp(c(0, 1, 1), c(1, 1, 1), sx),
            sy,
        ),
        sz,
    )
}

/// A faint 5 cm checkerboard so the table is not a flat colour.
fn table_texture(color: [u8; 3], p: &Vector3<f64>) -> [u8; 3] {
    let cell = ((p.x / 0.05).floor() as i64 + (p.y / 0.05).floor() as i64).rem_euclid(2);
    let k = if cell == 0 { 1.0 } else { 0.92 };
    color.map(|c| (f64::from(c) * k) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Primitive, SceneObject, SceneParams, ViewParams, sample_camera_pose};

    #[test]
    fn a_shape_parry_refuses_is_an_error_not_a_panic() {
        let mut object = SceneObject::primitive(
            0,
            Primitive::Cylinder {
                radius: f64::NAN,
                half_height: 0.05,
            },
            Isometry3::translation(0.0, 0.0, 0.05),
            ("red", [200, 0, 0]),
        );
        let k = CameraIntrinsics::d435_640x480()
            .scaled(16, 12)
            .expect("valid");
        let cam = tog_core::geometry::look_at(&Point3::new(0.0, 0.0, 0.6), &Point3::origin());
        let scene = |object: &SceneObject| TabletopScene {
            seed: 0,
            objects: vec![object.clone()],
        };
        let err = render(&scene(&object), &k, &cam).expect_err("NaN radius");
        assert!(err.to_string().contains("radius"), "{err}");
        object.shape.pieces.clear();
        let err = render(&scene(&object), &k, &cam).expect_err("no pieces");
        assert!(err.to_string().contains("pieces"), "{err}");
    }

    #[test]
    fn a_box_seen_from_straight_above_has_the_right_depth_and_label() {
        let scene = TabletopScene {
            seed: 0,
            objects: vec![SceneObject::primitive(
                0,
                Primitive::Box {
                    half_extents: [0.03, 0.02, 0.025],
                },
                Isometry3::translation(0.0, 0.0, 0.025),
                ("red", [200, 0, 0]),
            )],
        };
        let k = CameraIntrinsics::d435_640x480();
        let cam = tog_core::geometry::look_at(&Point3::new(0.0, 0.0, 0.6), &Point3::origin());
        let out = render(&scene, &k, &cam).expect("renders");
        // image centre: top of the box, 0.6 − 0.05 = 0.55 m away
        let d = out.frame.depth().get(320, 240).expect("hit");
        assert!((d - 0.55).abs() < 1e-6, "depth {d}");
        assert_eq!(out.labels.get(320, 240), Some(1));
        // far from the box: the table at 0.6 m
        let d = out.frame.depth().get(10, 10).expect("hit");
        assert!((d - 0.6).abs() < 1e-6);
        assert_eq!(out.labels.get(10, 10), Some(0));
        // the box's top face spans 6 cm × 4 cm: 0.06 · 615 / 0.55 ≈ 67 px wide
        let m = out.labels.mask_of(0);
        let n = m.count() as f64;
        let expected = (0.06 * 615.0 / 0.55) * (0.04 * 615.0 / 0.55);
        assert!((n / expected - 1.0).abs() < 0.05, "{n} vs {expected}");
        // a point of the box projects back onto the pixel it was seen at
        let p = out.frame.point_at(320, 240).expect("hit");
        let q = cam.transform_point(&p);
        assert!((q.z - 0.05).abs() < 1e-6);
    }

    #[test]
    fn a_hand_seen_from_above_has_the_right_depth_and_label() {
        let scene = TabletopScene {
            seed: 0,
            objects: vec![],
        };
        let params = crate::hand::HandParams::default();
        // level finger along +x, tip at (0.05, 0, 0.1)
        let hand = PointingHand::pointing_at(
            Point3::new(0.2, 0.0, 0.1),
            Point3::new(0.05, 0.0, 0.1),
            &params,
        );
        let k = CameraIntrinsics::d435_640x480();
        let cam = tog_core::geometry::look_at(&Point3::new(0.0, 0.0, 0.6), &Point3::origin());
        let out = render_with_hand(&scene, &k, &cam, Some(&hand)).expect("renders");
        let pip = hand.keypoints[crate::hand::INDEX_PIP];
        let q = k
            .project(&cam.inverse_transform_point(&pip))
            .expect("in front");
        let (u, v) = k.pixel(q.x, q.y).expect("inside");
        assert_eq!(out.labels.get(u, v), Some(HAND_LABEL));
        // the top of the proximal phalanx' end ball (radius 9 mm) above the joint
        let d = out.frame.depth().get(u, v).expect("hit");
        assert!(
            (f64::from(d) - (0.6 - 0.1 - 0.009)).abs() < 1e-3,
            "depth {d}"
        );
        // skin, lit from above: reddish, brighter than the table's albedo
        let [r, g, b] = out.frame.rgb().get(u, v).expect("inside");
        assert!(r > g && g > b && r > 200, "colour {r} {g} {b}");
        // hand pixels: a few thousand at 0.5 m
        let n = out.labels.mask_of(HAND_LABEL - 1).count();
        assert!((2000..60000).contains(&n), "{n} hand pixels");
    }

    #[test]
    fn a_hand_out_of_view_changes_nothing() {
        let scene = TabletopScene::generate(5, &SceneParams::default()).expect("valid");
        let cam = sample_camera_pose(5, &ViewParams::default()).expect("valid view params");
        let k = CameraIntrinsics::d435_640x480()
            .scaled(160, 120)
            .expect("valid");
        let far = PointingHand::pointing_at(
            Point3::new(30.0, 0.0, 0.1),
            Point3::new(29.0, 0.0, 0.1),
            &crate::hand::HandParams::default(),
        );
        let a = render(&scene, &k, &cam).expect("renders");
        for hand in [None, Some(&far)] {
            let b = render_with_hand(&scene, &k, &cam, hand).expect("renders");
            assert_eq!(a.frame.rgb(), b.frame.rgb());
            assert_eq!(a.frame.depth(), b.frame.depth());
            assert_eq!(a.labels, b.labels);
        }
    }

    #[test]
    fn renders_are_deterministic() {
        let scene = TabletopScene::generate(3, &SceneParams::default()).expect("valid");
        let cam = sample_camera_pose(3, &ViewParams::default()).expect("valid view params");
        let k = CameraIntrinsics::d435_640x480()
            .scaled(160, 120)
            .expect("valid");
        let a = render(&scene, &k, &cam).expect("renders");
        let b = render(&scene, &k, &cam).expect("renders");
        assert_eq!(a.frame.rgb(), b.frame.rgb());
        assert_eq!(a.frame.depth(), b.frame.depth());
        assert_eq!(a.labels, b.labels);
    }
}
