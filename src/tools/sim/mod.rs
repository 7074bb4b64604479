//! `servoloop sim`: a loopback robot that speaks only the public contract, as a real
//! controller would. It publishes JointState at its own fixed rate (or once per received
//! JointRates), integrates `q += qdot dt`, and enforces its own limits, counting every
//! command that would break one: a violation is a servo bug.
//!
//! Less-than-ideal robots on request: a first-order actuator lag, a fixed transport delay
//! and position noise.
//!
//! [`SimModel`] (`model.rs`) is the pure part, tested without IPC; [`run`] is the loop
//! around it.

pub mod franka;
mod model;

use model::{Noise, measured};
pub use model::{SimModel, Violations};

use crate::cli::args::SimArgs;
use crate::cli::{UsageError, joint_list};
use crate::config::Config;
use crate::contract::{JointRates, JointState, TOPIC_JOINT_RATES, TOPIC_JOINT_STATE};
use crate::ipc::{self, IpcError};
use crate::kinematics::JointVec;
use crate::sys::clock::{CycleTimer, Ticker, monotonic_ns};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Options of the simulated robot.
#[derive(Clone, Debug)]
pub struct SimOptions {
    pub prefix: Option<String>,
    /// Joint-state publication rate (Hz) in the clocked mode.
    pub rate_hz: f64,
    /// Publish one joint state per received JointRates (for the daemon's triggered mode).
    pub on_rates: bool,
    /// After each joint state, busy-poll for its answer this long (ns) before blocking on
    /// the rates event (`ipc::spin_until_ready`, as `ipc::AnswerWait` does); 0 = block.
    pub spin_ns: u64,
    /// Busy-wait this long (ns) before each publication deadline instead of sleeping
    /// through it (a controller cycle on time to the microsecond); 0 = sleep.
    pub cycle_spin_ns: u64,
    /// First-order actuator time constant (s); 0 = ideal.
    pub lag: f64,
    /// Transport delay of the commands (s); 0 = none.
    pub delay: f64,
    /// Standard deviation of the noise added to published positions (rad).
    pub noise: f64,
    /// Start configuration (rad).
    pub initial: JointVec,
    pub duration: Option<Duration>,
    /// The robot stops when the newest JointRates is older than this (s): a real controller
    /// does not keep moving on a command from a dead servo.
    pub command_timeout: f64,
    pub seed: u64,
    /// Write the round-trip histogram here at exit (round_trip.hgrm).
    pub histogram_dir: Option<std::path::PathBuf>,
    /// `--limits franka`: the Franka Control Interface's checks every cycle.
    pub franka: bool,
}

impl SimOptions {
    /// From `servoloop sim`'s arguments and the (validated) configuration.
    pub fn new(a: &SimArgs, config: &Config) -> Result<Self, UsageError> {
        let initial = match &a.initial {
            Some(q) => joint_list("initial", q, config.robot().dof())?,
            None => *config.sim_initial(),
        };
        let m = &a.robot_model;
        let franka = a.limits == Some(crate::cli::args::SimLimits::Franka);
        if franka && config.robot().dof() != 7 {
            return Err(UsageError(format!(
                "--limits franka: the Panda has 7 joints, this robot {}",
                config.robot().dof()
            )));
        }
        Ok(Self {
            prefix: a.ipc.iceoryx_prefix.clone(),
            rate_hz: a.rate,
            on_rates: a.on_rates,
            spin_ns: a.spin_us.saturating_mul(1000),
            cycle_spin_ns: a.cycle_spin_us.saturating_mul(1000),
            lag: m.lag,
            delay: m.delay,
            noise: m.noise,
            initial,
            duration: a.duration.map(Duration::from_secs_f64),
            // A real controller stops on a dead servo; the state timeout is the servo's
            // own notion of "too old", floored so a tiny one does not stop the sim at once.
            command_timeout: config.servo().state_timeout.max(0.05),
            seed: a.seed,
            histogram_dir: a.histogram_dir.clone(),
            franka,
        })
    }
}

