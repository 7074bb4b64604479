//! The tools around the daemon: clients of the same contract as any user's program.

pub mod bench;
pub mod bridge;
pub mod child;
pub mod demo;
pub mod metrics;
pub mod report;
pub mod scenario;
pub mod send;
pub mod sim;
pub mod stats;
