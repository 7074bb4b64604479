//! `servoloop replay`: the recorded inputs through the pure step, offline, and every
//! output compared with the recorded one bit for bit. Record on version A, replay on
//! version B: identical means B would have commanded exactly what A did.
//!
//! The step is a pure function of (state, inputs, now): the recording holds the inputs
//! and each tick's `now` (the wake-up for the obstacle table and the foreign-sample
//! count, the step's clock reading for the step), so the same state follows from the same
//! start. That start is the run's first tick: a recording that lacks it (the black box,
//! or a rotated run whose first file was removed) or has a gap (records the recorder
//! dropped) cannot be replayed bit for bit, and `replay` says so instead of comparing.

use crate::config::Config;
use crate::contract::JointRates;
use crate::recording::Recording;
use crate::recording::{HAS_JOG, HAS_JOINT_STATE, HAS_POSE, HAS_TWIST, TickRecord};
use crate::servo::step::{Inputs, Servo};

/// Why a recording cannot be replayed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplayError {
    #[error("the recording holds no tick")]
    Empty,
    #[error(
        "the recording starts at tick {0}, not at the run's first: the step's state at that \
         tick is not in it (a black box, or a rotated run whose first file is gone), so its \
         outputs cannot be compared bit for bit"
    )]
    NotFromStart(u64),
    #[error("ticks {from}..={to} are missing (dropped by the recorder or in a removed file)")]
    Gap { from: u64, to: u64 },
    #[error("tick {0} took an obstacle table that the recording does not hold")]
    MissingTable(u64),
}

/// The first tick whose output differs, field by field.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub tick: u64,
    /// (field, recorded, replayed), as text.
    pub fields: Vec<(String, String, String)>,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayReport {
    pub ticks: u64,
    pub differing: u64,
    pub first: Option<Difference>,
    /// The largest difference of a joint rate (rad/s) over all ticks.
    pub max_rate_difference: f64,
}

impl ReplayReport {
    pub fn identical(&self) -> bool {
        self.differing == 0
    }
}

impl std::fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.first {
            None => writeln!(f, "identical: {} ticks, every output bit for bit", self.ticks),
            Some(d) => {
                writeln!(f, "first difference at tick {}:", d.tick)?;
                for (name, a, b) in &d.fields {
                    writeln!(f, "  {name}: recorded {a}, replayed {b}")?;
                }
                writeln!(
                    f,
                    "{} of {} ticks differ; largest joint-rate difference {:.3e} rad/s",
                    self.differing, self.ticks, self.max_rate_difference
                )
            }
        }
    }
}

/// The recorded ticks are the run's from its first, without a gap.
pub fn check_complete(rec: &Recording) -> Result<(), ReplayError> {
    let first = rec.ticks.first().ok_or(ReplayError::Empty)?;
    if first.tick != 1 {
        return Err(ReplayError::NotFromStart(first.tick));
    }
    for w in rec.ticks.windows(2) {
        if w[1].tick != w[0].tick + 1 {
            return Err(ReplayError::Gap {
                from: w[0].tick + 1,
                to: w[1].tick - 1,
            });
        }
    }
    Ok(())
}

/// The configuration `rec` was recorded with (its metadata), validated as any file is.
pub fn recorded_config(rec: &Recording) -> Result<Config, crate::config::ConfigError> {
    let recorded = crate::config::RecordedConfig {
        raw_json: rec.meta.get("config_json").cloned().unwrap_or_default(),
        urdf: rec.meta.get("urdf").cloned(),
    };
    let file = rec
        .files
        .first()
        .map_or_else(String::new, |f| f.display().to_string());
    Config::from_recorded(&recorded, &format!("{file} (recorded configuration)"))
}

/// `servoloop replay`: the recording in `a.files` replayed with the `given` configuration,
/// else the recorded one; a file that ends early is said on `warn` and replayed as far as
/// it goes. An unreadable recording is a usage error, like an unreadable configuration.
pub fn command(
    a: &crate::cli::args::ReplayArgs,
    given: Option<&crate::config::ConfigSource>,
    warn: &mut impl std::io::Write,
) -> Result<ReplayReport, crate::cli::ToolError> {
    use crate::cli::UsageError;
    let rec = crate::recording::read(&a.files).map_err(|e| UsageError(e.to_string()))?;
    for (file, why) in &rec.cut_short {
        writeln!(
            warn,
            "servoloop: {} ends early ({why}): replaying what it holds",
            file.display()
        )?;
    }
    let config = match given {
        Some(source) => Config::load(source, &crate::config::Overrides::default())?,
        None => recorded_config(&rec)?,
    };
    Ok(replay(&rec, &config).map_err(|e| UsageError(e.to_string()))?)
}

