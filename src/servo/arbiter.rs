//! One command source in control per command kind.
//!
//! Rule (docs/ipc-contract.md, "Command sources"): the first publisher whose sample arrives
//! takes control of that command kind. While it is live, samples of the same kind from any
//! other publisher are rejected and counted, and its own commands stay in force. It is
//! live while its newest sample is no older than `command_timeout` (judged on the sample's
//! stamp, clamped to the daemon's clock so a stamp from the future cannot keep it alive
//! longer), and while it is connected: when the loop learns that its publisher is gone
//! ([`SourceArbiter::forget_owner`]), the next sample of another source takes over at
//! once. After that, the next publisher to send takes over. Pure: time enters as `now_ns`,
//! sources as iceoryx2's 128-bit publisher ids.

/// The publisher a sample came from (iceoryx2's `UniquePublisherId::value()`).
pub type SourceId = u128;

/// What to do with one sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SourceVerdict {
    /// From the source in control: use it.
    Accept,
    /// From a new source that took control (there was none, or the previous one timed out):
    /// use it.
    TookOver,
    /// From another source while the one in control is live: reject it.
    Foreign,
}

/// Who controls one command kind.
#[derive(Clone, Copy, Debug)]
pub struct SourceArbiter {
    owner: Option<SourceId>,
    /// Some source had control before (so the next one is a takeover).
    had_owner: bool,
    /// The owner's newest sample stamp, clamped to the clock (ns).
    last_ns: u64,
    timeout_ns: u64,
}

impl SourceArbiter {
    pub fn new(timeout_ns: u64) -> Self {
        Self {
            owner: None,
            had_owner: false,
            last_ns: 0,
            timeout_ns,
        }
    }

    /// The source in control, if any has sent yet.
    pub fn owner(&self) -> Option<SourceId> {
        self.owner
    }

    /// Judges one sample from `source`, stamped `stamp_ns`, arriving at `now_ns`.
    pub fn offer(&mut self, source: SourceId, stamp_ns: u64, now_ns: u64) -> SourceVerdict {
        let seen = stamp_ns.min(now_ns);
        match self.owner {
            Some(owner) if owner == source => {
                self.last_ns = self.last_ns.max(seen);
                SourceVerdict::Accept
            }
            Some(_) if now_ns.saturating_sub(self.last_ns) <= self.timeout_ns => SourceVerdict::Foreign,
            previous => {
                self.owner = Some(source);
                self.last_ns = seen;
                if previous.is_none() && !self.had_owner {
                    SourceVerdict::Accept
                } else {
                    SourceVerdict::TookOver
                }
            }
        }
    }

    /// The source in control disconnected (its publisher is gone from the service): the
    /// next sample from anyone takes over, without waiting for the timeout.
    pub fn forget_owner(&mut self) {
        if self.owner.take().is_some() {
            self.had_owner = true;
        }
    }
}
