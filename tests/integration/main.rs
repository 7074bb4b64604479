//! The integration tests, one binary with a module per concern (one build and link
//! instead of one per file). Tests with real processes each use their own iceoryx2
//! prefix (`common::ipc::unique_prefix`), so they run in parallel without seeing each
//! other. The allocation-counting test is its own binary (tests/alloc.rs): its global
//! allocator would count every other test's allocations.

// Memory and files stay flat over a long run; the interval log rotates.
mod aging;
// ARCHITECTURE.md names every file of src/ and quotes the contract's version.
mod architecture;
// `servoloop bridge` with real processes on 127.0.0.1 (feature `zenoh`).
#[cfg(feature = "zenoh")]
mod bridge;
// The bridge tests' remote host (a Zenoh session) and their shared helpers.
#[cfg(feature = "zenoh")]
mod bridge_remote;
// The black box's writes with a large window: the drain goes on, the exit ends in time.
mod black_box;
// The binary's subcommands and their errors, through the real binary.
mod cli;
// The EGM adapter and the emulated controller, with a real daemon (feature `egm`).
#[cfg(feature = "egm")]
mod egm;
// The RSI adapter and the emulated KUKA controller, with a real daemon (feature `rsi`).
#[cfg(feature = "rsi")]
mod rsi;
// Every argv rendered for a child parses back; bad arguments exit 2 before a child starts.
mod cli_args;
// The collision layer through the pure step: obstacles, walls, its own body, the cap.
mod collision;
// Shared helpers: the seeded RNG, configurations, the real-daemon harness.
mod common;
// The IPC contract's sizes, offsets, codes and names, as documented.
mod contract_layout;
// The daemon's loop with real iceoryx2 clients: answers, watchdogs, restarts.
mod daemon;
// `servoloop demo` on every scenario and shipped robot.
mod demo;
// The fast solver against the SVD reference, for every chain and task mask.
mod fast_solver;
// Faults and load: killed clients, bad messages, the loop thread's I/O and priority.
mod faults;
// The hostile probe's cases: files, values, robot files, pipes, fast controllers.
mod hardening;
// The recorder's and plot's files: no symlink followed, unique names, a full disk.
mod recorder_files;
// Recordings nobody's recorder wrote: every declared length bounded before it is read.
mod recording_caps;
// Histogram files and the tools that read them (`stats`, `bench`).
mod histograms;
// The obstacles service: tables through the pure step and the real daemon.
mod obstacles;
// The jerk-limited output stage: its bounds, its time law, against its properties.
mod jerk;
// Forward kinematics and Jacobians: the chain, the closed form, the recursions.
mod kinematics;
// The layering ARCHITECTURE.md states, checked on the source.
mod layers;
// The velocity, acceleration and position stages, as properties.
mod limits;
// Several daemons and robots on one host and prefix.
mod many_robots;
// Bodies fitted to a URDF's collision meshes, through the binary.
mod mesh_fit;
// Pose tracking: arrival, gains, feedforward, rejected targets.
mod pose;
// The arrival predictor on synthetic sequences.
mod predict;
// The flight recorder: recordings replayed bit for bit, the black box, the disk bound.
mod recording;
// Every shipped robot and URDF loading, end to end.
mod robots;
// The simulator's robot model (lag, delay, noise, limit counts).
mod sim_model;
// Damped least squares: the reference solve, damping, the bound at the singularity.
mod solver;
// One command source in control per kind; takeovers and conflicts.
mod sources;
// The pure step: watchdogs, command selection, status flags, without IPC.
mod step;
// The pure step's invariants over random inputs (proptest).
mod step_props;
// Every bad URDF exits 2 naming the element.
mod urdf_errors;
// The wake strategies with a controller: predictive, phase-locked, triggered.
mod wake_modes;