/// What the simulator reports at exit (`--summary-json`).
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct SimSummary {
    pub ticks: u64,
    pub published: u64,
    pub rates_received: u64,
    pub violations: Violations,
    /// Times the robot stopped because the servo's commands went stale.
    pub servo_timeouts: u64,
    pub final_joints: Vec<f64>,
    /// Round trip: JointState stamp to the arrival of the JointRates that answers it (ns).
    pub round_trip: crate::contract::LatencySummary,
    /// Per joint, the largest jerk seen (rad/s^3): `|c_k - 2 c_{k-1} + c_{k-2}| / dt^2` over
    /// every three consecutive commands (consecutive seqs, none of them an exempt stop).
    #[serde(default)]
    pub max_jerk: Vec<f64>,
    /// What a controller feels ([`AnswerTally`]): the samples counted, and of them those
    /// answered before the next was published, after it, and never.
    #[serde(default)]
    pub answers: AnswerTally,
    /// `--limits franka`: what the Franka Control Interface's checks counted.
    #[serde(default)]
    pub franka: Option<franka::FrankaCounts>,
}

/// Each published joint state, from the first one the servo answered to the last one the
/// simulator published (that one left out unless answered: the simulator stops right after
/// publishing it), by how its first answer came: before the next sample was published (in
/// time), after it (late: the controller's next cycle ran on the previous command), or
/// never (no answer named it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct AnswerTally {
    pub counted: u64,
    pub in_time: u64,
    pub late: u64,
    pub never: u64,
}

/// Matches answers to samples: JointRates name the joint sample they answer by
/// `joint_state_seq`; the round trip is that sample's stamp to the answer's arrival. Only
/// the first answer to a sample counts (a daemon ticking faster than the samples answers
/// the same one again), and answers to samples that fell out of the window (or were never
/// sent) are ignored, so dropped samples and dropped answers cannot produce wrong pairs.
#[derive(Clone, Debug)]
pub struct RoundTrip {
    /// (seq, stamp, answered) by seq modulo the window; pre-allocated.
    window: Vec<(u64, u64, bool)>,
    /// The newest seq sent, and the first one answered.
    newest: u64,
    first_answered: Option<u64>,
    /// Answers from `first_answered` on: before the next sample was sent, and after.
    in_time: u64,
    late: u64,
    /// Whether the newest sample was answered.
    newest_answered: bool,
}

impl RoundTrip {
    pub fn new(window: usize) -> Self {
        Self {
            window: vec![(0, 0, false); window.max(1)],
            newest: 0,
            first_answered: None,
            in_time: 0,
            late: 0,
            newest_answered: false,
        }
    }

    pub fn sent(&mut self, seq: u64, stamp_ns: u64) {
        let n = self.window.len();
        self.window[(seq as usize) % n] = (seq, stamp_ns, false);
        self.newest = seq;
        self.newest_answered = false;
    }

    /// The round trip (ns) if `joint_state_seq` is a sample in the window not answered yet.
    pub fn answered(&mut self, joint_state_seq: u64, arrival_ns: u64) -> Option<u64> {
        let n = self.window.len();
        let slot = &mut self.window[(joint_state_seq as usize) % n];
        if slot.0 != joint_state_seq || slot.2 || joint_state_seq == 0 {
            return None;
        }
        slot.2 = true;
        let first = *self.first_answered.get_or_insert(joint_state_seq);
        if joint_state_seq >= first {
            if joint_state_seq == self.newest {
                self.in_time += 1;
                self.newest_answered = true;
            } else {
                self.late += 1;
            }
        }
        Some(arrival_ns.saturating_sub(slot.1))
    }

    /// The tally so far (see [`AnswerTally`]).
    pub fn tally(&self) -> AnswerTally {
        let Some(first) = self.first_answered else {
            return AnswerTally::default();
        };
        let last = if self.newest_answered {
            self.newest
        } else {
            self.newest.saturating_sub(1)
        };
        let counted = (last + 1).saturating_sub(first);
        AnswerTally {
            counted,
            in_time: self.in_time,
            late: self.late,
            never: counted.saturating_sub(self.in_time + self.late),
        }
    }
}

