//! Latency histograms, shared by the daemon and the tools that measure: the pre-allocated
//! HdrHistogram sets and their names ([`latency`]), and the `.hgrm` files and rotated
//! interval logs written from them and read back ([`log`]).

pub mod latency;
pub mod log;
