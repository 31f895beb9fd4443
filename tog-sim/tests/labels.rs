//! Grasp labels are honest on shapes whose good grasps are known: on a box and a cylinder
//! that only fit the gripper one way, the best-scored grasps close across the short
//! side, and no valid grasp is wider than the gripper.

use tog_core::io::graspnet::{
    GRASPS_PER_POINT, GraspLabels, NUM_ANGLES, NUM_DEPTHS, NUM_VIEWS, generate_views,
    viewpoint_params_to_matrix,
};
use tog_core::nalgebra::{Point3, Vector3};
use tog_sim::{AnnotationParams, ObjectShape, Primitive, annotate_shape};

/// 1 cm spacing keeps the test quick; the rules do not depend on the spacing.
fn params() -> AnnotationParams {
    AnnotationParams {
        point_spacing: 0.01,
        ..AnnotationParams::default()
    }
}

struct Valid {
    score: f32,
    width: f32,
    point: Point3<f64>,
    approach: Vector3<f64>,
    closing: Vector3<f64>,
    depth: f64,
}

fn valid_grasps(l: &GraspLabels) -> Vec<Valid> {
    let views = generate_views(NUM_VIEWS);
    l.scores
        .iter()
        .enumerate()
        .filter(|(_, s)| **s > 0.0)
        .map(|(i, &score)| {
            let view = (i / (NUM_ANGLES * NUM_DEPTHS)) % NUM_VIEWS;
            let [angle, depth, width] = l.offsets[i];
            let r = viewpoint_params_to_matrix(&-views[view], f64::from(angle));
            let p = l.points[i / GRASPS_PER_POINT];
            Valid {
                score,
                width,
                point: Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])),
                approach: r.column(0).into_owned(),
                closing: r.column(1).into_owned(),
                depth: f64::from(depth),
            }
        })
        .collect()
}

#[test]
fn a_box_is_grasped_across_its_short_side_only() {
    // 4 × 11 × 14 cm: only the 4 cm side fits a 10 cm gripper
    let shape = ObjectShape::primitive(Primitive::Box {
        half_extents: [0.02, 0.055, 0.07],
    });
    let labels = annotate_shape(&shape, 1, &params()).expect("labels");
    labels.validate().expect("consistent");
    let valid = valid_grasps(&labels);
    assert!(valid.len() > 1000, "only {} valid grasps", valid.len());
    for g in &valid {
        assert!(g.width <= 0.1, "valid grasp {} m wide", g.width);
    }
    // corner pinches between two perpendicular faces are force closure at μ ≥ 1 and stay;
    // but most grasps close across the 4 cm side
    let across_x = valid.iter().filter(|g| g.closing.x.abs() > 0.5).count();
    assert!(
        across_x * 10 >= valid.len() * 8,
        "{across_x} of {} valid grasps close across the short side",
        valid.len()
    );
    let best: Vec<&Valid> = valid.iter().filter(|g| g.score == 0.1).collect();
    assert!(best.len() > 100, "only {} grasps at μ = 0.1", best.len());
    for g in &best {
        // μ 0.1 needs the line within atan(0.1) = 5.7° of the face normal
        assert!(
            g.closing.x.abs() > 6f64.to_radians().cos(),
            "{:?}",
            g.closing
        );
        // the opening clears 4 cm plus the 1 cm margin
        assert!(g.width >= 0.05 - 1e-6, "width {}", g.width);
    }
    // a contact line through the object: the centre is inside the box
    for g in &best {
        let c = g.point + g.approach * g.depth;
        assert!(c.x.abs() <= 0.02 + 1e-6 && c.y.abs() <= 0.055 + 1e-6 && c.z.abs() <= 0.07 + 1e-6);
    }
}

#[test]
fn a_long_cylinder_is_grasped_across_its_diameter_through_the_axis() {
    // r 2.5 cm, 16 cm long: the gripper fits around the diameter, never along the axis
    let shape = ObjectShape::primitive(Primitive::Cylinder {
        radius: 0.025,
        half_height: 0.08,
    });
    let labels = annotate_shape(&shape, 2, &params()).expect("labels");
    let valid = valid_grasps(&labels);
    assert!(valid.len() > 1000, "only {} valid grasps", valid.len());
    for g in &valid {
        assert!(g.width <= 0.1, "valid grasp {} m wide", g.width);
        assert!(
            g.closing.z.abs() < 0.8,
            "closes along the axis: {:?}",
            g.closing
        );
    }
    let best: Vec<&Valid> = valid.iter().filter(|g| g.score == 0.1).collect();
    assert!(best.len() > 100, "only {} grasps at μ = 0.1", best.len());
    for g in &best {
        assert!(
            g.closing.z.abs() < 6f64.to_radians().sin(),
            "{:?}",
            g.closing
        );
        // the line passes within r·sin(atan 0.1) ≈ 2.5 mm of the axis
        let c = g.point + g.approach * g.depth;
        let d = Vector3::new(c.x, c.y, 0.0);
        let off_axis = (d - g.closing * d.dot(&g.closing)).norm();
        assert!(off_axis < 0.003, "line {off_axis} m from the axis");
        // the chord of a line 3 mm off the axis, plus the 1 cm margin
        let chord = 2.0 * (0.025f64.powi(2) - 0.003f64.powi(2)).sqrt();
        assert!(
            f64::from(g.width) >= chord + 0.01 - 1e-6,
            "width {}",
            g.width
        );
    }
}

#[test]
fn labels_are_deterministic_and_bad_params_are_refused() {
    let shape = ObjectShape::primitive(Primitive::Sphere { radius: 0.03 });
    let p = AnnotationParams {
        point_spacing: 0.02,
        ..AnnotationParams::default()
    };
    assert_eq!(
        annotate_shape(&shape, 5, &p).expect("labels"),
        annotate_shape(&shape, 5, &p).expect("labels")
    );
    let bad = AnnotationParams {
        point_spacing: 0.0,
        ..AnnotationParams::default()
    };
    let err = annotate_shape(&shape, 5, &bad).expect_err("zero spacing");
    assert!(err.to_string().contains("point_spacing"), "{err}");
}
