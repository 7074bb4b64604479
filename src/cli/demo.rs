//! `servoloop demo`'s arguments.

use super::adapters::Interface;
use super::args::SimRobotArgs;
use crate::config::LoopMode;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug, Clone, PartialEq)]
pub struct DemoArgs {
    /// A built-in scenario (tour, line, circle, tool_rotation, wrist_singularity, shoulder,
    /// joint_limit, timeout, garbage, ur5e_tour, panda_tour, iiwa14_tour) or a scenario
    /// file. Default: the configuration's `demo.scenario`, else tour.
    #[arg(long)]
    pub scenario: Option<String>,
    /// Daemon loop rate (Hz); overrides servo.rate_hz.
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// Daemon mode; overrides servo.mode.
    #[arg(long, value_enum)]
    pub mode: Option<LoopMode>,
    /// How ideal the simulated robot is.
    #[command(flatten)]
    pub robot_model: SimRobotArgs,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// No progress line on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Record the daemon's ticks here (`run --record`), then replay them and draw them
    /// (DIR/demo.svg); a replay that differs fails the demo.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Run the scenario through a robot interface instead of the simulator: its adapter
    /// and its emulated controller, with the interface's cycle, lag and stop rules (built
    /// with `--features egm` or `rsi`).
    #[arg(long, value_enum, conflicts_with_all = ["lag", "delay", "noise"])]
    pub interface: Option<Interface>,
}
