pub mod clock;
pub mod rt;
