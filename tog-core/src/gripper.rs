//! A parallel-jaw gripper as boxes in the grasp frame (x approach, y closing, z height),
//! the model graspnet-baseline's model-free collision detector uses.
//!
//! For a grasp of width `w` and depth `d` (fingertips at `x = d`):
//! - fingers: `x ∈ [d − L, d]`, `|y| ∈ [w/2, w/2 + f]`, `|z| ≤ h/2`;
//! - palm: `x ∈ [d − L − f, d − L]`, `|y| ≤ w/2 + f`;
//! - approach corridor (the wrist sweeping in): `x ∈ [d − L − f − a, d − L − f]`;
//! - closing region (what the jaws close on): `x ∈ [d − L, d]`, `|y| < w/2`;
//!
//! with `L` = finger length, `f` = finger width, `h` = height and `a` = approach distance.
//!
//! A model with a [`Housing`] (the gripper's body behind the fingers, as a robot's URDF
//! has it) replaces the thin palm by that box, `x ∈ [d − L − ℓ, d − L]` with the
//! housing's width and height (at least the fingers'), and the corridor behind it takes
//! the same cross-section: the body sweeps through it on the approach.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::grasp::Grasp;

/// Dimensions of a parallel-jaw gripper, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GripperModel {
    /// Largest opening.
    pub max_width: f64,
    /// Finger thickness along the closing axis (also the palm thickness).
    pub finger_width: f64,
    /// Finger length along the approach, from the palm to the fingertip.
    pub finger_length: f64,
    /// Finger extent along the height axis.
    pub height: f64,
    /// Length of the corridor behind the palm that must be free for the approach.
    pub approach_distance: f64,
    /// The body behind the fingers; `None`: a palm as thick as a finger and as wide as
    /// the open jaws (graspnet-baseline's model-free model).
    pub housing: Option<Housing>,
}

/// The gripper's body behind the fingers, a box centred on the approach axis, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Housing {
    /// Along the approach, back from the fingers' base.
    pub length: f64,
    /// Along the closing axis, full width.
    pub width: f64,
    /// Along the height axis, full height.
    pub height: f64,
}

impl Default for GripperModel {
    fn default() -> Self {
        Self::robotiq_2f85()
    }
}

/// An axis-aligned box in the grasp frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripperBox {
    /// Centre, grasp frame.
    pub center: Point3<f64>,
    /// Half extents along x, y, z.
    pub half_extents: Vector3<f64>,
}

impl GripperBox {
    fn from_bounds(min: [f64; 3], max: [f64; 3]) -> Self {
        let min = Vector3::from(min);
        let max = Vector3::from(max);
        Self {
            center: Point3::from((min + max) / 2.0),
            half_extents: (max - min) / 2.0,
        }
    }

    /// Whether a grasp-frame point lies inside (boundary excluded).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        let d = p - self.center;
        d.x.abs() < self.half_extents.x
            && d.y.abs() < self.half_extents.y
            && d.z.abs() < self.half_extents.z
    }

    /// The camera-frame axis-aligned bounding box `(min, max)` of this box placed by a
    /// grasp's `rotation` and `translation`.
    pub fn camera_aabb(&self, grasp: &Grasp) -> (Point3<f64>, Point3<f64>) {
        let centre = grasp.rotation * self.center.coords + grasp.translation;
        let reach = grasp.rotation.abs() * self.half_extents;
        (Point3::from(centre - reach), Point3::from(centre + reach))
    }

    /// Whether this box placed by `grasp` overlaps the camera-frame axis-aligned box
    /// `[lo, hi]`, conservatively: boxes that touch, or miss by less than a nanometre,
    /// count as overlapping (the separating-axis test over 15 axes).
    pub fn overlaps_camera_aabb(&self, grasp: &Grasp, lo: &Point3<f64>, hi: &Point3<f64>) -> bool {
        let centre = grasp.rotation * self.center.coords + grasp.translation;
        let mid = (lo.coords + hi.coords) / 2.0;
        let half = (hi - lo) / 2.0 + Vector3::repeat(1e-9);
        crate::collision::obb_overlaps_aabb(
            &(centre - mid),
            &grasp.rotation,
            &self.half_extents,
            &half,
        )
    }

    /// Volume, m³.
    pub fn volume(&self) -> f64 {
        8.0 * self.half_extents.x * self.half_extents.y * self.half_extents.z
    }
}

