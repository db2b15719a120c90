//! Organ codes: the per-face `label` of a scene mesh.

use serde::{Deserialize, Serialize};

/// What a triangle of the scene belongs to. The numeric value is the `label` property written to
/// `scene.ply` (a stable contract: add codes, never renumber).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[repr(i32)]
pub enum Organ {
    /// Far background: the neighbouring canopy wall behind the tree.
    Background = 0,
    /// The orchard floor.
    Ground = 1,
    /// Trunk, scaffold branches and fruiting shoots (bark).
    Branch = 2,
    /// Main fruit-bearing branch: the bare stem above a cluster plus its rachis inside the cluster.
    Mfbb = 3,
    /// Fruit stalks: lateral branchlets and pedicels from the rachis to each fruit.
    FruitStalk = 4,
    /// A lychee fruit.
    Fruit = 5,
    /// A leaflet or leaf stalk of a compound leaf.
    Leaf = 6,
}

impl Organ {
    /// All organs, in code order.
    pub const ALL: [Organ; 7] =
        [Organ::Background, Organ::Ground, Organ::Branch, Organ::Mfbb, Organ::FruitStalk, Organ::Fruit, Organ::Leaf];

    /// The integer code written as the PLY `label`.
    pub fn code(self) -> i32 {
        self as i32
    }

    /// Lower-case name used in reports and the README.
    pub fn name(self) -> &'static str {
        match self {
            Organ::Background => "background",
            Organ::Ground => "ground",
            Organ::Branch => "branch",
            Organ::Mfbb => "mfbb",
            Organ::FruitStalk => "fruit_stalk",
            Organ::Fruit => "fruit",
            Organ::Leaf => "leaf",
        }
    }
}
