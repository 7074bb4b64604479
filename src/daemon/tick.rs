//! One tick of the loop: receive (with command-source arbitration), step, publish, record,
//! hand the histograms over; and the status message. Nothing here formats, logs, locks,
//! allocates (beyond iceoryx2's per-sample loan) or touches a file: what is worth logging
//! is counted and handed to the telemetry thread.

use super::answers::AnswerLedger;
use super::handover::{IoCounters, LoopSide, Snapshot, Summaries};
use super::record::{self, RecordTx, TickRecord};
use crate::config::{Config, LoopMode};
use crate::contract::{
    CONTRACT_VERSION, JointJogCommand, JointRates, JointState, LATENCY_COMPUTE, LATENCY_COUNT,
    LATENCY_INPUT_AGE, LATENCY_TICK, LatencySummary, ObstacleTable, PoseCommand, STATUS_PERIOD_NS,
    ServoStatus, TwistCommand, WAKE_STATE_AS_CONFIGURED, WAKE_STATE_AS_TRIGGERED,
};
use crate::daemon::lag::LagEstimate;
use crate::ipc::{self, Ipc, Pub, PubSubService, Sub};
use crate::servo::arbiter::{SourceArbiter, SourceVerdict};
use crate::servo::step::{Inputs, Servo};
use crate::sys::clock::monotonic_ns;
use iceoryx2::port::notifier::Notifier;

/// Every port the loop uses, created before the first tick.
pub(super) struct Ports {
    /// The command services, to see whether a publisher is still connected.
    pub twist_service: PubSubService<TwistCommand>,
    pub jog_service: PubSubService<JointJogCommand>,
    pub pose_service: PubSubService<PoseCommand>,
    pub joint_state: Sub<JointState>,
    pub twist: Sub<TwistCommand>,
    pub jog: Sub<JointJogCommand>,
    pub pose: Sub<PoseCommand>,
    pub obstacles: Sub<ObstacleTable>,
    pub rates: Pub<JointRates>,
    pub rates_event: Notifier<Ipc>,
    pub status: Pub<ServoStatus>,
}

/// What the wake strategy learned, for the status (copied after each tick: a few words).
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct WakeInfo {
    pub joint_state_period_s: f64,
    pub on_time: u64,
    pub early: u64,
    pub late: u64,
    pub phase_lock: bool,
    /// Predictive mode's fallbacks to the event wait, and whether it is in one now.
    pub fallbacks: u64,
    pub as_triggered: bool,
}

/// The loop's own bookkeeping beside the servo state.
pub(super) struct LoopState {
    pub wake: WakeInfo,
    pub missed_periods: u64,
    /// How each joint state was answered, as the controller feels it.
    pub answers: AnswerLedger,
    pub io: IoCounters,
    status_seq: u64,
    next_status_ns: u64,
    /// The newest percentiles the telemetry thread computed, for the status.
    pub latency_cache: [LatencySummary; LATENCY_COUNT],
    /// The telemetry thread's failed histogram writes, as of the last status.
    histogram_write_failures: u64,
    /// The histograms go to the telemetry thread this often (ns).
    handover_ns: u64,
    next_handover_ns: u64,
    /// One source in control per command kind.
    twist_source: SourceArbiter,
    jog_source: SourceArbiter,
    pose_source: SourceArbiter,
    mode: LoopMode,
    rate_hz: f64,
    dof: u32,
    /// The flight recorder's ring (None: recorder off), and its file-write failures.
    pub record: Option<RecordTx>,
    pub record_failures: Option<std::sync::Arc<record::thread::RecorderShared>>,
    /// `ServoStatus.recorder`.
    pub recorder_state: u32,
}

impl LoopState {
    pub(super) fn new(config: &Config, command_timeout_ns: u64, handover_ns: u64, start_ns: u64) -> Self {
        Self {
            wake: WakeInfo {
                phase_lock: config.servo().phase_lock,
                ..WakeInfo::default()
            },
            missed_periods: 0,
            answers: AnswerLedger::new(),
            io: IoCounters::default(),
            status_seq: 0,
            next_status_ns: 0,
            latency_cache: Default::default(),
            histogram_write_failures: 0,
            handover_ns,
            next_handover_ns: start_ns + handover_ns,
            twist_source: SourceArbiter::new(command_timeout_ns),
            jog_source: SourceArbiter::new(command_timeout_ns),
            pose_source: SourceArbiter::new(command_timeout_ns),
            mode: config.servo().mode,
            rate_hz: config.servo().rate_hz,
            dof: config.robot().dof() as u32,
            record: None,
            record_failures: None,
            recorder_state: crate::contract::RECORDER_OFF,
        }
    }

    /// Status messages published so far.
    pub(super) fn status_messages(&self) -> u64 {
        self.status_seq
    }

