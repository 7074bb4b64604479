//! Operating-system interfaces: the clock, the real-time setup, signals.

pub mod clock;
pub mod rt;
pub mod signals;
