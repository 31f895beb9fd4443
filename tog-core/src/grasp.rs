//! Parallel-jaw grasps in graspnetAPI's convention, and sets of them.
//!
//! A [`Grasp`] is exactly one row of graspnetAPI's `(N, 17)` float64 array
//! `[score, width, height, depth, R (9, row-major), t (3), object_id]`:
//! - `R`'s columns are the gripper axes in the camera frame: **approach** (+x, from the
//!   palm towards the fingertips), **closing direction** (+y, the jaws move along it,
//!   the width is measured along it) and **height** (+z, the fingers' thickness);
//! - `t` is the grasp point; the fingertips reach `t + depth · approach`, the contact
//!   line (dex-net's grasp centre) passes through that point along the closing axis;
//! - widths, heights and depths are metres; `object_id` is `-1` when unknown.
//!
//! Conversions are lossless: [`Grasp::to_row`] returns the very `f64` values
//! [`Grasp::from_row`] was given.

use std::ops::Index;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::nms::{NmsParams, nms_indices};

/// Number of values in one graspnet grasp row.
pub const GRASP_ROW_LEN: usize = 17;

/// Tolerance on `‖RᵀR − I‖` (max abs entry) accepted when reading a rotation; float32
/// arrays written by PyTorch pipelines are orthonormal to ~1e-7.
pub const ROTATION_TOLERANCE: f64 = 1e-4;

/// One parallel-jaw grasp (see the [module docs](self) for the convention).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grasp {
    /// Quality, higher is better (detectors document their scale).
    pub score: f64,
    /// Jaw opening before closing, metres.
    pub width: f64,
    /// Finger thickness along the height axis, metres (graspnetAPI default 0.02).
    pub height: f64,
    /// How far past the grasp point the fingertips reach along the approach, metres.
    pub depth: f64,
    /// Columns: approach, closing direction, height axis (camera frame).
    pub rotation: Matrix3<f64>,
    /// Grasp point in the camera frame, metres.
    pub translation: Vector3<f64>,
    /// Object the grasp belongs to, `-1` if unknown.
    pub object_id: i32,
}

impl Grasp {
    /// graspnetAPI's default finger height, metres.
    pub const DEFAULT_HEIGHT: f64 = 0.02;

    /// A grasp from its pose (`rotation` columns = approach, closing, height) with
    /// graspnetAPI's default height and unknown object.
    pub fn from_pose(pose: &Isometry3<f64>, width: f64, depth: f64, score: f64) -> Self {
        Self {
            score,
            width,
            height: Self::DEFAULT_HEIGHT,
            depth,
            rotation: *pose.rotation.to_rotation_matrix().matrix(),
            translation: pose.translation.vector,
            object_id: -1,
        }
    }

    /// A grasp from an approach direction and a closing direction (orthogonalised
    /// against the approach). `None` if the two are (nearly) parallel or not finite.
    pub fn from_axes(
        grasp_point: &Point3<f64>,
        approach: &Vector3<f64>,
        closing: &Vector3<f64>,
        width: f64,
        depth: f64,
        score: f64,
    ) -> Option<Self> {
        let x = approach.try_normalize(1e-9)?;
        let y = (closing - x * x.dot(closing)).try_normalize(1e-6)?;
        let z = x.cross(&y);
        Some(Self {
            score,
            width,
            height: Self::DEFAULT_HEIGHT,
            depth,
            rotation: Matrix3::from_columns(&[x, y, z]),
            translation: grasp_point.coords,
            object_id: -1,
        })
    }

    /// Reads one graspnet row, checking that the values describe a grasp: all finite,
    /// `R` orthonormal with determinant +1 (to [`ROTATION_TOLERANCE`]), width, height
    /// and depth ≥ 0 (graspnet's depth may be 0) and an integral object id.
    pub fn from_row(row: &[f64]) -> Result<Self> {
        let bad = |reason: String| Err(Error::InvalidGraspArray { reason });
        if row.len() != GRASP_ROW_LEN {
            return bad(format!("a grasp row has 17 values, got {}", row.len()));
        }
        if let Some(i) = row.iter().position(|x| !x.is_finite()) {
            return bad(format!("value {i} is {} (must be finite)", row[i]));
        }
        let rotation = Matrix3::from_row_slice(&row[4..13]);
        let err = (rotation.transpose() * rotation - Matrix3::identity()).amax();
        if err > ROTATION_TOLERANCE || rotation.determinant() <= 0.0 {
            return bad(format!(
                "rotation is not a proper rotation matrix (‖RᵀR − I‖∞ = {err:.2e}, det = {:.4})",
                rotation.determinant()
            ));
        }
        if row[1] < 0.0 || row[2] < 0.0 || row[3] < -1e-9 {
            return bad(format!(
                "width, height and depth must be >= 0, got {}, {}, {}",
                row[1], row[2], row[3]
            ));
        }
        let id = row[16];
        if id.fract() != 0.0 || id < f64::from(i32::MIN) || id > f64::from(i32::MAX) {
            return bad(format!("object id must be an integer, got {id}"));
        }
        Ok(Self {
            score: row[0],
            width: row[1],
            height: row[2],
            depth: row[3],
            rotation,
            translation: Vector3::new(row[13], row[14], row[15]),
            object_id: id as i32,
        })
    }

