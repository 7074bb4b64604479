//! The flight recorder: one fixed-size [`TickRecord`] per tick, pushed by the loop into a
//! pre-allocated single-producer ring (`rtrb`: wait-free, no allocation, no system call
//! after creation) and drained by the recorder thread ([`thread`]) at normal priority,
//! which writes MCAP files ([`file`], [`messages`]) or keeps the last seconds in memory as
//! a black box ([`blackbox`]).
//!
//! A record holds what the step took and what it gave: the inputs received that tick
//! (joint state, each command kind, the number of foreign command samples, whether an
//! obstacle table came; the table itself goes through a second, small ring), the clock
//! readings of the tick (wake-up, the step's `now`, after the step, after the send), and
//! the published [`JointRates`]. That is enough for `replay` to run the pure step again
//! and compare its outputs bit for bit, and for the plots.
//!
//! When a ring is full the record is dropped and counted ([`RecordTx::dropped`]), in the
//! status and in the file; the loop never waits for the recorder.

pub mod blackbox;
pub mod file;
pub mod messages;
pub mod schemas;
pub mod thread;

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

/// Records in the tick ring: half a second at `rate_hz` (at least 1024), rounded up to a
/// power of two. The recorder drains every few milliseconds; half a second covers a
/// recorder thread that a busy machine or a slow disk holds up that long.
pub fn ring_capacity(rate_hz: f64) -> usize {
    ((rate_hz * 0.5).ceil() as usize).max(1024).next_power_of_two()
}

/// Obstacle tables in flight: a perception node publishes tens per second.
pub const TABLE_RING: usize = 64;

/// The loop's end of the rings.
pub struct RecordTx {
    ticks: rtrb::Producer<TickRecord>,
    tables: rtrb::Producer<TableRecord>,
    /// Tick records (or tables) dropped because a ring was full.
    dropped: u64,
}

/// The recorder thread's end.
pub struct RecordRx {
    pub ticks: rtrb::Consumer<TickRecord>,
    pub tables: rtrb::Consumer<TableRecord>,
}

/// Both ends, allocated now (the only allocation of the recorder on the loop's side).
pub fn rings(rate_hz: f64) -> (RecordTx, RecordRx) {
    let (ticks, tick_rx) = rtrb::RingBuffer::new(ring_capacity(rate_hz));
    let (tables, table_rx) = rtrb::RingBuffer::new(TABLE_RING);
    (
        RecordTx {
            ticks,
            tables,
            dropped: 0,
        },
        RecordRx {
            ticks: tick_rx,
            tables: table_rx,
        },
    )
}

impl RecordTx {
    /// Pushes one tick's record (and its obstacle table, if one came); a full ring drops
    /// it and counts it. Wait-free: two atomic loads, a copy and a store.
    #[inline]
    pub fn push(&mut self, mut record: TickRecord, table: Option<&ObstacleTable>) {
        if let Some(table) = table {
            let r = TableRecord {
                tick: record.tick,
                table: *table,
            };
            if self.tables.push(r).is_err() {
                self.dropped += 1;
            }
        }
        record.dropped_before = self.dropped;
        if self.ticks.push(record).is_err() {
            self.dropped += 1;
        }
    }

    /// Records and tables dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The black box's length without `--black-box-seconds` (s).
pub const DEFAULT_BLACK_BOX_SECONDS: f64 = 10.0;

/// Where black boxes go without `--black-box-dir`: `$XDG_STATE_HOME/servoloop`, else
/// `$HOME/.local/state/servoloop` (the XDG place for what a program leaves behind to look
/// at later), else `/tmp/servoloop`.
pub fn default_black_box_dir() -> std::path::PathBuf {
    let env = |k| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(std::path::PathBuf::from)
    };
    env("XDG_STATE_HOME")
        .map(|d| d.join("servoloop"))
        .or_else(|| env("HOME").map(|h| h.join(".local/state/servoloop")))
        .unwrap_or_else(|| std::path::PathBuf::from("/tmp/servoloop"))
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

/// The status codes that make the black box write what it holds when one is first entered
/// (from a tick not in one of them): the robot's state unknown, garbage on an input, two
/// command sources fighting, the collision damper limiting the motion.
pub fn is_fault(status: u32) -> bool {
    use crate::contract::StatusCode as S;
    [
        S::StaleJointState,
        S::InvalidInput,
        S::SourceConflict,
        S::CollisionLimited,
    ]
    .iter()
    .any(|&c| c as u32 == status)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_ring_drops_and_counts_without_blocking() {
        let (mut tx, mut rx) = rings(1.0);
        let cap = ring_capacity(1.0);
        assert_eq!(cap, 1024);
        for t in 1..=(cap as u64 + 10) {
            tx.push(
                TickRecord {
                    tick: t,
                    ..TickRecord::default()
                },
                None,
            );
        }
        assert_eq!(tx.dropped(), 10);
        let first = rx.ticks.pop().unwrap();
        assert_eq!((first.tick, first.dropped_before), (1, 0));
        // Space again: the next record carries the count of those dropped before it.
        tx.push(
            TickRecord {
                tick: 5000,
                ..TickRecord::default()
            },
            None,
        );
        let mut last = first;
        while let Ok(r) = rx.ticks.pop() {
            last = r;
        }
        assert_eq!((last.tick, last.dropped_before), (5000, 10));
    }

    #[test]
    fn a_record_is_592_bytes_every_contract_message_whole() {
        // 56 bytes of tick, times and counts, then JointState 152, TwistCommand 72,
        // JointJogCommand 88, PoseCommand 80, JointRates 144: what a push copies.
        assert_eq!(std::mem::size_of::<TickRecord>(), 592);
    }

    #[test]
    fn the_ring_holds_half_a_second_at_the_loop_rate() {
        assert_eq!(ring_capacity(1000.0), 1024);
        assert_eq!(ring_capacity(10_000.0), 8192);
        assert!(ring_capacity(10_000.0) as f64 >= 10_000.0 * 0.5);
    }

    #[test]
    fn entering_a_stale_state_or_a_conflict_is_a_fault_limits_are_not() {
        use crate::contract::StatusCode as S;
        assert!(is_fault(S::StaleJointState as u32));
        assert!(is_fault(S::InvalidInput as u32));
        assert!(is_fault(S::SourceConflict as u32));
        assert!(is_fault(S::CollisionLimited as u32));
        for c in [
            S::Ok,
            S::Damped,
            S::Scaled,
            S::JointLimit,
            S::CommandTimeout,
            S::NoCommand,
            S::Arrived,
        ] {
            assert!(!is_fault(c as u32), "{c:?}");
        }
    }
}
