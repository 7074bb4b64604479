//! The command line: [`args`] (the clap types), [`argv`] (their rendering, for the
//! children this binary starts), and here the step from parsed arguments to the
//! overrides, daemon options and validated [`Config`] the library runs with (the tools'
//! own options are built by the tools: `SimOptions::new`, `SendCommand::new`). It sits
//! below `tools` (which spawn children with these types) and above `daemon`. `main.rs`
//! only dispatches.
//!
//! Exit codes: 0 success, 1 runtime failure, 2 bad configuration or arguments. Every
//! argument error is found before any child process starts: clap checks values at parse
//! time, and overrides go through `config`'s validation before `demo` or `bench` spawn.

pub mod adapters;
pub mod args;
pub mod argv;
pub mod demo;
mod parse;
pub mod recording;
pub mod ros2;

use crate::config::{Config, ConfigError, ConfigSource, Overrides};
use crate::daemon::DaemonOptions;
use crate::daemon::record::thread::RecorderMode;
use crate::kinematics::{JointVec, joint_vec};
use crate::recording::file::Rotation;
use args::{IpcArgs, RunArgs};

use std::time::Duration;

/// A usage error found after clap (it needs the configuration): reported like clap's
/// own, exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

impl UsageError {
    /// A command or option whose cargo feature this build lacks.
    pub fn not_built(what: &str, feature: &str) -> Self {
        Self(format!(
            "{what}: this servoloop was built without it: cargo build --release --features {feature}"
        ))
    }
}

