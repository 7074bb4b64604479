//! One tick of the loop: receive, step, publish, record; and the status message.

use super::RunSummary;
use super::histlog::Exporter;
use super::latency::{LATENCY_NAMES, LatencySet};
use crate::config::{Config, LoopMode};
use crate::contract::{
    CONTRACT_VERSION, Channel, JointJogCommand, JointRates, JointState, LATENCY_COMPUTE, LATENCY_COUNT,
    LATENCY_INPUT_AGE, LATENCY_TICK, LatencySummary, STATUS_PERIOD_NS, ServoStatus, TwistCommand,
};
use crate::ipc::{self, Ipc, Pub, Sub};
use crate::servo::step::{Inputs, Servo};
use crate::sys::clock::monotonic_ns;
use iceoryx2::port::notifier::Notifier;

/// Every port the loop uses, created before the first tick.
pub(super) struct Ports {
    pub joint_state: Sub<JointState>,
    pub twist: Sub<TwistCommand>,
    pub jog: Sub<JointJogCommand>,
    pub rates: Pub<JointRates>,
    pub rates_event: Notifier<Ipc>,
    pub status: Pub<ServoStatus>,
}

/// The loop's own bookkeeping beside the servo state.
pub(super) struct LoopState {
    pub missed_periods: u64,
    status_seq: u64,
    next_status_ns: u64,
    /// The status carries one freshly computed latency summary per message, round-robin,
    /// so the O(buckets) percentile walk costs one histogram per 20 ms, not four per tick.
    pub latency_cache: [LatencySummary; LATENCY_COUNT],
    next_latency: usize,
    summary_interval_ns: Option<u64>,
    next_summary_ns: u64,
    /// Rejections already reported in the log, per channel: the first is logged at once,
    /// the rest only as counts in the periodic summary.
    logged_first_reject: [bool; Channel::COUNT],
    /// Start of the current histogram interval (ns).
    pub interval_start_ns: u64,
    mode: LoopMode,
    rate_hz: f64,
    dof: u32,
}

impl LoopState {
    pub(super) fn new(config: &Config, summary_interval_ns: Option<u64>, start_ns: u64) -> Self {
        Self {
            missed_periods: 0,
            status_seq: 0,
            next_status_ns: 0,
            latency_cache: Default::default(),
            next_latency: 0,
            summary_interval_ns,
            next_summary_ns: start_ns + summary_interval_ns.unwrap_or(u64::MAX / 2),
            logged_first_reject: [false; Channel::COUNT],
            interval_start_ns: start_ns,
            mode: config.servo().mode,
            rate_hz: config.servo().rate_hz,
            dof: config.robot().dof() as u32,
        }
    }

    /// Publishes the status; `all` refreshes every latency summary (at exit), otherwise
    /// one, round-robin.
    pub(super) fn publish_status(
        &mut self,
        ports: &Ports,
        servo: &Servo,
        latency: &LatencySet,
        now: u64,
        all: bool,
    ) {
        if all {
            for i in 0..LATENCY_COUNT {
                self.latency_cache[i] = latency.summary(i);
            }
        } else {
            self.latency_cache[self.next_latency] = latency.summary(self.next_latency);
            self.next_latency = (self.next_latency + 1) % LATENCY_COUNT;
        }
        self.status_seq += 1;
        let c = &servo.counters;
        let last = servo.last_output();
        let (reject_channel, reject_reason) = servo
            .last_reject
            .map(|(ch, r)| (ch as u32, r as u32))
            .unwrap_or((0, 0));
        let status = ServoStatus {
            seq: self.status_seq,
            stamp_ns: now,
            contract_version: CONTRACT_VERSION,
            status: last.status,
            flags: last.flags,
            dof: self.dof,
            mode: self.mode.wire_code(),
            last_reject_reason: reject_reason,
            last_reject_channel: reject_channel,
            reserved: 0,
            rate_hz: self.rate_hz,
            ticks: c.ticks,
            missed_periods: self.missed_periods,
            rejected_joint_state: c.rejected_joint_state,
            rejected_twist: c.rejected_twist,
            rejected_jog: c.rejected_jog,
            status_changes: c.status_changes,
            publisher_restarts: c.publisher_restarts,
            last_joint_state_seq: last.joint_state_seq,
            last_command_seq: last.command_seq,
            sigma_min: last.sigma_min,
            damping: last.damping,
            scale: last.scale,
            latency: self.latency_cache,
        };
        let _ = ipc::send(&ports.status, status);
    }
}

