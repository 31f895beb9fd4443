//! TOGNet, the region-focal grasp network (work in progress: so far the grasp
//! representation its heads predict, see [`representation`]).

pub mod representation;

pub use representation::{LocalGrasp, OrientationAnchors, decode, encode};