/// Runs the step over `rec` with `config` and compares every output.
pub fn replay(rec: &Recording, config: &Config) -> Result<ReplayReport, ReplayError> {
    check_complete(rec)?;
    let mut servo = Servo::new(config);
    let mut report = ReplayReport {
        ticks: 0,
        differing: 0,
        first: None,
        max_rate_difference: 0.0,
    };
    for r in &rec.ticks {
        // The loop's order within a tick: the foreign samples and the table at the
        // wake-up, then the step at its own clock reading.
        servo.reject_foreign(r.foreign, r.wake_ns);
        if r.present & crate::recording::HAS_OBSTACLES != 0 {
            let t = rec.tables.get(&r.tick).ok_or(ReplayError::MissingTable(r.tick))?;
            let _ = servo.offer_obstacles(&t.table, r.wake_ns);
        }
        let out = servo.step(&inputs_of(r), r.input_ns);
        report.ticks += 1;
        let fields = differences(&r.rates, &out.rates);
        for i in 0..crate::contract::MAX_JOINTS {
            let d = (r.rates.velocity[i] - out.rates.velocity[i]).abs();
            if d > report.max_rate_difference || d.is_nan() {
                report.max_rate_difference = d;
            }
        }
        if !fields.is_empty() {
            report.differing += 1;
            report.first.get_or_insert(Difference { tick: r.tick, fields });
        }
    }
    Ok(report)
}

fn inputs_of(r: &TickRecord) -> Inputs {
    let has = |bit| r.present & bit != 0;
    Inputs {
        joint_state: has(HAS_JOINT_STATE).then_some(r.joint_state),
        twist: has(HAS_TWIST).then_some(r.twist),
        jog: has(HAS_JOG).then_some(r.jog),
        pose: has(HAS_POSE).then_some(r.pose),
    }
}

/// The fields of two messages that differ in a single bit, named.
pub fn differences(a: &JointRates, b: &JointRates) -> Vec<(String, String, String)> {
    let mut out = Vec::new();
    let mut u = |name: &str, x: u64, y: u64| {
        if x != y {
            out.push((name.to_string(), x.to_string(), y.to_string()));
        }
    };
    u("seq", a.seq, b.seq);
    u("stamp_ns", a.stamp_ns, b.stamp_ns);
    u("joint_state_seq", a.joint_state_seq, b.joint_state_seq);
    u(
        "joint_state_stamp_ns",
        a.joint_state_stamp_ns,
        b.joint_state_stamp_ns,
    );
    u("command_seq", a.command_seq, b.command_seq);
    u("dof", a.dof.into(), b.dof.into());
    u("status", a.status.into(), b.status.into());
    u("flags", a.flags.into(), b.flags.into());
    let mut f = |name: String, x: f64, y: f64| {
        if x.to_bits() != y.to_bits() {
            out.push((name, format!("{x:e}"), format!("{y:e}")));
        }
    };
    for i in 0..crate::contract::MAX_JOINTS {
        f(format!("velocity[{i}]"), a.velocity[i], b.velocity[i]);
    }
    f("sigma_min".into(), a.sigma_min, b.sigma_min);
    f("damping".into(), a.damping, b.damping);
    f("scale".into(), a.scale, b.scale);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(ticks: &[u64]) -> Recording {
        Recording {
            ticks: ticks
                .iter()
                .map(|&tick| TickRecord {
                    tick,
                    ..TickRecord::default()
                })
                .collect(),
            ..Recording::default()
        }
    }

    #[test]
    fn a_recording_must_start_at_the_first_tick_and_have_no_gap() {
        assert_eq!(check_complete(&rec(&[])), Err(ReplayError::Empty));
        assert_eq!(check_complete(&rec(&[5, 6])), Err(ReplayError::NotFromStart(5)));
        assert_eq!(
            check_complete(&rec(&[1, 2, 5])),
            Err(ReplayError::Gap { from: 3, to: 4 })
        );
        assert_eq!(check_complete(&rec(&[1, 2, 3])), Ok(()));
    }

    #[test]
    fn a_difference_in_the_last_bit_of_a_rate_is_named() {
        let a = JointRates::default();
        let mut b = a;
        b.velocity[2] = f64::from_bits(1);
        b.status = 3;
        let d = differences(&a, &b);
        assert_eq!(
            d.iter().map(|x| x.0.as_str()).collect::<Vec<_>>(),
            ["status", "velocity[2]"]
        );
        assert!(differences(&a, &a).is_empty());
        // -0.0 and 0.0 are different bits: a replay reports it.
        b = a;
        b.damping = -0.0;
        assert_eq!(differences(&a, &b).len(), 1);
    }
}
