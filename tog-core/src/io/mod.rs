//! File formats: graspnet `.npy` grasp arrays, numpy `.npz` archives, MATLAB `.mat`
//! files, the GraspNet-1Billion layout, frame folders (PNG + JSON) and grasp overlays.

pub mod frame_folder;
pub mod graspnet;
pub mod mat;
pub mod npy;
pub mod npz;
pub mod overlay;

pub use frame_folder::{CameraJson, read_frame_folder, write_frame_folder};
pub use overlay::{OverlayStyle, draw_grasps, write_png};
