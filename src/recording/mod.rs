//! The flight recording's format, shared by the daemon's recorder and the tools that read
//! recordings back (`replay`, `plot`, `demo`): one fixed-size [`TickRecord`] per tick, the
//! MCAP channels and their schemas ([`schemas`]), a record's encoding ([`messages`]), the
//! files and their rotation ([`file`]), and recordings read back ([`reader`]).
//!
//! A record holds what the step took and what it gave: the inputs received that tick
//! (joint state, each command kind, the number of foreign command samples, whether an
//! obstacle table came; the table itself goes through a second, small ring), the clock
//! readings of the tick (wake-up, the step's `now`, after the step, after the send), and
//! the published [`JointRates`]. That is enough for `replay` to run the pure step again
//! and compare its outputs bit for bit, and for the plots.

pub mod file;
pub mod messages;
pub mod reader;
pub mod schemas;

pub use reader::{Recording, RecordingError, files, read};

use crate::contract::{JointJogCommand, JointRates, JointState, ObstacleTable, PoseCommand, TwistCommand};
use crate::servo::step::Inputs;

/// [`TickRecord::present`]: which inputs arrived this tick.
pub const HAS_JOINT_STATE: u32 = 1;
pub const HAS_TWIST: u32 = 1 << 1;
pub const HAS_JOG: u32 = 1 << 2;
pub const HAS_POSE: u32 = 1 << 3;
/// An obstacle table was offered to the servo this tick (its record is in the table ring).
pub const HAS_OBSTACLES: u32 = 1 << 4;

/// One tick as the loop saw it. `repr(C)` and `Copy`: pushed by value into the ring.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct TickRecord {
    /// The step's tick count after this tick (1 for the first tick of a run).
    pub tick: u64,
    /// CLOCK_MONOTONIC (ns): the wake-up (the obstacle table's `now`), the step's `now`
    /// (taken after the inputs), after the step, after the send and notify.
    pub wake_ns: u64,
    pub input_ns: u64,
    pub output_ns: u64,
    pub sent_ns: u64,
    /// `HAS_*` bits.
    pub present: u32,
    /// Command samples from a publisher not in control (`Servo::reject_foreign`).
    pub foreign: u32,
    /// Records dropped before this one (the ring was full), cumulative.
    pub dropped_before: u64,
    pub joint_state: JointState,
    pub twist: TwistCommand,
    pub jog: JointJogCommand,
    pub pose: PoseCommand,
    /// What the step published.
    pub rates: JointRates,
}

impl TickRecord {
    /// The tick's record: what the step took (`inputs`, the `foreign` samples, whether a
    /// table was offered) and gave (`rates`), at the tick's four clock readings (wake-up,
    /// the step's now, after the step, after the send).
    #[inline]
    pub fn of(
        inputs: &Inputs,
        foreign: u32,
        table: bool,
        rates: &JointRates,
        tick: u64,
        times: [u64; 4],
    ) -> Self {
        let bit = |on: bool, bit: u32| if on { bit } else { 0 };
        let present = bit(inputs.joint_state.is_some(), HAS_JOINT_STATE)
            | bit(inputs.twist.is_some(), HAS_TWIST)
            | bit(inputs.jog.is_some(), HAS_JOG)
            | bit(inputs.pose.is_some(), HAS_POSE)
            | bit(table, HAS_OBSTACLES);
        Self {
            tick,
            wake_ns: times[0],
            input_ns: times[1],
            output_ns: times[2],
            sent_ns: times[3],
            present,
            foreign,
            dropped_before: 0,
            joint_state: inputs.joint_state.unwrap_or_default(),
            twist: inputs.twist.unwrap_or_default(),
            jog: inputs.jog.unwrap_or_default(),
            pose: inputs.pose.unwrap_or_default(),
            rates: *rates,
        }
    }
}

/// An obstacle table and the tick that took it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TableRecord {
    pub tick: u64,
    pub table: ObstacleTable,
}

/// The run's metadata in every file: what `replay` rebuilds the configuration from, what
/// the tools name the joints by, and how to turn the daemon's clock into wall time.
pub fn run_metadata(
    config: &crate::config::Config,
    prefix: &str,
) -> std::collections::BTreeMap<String, String> {
    let now_mono = crate::sys::clock::monotonic_ns();
    let now_wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let recorded = config.recorded();
    let mut m = std::collections::BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    put("servoloop_version", env!("CARGO_PKG_VERSION").into());
    put("contract_version", crate::contract::CONTRACT_VERSION.to_string());
    put("robot", config.robot().name.clone());
    put("iceoryx_prefix", prefix.into());
    put("rate_hz", config.servo().rate_hz.to_string());
    put("mode", config.servo().mode.as_str().into());
    put("dof", config.robot().dof().to_string());
    put(
        "joint_names",
        serde_json::to_string(&config.robot().joint_names).unwrap_or_default(),
    );
    put("config_source", config.source().into());
    put("config_json", recorded.raw_json.clone());
    if let Some(urdf) = &recorded.urdf {
        put("urdf", urdf.clone());
    }
    put("clock", "CLOCK_MONOTONIC".into());
    // Add to a log time (ns) for UNIX time (ns).
    put(
        "wall_minus_monotonic_ns",
        (now_wall as i128 - now_mono as i128).to_string(),
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_is_592_bytes_every_contract_message_whole() {
        // 56 bytes of tick, times and counts, then JointState 152, TwistCommand 72,
        // JointJogCommand 88, PoseCommand 80, JointRates 144: what a push copies.
        assert_eq!(std::mem::size_of::<TickRecord>(), 592);
    }
}
