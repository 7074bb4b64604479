pub mod analysis;
pub mod step;