/// `DIR/round_trip.hgrm`, read back by `bench`.
fn write_round_trip(dir: &std::path::Path, h: &hdrhistogram::Histogram<u64>) -> std::io::Result<()> {
    use crate::histograms::log::{NS_PER_US, write_hgrm};
    std::fs::create_dir_all(dir)?;
    let mut f = std::fs::File::create(dir.join("round_trip.hgrm"))?;
    write_hgrm(&mut f, h, NS_PER_US)
}

/// Runs the simulator until `shutdown` or the duration. One function on purpose: the
/// cycle wait -> take the answer -> watchdog -> integrate -> publish reads best in order,
/// and its state (the pending answer, the round-trip matcher) is shared by every step.
pub fn run(config: &Config, opts: &SimOptions, shutdown: &AtomicBool) -> Result<SimSummary, IpcError> {
    let mut sim = SimLoop::start(config, opts)?;
    while !shutdown.load(Ordering::Relaxed) && sim.end.is_none_or(|e| monotonic_ns() < e) {
        sim.catch_answer();
        if opts.on_rates {
            ipc::wait_event(&sim.ports.rates_listener, sim.period_ns);
            sim.take();
        } else {
            sim.wait_for_the_cycle(shutdown);
        }
        sim.cycle();
    }
    sim.finish()
}

/// The simulator's ports: it publishes joint states and reads the rates, and always
/// listens on the rates event, so that between its own ticks it waits for the answer and
/// measures the round trip at the answer's arrival, not at the next tick.
struct SimPorts {
    _node: iceoryx2::node::Node<ipc::Ipc>,
    js_pub: ipc::Pub<JointState>,
    js_event: iceoryx2::port::notifier::Notifier<ipc::Ipc>,
    rates_sub: ipc::Sub<JointRates>,
    rates_listener: iceoryx2::port::listener::Listener<ipc::Ipc>,
}

/// The simulator's loop: the robot model, its clock, and what it has measured.
struct SimLoop<'a> {
    opts: &'a SimOptions,
    ports: SimPorts,
    model: SimModel,
    noise: Noise,
    round_trip: hdrhistogram::Histogram<u64>,
    summary: SimSummary,
    n: usize,
    period_ns: u64,
    cycle_spin_ns: u64,
    timeout_ns: u64,
    /// The command in force, and when the servo last answered.
    cmd: JointVec,
    last_rates_ns: Option<u64>,
    stopped_for_timeout: bool,
    matcher: RoundTrip,
    /// Rates received and not yet applied.
    pending: Option<JointRates>,
    seq: u64,
    last_stamp: u64,
    end: Option<u64>,
    ticker: Ticker,
    /// How long before each deadline the wait for answers ends.
    guard_ns: u64,
    /// Ends each blocking wait for answers without a timeout of the wait's own: a short
    /// timeout reprograms the timer hardware twice per answer, which on a VM costs more
    /// than the whole round trip (sys::clock::CycleTimer). Armed once per cycle, off the
    /// answer's path; none when the simulator spins for its answers.
    cycle_timer: Option<CycleTimer>,
    last_ns: u64,
    franka: Option<franka::FrankaChecks>,
}

