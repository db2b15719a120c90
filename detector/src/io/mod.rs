//! What the stack reads and writes: PLY point clouds, capture folders (ours and Open3D's), and the atomic
//! file writes both use.

pub mod capture_reader;
pub mod ply;
