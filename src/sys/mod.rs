//! Operating-system interfaces: the clock, the real-time setup, signals, CPU time, files
//! other users cannot redirect.

pub mod clock;
pub mod cputime;
pub mod files;
pub mod rt;
pub mod signals;
