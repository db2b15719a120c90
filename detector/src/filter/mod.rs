//! The filters a cloud passes through before detection: the colour filter (paper eq. (2)), statistical
//! outlier removal (eq. (3)) with its batch k-NN, radius outlier removal, voxel downsampling and cropping.

pub mod color_filter;
pub mod crop;
mod neighbor_grid;
pub mod radius_outlier;
pub mod statistical_outlier;
pub mod voxel;
