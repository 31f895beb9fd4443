//! Ground-truth checks of grasps against the scene's exact geometry (not the cloud a
//! detector saw): whether the grasp point lies on the target's surface and whether the
//! gripper's boxes intersect any object or the table.

use nalgebra::{Isometry3, Point3, Translation3};
use parry3d_f64::query::{contact, distance, intersection_test};
use parry3d_f64::shape::{Cuboid, SharedShape};
use tog_core::geometry::{to_parry_point, to_parry_pose, to_parry_vector};
use tog_core::{Grasp, GripperModel, Result};

use crate::scene::TabletopScene;

/// Verdict on one grasp.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspCheck {
    /// Distance from the grasp point to the target's surface, metres.
    pub distance_to_target: f64,
    /// What the gripper hits, each as `"<body>: <part>"`: the body is `"table"` or an
    /// object as `"object 3 (red box)"`, the part `"left finger"`, `"right finger"`,
    /// `"palm"` or `"wrist"` (the approach corridor).
    pub collides_with: Vec<String>,
    /// Deepest penetration of a gripper part into a body, metres (0 when free).
    pub max_penetration: f64,
}

impl GraspCheck {
    /// Whether the gripper hits nothing.
    pub fn collision_free(&self) -> bool {
        self.collides_with.is_empty()
    }
}

/// Distance from a table-frame point to the surface of object `id` (inside or outside);
/// `None` when the scene has no such object.
///
/// # Errors
/// As [`SceneObject::validate`](crate::scene::SceneObject::validate) for the object.
pub fn distance_to_object(
    scene: &TabletopScene,
    id: u16,
    p_table: &Point3<f64>,
) -> Result<Option<f64>> {
    let Some(o) = scene.object(id) else {
        return Ok(None);
    };
    let (shape, pose) = o.shape_and_pose()?;
    let proj = shape.project_point(&to_parry_pose(&pose), to_parry_point(p_table), false);
    Ok(Some((proj.point - to_parry_point(p_table)).length()))
}

/// Checks a grasp given in the camera frame; `camera_pose` is `T_table←camera`. The
/// gripper is its fingers, palm and approach corridor ([`GripperModel::boxes`]) at the
/// grasp's width and depth. For many grasps on one scene use [`check_grasps`], which
/// builds the scene's shapes once. `Err` when the scene fails
/// [`TabletopScene::validate`].
pub fn check_grasp(
    scene: &TabletopScene,
    camera_pose: &Isometry3<f64>,
    grasp: &Grasp,
    target_id: u16,
    gripper: &GripperModel,
) -> Result<GraspCheck> {
    Ok(check_grasps(
        scene,
        camera_pose,
        std::slice::from_ref(grasp),
        target_id,
        gripper,
    )?
    .pop()
    .expect("check_grasps returns one check per grasp"))
}