/// Why a subcommand's library entry point failed. Usage and configuration errors keep
/// their kind, because `main` maps them to exit code 2; every other failure exits 1.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    #[error(transparent)]
    Usage(#[from] UsageError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    RealTime(#[from] crate::sys::rt::RtError),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// A runtime failure of the step the entry point names.
    #[error("{what}: {source}")]
    Failed {
        what: String,
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl ToolError {
    /// `source` as the runtime failure of `what`.
    pub fn failed<E: std::error::Error + Send + Sync + 'static>(what: &str) -> impl FnOnce(E) -> Self + '_ {
        move |e| Self::Failed {
            what: what.to_string(),
            source: Box::new(e),
        }
    }
}

/// A joint list of the robot's length (`--initial`, `--jog`, `--joints`).
pub fn joint_list(flag: &str, values: &[f64], dof: usize) -> Result<JointVec, UsageError> {
    if values.len() != dof {
        return Err(UsageError(format!(
            "--{flag}: expected {dof} values (one per joint), got {}",
            values.len()
        )));
    }
    Ok(joint_vec(values))
}

/// `analyze`'s inputs, checked by the daemon's own rules before anything is computed: a
/// tool never computes rates for an input the daemon would reject.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalyzeInputs {
    pub q: JointVec,
    pub twist: Option<crate::kinematics::Twist>,
    pub wrench: Option<crate::kinematics::Wrench>,
}

impl args::AnalyzeArgs {
    /// The joints, twist and wrench, or the flag at fault and the rule it breaks.
    pub fn inputs(&self, config: &Config) -> Result<AnalyzeInputs, UsageError> {
        use crate::kinematics::{Twist, Wrench};
        let q = joint_list("joints", &self.joints, config.robot().dof())?;
        let twist = self.twist.map(|v| Twist::from_column_slice(&v));
        let wrench = self.wrench.map(|v| Wrench::from_column_slice(&v));
        if let Err((channel, reason)) =
            crate::servo::step::Servo::new(config).check_user_input(&q, twist.as_ref())
        {
            let (flag, limits) = match channel {
                crate::contract::Channel::Twist => {
                    ("--twist", "servo.input.max_linear_speed and max_angular_speed")
                }
                _ => ("--joints", "the joints' position limits"),
            };
            return Err(UsageError(format!(
                "{flag}: the daemon would reject this input: {} ({reason}; see {limits})",
                reason.name()
            )));
        }
        if wrench.is_some_and(|w| !w.iter().all(|x| x.is_finite())) {
            return Err(UsageError("--wrench: every value must be finite".into()));
        }
        Ok(AnalyzeInputs { q, twist, wrench })
    }
}

impl args::BenchArgs {
    /// The daemon's configuration as the bench runs it: its rate, mode, phase lock and
    /// priority.
    pub fn overrides(&self) -> Overrides {
        Overrides {
            rate_hz: Some(self.rate),
            mode: Some(self.mode),
            phase_lock: self.phase_lock,
            no_phase_lock: self.no_phase_lock,
            fifo_priority: self.fifo_priority,
            ..Overrides::default()
        }
    }
}

impl args::DemoArgs {
    /// The daemon's configuration as the demo runs it: its rate and mode when given.
    pub fn overrides(&self) -> Overrides {
        Overrides {
            rate_hz: self.rate,
            mode: self.mode,
            ..Overrides::default()
        }
    }
}

fn seconds(s: f64) -> Duration {
    Duration::from_secs_f64(s)
}

impl IpcArgs {
    /// The overrides every IPC subcommand applies: the robot name.
    pub fn overrides(&self) -> Overrides {
        Overrides {
            robot_name: self.robot.clone(),
            ..Overrides::default()
        }
    }

    /// The configuration, with `--robot` applied (so `sim --robot r2` and `run --robot r2`
    /// talk on the same services).
    pub fn load_config(&self, source: &ConfigSource) -> Result<Config, ConfigError> {
        Config::load(source, &self.overrides())
    }
}

/// The black box's largest window, in ticks: 2^20 (621 MB).
pub const MAX_BLACK_BOX_RECORDS: u64 = 1 << 20;

impl RunArgs {
    /// Every configuration key `run` overrides.
    pub fn overrides(&self) -> Overrides {
        Overrides {
            rate_hz: self.rate,
            mode: self.mode,
            phase_lock: self.phase_lock,
            no_phase_lock: self.no_phase_lock,
            max_spin: self.max_spin,
            fifo_priority: self.fifo_priority,
            cpus: (!self.cpu.is_empty()).then(|| self.cpu.iter().map(|&c| c as i64).collect()),
            no_mlock: self.no_mlock,
            strict_rt: self.strict_rt,
            ..self.ipc.overrides()
        }
    }

    pub fn daemon_options(&self) -> DaemonOptions {
        DaemonOptions {
            prefix: self.ipc.iceoryx_prefix.clone(),
            duration: self.duration.map(seconds),
            summary_interval: Some(seconds(self.summary_interval)).filter(|d| !d.is_zero()),
            histogram_dir: self.histogram_dir.clone(),
            histogram_log_max_bytes: self.histogram_log_max_bytes,
            recorder: self.recorder_mode(),
        }
    }

    /// What the flight recorder does with these flags.
    pub fn recorder_mode(&self) -> Option<RecorderMode> {
        let r = &self.recording;
        match &r.record {
            Some(dir) => Some(RecorderMode::Files(Rotation {
                dir: dir.clone(),
                file_max_bytes: r.record_file_bytes,
                total_max_bytes: r.record_max_bytes,
                prefix: "servoloop-".into(),
            })),
            None if r.black_box_seconds > 0.0 => Some(RecorderMode::BlackBox {
                seconds: r.black_box_seconds,
                dir: r
                    .black_box_dir
                    .clone()
                    .unwrap_or_else(crate::daemon::record::default_black_box_dir),
            }),
            None => None,
        }
    }

    /// The black box at the loop's rate fits in memory: at most
    /// [`MAX_BLACK_BOX_RECORDS`] records (592 bytes each, allocated and locked at start).
    pub fn validate_for_rate(&self, rate_hz: f64) -> Result<(), UsageError> {
        let r = &self.recording;
        let records = (r.black_box_seconds * rate_hz).ceil();
        if r.record.is_none() && records > MAX_BLACK_BOX_RECORDS as f64 {
            return Err(UsageError(format!(
                "--black-box-seconds {} at {rate_hz} Hz keeps {records} ticks in memory ({:.0} MB): \
                 at most {MAX_BLACK_BOX_RECORDS}; use --record DIR for longer",
                r.black_box_seconds,
                records * std::mem::size_of::<crate::recording::TickRecord>() as f64 / 1e6
            )));
        }
        Ok(())
    }

    /// The checks between flags that clap does not make.
    pub fn validate(&self) -> Result<(), UsageError> {
        let r = &self.recording;
        if r.record.is_some() && r.record_max_bytes < 2 * r.record_file_bytes {
            return Err(UsageError(format!(
                "--record-max-bytes {} is less than twice --record-file-bytes {}: the file \
                 being written and the one before it must fit",
                r.record_max_bytes, r.record_file_bytes
            )));
        }
        // The recorder's directory, when it exists already: one another user made or can
        // write into is refused now rather than at the first write (a missing one is
        // made, and checked, when the recorder first writes).
        let dir = match self.recorder_mode() {
            Some(RecorderMode::Files(rot)) => Some(rot.dir),
            Some(RecorderMode::BlackBox { dir, .. }) => Some(dir),
            None => None,
        };
        if let Some(dir) = dir.filter(|d| d.symlink_metadata().is_ok()) {
            crate::sys::files::trusted_dir(&dir)
                .map_err(|why| UsageError(format!("the recorder's directory {why}")))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A build without a feature names the command and the cargo line that adds it (what
    /// `bridge` prints in a build without `zenoh`, which exits 2 as every usage error).
    #[test]
    fn a_command_not_built_says_how_to_build_it() {
        let e = UsageError::not_built("bridge", "zenoh").to_string();
        assert!(e.starts_with("bridge: "), "{e}");
        assert!(e.contains("cargo build --release --features zenoh"), "{e}");
    }
}