impl<'a> SimLoop<'a> {
    fn start(config: &Config, opts: &'a SimOptions) -> Result<Self, IpcError> {
        let robot = config.robot().name.as_str();
        let icfg = ipc::iceoryx_config(opts.prefix.as_deref())?;
        let node = ipc::create_node(&format!("servoloop-sim-{robot}"), &icfg)?;
        node.try_cleanup_dead_nodes();
        let ports = SimPorts {
            js_pub: ipc::publisher::<JointState, _>(&node, robot, TOPIC_JOINT_STATE)?,
            js_event: ipc::notifier(&node, robot, TOPIC_JOINT_STATE)?,
            rates_sub: ipc::subscriber::<JointRates>(&node, robot, TOPIC_JOINT_RATES)?,
            rates_listener: ipc::listener(&node, robot, TOPIC_JOINT_RATES)?,
            _node: node,
        };
        let period_ns = (1e9 / opts.rate_hz).round() as u64;
        // Never busy-wait more than half of each cycle: at 10 kHz, 200 us would be all of it.
        let cycle_spin_ns = opts.cycle_spin_ns.min(period_ns / 2);
        let delay_ticks = (opts.delay * opts.rate_hz).round() as usize;
        let start = monotonic_ns();
        let ticker = Ticker::new(period_ns, start);
        const GUARD_NS: u64 = 200_000;
        let guard_ns = GUARD_NS.min(period_ns / 4).max(cycle_spin_ns);
        let cycle_timer = if opts.spin_ns == 0 {
            let mut t = CycleTimer::new().map_err(|e| IpcError {
                what: "creating the simulator's cycle timer".into(),
                detail: e.to_string(),
            })?;
            t.arm_at(ticker.next_deadline_ns() - guard_ns);
            Some(t)
        } else {
            None
        };
        tracing::info!(
            robot,
            rate_hz = opts.rate_hz,
            on_rates = opts.on_rates,
            lag = opts.lag,
            delay = opts.delay,
            noise = opts.noise,
            "servoloop sim started"
        );
        Ok(Self {
            opts,
            ports,
            model: SimModel::new(config, opts.initial, opts.lag, delay_ticks),
            noise: Noise(opts.seed),
            round_trip: crate::histograms::latency::new_histogram(),
            summary: SimSummary::default(),
            n: config.robot().dof(),
            period_ns,
            cycle_spin_ns,
            timeout_ns: (opts.command_timeout * 1e9) as u64,
            cmd: JointVec::zeros(),
            last_rates_ns: None,
            stopped_for_timeout: false,
            matcher: RoundTrip::new(1024),
            pending: None,
            seq: 0,
            last_stamp: 0,
            end: opts.duration.map(|d| start + d.as_nanos() as u64),
            ticker,
            guard_ns,
            cycle_timer,
            last_ns: start,
            franka: opts.franka.then(franka::FrankaChecks::default),
        })
    }

    /// Takes the newest rates, if any, recording the round trip of the sample they answer.
    fn take(&mut self) {
        let (newest, _) = ipc::receive_newest(&self.ports.rates_sub);
        if let Some(r) = newest {
            if let Some(rt) = self.matcher.answered(r.joint_state_seq, monotonic_ns()) {
                self.round_trip.saturating_record(rt.max(1));
            }
            self.summary.rates_received += 1;
            self.pending = Some(r);
        }
    }

    /// With `--spin-us`: catches the answer to the last sample without an event wake-up,
    /// never past the next deadline.
    fn catch_answer(&mut self) {
        if self.opts.spin_ns > 0 && self.seq > 0 {
            let until = (self.last_stamp + self.opts.spin_ns).min(self.ticker.next_deadline_ns());
            if ipc::spin_until_ready(&self.ports.rates_sub, until) {
                self.take();
            }
        }
    }

