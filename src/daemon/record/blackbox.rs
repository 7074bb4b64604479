//! The black box: the last N seconds of tick records in memory (allocated once, at
//! start), written to an MCAP file when the status first enters a fault, on SIGUSR1, and
//! at exit after a fault. [`Window`] and [`Trigger`] are pure; the thread writes.

use super::{TableRecord, TickRecord, is_fault};

/// The newest `capacity` tick records, oldest overwritten, and the obstacle tables taken
/// meanwhile.
pub struct Window {
    ticks: Vec<TickRecord>,
    /// Next slot to write.
    head: usize,
    full: bool,
    tables: std::collections::VecDeque<TableRecord>,
}

/// Tables kept with the window: a table replaces the one before it, so the newest few
/// describe the cell of the whole window.
const TABLES_KEPT: usize = 64;

impl Window {
    /// Room for `capacity` records (at least one), allocated now.
    pub fn new(capacity: usize) -> Self {
        Self {
            ticks: vec![TickRecord::default(); capacity.max(1)],
            head: 0,
            full: false,
            tables: std::collections::VecDeque::with_capacity(TABLES_KEPT),
        }
    }

    pub fn push(&mut self, r: &TickRecord) {
        self.ticks[self.head] = *r;
        self.head = (self.head + 1) % self.ticks.len();
        self.full |= self.head == 0;
    }

    pub fn push_table(&mut self, t: &TableRecord) {
        if self.tables.len() == TABLES_KEPT {
            self.tables.pop_front();
        }
        self.tables.push_back(*t);
    }

    pub fn len(&self) -> usize {
        if self.full { self.ticks.len() } else { self.head }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The records, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &TickRecord> {
        let (newer, older) = self.ticks.split_at(self.head);
        let older = if self.full { older } else { &[][..] };
        older.iter().chain(newer.iter())
    }

    /// The tables taken at or after `tick`.
    pub fn tables_since(&self, tick: u64) -> impl Iterator<Item = &TableRecord> {
        self.tables.iter().filter(move |t| t.tick >= tick)
    }
}

/// Why the black box was written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reason {
    /// The status entered a fault at this tick.
    Fault { tick: u64, status: u32 },
    /// SIGUSR1.
    Signal,
}

impl Reason {
    pub fn describe(self) -> String {
        match self {
            Reason::Fault { tick, status } => {
                let name = crate::contract::StatusCode::from_u32(status).map_or("?", |s| s.name());
                format!("status {name} at tick {tick}")
            }
            Reason::Signal => "SIGUSR1".into(),
        }
    }
}

/// When to write: a fault is entered (the status goes from a non-fault to a fault code);
/// the file is written `after_ns` later (so it shows what followed, too), or at exit if
/// the run ends first. One write pending at a time.
#[derive(Clone, Debug, Default)]
pub struct Trigger {
    prev_status: Option<u32>,
    /// (reason, write when a record at or after this time arrives).
    pending: Option<(Reason, u64)>,
}

impl Trigger {
    /// Observes one record; returns the reason when the black box is due now.
    pub fn observe(&mut self, r: &TickRecord, after_ns: u64) -> Option<Reason> {
        let status = r.rates.status;
        let entered = is_fault(status) && self.prev_status.is_some_and(|p| !is_fault(p));
        self.prev_status = Some(status);
        if entered && self.pending.is_none() {
            self.pending = Some((
                Reason::Fault { tick: r.tick, status },
                r.sent_ns.saturating_add(after_ns),
            ));
        }
        match self.pending {
            Some((reason, due)) if r.sent_ns >= due => {
                self.pending = None;
                Some(reason)
            }
            _ => None,
        }
    }

    /// A fault seen but not yet written (the exit writes it).
    pub fn take_pending(&mut self) -> Option<Reason> {
        self.pending.take().map(|(r, _)| r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contract::StatusCode as S;

    fn rec(tick: u64, status: S) -> TickRecord {
        let mut r = TickRecord {
            tick,
            sent_ns: tick * 1_000_000,
            ..TickRecord::default()
        };
        r.rates.status = status as u32;
        r
    }

    #[test]
    fn the_window_keeps_the_newest_records_oldest_first() {
        let mut w = Window::new(3);
        assert!(w.is_empty());
        for t in 1..=2 {
            w.push(&rec(t, S::Ok));
        }
        assert_eq!(w.iter().map(|r| r.tick).collect::<Vec<_>>(), [1, 2]);
        for t in 3..=7 {
            w.push(&rec(t, S::Ok));
        }
        assert_eq!(w.iter().map(|r| r.tick).collect::<Vec<_>>(), [5, 6, 7]);
        assert_eq!(w.len(), 3);
    }

    #[test]
    fn a_fault_entered_is_written_after_the_delay_and_the_start_up_stale_state_is_not_a_fault() {
        let mut t = Trigger::default();
        // No joint state yet: STALE from the first tick is how a run starts.
        assert_eq!(t.observe(&rec(1, S::StaleJointState), 5_000_000), None);
        assert_eq!(t.observe(&rec(2, S::StaleJointState), 5_000_000), None);
        assert_eq!(t.observe(&rec(3, S::Ok), 5_000_000), None);
        // Entered at tick 4 (4 ms): due at 9 ms.
        assert_eq!(t.observe(&rec(4, S::StaleJointState), 5_000_000), None);
        for k in 5..9 {
            assert_eq!(t.observe(&rec(k, S::Ok), 5_000_000), None, "tick {k}");
        }
        let due = t.observe(&rec(9, S::Ok), 5_000_000);
        assert_eq!(
            due,
            Some(Reason::Fault {
                tick: 4,
                status: S::StaleJointState as u32
            })
        );
        assert_eq!(t.take_pending(), None);
        // A second fault is a second write; one not yet due is the exit's.
        t.observe(&rec(10, S::SourceConflict), 5_000_000);
        assert!(t.take_pending().is_some());
    }
}
