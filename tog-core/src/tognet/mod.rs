//! TOGNet, the paper's region-focal grasp network.
//!
//! Always available (no deep-learning dependency):
//! - [`representation`]: the grasp representation `(Δt, θ, β, γ, w)` its heads predict;
//! - [`centers`]: the region centres of its dataset (graspable-area heatmap, grid sampling);
//! - [`dataset`]: region patches, their labels, the heads' targets and the on-disk shards;
//! - [`augment`]: the eight exact symmetries of a patch and its labels, for training;
//! - [`stream`]: training sets larger than memory, read a few shards at a time.
//!
//! With the `tognet` feature (on by default), on burn's pure-Rust CPU backend (`cuda`
//! feature: NVIDIA GPUs):
//! - [`net`]: the network; [`weights`]: checkpoints and batched inference (on the CPU
//!   through a BatchNorm-folded im2col + gemm path, elsewhere through burn);
//! - [`train`]: anchors, batches and the loss for a training loop;
//! - [`detect`]: [`TogNetDetector`], TOGNet as a [`crate::GraspDetector`].

pub mod augment;
pub mod centers;
pub mod dataset;
pub mod representation;
pub mod stream;

#[cfg(feature = "tognet")]
mod cpu;
#[cfg(feature = "tognet")]
pub mod detect;
#[cfg(feature = "tognet")]
pub mod net;
#[cfg(feature = "tognet")]
pub mod train;
#[cfg(feature = "tognet")]
pub mod weights;

pub use centers::{CenterParams, Heatmap, graspable_heatmap, sample_centers};
pub use representation::{LocalGrasp, OrientationAnchors, decode, encode};

#[cfg(feature = "tognet")]
pub use detect::{
    FILTER_REPORT, FIT_SLICE, MAX_FIT_PUSH, PUSH_STEP, TogNetDetector, TogNetDetectorConfig,
    decode_regions, fit_width,
};
#[cfg(feature = "tognet")]
pub use net::{StemKind, TogNetConfig, TogNetModel, TogNetOutput};
#[cfg(feature = "tognet")]
pub use weights::{RegionPredictions, TogNet, device_from_name};
