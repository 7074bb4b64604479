//! The flight recorder's loop side: the pre-allocated single-producer rings
//! (`rtrb`: wait-free, no allocation, no system call after creation) that carry one
//! [`TickRecord`] per tick to the recorder thread ([`thread`]), which writes MCAP files
//! (`crate::recording`) or keeps the last seconds in memory as a black box ([`blackbox`]).
//!
//! When a ring is full the record is dropped and counted ([`RecordTx::dropped`]), in the
//! status and in the file; the loop never waits for the recorder.

pub mod blackbox;
pub mod dump;
pub mod thread;

use crate::contract::ObstacleTable;
pub use crate::recording::{TableRecord, TickRecord};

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
