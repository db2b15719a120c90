//! The learned picking-point detectors of lychee-sim's perception stack: sparse convolution on candle with
//! MinkowskiEngine's semantics ([`sparse`]) and the networks built on it (Fcaf3d-lychee, FCAF3D and TR3D:
//! [`fcaf3d`]), and the point-based VoteNet ([`votenet`]).
//!
//! It sits on the classical stack (`detector`): it takes an [`detector::ObservedCloud`] and returns
//! [`detector::Detection`]s, as the geometric detector does, and like it depends on no simulator crate.

mod tensors;

pub mod checkpoint;
pub mod error;
pub mod fcaf3d;
pub mod learned_detector;
pub mod network;
pub mod sparse;
pub mod votenet;

pub use error::LearnedError;