    /// Every counter as of `now`, for the telemetry thread.
    pub(super) fn snapshot(&self, servo: &Servo, now: u64) -> Snapshot {
        Snapshot {
            end_ns: now,
            counters: servo.counters,
            io: self.io,
            missed_periods: self.missed_periods,
            solver_tiers: servo.fast.stats,
            last_reject: servo.last_reject,
            wake_fallbacks: self.wake.fallbacks,
            last: false,
        }
    }

    /// Publishes the status with the newest percentiles in `summaries`.
    pub(super) fn publish_status(&mut self, ports: &Ports, servo: &Servo, summaries: &Summaries, now: u64) {
        summaries.load_into(&mut self.latency_cache);
        self.histogram_write_failures = summaries.write_failures();
        self.status_seq += 1;
        let status = self.status(servo, now);
        if ipc::send(&ports.status, status).is_err() {
            self.io.send_failures += 1;
        }
    }

    fn status(&self, servo: &Servo, now: u64) -> ServoStatus {
        let c = &servo.counters;
        let last = servo.last_output();
        let (reject_channel, reject_reason) = servo
            .last_reject
            .map(|(ch, r)| (ch as u32, r as u32))
            .unwrap_or((0, 0));
        let (min_distance, kind, body, other) = servo.collision_fields();
        let (obstacle_table_seq, dynamic_obstacles) = servo.obstacle_table();
        // Four relaxed atomic loads: the recorder thread's newest fit.
        let fit = self.record_failures.as_ref().and_then(|r| r.lag());
        let (lag, lag_dead_time, lag_time_constant, lag_confidence) = LagEstimate::wire(fit);
        ServoStatus {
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
            rejected_foreign_source: c.rejected_foreign_source,
            source_takeovers: self.io.source_takeovers,
            send_failures: self.io.send_failures,
            notify_failures: self.io.notify_failures,
            receive_failures: self.io.receive_failures,
            joint_state_period: self.wake.joint_state_period_s,
            clock_drift_ppm: if self.wake.joint_state_period_s > 0.0 {
                (self.wake.joint_state_period_s * self.rate_hz - 1.0) * 1e6
            } else {
                0.0
            },
            arrivals_on_time: self.wake.on_time,
            arrivals_early: self.wake.early,
            arrivals_late: self.wake.late,
            phase_lock: self.wake.phase_lock as u32,
            reserved2: 0,
            rejected_pose: c.rejected_pose,
            hard_stops: c.hard_stops,
            // The wire's -1 says "no pose command in force".
            pose_error_linear: servo.pose_error().map_or(-1.0, |e| e.linear),
            pose_error_angular: servo.pose_error().map_or(-1.0, |e| e.angular),
            histogram_write_failures: self.histogram_write_failures,
            coalesced_ticks: c.coalesced_ticks,
            solve_failures: c.solve_failures,
            min_distance,
            min_pair_kind: kind as u32,
            min_pair_body: body,
            min_pair_other: other,
            reserved3: 0,
            collision_limited_ticks: c.collision_limited_ticks,
            tool_speed_limited_ticks: c.tool_speed_limited_ticks,
            obstacle_tables: c.obstacle_tables,
            rejected_obstacles: c.rejected_obstacles,
            obstacle_table_seq,
            dynamic_obstacles,
            reserved4: 0,
            samples_answered: self.answers.counts.answered,
            samples_answered_late: self.answers.counts.late,
            samples_skipped: self.answers.counts.skipped,
            wake_fallbacks: self.wake.fallbacks,
            wake_state: if self.wake.as_triggered {
                WAKE_STATE_AS_TRIGGERED
            } else {
                WAKE_STATE_AS_CONFIGURED
            },
            reserved5: 0,
            records_dropped: self.record.as_ref().map_or(0, RecordTx::dropped),
            record_write_failures: self
                .record_failures
                .as_ref()
                .map_or(0, |f| f.write_failures.load(std::sync::atomic::Ordering::Relaxed)),
            recorder: self.recorder_state,
            reserved6: 0,
            lag,
            lag_dead_time,
            lag_time_constant,
            lag_confidence,
        }
    }
}

/// The newest command of one kind from the source in control; counts the others. A
/// sample from another source while one is in control is checked once against the
/// service's publishers: if the one in control has disconnected, the sender takes over.
fn receive_command<T: Copy + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
    service: &PubSubService<T>,
    sub: &Sub<T>,
    arbiter: &mut SourceArbiter,
    stamp: impl Fn(&T) -> u64,
    now: u64,
    io: &mut IoCounters,
    foreign: &mut u32,
) -> Option<T> {
    let mut newest = None;
    let received = ipc::receive_each(sub, |source, msg| {
        let mut verdict = arbiter.offer(source, stamp(msg), now);
        if verdict == SourceVerdict::Foreign
            && let Some(owner) = arbiter.owner()
            && !ipc::publisher_connected(service, owner)
        {
            arbiter.forget_owner();
            verdict = arbiter.offer(source, stamp(msg), now);
        }
        match verdict {
            SourceVerdict::Accept => newest = Some(*msg),
            SourceVerdict::TookOver => {
                io.source_takeovers += 1;
                newest = Some(*msg);
            }
            SourceVerdict::Foreign => *foreign += 1,
        }
    });
    if received.is_err() {
        io.receive_failures += 1;
    }
    newest
}

