pub mod clock;
pub mod rt;
pub mod signals;
