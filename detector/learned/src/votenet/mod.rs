//! VoteNet (Qi et al., "Deep Hough Voting for 3D Object Detection in Point Clouds", ICCV 2019), Table 1's
//! point-based row, as mmdetection3d builds it (`configs/_base_/models/votenet.py`): a PointNet++ backbone with
//! four set-abstraction layers and two feature-propagation layers, one vote per seed, the votes' aggregation
//! into proposals, and a proposal head. Its boxes are axis-aligned and of one class and one size, so it has
//! no heading bins, no size classes and no semantic head; every distance is scaled from rooms to a lychee
//! cluster ([`config::ROOM_TO_CLUSTER`]).
//!
//! - [`config`]: [`VoteNetConfig`], its presets and the scaled distances.
//! - [`pointnet2`]: farthest-point sampling, ball query, 3-NN interpolation, set abstraction, feature propagation.
//! - [`model`]: [`VoteNet`], voting and aggregation.
//! - [`loss`]: vote, objectness, centre and size losses.
//! - [`inference`]: scores, boxes and NMS → [`detector::Detection`]s.
//! - [`train`]: one training step.

pub mod config;
pub mod inference;
pub mod loss;
pub mod model;
pub mod pointnet2;
pub mod train;

pub use config::VoteNetConfig;
pub use loss::{votenet_loss, VoteNetLoss};
pub use model::{sample_points, sampling_seed, ProposalSampling, VoteNet, VoteNetOutput};
