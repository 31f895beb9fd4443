//! Grasp non-maximum suppression.
//!
//! Greedy, best score first, like graspnetAPI's `grasp_nms`: a grasp is suppressed when
//! some already kept grasp is closer than **both** the translation threshold (distance
//! between grasp points) and the rotation threshold (geodesic angle between the
//! rotations). A parallel-jaw gripper looks the same after turning 180° about its
//! approach axis, so by default the rotation distance is the smaller of the angles to
//! `R` and to `R · Rx(π)`; graspnetAPI itself ignores that symmetry, which
//! [`NmsParams::graspnet`] reproduces for evaluation.

use nalgebra::Matrix3;

use crate::grasp::Grasp;

/// Thresholds of grasp NMS.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NmsParams {
    /// Translation threshold, metres.
    pub translation: f64,
    /// Rotation threshold, radians.
    pub rotation: f64,
    /// Treat a grasp and its 180° flip about the approach axis as the same grasp.
    pub symmetric: bool,
}

impl Default for NmsParams {
    /// 3 cm, 30°, symmetric.
    fn default() -> Self {
        Self {
            translation: 0.03,
            rotation: 30f64.to_radians(),
            symmetric: true,
        }
    }
}

impl NmsParams {
    /// graspnetAPI's evaluation NMS exactly: 3 cm, 30°, no flip symmetry.
    pub fn graspnet() -> Self {
        Self {
            translation: 0.03,
            rotation: 30f64.to_radians(),
            symmetric: false,
        }
    }

    /// Whether grasp `b` lies within both thresholds of grasp `a` (strictly, as
    /// graspnetAPI compares).
    pub fn suppresses(&self, a: &Grasp, b: &Grasp) -> bool {
        (a.translation - b.translation).norm() < self.translation
            && rotation_distance(&a.rotation, &b.rotation, self.symmetric) < self.rotation
    }
}

/// Geodesic angle between two rotations, radians in `[0, π]`; with `symmetric`, the
/// minimum over the 180° flip of `b` about its approach (x) axis.
pub fn rotation_distance(a: &Matrix3<f64>, b: &Matrix3<f64>, symmetric: bool) -> f64 {
    let angle = |trace: f64| (0.5 * (trace.clamp(-1.0, 3.0) - 1.0)).acos();
    // trace(Aᵀ B) without forming the product
    let t = a.component_mul(b).sum();
    let d = angle(t);
    if !symmetric {
        return d;
    }
    // B · Rx(π) negates B's y and z columns.
    let tx = a.column(0).dot(&b.column(0));
    let flipped = angle(2.0 * tx - t);
    d.min(flipped)
}

/// Indices of the grasps NMS keeps, best score first (ties keep input order).
pub fn nms_indices(grasps: &[Grasp], params: &NmsParams) -> Vec<usize> {
    let mut order: Vec<usize> = (0..grasps.len()).collect();
    order.sort_by(|&i, &j| grasps[j].score.total_cmp(&grasps[i].score));
    let mut kept: Vec<usize> = Vec::new();
    'candidates: for i in order {
        for &k in &kept {
            if params.suppresses(&grasps[k], &grasps[i]) {
                continue 'candidates;
            }
        }
        kept.push(i);
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::GraspSet;
    use crate::grasp::tests::{arb_grasp, arb_rotation};
    use nalgebra::{Rotation3, Vector3};
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn distance_is_a_symmetric_metric(a in arb_rotation(), b in arb_rotation()) {
            for sym in [false, true] {
                let dab = rotation_distance(&a, &b, sym);
                let dba = rotation_distance(&b, &a, sym);
                prop_assert!((dab - dba).abs() < 1e-6);
                prop_assert!((0.0..=std::f64::consts::PI + 1e-12).contains(&dab));
                prop_assert!(rotation_distance(&a, &a, sym) < 1e-6);
            }
            prop_assert!(rotation_distance(&a, &b, true) <= rotation_distance(&a, &b, false) + 1e-12);
        }

        #[test]
        fn flip_about_approach_is_free_only_when_symmetric(a in arb_rotation()) {
            let flip = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
            let b = a * flip.matrix();
            prop_assert!(rotation_distance(&a, &b, true) < 1e-6);
            prop_assert!((rotation_distance(&a, &b, false) - std::f64::consts::PI).abs() < 1e-6);
        }

        #[test]
        fn nms_invariants(gs in proptest::collection::vec(arb_grasp(), 0..60), sym in any::<bool>()) {
            // squeeze the translations so that suppression actually happens
            let gs: Vec<Grasp> = gs.into_iter().map(|mut g| { g.translation *= 0.05; g }).collect();
            let params = NmsParams { symmetric: sym, ..NmsParams::default() };
            let set = GraspSet::from(gs.clone());
            let kept = set.nms(&params);
            // sorted by score
            prop_assert!(kept.as_slice().windows(2).all(|w| w[0].score >= w[1].score));
            // no kept pair suppresses each other
            for (i, a) in kept.iter().enumerate() {
                for b in kept.iter().skip(i + 1) {
                    prop_assert!(!params.suppresses(a, b));
                }
            }
            // every dropped grasp is suppressed by a kept grasp that scores at least as well
            let idx = nms_indices(&gs, &params);
            for (j, g) in gs.iter().enumerate() {
                if !idx.contains(&j) {
                    prop_assert!(idx.iter().any(|&k| gs[k].score >= g.score && params.suppresses(&gs[k], g)));
                }
            }
            // the best grasp always survives, and NMS is idempotent
            if let Some(best) = set.best() {
                prop_assert_eq!(kept[0].score, best.score);
            }
            prop_assert_eq!(kept.nms(&params), kept.clone());
        }
    }

    #[test]
    fn graspnet_params_ignore_symmetry() {
        let p = NmsParams::graspnet();
        assert!(!p.symmetric);
        assert!((p.rotation - std::f64::consts::PI / 6.0).abs() < 1e-12);
    }
}
