//! Ray casting against a scene mesh: the backends (parry's BVH, Embree opened at run time) behind
//! [`RayCaster`](caster::RayCaster), and the per-pixel ray table of a lens.

pub mod caster;
pub mod embree;
pub mod table;
