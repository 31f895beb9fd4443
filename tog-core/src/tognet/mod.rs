//! TOGNet, the region-focal grasp network (work in progress: so far the grasp
//! representation its heads predict, [`representation`], and the region centres of its
//! dataset, [`centers`]).

pub mod centers;
pub mod representation;

pub use centers::{CenterParams, Heatmap, graspable_heatmap, sample_centers};
pub use representation::{LocalGrasp, OrientationAnchors, decode, encode};