/// [`check_grasp`] for every grasp of a slice, in order.
pub fn check_grasps(
    scene: &TabletopScene,
    camera_pose: &Isometry3<f64>,
    grasps: &[Grasp],
    target_id: u16,
    gripper: &GripperModel,
) -> Result<Vec<GraspCheck>> {
    scene.validate()?;
    let (table, table_pose) = scene.table();
    let mut bodies: Vec<(String, SharedShape, Isometry3<f64>)> = scene
        .objects
        .iter()
        .map(|o| {
            let (s, p) = o.shape_and_pose_unchecked();
            (
                format!("object {} ({} {})", o.id, o.color_name, o.category),
                s,
                p,
            )
        })
        .collect();
    bodies.push(("table".into(), SharedShape::new(table), table_pose));
    let target = scene
        .objects
        .iter()
        .position(|o| o.id == target_id)
        .map(|i| (&bodies[i].1, to_parry_pose(&bodies[i].2)));
    Ok(grasps
        .iter()
        .map(|grasp| {
            let g = grasp.transformed(camera_pose);
            let distance_to_target = target.as_ref().map_or(f64::INFINITY, |(shape, pose)| {
                let p = to_parry_point(&g.point());
                (shape.project_point(pose, p, false).point - p).length()
            });
            let gripper_pose = g.pose();
            let b = gripper.boxes(g.width, g.depth);
            let parts = [
                ("left finger", b.left),
                ("right finger", b.right),
                ("palm", b.palm),
                ("wrist", b.approach),
            ];
            let mut collides_with = Vec::new();
            let mut max_penetration: f64 = 0.0;
            for (name, shape, pose) in &bodies {
                for (part_name, part) in &parts {
                    let part_pose = gripper_pose * Translation3::from(part.center.coords);
                    let cuboid = Cuboid::new(to_parry_vector(&part.half_extents));
                    let (p1, p2) = (to_parry_pose(&part_pose), to_parry_pose(pose));
                    let hit = intersection_test(&p1, &cuboid, &p2, shape.as_ref())
                        .map(|r| r.intersecting)
                        .unwrap_or(true);
                    if hit {
                        collides_with.push(format!("{name}: {part_name}"));
                        if let Ok(Some(c)) = contact(&p1, &cuboid, &p2, shape.as_ref(), 0.0) {
                            max_penetration = max_penetration.max(-c.dist);
                        }
                    }
                }
            }
            GraspCheck {
                distance_to_target,
                collides_with,
                max_penetration,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Primitive, SceneObject};
    use crate::shape::PieceGeometry;
    use nalgebra::Vector3;

    fn one_box() -> TabletopScene {
        TabletopScene {
            seed: 0,
            objects: vec![SceneObject::primitive(
                0,
                Primitive::Box {
                    half_extents: [0.02, 0.02, 0.03],
                },
                Isometry3::translation(0.0, 0.0, 0.03),
                ("red", [200, 0, 0]),
            )],
        }
    }

    #[test]
    fn top_down_grasps_clear_or_hit_as_geometry_says() {
        let scene = one_box();
        // camera frame = table frame rotated so the camera looks down from 0.5 m
        let cam = tog_core::geometry::look_at(&Point3::new(0.0, 0.0, 0.5), &Point3::origin());
        let to_cam = cam.inverse();
        let grasp_at = |width: f64, depth: f64| {
            // grasp point on the top face, approach straight down, closing along table x
            let t = to_cam.transform_point(&Point3::new(0.0, 0.0, 0.06));
            let a = to_cam.transform_vector(&-Vector3::z());
            let c = to_cam.transform_vector(&Vector3::x());
            Grasp::from_axes(&t, &a, &c, width, depth, 1.0).expect("valid")
        };
        let g = GripperModel::robotiq_2f85();
        let ok = check_grasp(&scene, &cam, &grasp_at(0.06, 0.03), 0, &g).expect("valid scene");
        assert!(ok.collision_free(), "{ok:?}");
        assert_eq!(ok.max_penetration, 0.0);
        assert!(ok.distance_to_target < 1e-9);
        let narrow = check_grasp(&scene, &cam, &grasp_at(0.03, 0.03), 0, &g).expect("valid scene");
        assert_eq!(
            narrow.collides_with,
            vec![
                "object 0 (red box): left finger".to_string(),
                "object 0 (red box): right finger".to_string()
            ]
        );
        // jaws at ±15 mm on a box of ±20 mm: the fingers sink 5 mm into it
        assert!((narrow.max_penetration - 0.005).abs() < 1e-6, "{narrow:?}");
        let deep = check_grasp(&scene, &cam, &grasp_at(0.06, 0.07), 0, &g).expect("valid scene");
        assert!(
            deep.collides_with.iter().any(|c| c.starts_with("table: ")),
            "{deep:?}"
        );
    }

    #[test]
    fn a_scene_with_a_bad_shape_is_an_error() {
        let mut scene = one_box();
        scene.objects[0].shape.pieces[0].geometry = PieceGeometry::Primitive(Primitive::Box {
            half_extents: [0.02, f64::NAN, 0.03],
        });
        let cam = tog_core::geometry::look_at(&Point3::new(0.0, 0.0, 0.5), &Point3::origin());
        let grasp = Grasp::from_pose(&Isometry3::translation(0.0, 0.0, 0.5), 0.05, 0.02, 1.0);
        let err = check_grasps(&scene, &cam, &[grasp], 0, &GripperModel::robotiq_2f85())
            .expect_err("NaN half extent");
        assert!(err.to_string().contains("half_extents"), "{err}");
    }
}

/// What touches what in a scene, for checking settled piles.
#[derive(Clone, Debug, PartialEq)]
pub struct RestingReport {
    /// For each object: its largest penetration into the table or another object, metres
    /// (0 when it only touches), and with what (`None` = the table).
    pub penetration: Vec<(f64, Option<u16>)>,
    /// For each object: the gap to its nearest support (table or object), metres; 0 when
    /// touching.
    pub support_gap: Vec<f64>,
}

impl RestingReport {
    /// The deepest penetration in the scene, metres.
    pub fn max_penetration(&self) -> f64 {
        self.penetration.iter().map(|p| p.0).fold(0.0, f64::max)
    }
    /// The largest support gap in the scene, metres.
    pub fn max_support_gap(&self) -> f64 {
        self.support_gap.iter().copied().fold(0.0, f64::max)
    }
}

/// Signed distance between two posed shapes: negative is penetration depth.
fn signed_distance(a: &(SharedShape, Isometry3<f64>), b: &(SharedShape, Isometry3<f64>)) -> f64 {
    let (pa, pb) = (to_parry_pose(&a.1), to_parry_pose(&b.1));
    let d = distance(&pa, a.0.as_ref(), &pb, b.0.as_ref()).map_or(0.0, |d| d.distance);
    if d > 0.0 {
        return d;
    }
    contact(&pa, a.0.as_ref(), &pb, b.0.as_ref(), 0.0)
        .ok()
        .flatten()
        .map_or(0.0, |c| c.dist.min(0.0))
}

/// Penetrations and support gaps of every object against the exact geometry of the
/// others and the table.
///
/// # Errors
/// As [`TabletopScene::validate`].
pub fn resting_report(scene: &TabletopScene) -> Result<RestingReport> {
    scene.validate()?;
    let (t, tp) = scene.table();
    let table = (SharedShape::new(t), tp);
    let shapes: Vec<_> = scene
        .objects
        .iter()
        .map(|o| o.shape_and_pose_unchecked())
        .collect();
    let mut penetration = Vec::with_capacity(shapes.len());
    let mut support_gap = Vec::with_capacity(shapes.len());
    for (i, s) in shapes.iter().enumerate() {
        let to_table = signed_distance(s, &table);
        let (mut deepest, mut with, mut gap) = ((-to_table).max(0.0), None, to_table.max(0.0));
        for (j, other) in shapes.iter().enumerate() {
            if i == j {
                continue;
            }
            let d = signed_distance(s, other);
            if -d > deepest {
                deepest = -d;
                with = Some(scene.objects[j].id);
            }
            gap = gap.min(d.max(0.0));
        }
        penetration.push((deepest, with));
        support_gap.push(gap);
    }
    Ok(RestingReport {
        penetration,
        support_gap,
    })
}
