//! servoloop: a real-time Cartesian servo for industrial arms.
pub mod cli;
pub mod config;
pub mod contract;
pub mod daemon;
pub mod ipc;
pub mod kinematics;
pub mod servo;
pub mod solver;
pub mod sys;
pub mod tools;
