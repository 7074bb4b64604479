//! The servo: the pure step, its input checks, command-source arbitration, and one-pose
//! analysis. Nothing here does I/O or reads a clock.

pub mod analysis;
pub mod arbiter;
pub mod step;
