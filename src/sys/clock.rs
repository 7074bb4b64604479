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
