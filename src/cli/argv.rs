//! Typed arguments -> the argv that `servoloop` parses back into the same value. The
//! only place a flag of a spawned subcommand is spelled as a string; a test parses every
//! rendering back with `Cli::try_parse_from` and compares, so a renamed flag fails there,
//! not at run time in a child.

use super::args::{
    AdapterArgs, BenchPongArgs, BridgeArgs, EgmArgs, EmulateEgmArgs, EmulateRsiArgs, IpcArgs, RsiArgs,
    RunArgs, SimArgs, SimRobotArgs,
};
use crate::config::ConfigSource;

/// A subcommand this binary starts as a child of itself.
pub trait ChildArgs {
    /// The subcommand's name.
    const SUBCOMMAND: &'static str;
    /// Its options, in any order clap accepts.
    fn push_options(&self, argv: &mut Vec<String>);
}

/// `[--config FILE | --urdf FILE [--base-link L] [--tip-link L]] SUBCOMMAND OPTIONS...`
/// (without the program name).
pub fn argv<A: ChildArgs>(source: &ConfigSource, args: &A) -> Vec<String> {
    let mut argv = Vec::new();
    opt(&mut argv, "--config", source.config.as_ref().map(|c| c.display()));
    opt(&mut argv, "--urdf", source.urdf.as_ref().map(|c| c.display()));
    opt(&mut argv, "--base-link", source.base_link.as_ref());
    opt(&mut argv, "--tip-link", source.tip_link.as_ref());
    argv.push(A::SUBCOMMAND.into());
    args.push_options(&mut argv);
    argv
}

fn opt(argv: &mut Vec<String>, flag: &str, value: Option<impl ToString>) {
    if let Some(v) = value {
        argv.push(flag.into());
        argv.push(v.to_string());
    }
}

fn flag(argv: &mut Vec<String>, flag: &str, on: bool) {
    if on {
        argv.push(flag.into());
    }
}

/// `a,b,c` (Rust's float formatting round-trips exactly).
fn list<T: ToString>(values: &[T]) -> String {
    values.iter().map(T::to_string).collect::<Vec<_>>().join(",")
}

impl IpcArgs {
    fn push_options(&self, argv: &mut Vec<String>) {
        opt(argv, "--robot", self.robot.as_ref());
        opt(argv, "--iceoryx-prefix", self.iceoryx_prefix.as_ref());
    }
}

impl SimRobotArgs {
    fn push_options(&self, argv: &mut Vec<String>) {
        opt(argv, "--lag", Some(self.lag));
        opt(argv, "--delay", Some(self.delay));
        opt(argv, "--noise", Some(self.noise));
    }
}

impl ChildArgs for RunArgs {
    const SUBCOMMAND: &'static str = "run";
    fn push_options(&self, argv: &mut Vec<String>) {
        self.ipc.push_options(argv);
        opt(argv, "--rate", self.rate);
        opt(argv, "--mode", self.mode);
        flag(argv, "--phase-lock", self.phase_lock);
        flag(argv, "--no-phase-lock", self.no_phase_lock);
        opt(argv, "--max-spin", self.max_spin);
        opt(argv, "--duration", self.duration);
        opt(argv, "--summary-interval", Some(self.summary_interval));
        opt(argv, "--fifo-priority", self.fifo_priority);
        opt(argv, "--cpu", (!self.cpu.is_empty()).then(|| list(&self.cpu)));
        flag(argv, "--no-mlock", self.no_mlock);
        flag(argv, "--strict-rt", self.strict_rt);
        opt(
            argv,
            "--histogram-dir",
            self.histogram_dir.as_ref().map(|p| p.display()),
        );
        opt(
            argv,
            "--histogram-log-max-bytes",
            Some(self.histogram_log_max_bytes),
        );
        let r = &self.recording;
        opt(argv, "--record", r.record.as_ref().map(|p| p.display()));
        opt(argv, "--record-file-bytes", Some(r.record_file_bytes));
        opt(argv, "--record-max-bytes", Some(r.record_max_bytes));
        opt(argv, "--black-box-seconds", Some(r.black_box_seconds));
        opt(
            argv,
            "--black-box-dir",
            r.black_box_dir.as_ref().map(|p| p.display()),
        );
    }
}

impl ChildArgs for SimArgs {
    const SUBCOMMAND: &'static str = "sim";
    fn push_options(&self, argv: &mut Vec<String>) {
        self.ipc.push_options(argv);
        opt(argv, "--rate", Some(self.rate));
        flag(argv, "--on-rates", self.on_rates);
        opt(argv, "--spin-us", Some(self.spin_us));
        opt(argv, "--cycle-spin-us", Some(self.cycle_spin_us));
        self.robot_model.push_options(argv);
        opt(argv, "--initial", self.initial.as_deref().map(list));
        opt(argv, "--duration", self.duration);
        flag(argv, "--summary-json", self.summary_json);
        opt(
            argv,
            "--limits",
            self.limits.map(|l| match l {
                super::args::SimLimits::Franka => "franka",
            }),
        );
        opt(argv, "--seed", Some(self.seed));
        opt(
            argv,
            "--histogram-dir",
            self.histogram_dir.as_ref().map(|p| p.display()),
        );
        opt(argv, "--cpu", self.cpu);
        opt(argv, "--fifo-priority", self.fifo_priority);
    }
}

