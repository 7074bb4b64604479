//! CLOCK_MONOTONIC, the contract's time base, and a fixed-rate ticker on absolute
//! deadlines (`clock_nanosleep(TIMER_ABSTIME)`: no drift, and a late wake-up is counted
//! as missed periods instead of being absorbed).

/// CLOCK_MONOTONIC in nanoseconds.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `deadline_ns` on CLOCK_MONOTONIC. Returns early on a signal; callers
/// re-check their shutdown flag.
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: a plain syscall on a timespec we own.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        );
    }
}

/// One wake-up of a [`Ticker`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// When the loop actually woke (ns).
    pub wake_ns: u64,
    /// The deadline it was sleeping for (ns).
    pub scheduled_ns: u64,
    /// Whole periods that passed unserved before this wake-up.
    pub missed: u64,
}

/// A fixed-rate loop clock.
#[derive(Clone, Copy, Debug)]
pub struct Ticker {
    period_ns: u64,
    next_ns: u64,
}

impl Ticker {
    /// First deadline one period after `start_ns`.
    pub fn new(period_ns: u64, start_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self {
            period_ns,
            next_ns: start_ns + period_ns,
        }
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The deadline the next `wait` sleeps for.
    pub fn next_deadline_ns(&self) -> u64 {
        self.next_ns
    }

    /// Moves the next deadline by `delta_ns` (the phase lock slews the grid toward the
    /// controller's arrivals, a bounded step per period; the rate stays the configured one).
    pub fn shift(&mut self, delta_ns: i64) {
        self.next_ns = self.next_ns.saturating_add_signed(delta_ns);
    }

    /// Like [`Ticker::wait`], but sleeps only until `spin_ns` before the deadline and
    /// busy-waits the rest: a wake-up on time to the microsecond, for `spin_ns` of CPU.
    pub fn wait_precise(&mut self, spin_ns: u64) -> Tick {
        let scheduled = self.next_ns;
        sleep_until(scheduled.saturating_sub(spin_ns));
        while monotonic_ns() < scheduled {
            std::hint::spin_loop();
        }
        self.settle(scheduled)
    }

    /// Sleeps to the next deadline. A wake-up one or more periods late counts those
    /// periods as missed and moves the next deadline past `wake`, so the loop does not
    /// burst to catch up.
    pub fn wait(&mut self) -> Tick {
        let scheduled = self.next_ns;
        sleep_until(scheduled);
        self.settle(scheduled)
    }

    /// Ends the current period now, before its deadline (an event came first): the next
    /// deadline is one period after this one's, as if the loop had slept to it.
    pub fn end_early(&mut self) -> Tick {
        let scheduled = self.next_ns;
        let wake = monotonic_ns();
        if wake >= scheduled {
            return self.settle(scheduled);
        }
        self.next_ns += self.period_ns;
        Tick {
            wake_ns: wake,
            scheduled_ns: scheduled,
            missed: 0,
        }
    }

    /// After waking for `scheduled`: missed periods, the next deadline.
    fn settle(&mut self, scheduled: u64) -> Tick {
        let wake = monotonic_ns();
        let mut missed = 0;
        if wake >= scheduled + self.period_ns {
            missed = (wake - scheduled) / self.period_ns;
            self.next_ns += missed * self.period_ns;
        }
        self.next_ns += self.period_ns;
        Tick {
            wake_ns: wake,
            scheduled_ns: scheduled,
            missed,
        }
    }
}

/// A one-shot CLOCK_MONOTONIC timer on a file descriptor (`timerfd`), armed at absolute
/// times, that an event wait can end on without a timeout of its own.
///
/// Why: a wait with a short timeout arms a kernel timer on each call, and it is usually the
/// CPU's earliest, so arming it and cancelling it when the event comes first each reprogram
/// the timer hardware. On a virtual machine each reprogram is a VM exit, which doubled a
/// waiting simulator's round trip (docs/ipc-contract.md, "Waiting for the answer"). A
/// cycle timer is armed once per
/// cycle, ahead of time, and is not cancelled when the event wins: the wait itself sets no
/// timer.
pub struct CycleTimer {
    fd: std::os::fd::OwnedFd,
    /// The expiry it is armed for (ns, CLOCK_MONOTONIC); 0 = not armed.
    at_ns: u64,
}

impl CycleTimer {
    pub fn new() -> std::io::Result<Self> {
        use std::os::fd::FromRawFd;
        // SAFETY: a plain syscall; the descriptor it returns is ours alone.
        let fd =
            unsafe { libc::timerfd_create(libc::CLOCK_MONOTONIC, libc::TFD_NONBLOCK | libc::TFD_CLOEXEC) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: `fd` is a fresh descriptor owned by nobody else.
        let fd = unsafe { std::os::fd::OwnedFd::from_raw_fd(fd) };
        Ok(Self { fd, at_ns: 0 })
    }

    /// Arms it to fire at `at_ns` (CLOCK_MONOTONIC ns; a time already past fires at once),
    /// replacing any earlier arming; an expiry not yet read is cleared too (the kernel
    /// resets a timerfd's expiry count when it is set).
    pub fn arm_at(&mut self, at_ns: u64) {
        let at_ns = at_ns.max(1);
        let spec = libc::itimerspec {
            it_interval: libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            },
            it_value: libc::timespec {
                tv_sec: (at_ns / 1_000_000_000) as libc::time_t,
                tv_nsec: (at_ns % 1_000_000_000) as libc::c_long,
            },
        };
        // SAFETY: the descriptor is ours; the itimerspec is a value we own.
        unsafe {
            libc::timerfd_settime(
                std::os::fd::AsRawFd::as_raw_fd(&self.fd),
                libc::TFD_TIMER_ABSTIME,
                &spec,
                std::ptr::null_mut(),
            )
        };
        self.at_ns = at_ns;
    }

