//! Procedural lychee-tree scenes for lychee-sim.
//!
//! A [`Scene`] is a labelled triangle mesh in the arm base frame (`base`, z up, metres) with materials, the
//! ground-truth [`Target`]s (picking point, stem axis, cut segment) and their *measured* occlusion.

pub mod builder;
pub mod config;
pub mod error;
pub mod export;
pub mod fruit;
pub mod generate;
pub mod import;
pub mod leaf;
pub mod materials;
pub mod mesh;
pub mod mfbb;
pub mod occlusion;
pub mod organ;
pub mod primitives;
pub mod raycast;
pub mod rng;
pub mod target;
pub mod tree;

pub use config::SceneConfig;
pub use error::SceneError;
pub use generate::{generate, primary_picking_point};
pub use materials::Material;
pub use mesh::SceneMesh;
pub use occlusion::{OcclusionThresholds, RangeViewpoint, Viewpoint};
pub use organ::Organ;
pub use raycast::{RayHit, SceneRaycaster};
pub use target::{OcclusionLevel, OcclusionMeasurement, Target, TargetRecord, ViewBoxes};

use glam::Vec3;

/// A generated scene: geometry, ground truth and lighting.
#[derive(Clone, Debug)]
pub struct Scene {
    /// All surfaces, in `base`.
    pub mesh: SceneMesh,
    /// Ground-truth targets; exactly one is `primary`.
    pub targets: Vec<Target>,
    /// Unit vector from the scene towards the sun, `base`.
    pub sun_direction: Vec3,
    /// The seed the scene was generated from.
    pub seed: u64,
}

impl Scene {
    /// The primary target (the cluster the arm is sent to).
    pub fn primary(&self) -> Option<&Target> {
        self.targets.iter().find(|t| t.primary)
    }
}