impl ChildArgs for BenchPongArgs {
    const SUBCOMMAND: &'static str = "bench-pong";
    fn push_options(&self, argv: &mut Vec<String>) {
        opt(argv, "--iceoryx-prefix", self.iceoryx_prefix.as_ref());
        flag(argv, "--polling", self.polling);
        opt(argv, "--udp", self.udp);
        opt(argv, "--relay", self.relay.as_ref());
        opt(argv, "--zenoh", self.zenoh.as_ref());
        opt(argv, "--cpu", self.cpu);
        opt(argv, "--fifo-priority", self.fifo_priority);
    }
}

impl ChildArgs for BridgeArgs {
    const SUBCOMMAND: &'static str = "bridge";
    fn push_options(&self, argv: &mut Vec<String>) {
        for r in &self.robots {
            opt(argv, "--robot", Some(r));
        }
        opt(argv, "--iceoryx-prefix", self.iceoryx_prefix.as_ref());
        for e in &self.connect {
            opt(argv, "--connect", Some(e));
        }
        for e in &self.listen {
            opt(argv, "--listen", Some(e));
        }
        opt(
            argv,
            "--zenoh-config",
            self.zenoh_config.as_ref().map(|p| p.display()),
        );
        opt(argv, "--decimate", Some(self.decimate));
        flag(argv, "--accept-commands", self.accept_commands);
        flag(argv, "--insecure", self.insecure);
        opt(argv, "--max-command-age", Some(self.max_command_age));
        opt(argv, "--max-command-rate", Some(self.max_command_rate));
        opt(argv, "--stats-interval", Some(self.stats_interval));
        opt(argv, "--duration", self.duration);
        opt(argv, "--nice", Some(self.nice));
        opt(argv, "--cpu", (!self.cpu.is_empty()).then(|| list(&self.cpu)));
        let r = &self.ros2;
        flag(argv, "--ros2", r.ros2);
        opt(argv, "--ros-domain", Some(r.ros_domain));
        opt(argv, "--ros-namespace", Some(&r.ros_namespace));
        opt(argv, "--ros-node-name", Some(&r.ros_node_name));
        opt(argv, "--ros-twist-topic", Some(&r.ros_twist_topic));
        opt(argv, "--ros-jog-topic", Some(&r.ros_jog_topic));
        opt(argv, "--ros-pose-topic", Some(&r.ros_pose_topic));
        opt(argv, "--ros-status-topic", Some(&r.ros_status_topic));
        opt(argv, "--ros-rates-topic", Some(&r.ros_rates_topic));
        opt(
            argv,
            "--ros-rates-joints",
            (!r.ros_rates_joints.is_empty()).then(|| list(&r.ros_rates_joints)),
        );
        opt(argv, "--ros-joint-states-topic", Some(&r.ros_joint_states_topic));
        flag(argv, "--ros-joint-states", r.ros_joint_states);
        opt(argv, "--ros-base-frame", r.ros_base_frame.as_ref());
        opt(argv, "--ros-tool-frame", r.ros_tool_frame.as_ref());
    }
}

impl AdapterArgs {
    fn push_options(&self, argv: &mut Vec<String>) {
        self.ipc.push_options(argv);
        opt(argv, "--listen", self.listen);
        opt(argv, "--controller", self.controller);
        opt(argv, "--session-timeout", self.session_timeout);
        opt(argv, "--answer-timeout", self.answer_timeout);
        opt(argv, "--answer-spin", self.answer_spin);
        opt(argv, "--duration", self.duration);
        opt(argv, "--cpu", self.rt.cpu);
        opt(argv, "--fifo-priority", self.rt.fifo_priority);
    }
}

impl ChildArgs for EgmArgs {
    const SUBCOMMAND: &'static str = "egm";
    fn push_options(&self, argv: &mut Vec<String>) {
        self.adapter.push_options(argv);
        opt(argv, "--cycle", Some(self.cycle));
    }
}

/// `emulate egm ...`: the subcommand is `emulate`, its own subcommand the first option.
impl ChildArgs for EmulateEgmArgs {
    const SUBCOMMAND: &'static str = "emulate";
    fn push_options(&self, argv: &mut Vec<String>) {
        argv.push("egm".into());
        opt(argv, "--target", Some(self.target));
        opt(argv, "--cycle", Some(self.cycle));
        opt(argv, "--initial", self.initial.as_deref().map(list));
        opt(argv, "--dead-time", Some(self.dead_time));
        opt(argv, "--time-constant", Some(self.time_constant));
        opt(argv, "--comm-timeout", Some(self.comm_timeout));
        opt(
            argv,
            "--max-position-deviation",
            Some(self.max_position_deviation),
        );
        opt(argv, "--duration", self.duration);
        opt(argv, "--cpu", self.rt.cpu);
        opt(argv, "--fifo-priority", self.rt.fifo_priority);
    }
}

impl ChildArgs for EmulateRsiArgs {
    const SUBCOMMAND: &'static str = "emulate";
    fn push_options(&self, argv: &mut Vec<String>) {
        argv.push("rsi".into());
        opt(argv, "--target", Some(self.target));
        opt(argv, "--cycle", Some(self.cycle));
        opt(argv, "--initial", self.initial.as_deref().map(list));
        opt(argv, "--dead-time", Some(self.dead_time));
        opt(argv, "--time-constant", Some(self.time_constant));
        opt(argv, "--timeout", Some(self.timeout));
        opt(argv, "--duration", self.duration);
        opt(argv, "--cpu", self.rt.cpu);
        opt(argv, "--fifo-priority", self.rt.fifo_priority);
    }
}

impl ChildArgs for RsiArgs {
    const SUBCOMMAND: &'static str = "rsi";
    fn push_options(&self, argv: &mut Vec<String>) {
        self.adapter.push_options(argv);
        opt(argv, "--cycle", Some(self.cycle));
    }
}