    /// The time it is armed for (ns), 0 if never armed.
    pub fn at_ns(&self) -> u64 {
        self.at_ns
    }

    /// True once the armed time has passed (by the clock, whether or not the expiry was
    /// read).
    pub fn expired(&self) -> bool {
        self.at_ns != 0 && monotonic_ns() >= self.at_ns
    }

    /// Blocks until the armed time (at once if it has passed or it is not armed). Returns
    /// early on a signal; callers re-check their shutdown flag.
    pub fn wait(&self) {
        if self.at_ns == 0 || self.expired() {
            return;
        }
        let mut pfd = libc::pollfd {
            fd: self.raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one pollfd we own; no timeout (the timer is the timeout).
        unsafe { libc::ppoll(&mut pfd, 1, std::ptr::null(), std::ptr::null()) };
    }

    /// The descriptor, readable once the timer has fired (for a `ppoll` beside others).
    pub fn raw_fd(&self) -> std::os::fd::RawFd {
        std::os::fd::AsRawFd::as_raw_fd(&self.fd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unarmed: never expired, `wait` does not block. Armed in the past: expired, `wait`
    /// returns at once and the descriptor is readable. Armed ahead: `wait` returns at its
    /// time, not before (the lower bound is the contract; the upper one, 1 s, only catches
    /// a wait that never ends). Re-arming ahead clears the old expiry.
    #[test]
    fn a_cycle_timer_fires_at_its_time_and_rearms() {
        let mut t = CycleTimer::new().unwrap();
        assert!(!t.expired());
        t.wait();
        t.arm_at(monotonic_ns().saturating_sub(1_000));
        assert!(t.expired());
        t.wait();
        let readable = |t: &CycleTimer| {
            let mut pfd = libc::pollfd {
                fd: t.raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one pollfd we own, zero timeout.
            unsafe { libc::poll(&mut pfd, 1, 0) == 1 }
        };
        assert!(readable(&t), "an expired timer's descriptor is readable");
        let at = monotonic_ns() + 20_000_000;
        t.arm_at(at);
        assert!(!readable(&t), "re-arming clears the old expiry");
        assert!(!t.expired());
        t.wait();
        let now = monotonic_ns();
        assert!(now >= at, "woke {} us early", (at - now) / 1000);
        assert!(now < at + 1_000_000_000);
        assert!(t.expired() && readable(&t));
    }
}