/// The gripper's parts for one grasp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GripperBoxes {
    /// Finger on the −y side.
    pub left: GripperBox,
    /// Finger on the +y side.
    pub right: GripperBox,
    /// Palm joining the fingers.
    pub palm: GripperBox,
    /// Corridor behind the palm.
    pub approach: GripperBox,
    /// Space between the fingers.
    pub closing: GripperBox,
}

impl GripperBox {
    /// The box grown by `margin` on every side.
    pub fn inflated(&self, margin: f64) -> Self {
        Self {
            center: self.center,
            half_extents: self.half_extents.add_scalar(margin),
        }
    }
}

impl GripperBoxes {
    /// Every part grown by `margin` on every side (the closing region unchanged).
    pub fn inflated(&self, margin: f64) -> Self {
        Self {
            left: self.left.inflated(margin),
            right: self.right.inflated(margin),
            palm: self.palm.inflated(margin),
            approach: self.approach.inflated(margin),
            closing: self.closing,
        }
    }

    /// The solid parts (fingers and palm), without the approach corridor.
    pub fn solid(&self) -> [GripperBox; 3] {
        [self.left, self.right, self.palm]
    }
}

impl GripperModel {
    /// A Robotiq 2F-85: 85 mm stroke, 22 mm wide pads, 10 mm thick fingers reaching 50 mm
    /// past the body; the body 10 cm long, 13 cm across the closing axis and 7.5 cm high
    /// (the `gripper_base` box of tog-planning's UR5e + 2F-85 URDF, so that the detectors'
    /// filter and the planner see the same gripper); 5 cm approach corridor as
    /// graspnet-baseline's inference filter.
    pub fn robotiq_2f85() -> Self {
        Self {
            max_width: 0.085,
            finger_width: 0.01,
            finger_length: 0.05,
            height: 0.022,
            approach_distance: 0.05,
            housing: Some(Housing {
                length: 0.10,
                width: 0.13,
                height: 0.075,
            }),
        }
    }

    /// graspnet-baseline's `ModelFreeCollisionDetector` defaults (finger width 1 cm,
    /// length 6 cm, height 2 cm, 3 cm approach) with graspnetAPI's 10 cm maximum width.
    pub fn graspnet_baseline() -> Self {
        Self {
            max_width: 0.1,
            finger_width: 0.01,
            finger_length: 0.06,
            height: 0.02,
            approach_distance: 0.03,
            housing: None,
        }
    }