/// The run's figures, logged at each summary interval and at exit.
pub(super) fn log_summary(label: &str, s: &RunSummary) {
    let c = &s.counters;
    tracing::info!(
        ticks = c.ticks,
        missed_periods = s.missed_periods,
        rejected_joint_state = c.rejected_joint_state,
        rejected_twist = c.rejected_twist,
        rejected_jog = c.rejected_jog,
        status_changes = c.status_changes,
        publisher_restarts = c.publisher_restarts,
        fast_solver_predicted = s.solver_tiers.predicted,
        fast_solver_iterated = s.solver_tiers.iterated,
        fast_solver_svd = s.solver_tiers.svd,
        "{label} summary"
    );
    for (name, l) in LATENCY_NAMES.iter().zip(s.latency.iter()) {
        if l.count > 0 {
            tracing::info!("{label} {name}: {l}");
        }
    }
}

/// One tick after the wake-up at `wake` (ns).
pub(super) fn tick(
    ports: &Ports,
    servo: &mut Servo,
    latency: &mut LatencySet,
    ls: &mut LoopState,
    wake: u64,
    exporter: Option<&mut Exporter>,
) {
    let (joint_state, e1) = ipc::receive_newest(&ports.joint_state);
    let (twist, e2) = ipc::receive_newest(&ports.twist);
    let (jog, e3) = ipc::receive_newest(&ports.jog);
    let inputs = Inputs {
        joint_state,
        twist,
        jog,
    };
    let t_in = monotonic_ns();
    let out = servo.step(&inputs, wake);
    let t_out = monotonic_ns();
    let _ = ipc::send(&ports.rates, out.rates);
    let _ = ports.rates_event.notify();
    let t_sent = monotonic_ns();

    latency.record(LATENCY_COMPUTE, t_out - t_in);
    latency.record(LATENCY_TICK, t_sent.saturating_sub(wake));
    if out.rates.joint_state_stamp_ns != 0 {
        latency.record(
            LATENCY_INPUT_AGE,
            t_sent.saturating_sub(out.rates.joint_state_stamp_ns),
        );
    }

    // Rare events only: nothing below fires in steady state.
    if out.restart_seen {
        tracing::info!(
            seq = out.rates.joint_state_seq,
            "an input's seq went backwards: publisher restarted"
        );
    }
    if let Some((channel, reason)) = out.rejected
        && !ls.logged_first_reject[channel.index()]
    {
        ls.logged_first_reject[channel.index()] = true;
        tracing::warn!(
            channel = channel.topic(),
            %reason,
            "rejected an input message (further ones are only counted)"
        );
    }
    for e in [e1, e2, e3].into_iter().filter_map(Result::err) {
        tracing::debug!(%e, "receive failed");
    }
    if t_sent >= ls.next_status_ns {
        ls.next_status_ns = t_sent + STATUS_PERIOD_NS;
        ls.publish_status(ports, servo, latency, t_sent, false);
    }
    if let Some(interval) = ls.summary_interval_ns
        && t_sent >= ls.next_summary_ns
    {
        ls.next_summary_ns = t_sent + interval;
        if let (Some(e), Some(hist)) = (exporter, latency.interval.as_mut()) {
            // Hands the interval to the writer thread without waiting; the copy is
            // allocation-free. Then the interval starts over either way.
            e.offer(hist, ls.interval_start_ns, t_sent);
            for h in hist.iter_mut() {
                h.reset();
            }
            ls.interval_start_ns = t_sent;
        }
        let summary = RunSummary {
            counters: servo.counters,
            missed_periods: ls.missed_periods,
            latency: ls.latency_cache,
            dead_nodes_cleaned: 0,
            solver_tiers: servo.fast.stats,
        };
        log_summary("periodic", &summary);
    }
}