/// What arrived since the previous tick beyond the step's inputs, for the recorder.
#[derive(Default)]
struct Received {
    foreign: u32,
    table: Option<ObstacleTable>,
}

/// Everything that arrived since the previous tick.
fn receive(ports: &Ports, ls: &mut LoopState, servo: &mut Servo, now: u64) -> (Inputs, Received) {
    let (joint_state, received) = ipc::receive_newest(&ports.joint_state);
    if received.is_err() {
        ls.io.receive_failures += 1;
    }
    let mut foreign = 0;
    let twist = receive_command(
        &ports.twist_service,
        &ports.twist,
        &mut ls.twist_source,
        |t| t.stamp_ns,
        now,
        &mut ls.io,
        &mut foreign,
    );
    let jog = receive_command(
        &ports.jog_service,
        &ports.jog,
        &mut ls.jog_source,
        |j| j.stamp_ns,
        now,
        &mut ls.io,
        &mut foreign,
    );
    let pose = receive_command(
        &ports.pose_service,
        &ports.pose,
        &mut ls.pose_source,
        |p| p.stamp_ns,
        now,
        &mut ls.io,
        &mut foreign,
    );
    servo.reject_foreign(foreign, now);
    // The newest table only (a table replaces the one before it); a rejected one is
    // counted by the servo and changes nothing.
    let (table, received) = ipc::receive_newest(&ports.obstacles);
    if received.is_err() {
        ls.io.receive_failures += 1;
    }
    if let Some(table) = &table {
        let _ = servo.offer_obstacles(table, now);
    }
    (
        Inputs {
            joint_state,
            twist,
            jog,
            pose,
        },
        Received { foreign, table },
    )
}

/// One tick after the wake-up at `wake` (ns). Returns what it received (the arrival
/// predictor needs the joint state's seq; the cache warm-up replays the inputs).
pub(super) fn tick(
    ports: &Ports,
    servo: &mut Servo,
    ls: &mut LoopState,
    hist: &mut LoopSide,
    summaries: &Summaries,
    wake: u64,
) -> Inputs {
    let (inputs, received) = receive(ports, ls, servo, wake);
    let t_in = monotonic_ns();
    // The step judges stamps and ages against a clock read after the inputs were taken:
    // judged against `wake`, a command published during a stall between the wake-up and
    // the receive (10+ ms on a busy host) would look to come from the future and be
    // rejected (FUTURE_STAMP).
    let out = servo.step(&inputs, t_in);
    let t_out = monotonic_ns();
    if ipc::send(&ports.rates, out.rates).is_err() {
        ls.io.send_failures += 1;
    }
    if ports.rates_event.notify().is_err() {
        ls.io.notify_failures += 1;
    }
    let t_sent = monotonic_ns();
    if out.rates.joint_state_stamp_ns != 0 {
        ls.answers
            .answered(out.rates.joint_state_seq, out.rates.joint_state_stamp_ns, t_sent);
    }

    if let Some(rec) = &mut ls.record {
        let r = TickRecord::of(
            &inputs,
            received.foreign,
            received.table.is_some(),
            &out.rates,
            servo.counters.ticks,
            [wake, t_in, t_out, t_sent],
        );
        rec.push(r, received.table.as_ref());
    }

    let latency = &mut hist.active().latency;
    latency.record(LATENCY_COMPUTE, t_out - t_in);
    latency.record(LATENCY_TICK, t_sent.saturating_sub(wake));
    if out.rates.joint_state_stamp_ns != 0 {
        latency.record(
            LATENCY_INPUT_AGE,
            t_sent.saturating_sub(out.rates.joint_state_stamp_ns),
        );
    }
    if t_sent >= ls.next_status_ns {
        ls.next_status_ns = t_sent + STATUS_PERIOD_NS;
        ls.publish_status(ports, servo, summaries, t_sent);
    }
    if t_sent >= ls.next_handover_ns {
        // On a fixed grid (no drift by a tick per period); after a stall, the next point
        // of the grid that is still ahead.
        ls.next_handover_ns = next_on_grid(ls.next_handover_ns, ls.handover_ns, t_sent);
        // Without waiting: if the telemetry thread is still busy, this interval just goes
        // on (nothing is lost).
        let _ = hist.try_hand_over(ls.snapshot(servo, t_sent));
    }
    inputs
}

/// The first point `last + k * period` (k >= 1) after `now`.
pub(super) fn next_on_grid(last: u64, period: u64, now: u64) -> u64 {
    let period = period.max(1);
    let next = last.saturating_add(period);
    if next > now {
        next
    } else {
        next + ((now - next) / period + 1) * period
    }
}