    /// The graspnet row of this grasp.
    pub fn to_row(&self) -> [f64; GRASP_ROW_LEN] {
        let mut row = [0.0; GRASP_ROW_LEN];
        row[0] = self.score;
        row[1] = self.width;
        row[2] = self.height;
        row[3] = self.depth;
        for r in 0..3 {
            for c in 0..3 {
                row[4 + 3 * r + c] = self.rotation[(r, c)];
            }
        }
        row[13] = self.translation.x;
        row[14] = self.translation.y;
        row[15] = self.translation.z;
        row[16] = f64::from(self.object_id);
        row
    }

    /// Approach direction (palm → fingertips), camera frame.
    pub fn approach(&self) -> Vector3<f64> {
        self.rotation.column(0).into_owned()
    }
    /// Closing direction (the axis the jaws move along).
    pub fn closing_axis(&self) -> Vector3<f64> {
        self.rotation.column(1).into_owned()
    }
    /// Height axis (finger thickness direction).
    pub fn height_axis(&self) -> Vector3<f64> {
        self.rotation.column(2).into_owned()
    }
    /// The grasp point `t`.
    pub fn point(&self) -> Point3<f64> {
        Point3::from(self.translation)
    }
    /// Centre of the contact line, `t + depth · approach` (dex-net's grasp centre).
    pub fn contact_center(&self) -> Point3<f64> {
        Point3::from(self.translation + self.depth * self.approach())
    }

    /// The gripper pose `T_camera←gripper`. The rotation is re-orthonormalised, so use
    /// [`Grasp::rotation`] where bit-exactness matters.
    pub fn pose(&self) -> Isometry3<f64> {
        // `Rotation3::from_matrix` iterates until it converges, which an infinite matrix
        // never does; a bounded count gives the same rotation for any finite one (they
        // converge in far fewer) and returns for any other
        let rot =
            Rotation3::from_matrix_eps(&self.rotation, f64::EPSILON, 10_000, Rotation3::identity());
        Isometry3::from_parts(
            Translation3::from(self.translation),
            UnitQuaternion::from_rotation_matrix(&rot),
        )
    }

    /// This grasp expressed in another frame: `T_new←camera · grasp`.
    pub fn transformed(&self, t: &Isometry3<f64>) -> Self {
        let r = t.rotation.to_rotation_matrix();
        Self {
            rotation: r.matrix() * self.rotation,
            translation: t.transform_point(&self.point()).coords,
            ..*self
        }
    }
}

/// An ordered collection of grasps (graspnetAPI's `GraspGroup`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GraspSet {
    grasps: Vec<Grasp>,
}

