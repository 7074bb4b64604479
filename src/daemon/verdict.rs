//! Whether predictive mode's prediction pays on this machine: a running verdict over the
//! samples it predicted (`daemon::wake` applies it). Pure: it sees only how each sample
//! was seen ([`Seen`]).
//!
//! Every [`VERDICT_SAMPLES`] predicted samples, if the spin caught fewer than [`MIN_CAUGHT`]
//! of them as they arrived (the rest were there before the loop woke, or came after the
//! spin's window), the machine's wake-ups are too slow or too irregular for the spin to
//! gain anything over the event: the mode waits on the event alone (as triggered mode),
//! and predicts again after [`RETRY_AFTER`] samples answered so. A failed trial costs no
//! sample: every wait of the mode ends on the sample's event.

use super::predict::Seen;

/// Predicted samples per verdict on whether the prediction pays.
pub const VERDICT_SAMPLES: u32 = 64;
/// The prediction pays while the spin catches at least this share of the samples it
/// predicted as they arrive.
pub const MIN_CAUGHT: f64 = 0.5;
/// Samples answered on the event alone, after a fallback, before predicting again.
pub const RETRY_AFTER: u32 = 1024;

/// The running verdict on whether predicting pays (see the module's text).
#[derive(Clone, Copy, Debug, Default)]
pub struct PredictionVerdict {
    /// Of the predicted samples since the last verdict: caught by the spin, and all.
    caught: u32,
    predicted: u32,
    /// Waiting on the event alone, and the samples answered so since the fallback.
    pub as_triggered: bool,
    waited: u32,
    pub fallbacks: u64,
}

impl PredictionVerdict {
    /// One predicted (or, after a fallback, event-answered) sample, as it was seen.
    pub fn seen(&mut self, seen: Seen) {
        if self.as_triggered {
            self.waited += 1;
            if self.waited >= RETRY_AFTER {
                *self = Self {
                    fallbacks: self.fallbacks,
                    ..Self::default()
                };
            }
            return;
        }
        match seen {
            Seen::Exact => self.caught += 1,
            Seen::Early | Seen::Late => {}
            Seen::Unpredicted => return,
        }
        self.predicted += 1;
        if self.predicted >= VERDICT_SAMPLES {
            if (self.caught as f64) < MIN_CAUGHT * self.predicted as f64 {
                self.as_triggered = true;
                self.fallbacks += 1;
                self.waited = 0;
            }
            self.caught = 0;
            self.predicted = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{MIN_CAUGHT, PredictionVerdict, RETRY_AFTER, Seen, VERDICT_SAMPLES};

    /// `VERDICT_SAMPLES` predicted samples, `caught` of them caught by the spin.
    fn verdict_after(v: &mut PredictionVerdict, caught: u32) {
        for i in 0..VERDICT_SAMPLES {
            v.seen(if i < caught { Seen::Exact } else { Seen::Early });
        }
    }

    #[test]
    fn a_spin_that_catches_under_half_the_samples_falls_back_to_the_event_wait() {
        let mut v = PredictionVerdict::default();
        let under = (MIN_CAUGHT * VERDICT_SAMPLES as f64) as u32 - 1;
        verdict_after(&mut v, under);
        assert!(v.as_triggered);
        assert_eq!(v.fallbacks, 1);
    }

    #[test]
    fn a_spin_that_catches_half_or_more_keeps_predicting() {
        let mut v = PredictionVerdict::default();
        for _ in 0..10 {
            verdict_after(&mut v, (MIN_CAUGHT * VERDICT_SAMPLES as f64) as u32);
        }
        assert!(!v.as_triggered);
        assert_eq!(v.fallbacks, 0);
    }

    #[test]
    fn after_a_fallback_it_predicts_again_after_the_retry_samples_and_counts_each_fallback() {
        let mut v = PredictionVerdict::default();
        verdict_after(&mut v, 0);
        assert!(v.as_triggered);
        // Answered on the event alone: no prediction in force.
        for _ in 0..RETRY_AFTER - 1 {
            v.seen(Seen::Unpredicted);
        }
        assert!(v.as_triggered);
        v.seen(Seen::Unpredicted);
        assert!(!v.as_triggered, "tries predicting again");
        verdict_after(&mut v, 0);
        assert_eq!((v.as_triggered, v.fallbacks), (true, 2));
    }

    #[test]
    fn samples_without_a_prediction_do_not_count_toward_a_verdict() {
        let mut v = PredictionVerdict::default();
        for _ in 0..10 * VERDICT_SAMPLES {
            v.seen(Seen::Unpredicted);
        }
        assert!(!v.as_triggered);
    }
}
