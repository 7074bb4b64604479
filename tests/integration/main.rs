//! The integration tests, one binary with a module per concern (one build and link
//! instead of one per file). Tests with real processes each use their own iceoryx2
//! prefix (`common::ipc::unique_prefix`), so they run in parallel without seeing each
//! other. The allocation-counting test is its own binary (tests/alloc.rs): its global
//! allocator would count every other test's allocations.

mod aging;
#[cfg(feature = "zenoh")]
mod bridge;
#[cfg(feature = "zenoh")]
mod bridge_remote;
mod cli;
mod cli_args;
mod common;
mod contract_layout;
mod daemon;
mod demo;
mod fast_solver;
mod faults;
mod hardening;
mod histograms;
mod jerk;
mod kinematics;
mod layers;
mod limits;
mod many_robots;
mod pose;
mod predict;
mod robots;
mod sim_model;
mod solver;
mod sources;
mod step;
mod step_props;
mod urdf_errors;
mod wake_modes;