impl GraspSet {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reads a flat row-major `(N, 17)` array.
    pub fn from_array(values: &[f64]) -> Result<Self> {
        if !values.len().is_multiple_of(GRASP_ROW_LEN) {
            return Err(Error::InvalidGraspArray {
                reason: format!(
                    "{} values do not make rows of 17 (graspnet arrays are (N, 17))",
                    values.len()
                ),
            });
        }
        let grasps = values
            .chunks_exact(GRASP_ROW_LEN)
            .enumerate()
            .map(|(i, row)| {
                Grasp::from_row(row).map_err(|e| match e {
                    Error::InvalidGraspArray { reason } => Error::InvalidGraspArray {
                        reason: format!("row {i}: {reason}"),
                    },
                    other => other,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { grasps })
    }

    /// The flat row-major `(N, 17)` array.
    pub fn to_array(&self) -> Vec<f64> {
        self.grasps.iter().flat_map(|g| g.to_row()).collect()
    }

    /// Reads a graspnet `.npy` file (`(N, 17)` float64, as graspnetAPI's `save_npy` writes).
    pub fn read_npy(path: impl AsRef<Path>) -> Result<Self> {
        crate::io::npy::read_grasps(path.as_ref())
    }

    /// Writes a graspnet `.npy` file (`(N, 17)` float64, C order).
    pub fn write_npy(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::io::npy::write_grasps(path.as_ref(), self)
    }

    /// Number of grasps.
    pub fn len(&self) -> usize {
        self.grasps.len()
    }
    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.grasps.is_empty()
    }
    /// The grasps, in order.
    pub fn as_slice(&self) -> &[Grasp] {
        &self.grasps
    }
    /// Iterates the grasps in order.
    pub fn iter(&self) -> std::slice::Iter<'_, Grasp> {
        self.grasps.iter()
    }
    /// Appends a grasp.
    pub fn push(&mut self, g: Grasp) {
        self.grasps.push(g);
    }
    /// The best grasp by score, if any.
    pub fn best(&self) -> Option<&Grasp> {
        self.grasps
            .iter()
            .max_by(|a, b| a.score.total_cmp(&b.score))
    }

    /// Sorts by score, best first (stable: equal scores keep their order).
    pub fn sort_by_score(&mut self) {
        self.grasps.sort_by(|a, b| b.score.total_cmp(&a.score));
    }

    /// The `k` best grasps, best first.
    pub fn top_k(&self, k: usize) -> Self {
        let mut s = self.clone();
        s.sort_by_score();
        s.grasps.truncate(k);
        s
    }

    /// Greedy grasp NMS (best first): a grasp is dropped when a better kept grasp is
    /// closer than both thresholds. The result is sorted by score. See [`crate::nms`].
    pub fn nms(&self, params: &NmsParams) -> Self {
        let keep = nms_indices(&self.grasps, params);
        Self {
            grasps: keep.into_iter().map(|i| self.grasps[i]).collect(),
        }
    }

    /// Clips every width into `[min, max]` (graspnetAPI clips to `[0, 0.1]` before
    /// evaluation).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] unless `min ≤ max`, both finite; nothing is clipped then.
    pub fn clip_widths(&mut self, min: f64, max: f64) -> Result<()> {
        if !(min.is_finite() && max.is_finite() && min <= max) {
            return Err(Error::invalid_argument(
                "widths",
                format!("clip widths into [{min}, {max}] m: needs finite bounds with min ≤ max"),
            ));
        }
        for g in &mut self.grasps {
            g.width = g.width.clamp(min, max);
        }
        Ok(())
    }

    /// Keeps the grasps for which `keep` is true.
    pub fn retain(&mut self, keep: impl FnMut(&Grasp) -> bool) {
        self.grasps.retain(keep);
    }

    /// Every grasp expressed in another frame (`T_new←camera`).
    pub fn transformed(&self, t: &Isometry3<f64>) -> Self {
        self.grasps.iter().map(|g| g.transformed(t)).collect()
    }
}

impl FromIterator<Grasp> for GraspSet {
    fn from_iter<I: IntoIterator<Item = Grasp>>(iter: I) -> Self {
        Self {
            grasps: iter.into_iter().collect(),
        }
    }
}

impl IntoIterator for GraspSet {
    type Item = Grasp;
    type IntoIter = std::vec::IntoIter<Grasp>;
    fn into_iter(self) -> Self::IntoIter {
        self.grasps.into_iter()
    }
}

impl<'a> IntoIterator for &'a GraspSet {
    type Item = &'a Grasp;
    type IntoIter = std::slice::Iter<'a, Grasp>;
    fn into_iter(self) -> Self::IntoIter {
        self.grasps.iter()
    }
}

impl From<Vec<Grasp>> for GraspSet {
    fn from(grasps: Vec<Grasp>) -> Self {
        Self { grasps }
    }
}

impl Index<usize> for GraspSet {
    type Output = Grasp;
    fn index(&self, i: usize) -> &Grasp {
        &self.grasps[i]
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A random proper rotation from a random unit quaternion.
    pub(crate) fn arb_rotation() -> impl Strategy<Value = Matrix3<f64>> {
        (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
            .prop_filter("non-degenerate quaternion", |(w, x, y, z)| {
                w * w + x * x + y * y + z * z > 1e-3
            })
            .prop_map(|(w, x, y, z)| {
                let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
                *q.to_rotation_matrix().matrix()
            })
    }

    pub(crate) fn arb_grasp() -> impl Strategy<Value = Grasp> {
        (
            -1.0f64..2.0,
            0.0f64..0.1,
            0.0f64..0.05,
            0.0f64..0.05,
            arb_rotation(),
            proptest::array::uniform3(-1.0f64..1.0),
            -1i32..100,
        )
            .prop_map(
                |(score, width, height, depth, rotation, t, object_id)| Grasp {
                    score,
                    width,
                    height,
                    depth,
                    rotation,
                    translation: Vector3::from(t),
                    object_id,
                },
            )
    }

    #[test]
    fn bad_clip_bounds_are_errors_and_a_nan_rotation_still_gives_a_pose() {
        let g = Grasp {
            score: 0.5,
            width: 0.05,
            height: 0.02,
            depth: 0.02,
            rotation: Matrix3::identity(),
            translation: Vector3::new(0.0, 0.0, 0.5),
            object_id: 0,
        };
        let mut set = GraspSet::from(vec![g]);
        for (min, max) in [(0.1, 0.0), (0.0, f64::NAN), (f64::NEG_INFINITY, 0.1)] {
            let err = set.clip_widths(min, max).expect_err("bad bounds");
            assert!(err.to_string().contains("min ≤ max"), "{err}");
        }
        assert_eq!(set[0].width, 0.05, "nothing clipped");
        set.clip_widths(0.0, 0.04).expect("valid bounds");
        assert_eq!(set[0].width, 0.04);
        // a rotation that is not finite gives a pose, not a hang (an infinite one
        // looped forever before)
        for v in [f64::NAN, f64::INFINITY] {
            let bad = Grasp {
                rotation: Matrix3::from_element(v),
                ..g
            };
            let _ = bad.pose();
        }
    }

    proptest! {
        #[test]
        fn row_round_trip_is_bit_exact(g in arb_grasp()) {
            let row = g.to_row();
            let back = Grasp::from_row(&row).expect("valid row");
            prop_assert_eq!(back, g);
            prop_assert_eq!(back.to_row().map(f64::to_bits), row.map(f64::to_bits));
        }

        #[test]
        fn array_round_trip(gs in proptest::collection::vec(arb_grasp(), 0..20)) {
            let set = GraspSet::from(gs);
            let back = GraspSet::from_array(&set.to_array()).expect("valid");
            prop_assert_eq!(back, set);
        }

        #[test]
        fn pose_matches_axes(g in arb_grasp()) {
            let pose = g.pose();
            let x = pose.rotation * Vector3::x();
            prop_assert!((x - g.approach()).norm() < 1e-9);
            let y = pose.rotation * Vector3::y();
            prop_assert!((y - g.closing_axis()).norm() < 1e-9);
            let back = Grasp::from_pose(&pose, g.width, g.depth, g.score);
            prop_assert!((back.rotation - g.rotation).amax() < 1e-9);
        }

        #[test]
        fn transform_then_inverse_is_identity(g in arb_grasp(), r in arb_rotation(), t in proptest::array::uniform3(-1.0f64..1.0)) {
            let iso = Isometry3::from_parts(
                Translation3::from(Vector3::from(t)),
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
            );
            let back = g.transformed(&iso).transformed(&iso.inverse());
            prop_assert!((back.rotation - g.rotation).amax() < 1e-9);
            prop_assert!((back.translation - g.translation).norm() < 1e-9);
        }
    }

    #[test]
    fn invalid_rows_are_rejected_with_reasons() {
        let g = Grasp::from_axes(
            &Point3::origin(),
            &Vector3::z(),
            &Vector3::x(),
            0.05,
            0.02,
            1.0,
        )
        .expect("valid axes");
        let mut row = g.to_row();
        row[5] = 2.0;
        assert!(matches!(
            Grasp::from_row(&row),
            Err(Error::InvalidGraspArray { .. })
        ));
        let mut row = g.to_row();
        row[14] = f64::NAN;
        assert!(Grasp::from_row(&row).is_err());
        let mut row = g.to_row();
        // a reflection (det = -1)
        for x in &mut row[10..13] {
            *x = -*x;
        }
        assert!(Grasp::from_row(&row).is_err());
        let mut row = g.to_row();
        row[16] = 1.5;
        assert!(Grasp::from_row(&row).is_err());
        assert!(Grasp::from_row(&row[..16]).is_err());
        let err = GraspSet::from_array(&[0.0; 18]).expect_err("not a multiple of 17");
        assert!(err.to_string().contains("(N, 17)"));
    }

    #[test]
    fn sort_and_top_k() {
        let base = Grasp::from_axes(
            &Point3::origin(),
            &Vector3::z(),
            &Vector3::x(),
            0.05,
            0.02,
            0.0,
        )
        .expect("valid");
        let set: GraspSet = [0.3, 0.9, 0.1, 0.5]
            .iter()
            .map(|&s| Grasp { score: s, ..base })
            .collect();
        let top = set.top_k(2);
        assert_eq!(
            top.iter().map(|g| g.score).collect::<Vec<_>>(),
            vec![0.9, 0.5]
        );
        assert_eq!(set.best().map(|g| g.score), Some(0.9));
        assert_eq!(set.top_k(10).len(), 4);
    }

    #[test]
    fn contact_center_is_depth_along_approach() {
        let g = Grasp::from_axes(
            &Point3::new(0.0, 0.0, 0.5),
            &Vector3::z(),
            &Vector3::x(),
            0.05,
            0.03,
            1.0,
        )
        .expect("valid");
        assert!((g.contact_center() - Point3::new(0.0, 0.0, 0.53)).norm() < 1e-12);
        assert!((g.height_axis() - Vector3::z().cross(&Vector3::x())).norm() < 1e-12);
    }
}
