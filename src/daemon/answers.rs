//! How the loop answered the controller's samples, counted as the controller feels it: each
//! joint state answered in time, answered late, or never answered. Pure: times are
//! arguments (ns, CLOCK_MONOTONIC); nothing here reads a clock, allocates or fails.
//!
//! - **Answered**: a tick published rates naming the sample's `seq` (the first answer only:
//!   a loop that ticks faster than the samples come answers one sample again).
//! - **Late**: that first answer left more than one sample interval after the sample's
//!   stamp, i.e. after the controller's next sample was due. The interval is the
//!   controller's own, measured from the stamps (`(stamp - previous stamp) / (seq -
//!   previous seq)`), so a controller at another rate than the loop's is judged by its own
//!   period; until two samples have been seen nothing is judged late.
//! - **Skipped**: seqs the loop never answered, seen as gaps between the seqs it answered
//!   (the latest-value buffer kept only the newer sample).
//!
//! A seq that goes backwards is a restarted publisher: the count goes on from its samples.

/// The counts since start (contract version 8: `ServoStatus.samples_*`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AnswerCounts {
    pub answered: u64,
    pub late: u64,
    pub skipped: u64,
}

/// The newest answered sample and the counts.
#[derive(Clone, Copy, Debug, Default)]
pub struct AnswerLedger {
    /// (seq, stamp) of the newest sample answered.
    last: Option<(u64, u64)>,
    /// The controller's sample interval (ns) from the two newest answered samples; 0 until
    /// known.
    interval_ns: u64,
    pub counts: AnswerCounts,
}

impl AnswerLedger {
    pub fn new() -> Self {
        Self::default()
    }

    /// A tick sent its rates at `sent_ns`, answering the sample `seq` stamped `stamp_ns`.
    pub fn answered(&mut self, seq: u64, stamp_ns: u64, sent_ns: u64) {
        match self.last {
            Some((last_seq, _)) if seq == last_seq => return, // answered again
            Some((last_seq, last_stamp)) if seq > last_seq => {
                let gap = seq - last_seq;
                self.counts.skipped += gap - 1;
                if stamp_ns > last_stamp {
                    self.interval_ns = (stamp_ns - last_stamp) / gap;
                }
            }
            // The first sample, or a restarted publisher: no interval to judge by yet.
            _ => self.interval_ns = 0,
        }
        self.counts.answered += 1;
        if self.interval_ns > 0 && sent_ns.saturating_sub(stamp_ns) > self.interval_ns {
            self.counts.late += 1;
        }
        self.last = Some((seq, stamp_ns));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn each_sample_answered_within_its_period_counts_once_and_in_time() {
        let mut l = AnswerLedger::new();
        for seq in 1..=100 {
            let stamp = seq * MS;
            l.answered(seq, stamp, stamp + 20_000);
            l.answered(seq, stamp, stamp + 500_000); // a second answer to the same sample
        }
        assert_eq!(
            l.counts,
            AnswerCounts {
                answered: 100,
                late: 0,
                skipped: 0
            }
        );
    }

    #[test]
    fn an_answer_after_the_next_sample_was_due_is_late_and_a_gap_is_skipped() {
        let mut l = AnswerLedger::new();
        l.answered(1, MS, MS + 10_000);
        l.answered(2, 2 * MS, 2 * MS + 10_000);
        // Sample 3 answered 1.2 periods after its stamp: late.
        l.answered(3, 3 * MS, 3 * MS + 1_200_000);
        // 4 and 5 never answered; 6 in time (its interval measured over the gap: 1 ms).
        l.answered(6, 6 * MS, 6 * MS + 10_000);
        assert_eq!(
            l.counts,
            AnswerCounts {
                answered: 4,
                late: 1,
                skipped: 2
            }
        );
    }

    #[test]
    fn lateness_is_judged_by_the_controllers_own_period() {
        // A 500 Hz controller: 1.5 ms after the stamp is still before its next sample.
        let mut l = AnswerLedger::new();
        for seq in 1..=10 {
            l.answered(seq, seq * 2 * MS, seq * 2 * MS + 1_500_000);
        }
        assert_eq!(l.counts.late, 0);
        l.answered(11, 22 * MS, 22 * MS + 2_100_000);
        assert_eq!(l.counts.late, 1);
    }

    #[test]
    fn a_restarted_publisher_is_neither_skipped_nor_judged_on_the_old_interval() {
        let mut l = AnswerLedger::new();
        l.answered(500, 500 * MS, 500 * MS + 10_000);
        l.answered(501, 501 * MS, 501 * MS + 10_000);
        // The publisher restarts at seq 1, a while later, first answered slowly.
        l.answered(1, 900 * MS, 900 * MS + 5 * MS);
        l.answered(2, 901 * MS, 901 * MS + 10_000);
        assert_eq!(
            l.counts,
            AnswerCounts {
                answered: 4,
                late: 0,
                skipped: 0
            }
        );
    }
}
