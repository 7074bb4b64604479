//! servoloop: a real-time Cartesian servo for industrial arms.
//!
//! Layers, one direction (see ARCHITECTURE.md):
//! `config`, `kinematics`, `irb1400`, `solver`, `limits` (pure) <- `analysis`, `step`
//! (pure) <- `contract`, `ipc`, `daemon` (I/O) <- the CLI in `main.rs`.

pub mod analysis;
pub mod bench;
pub mod clock;
pub mod config;
pub mod contract;
pub mod daemon;
pub mod demo;
pub mod fast;
pub mod histlog;
pub mod ipc;
pub mod irb1400;
pub mod kinematics;
pub mod latency;
pub mod limits;
pub mod report;
pub mod rt;
pub mod scenario;
pub mod send;
pub mod sim;
pub mod solver;
pub mod stats;
pub mod step;
