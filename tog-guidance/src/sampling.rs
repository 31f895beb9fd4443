//! Region-centre sampling: farthest-point sampling over a target's 3D points, so the K
//! centres TOGNet crops around spread over the whole visible target.

use nalgebra::Point3;
pub use tog_core::sampling::{farthest_point_indices, sample_region_centres};
use tog_core::{Mask, RgbdFrame};

/// Default number of region centres per target (the paper's K).
pub const DEFAULT_REGION_CENTRES: usize = 16;

/// The 3D points under a mask that have depth (camera frame, scan order). The mask must
/// have the frame's size.
pub fn masked_points(frame: &RgbdFrame, mask: &Mask) -> tog_core::Result<Vec<Point3<f64>>> {
    Ok(tog_core::PointCloud::from_frame_masked(frame, mask)?
        .points()
        .to_vec())
}
