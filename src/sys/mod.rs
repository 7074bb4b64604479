//! Operating-system interfaces: the clock, the real-time setup, signals, CPU time.

pub mod clock;
pub mod cputime;
pub mod rt;
pub mod signals;
