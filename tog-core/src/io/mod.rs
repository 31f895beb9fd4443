//! File formats: `.npy` arrays and graspnet grasp arrays, numpy `.npz` archives, MATLAB `.mat`
//! files, the GraspNet-1Billion layout and its model files (PLY vertices, dex-net SDF), frame folders (PNG + JSON), grasp overlays
//! and (feature `mcap`) MCAP recordings with Foxglove schemas.

pub mod frame_folder;
pub mod graspnet;
pub mod mat;
#[cfg(feature = "mcap")]
pub mod mcap;
pub mod model;
pub mod npy;
pub mod npz;
pub mod overlay;

pub use frame_folder::{CameraJson, read_frame_folder, write_frame_folder};
pub use overlay::{OverlayStyle, draw_grasps, draw_grasps_colored, write_png};

/// Assertions shared by the format modules' tests.
#[cfg(test)]
pub(crate) mod test_util {
    use crate::error::{Error, Result};

    /// `result` is an [`Error::Format`] whose message names `file` and contains `needle`.
    pub(crate) fn assert_format_error(
        result: Result<impl std::fmt::Debug>,
        file: &str,
        needle: &str,
    ) {
        match result {
            Err(e @ Error::Format { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains(file), "{msg}");
                assert!(msg.contains(needle), "{msg} lacks {needle:?}");
            }
            other => panic!("expected a format error, got {other:?}"),
        }
    }
}
