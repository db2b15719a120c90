//! The Fcaf3d-lychee detector: FCAF3D (Rukhovich et al., "FCAF3D: Fully Convolutional Anchor-Free 3D
//! Object Detection", ECCV 2022) with squeeze-excitation residual blocks, on the sparse convolutions of
//! [`crate::sparse`], adapted to picking points: a head level at a tensor stride of 2 voxels (2 cm), and by
//! default ([`Target::Point`]) supervision that fits a point rather than a box — positives chosen by distance
//! from the picking point, a Gaussian centerness target, a regression of the offset to the point — plus an
//! auxiliary per-voxel organ segmentation of the finest level, which only a simulator can label. FCAF3D's own
//! box supervision ([`Target::Box`]) stays for the plain-FCAF3D ablation row and for older checkpoints; either
//! way the detection's box is the picking-point box (0.02 × 0.02 × 0.04 m, [`detector::DEFAULT_BOX_SIZE_M`]).
//!
//! - [`config`]: [`Fcaf3dConfig`] and its width presets (`cpu`, `paper`, `layer4-512`), serialised beside checkpoints.
//! - [`backbone`]: stem + four stages of [`crate::sparse::SeResBlock`]s (MinkResNet).
//! - [`blocks`]: the conv → BN → activation block of both necks.
//! - [`neck_head`]: the generative neck with pruning and the shared anchor-free head.
//! - [`tr3d_neck`]: TR3D's neck (two head levels, kernel-3 generative up-blocks, no pruning): with
//!   [`Target::NearestBox`] and no centerness, the network is TR3D ([`Fcaf3dConfig::tr3d`]).
//! - [`model`]: [`Fcaf3d`], the whole network, and the voxelisation of its input.
//! - [`assigner`]: FCAF3D's target assignment for tiny boxes, and the picking-point assignment by distance.
//! - [`loss`]: focal + centerness BCE + IoU losses as candle ops.
//! - [`optim`]: a minimal AdamW with global-norm clipping.
//! - [`inference`]: scores, top-k, axis-aligned 3D NMS → [`detector::Detection`]s.
//! - [`boxes`]: axis-aligned boxes and their IoU.
//! - [`train`]: training samples, FCAF3D's augmentations and step schedule, one training step (the samples,
//!   augmentations and schedule serve VoteNet too).
//! - [`scene`]: seeded synthetic stitched-cloud-like scenes for tests and benchmarks.

pub mod assigner;
pub mod backbone;
pub mod blocks;
pub mod boxes;
pub mod config;
pub mod inference;
pub mod loss;
pub mod model;
pub mod neck_head;
pub mod optim;
pub mod scene;
pub mod tr3d_neck;
pub mod train;

pub use assigner::{assign, assign_for, assign_points, LevelTargets};
pub use backbone::Backbone;
pub use boxes::Aabb;
pub use config::{Fcaf3dConfig, InferenceConfig, Neck, Target};
pub use inference::detect;
pub use loss::{fcaf3d_loss, LossParts};
pub use model::{voxelize, voxelize_kept, Fcaf3d};
pub use neck_head::{LevelOutput, NeckHead, Regression};
pub use optim::AdamW;
pub use tr3d_neck::Tr3dNeck;
pub use train::{Augmentation, LossFigures, StepStats, TrainConfig, TrainSample};
