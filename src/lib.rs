//! servoloop: a real-time Cartesian servo for industrial arms.
//!
//! Codemap (ARCHITECTURE.md has the whole picture and the invariants). Layers, each
//! importing only from the layers above it in this list:
//!
//! - [`kinematics`], [`solver`]: pure math. Chains, Jacobians, the IRB 1400 closed form,
//!   joint limits; the damped least-squares solve (SVD reference, certified fast path).
//! - [`config`]: TOML -> validated, read-only [`Config`].
//! - [`contract`]: the wire types, names and codes (data only, no I/O). Public API.
//! - [`ros2`]: ROS 2 on the wire: CDR, the messages, type hashes, rmw_zenoh's names.
//! - [`servo`]: the pure step, `(state, inputs, now) -> output`, and one-pose analysis.
//! - [`sys`]: the clock, real-time setup, signals. [`ipc`]: iceoryx2 ports and QoS.
//! - [`daemon`]: the loop around the step (wake strategies, tick, histograms).
//! - [`cli`]: the command line as types, and its step to overrides and daemon options.
//! - [`tools`]: the simulator, `send`, `stats`, scenarios, `demo`, `bench`, the
//!   child-process helper; clients of the contract like any user (they start children
//!   of this binary with [`cli`]'s types). `main.rs` only dispatches.
//!
//! The stable API for other programs is the contract ([`contract`], [`ipc::ClientPorts`])
//! and the pure core ([`Config`], [`Servo`], [`kinematics`], [`solver`]); the rest is public
//! for this crate's binary, tests and benches, and may change with them.

pub mod cli;
pub mod collision;
pub mod config;
pub mod contract;
pub mod daemon;
pub mod ipc;
pub mod kinematics;
pub mod ros2;
pub mod servo;
pub mod solver;
pub mod sys;
pub mod tools;

pub use config::Config;
pub use ipc::ClientPorts;
pub use servo::step::Servo;
