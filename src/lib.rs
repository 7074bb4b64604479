//! servoloop: a real-time Cartesian servo for industrial arms.
//!
//! Codemap (ARCHITECTURE.md has the whole picture and the invariants). Layers, each
//! importing only from the layers above it in this list:
//!
//! - [`kinematics`], [`solver`]: pure math. Chains, Jacobians, the IRB 1400 closed form,
//!   joint limits; the damped least-squares solve (SVD reference, certified fast path).
//! - [`collision`]: pure geometry. The body model, the cell, distances, the velocity damper.
//! - [`config`]: TOML and URDF -> validated, read-only [`Config`].
//! - [`contract`]: the wire types, names and codes (data only, no I/O). Public API.
//! - [`ros2`]: ROS 2 on the wire: CDR, the messages, type hashes, rmw_zenoh's names.
//! - [`servo`]: the pure step, `(state, inputs, now) -> output`, and one-pose analysis.
//! - [`sys`]: the clock, real-time setup, signals. [`ipc`]: iceoryx2 ports, QoS, waits.
//! - [`histograms`]: the latency histograms and their files. [`recording`]: the flight
//!   recording's format, written by the daemon and read back by the tools.
//! - [`daemon`]: the loop around the step (wake strategies, tick, telemetry, recorder).
//! - [`cli`]: the command line as types, and its step to overrides and daemon options.
//! - [`adapters`]: the robot-controller adapters (`egm`, `rsi`) and their UDP loop.
//! - [`bridge`]: the contract on Zenoh, and one robot as a ROS 2 node.
//! - [`tools`]: what a developer runs: the simulator, the emulators, `send`, `stats`,
//!   scenarios, `demo`, `bench`, `replay`, `plot`, the child-process helper. The
//!   processes start children of this binary with [`cli`]'s types. `main.rs` only
//!   dispatches.
//!
//! The stable API for other programs is the contract ([`contract`], [`ipc::ClientPorts`])
//! and the pure core ([`Config`], [`Servo`], [`kinematics`], [`solver`]); the rest is public
//! for this crate's binary, tests and benches, and may change with them.

pub mod adapters;
pub mod bridge;
pub mod cli;
pub mod collision;
pub mod config;
pub mod contract;
pub mod daemon;
pub mod histograms;
pub mod ipc;
pub mod kinematics;
pub mod recording;
pub mod ros2;
pub mod servo;
pub mod solver;
pub mod sys;
pub mod tools;

pub use config::Config;
pub use ipc::ClientPorts;
pub use servo::step::Servo;
