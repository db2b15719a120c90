//! Where and when the arm goes: the three capture poses, their collision-free replanning and the episode's time line.

pub mod capture_poses;
pub mod collision_free;
pub mod timing;