    /// Checks that every dimension is finite and positive.
    pub fn validate(&self) -> Result<()> {
        let dims = [
            ("max_width", self.max_width),
            ("finger_width", self.finger_width),
            ("finger_length", self.finger_length),
            ("height", self.height),
            ("approach_distance", self.approach_distance),
        ];
        let housing = self.housing.iter().flat_map(|h| {
            [
                ("housing.length", h.length),
                ("housing.width", h.width),
                ("housing.height", h.height),
            ]
        });
        for (name, v) in dims.into_iter().chain(housing) {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid_argument(
                    "gripper",
                    format!("{name} must be finite and > 0 metres, got {v}"),
                ));
            }
        }
        Ok(())
    }

    /// The gripper's boxes for opening `width` and depth `depth`, grasp frame.
    pub fn boxes(&self, width: f64, depth: f64) -> GripperBoxes {
        let (l, f, hh, a) = (
            self.finger_length,
            self.finger_width,
            self.height / 2.0,
            self.approach_distance,
        );
        let hw = width / 2.0;
        // the palm's length and half cross-section
        let (p, py, pz) = match self.housing {
            None => (f, hw + f, hh),
            Some(h) => (
                h.length,
                (h.width / 2.0).max(hw + f),
                (h.height / 2.0).max(hh),
            ),
        };
        GripperBoxes {
            left: GripperBox::from_bounds([depth - l, -hw - f, -hh], [depth, -hw, hh]),
            right: GripperBox::from_bounds([depth - l, hw, -hh], [depth, hw + f, hh]),
            palm: GripperBox::from_bounds([depth - l - p, -py, -pz], [depth - l, py, pz]),
            approach: GripperBox::from_bounds(
                [depth - l - p - a, -py, -pz],
                [depth - l - p, py, pz],
            ),
            closing: GripperBox::from_bounds([depth - l, -hw, -hh], [depth, hw, hh]),
        }
    }

    /// The widest opening at which the palm and approach corridor ([`Self::boxes`]) do
    /// not depend on the width: the housing's width less two fingers, 0 without a housing
    /// (the palm then spans the open jaws). For any two openings up to it, the body is
    /// the same box.
    pub fn body_fixed_up_to(&self) -> f64 {
        self.housing
            .map_or(0.0, |h| (h.width - 2.0 * self.finger_width).max(0.0))
    }

    /// Radius of a sphere around the grasp point that contains every box.
    pub fn bounding_radius(&self, width: f64, depth: f64) -> f64 {
        let b = self.boxes(width, depth);
        [b.left, b.right, b.palm, b.approach]
            .iter()
            .map(|bx| (bx.center.coords.abs() + bx.half_extents).norm())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_tile_the_gripper() {
        let g = GripperModel {
            housing: None,
            ..GripperModel::robotiq_2f85()
        };
        g.validate().expect("valid");
        let b = g.boxes(0.06, 0.02);
        // fingertips at x = depth, fingers 5 cm long
        assert!((b.left.center.x + b.left.half_extents.x - 0.02).abs() < 1e-12);
        assert!((2.0 * b.left.half_extents.x - 0.05).abs() < 1e-12);
        // jaws' inner faces at ±w/2
        assert!((b.right.center.y - b.right.half_extents.y - 0.03).abs() < 1e-12);
        assert!(b.closing.contains(&Point3::new(0.0, 0.0, 0.0)));
        assert!(!b.closing.contains(&Point3::new(0.0, 0.031, 0.0)));
        assert!(b.right.contains(&Point3::new(0.0, 0.035, 0.0)));
        assert!(b.palm.contains(&Point3::new(-0.035, 0.0, 0.0)));
        assert!(b.approach.contains(&Point3::new(-0.06, 0.0, 0.0)));
        let r = g.bounding_radius(0.06, 0.02);
        for bx in [b.left, b.right, b.palm, b.approach] {
            assert!((bx.center.coords.abs() + bx.half_extents).norm() <= r + 1e-12);
        }
    }

    #[test]
    fn a_housing_replaces_the_palm_and_widens_the_corridor() {
        let g = GripperModel::robotiq_2f85();
        let h = g.housing.expect("the 2F-85 has a body");
        let b = g.boxes(0.04, 0.02);
        // the body spans 10 cm back from the fingers' base at x = depth - L = -0.03
        assert!((b.palm.center.x + b.palm.half_extents.x + 0.03).abs() < 1e-12);
        assert!((2.0 * b.palm.half_extents.x - h.length).abs() < 1e-12);
        assert!((2.0 * b.palm.half_extents.y - h.width).abs() < 1e-12);
        assert!((2.0 * b.palm.half_extents.z - h.height).abs() < 1e-12);
        // a neighbour 5 cm to the side, 5 cm above the grasp point, hits the body but
        // would pass the thin palm
        let neighbour = Point3::new(-0.05, 0.05, 0.0);
        assert!(b.palm.contains(&neighbour));
        let thin = GripperModel { housing: None, ..g };
        let tb = thin.boxes(0.04, 0.02);
        assert!(!tb.palm.contains(&neighbour) && !tb.approach.contains(&neighbour));
        // the corridor starts behind the body with its cross-section
        assert!((b.approach.center.x + b.approach.half_extents.x - (-0.13)).abs() < 1e-12);
        assert_eq!(b.approach.half_extents.y, b.palm.half_extents.y);
        // fingers and closing region are the thin model's
        assert_eq!(
            (b.left, b.right, b.closing),
            (tb.left, tb.right, tb.closing)
        );
        // a jaw opened wider than the body keeps the body around the fingers
        let wide = GripperModel {
            housing: Some(Housing { width: 0.02, ..h }),
            ..g
        }
        .boxes(0.08, 0.02);
        assert!((wide.palm.half_extents.y - (0.04 + g.finger_width)).abs() < 1e-12);
        let r = g.bounding_radius(0.04, 0.02);
        for bx in [b.left, b.right, b.palm, b.approach] {
            assert!((bx.center.coords.abs() + bx.half_extents).norm() <= r + 1e-12);
        }
        assert!(GripperModel::graspnet_baseline().housing.is_none());
    }

    #[test]
    fn invalid_dimensions_are_rejected() {
        let g = GripperModel {
            housing: Some(Housing {
                length: 0.1,
                width: f64::NAN,
                height: 0.07,
            }),
            ..GripperModel::default()
        };
        let e = g.validate().expect_err("NaN housing").to_string();
        assert!(e.contains("housing.width"), "{e}");
        let g = GripperModel {
            finger_length: -0.01,
            ..GripperModel::default()
        };
        assert!(g.validate().is_err());
    }
}