    /// Waits for answers until shortly before the next deadline, then sleeps to it exactly
    /// (the event wait is not precise enough to clock the robot). A simulator that blocks
    /// for its answers ends that wait on the cycle timer; one that spins for them first
    /// (`--spin-us`) rarely blocks, and keeps the plain timeout and sleep, which measured
    /// faster for it.
    fn wait_for_the_cycle(&mut self, shutdown: &AtomicBool) {
        let deadline = self.ticker.next_deadline_ns();
        let wait_end = deadline - self.guard_ns;
        loop {
            let now = monotonic_ns();
            let answered = self.pending.is_some_and(|r| r.joint_state_seq == self.seq);
            if answered || now >= wait_end || shutdown.load(Ordering::Relaxed) {
                break;
            }
            match &self.cycle_timer {
                Some(t) => ipc::wait_event_or_timer(&self.ports.rates_listener, t),
                None => ipc::wait_event(&self.ports.rates_listener, wait_end - now),
            };
            self.take();
        }
        if let Some(t) = &self.cycle_timer {
            t.wait();
        }
        if self.cycle_spin_ns > 0 {
            // Busy-wait to the deadline, taking answers as they come (their round trip
            // measured when they arrive, not at the next cycle). The next cycle's timer is
            // armed here, where the spin absorbs its cost.
            crate::sys::clock::sleep_until(deadline.saturating_sub(self.cycle_spin_ns));
            let next = deadline + self.period_ns - self.guard_ns;
            if let Some(t) = &mut self.cycle_timer {
                t.arm_at(next);
            }
            while monotonic_ns() < deadline {
                if self.ports.rates_sub.has_samples().unwrap_or(false) {
                    self.take();
                }
                std::hint::spin_loop();
            }
            self.ticker.wait_precise(0);
        } else {
            self.ticker.wait();
        }
        // After missed periods the ticker skipped ahead: follow it.
        let next_end = self.ticker.next_deadline_ns() - self.guard_ns;
        if let Some(t) = &mut self.cycle_timer
            && t.at_ns() != next_end
        {
            t.arm_at(next_end);
        }
        self.take();
    }

    /// One cycle of the robot: apply the newest answer (or stop when the servo went quiet,
    /// as a real controller would), integrate, publish the measured joints and notify.
    fn cycle(&mut self) {
        let now = monotonic_ns();
        self.summary.ticks += 1;
        let mut commanded = None;
        if let Some(r) = self.pending.take() {
            self.cmd = self.model.check_command(&r);
            self.last_rates_ns = Some(now);
            self.stopped_for_timeout = false;
            commanded = Some(std::array::from_fn::<f64, 7, _>(|i| r.velocity[i]));
        }
        // FCI checks the command as sent, before any clamp of ours; an aborted motion
        // stands still until the next command.
        let period_s = self.period_ns as f64 * 1e-9;
        if let Some(f) = &mut self.franka
            && !f.cycle(commanded.as_ref(), period_s)
        {
            self.cmd = JointVec::zeros();
        }
        if self
            .last_rates_ns
            .is_some_and(|t| now.saturating_sub(t) > self.timeout_ns)
            && !self.stopped_for_timeout
        {
            self.stopped_for_timeout = true;
            self.summary.servo_timeouts += 1;
            self.cmd = JointVec::zeros();
        }
        let dt = (now - self.last_ns) as f64 * 1e-9;
        self.last_ns = now;
        self.model.advance(&self.cmd, dt);
        self.seq += 1;
        let stamp = monotonic_ns();
        let js = measured(
            &self.model,
            self.n,
            self.seq,
            stamp,
            self.opts.noise,
            &mut self.noise,
        );
        if ipc::send(&self.ports.js_pub, js).is_ok() {
            self.summary.published += 1;
            self.matcher.sent(self.seq, stamp);
        }
        let _ = self.ports.js_event.notify();
        self.last_stamp = stamp;
    }

    /// The summary, and the round-trip histogram written when asked for.
    fn finish(mut self) -> Result<SimSummary, IpcError> {
        let n = self.n;
        let summary = &mut self.summary;
        summary.violations = self.model.violations.clone();
        summary.final_joints = self.model.q.iter().take(n).copied().collect();
        summary.max_jerk = self.model.max_jerk.iter().take(n).copied().collect();
        summary.round_trip = crate::histograms::latency::summarize(&self.round_trip);
        summary.answers = self.matcher.tally();
        summary.franka = self.franka.as_ref().map(|f| f.counts);
        if let Some(dir) = &self.opts.histogram_dir {
            write_round_trip(dir, &self.round_trip).map_err(|e| IpcError {
                what: format!("writing {}", dir.display()),
                detail: e.to_string(),
            })?;
        }
        tracing::info!(
            ticks = summary.ticks,
            violations = summary.violations.total(),
            servo_timeouts = summary.servo_timeouts,
            "servoloop sim stopped"
        );
        Ok(self.summary)
    }
}
