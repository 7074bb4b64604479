//! The output stage, the step's last part (docs/output-stage.md): the velocity,
//! acceleration and position limits on the desired rates (a null-space motion giving way
//! first), the jerk-limited shaper when the robot has jerk limits, the wall-clock budget
//! that paces its steps (several a tick behind a controller slower than the rate), and
//! the final message.
//!
//! Invariant: no allocation, no clock, no I/O, no panic on any input.

use super::Servo;
use crate::contract::{JointRates, StatusCode};
use crate::kinematics::JointVec;

/// The most output steps the budget banks: after a pause, the next step may come at
/// `COALESCE_PERIOD_FRACTION` of a period after the one before it, never sooner.
/// A new servo starts with the bank full.
pub(super) const STEP_BUDGET_MAX: f64 = 2.0 - crate::contract::COALESCE_PERIOD_FRACTION;

/// The most output steps one tick takes behind a controller slower than the rate (a 4 ms
/// EGM cycle is 4 at 1 kHz, a 12 ms RSI cycle 12): 64 ms at 1 kHz, 6.4 ms at 10 kHz; a
/// slower controller ramps slower, never faster.
pub const CATCH_UP_STEPS: u32 = 64;

/// How many sample intervals the controller's cycle is measured over.
const CYCLE_WINDOW: usize = 16;

/// The controller's cycle in whole periods: the median of the last `CYCLE_WINDOW`
/// intervals between ticks, rounded down after a 0.15-period allowance for the
/// measurement's jitter, so a 4 ms cycle at 1 kHz gives 4 steps and a 1.5 ms one gives 1
/// (never more steps than the cycle holds: the controller checks our rates' changes per
/// its own cycle). A median, not a mean: one pause or one late sample moves it not at all.
#[derive(Clone, Debug)]
pub(super) struct CycleSteps {
    intervals: [f64; CYCLE_WINDOW],
    filled: usize,
    /// Steps per sample, from the last full window (1 until one is full).
    steps: u32,
}

impl CycleSteps {
    pub(super) fn new() -> Self {
        Self {
            intervals: [0.0; CYCLE_WINDOW],
            filled: 0,
            steps: 1,
        }
    }

    /// Records one interval (in periods; finite, non-negative) and returns the steps.
    fn record(&mut self, periods: f64) -> u32 {
        self.intervals[self.filled] = periods;
        self.filled += 1;
        if self.filled == CYCLE_WINDOW {
            self.filled = 0;
            let mut sorted = self.intervals;
            sorted.sort_unstable_by(f64::total_cmp);
            let median = 0.5 * (sorted[CYCLE_WINDOW / 2 - 1] + sorted[CYCLE_WINDOW / 2]);
            // Saturating cast: `median` is finite and non-negative.
            self.steps = ((median + 0.15).floor() as u32).clamp(1, CATCH_UP_STEPS);
        }
        self.steps
    }
}

impl Servo {
    /// How many output steps to take at `now_ns`: one in the clocked mode (its own clock
    /// paces the steps); in the modes that tick on the controller's samples, the whole
    /// steps the budget holds (one earned per period of wall-clock time), at most the
    /// controller's cycle in periods ([`CycleSteps`]): zero when the samples come faster
    /// than the rate (the previous rates answer), one per sample at the rate, and a 4 ms
    /// controller's worth in front of a 1 kHz daemon, so the time law advances by the
    /// time that passed and the arm ramps as configured in real time.
    pub(super) fn take_steps(&mut self, now_ns: u64) -> u32 {
        let elapsed = self
            .last_tick_ns
            .map(|t| now_ns.saturating_sub(t) as f64 * 1e-9 / self.dt);
        self.last_tick_ns = Some(now_ns);
        let Some(budget) = &mut self.step_budget else {
            return 1;
        };
        let cycle = match elapsed {
            Some(e) => {
                let cycle = self.cycle.record(e);
                *budget = (*budget + e).min(STEP_BUDGET_MAX + f64::from(cycle - 1));
                cycle
            }
            None => 1,
        };
        // Saturating cast: the budget is finite and non-negative.
        let steps = (budget.floor() as u32).min(cycle);
        *budget -= f64::from(steps);
        steps
    }

    /// The rates to publish from `desired` at the measured position `q`, and the velocity
    /// scale: the limits (with the secondary motion's share when `with_secondary`), then
    /// the shaper; flags SCALED, JOINT_LIMIT and RAMPING, and moves `prev_qdot` (and the
    /// shaper's `prev_accel`) on. Inlined: the body of the hot path, split out for reading.
    #[inline(always)]
    pub(super) fn output_stage(
        &mut self,
        q: &JointVec,
        desired: &JointVec,
        with_secondary: bool,
        flags: &mut u32,
    ) -> (JointVec, f64) {
        let limits = &self.robot.limits;
        let lags = self.shaper.as_ref().map(|s| &s.braking_lag);
        let (q, desired) = (*q, *desired);
        let limited = if !with_secondary {
            self.last_share = 0.0;
            limits.apply_lagged(&q, &desired, Some(&self.prev_qdot), self.dt, lags)
        } else {
            // The secondary motion gives way first: only the share of it that fits the
            // velocity and acceleration limits beside the primary is added, and none of it
            // if it makes the position stage cut a joint the primary alone would not.
            let sec = self.secondary;
            let share =
                limits.secondary_share(&desired, &sec, Some(&self.prev_qdot), self.dt, self.last_share);
            self.last_share = share;
            let with =
                limits.apply_lagged(&q, &(desired + sec * share), Some(&self.prev_qdot), self.dt, lags);
            if with.position_limited != 0 && share > 0.0 {
                let without = limits.apply_lagged(&q, &desired, Some(&self.prev_qdot), self.dt, lags);
                if without.position_limited.count_ones() < with.position_limited.count_ones() {
                    without
                } else {
                    with
                }
            } else {
                with
            }
        };
        if limited.velocity_scale < 1.0 || limited.acceleration_scale < 1.0 {
            *flags |= StatusCode::Scaled.flag();
        }
        if limited.position_limited != 0 {
            *flags |= StatusCode::JointLimit.flag();
        }
        let mut published = limited.qdot;
        if let Some(shaper) = &self.shaper {
            let shaped = shaper.shape(&q, &limited.qdot, &self.prev_qdot, &self.prev_accel);
            if shaped.ramping {
                *flags |= StatusCode::Ramping.flag();
            }
            if shaped.position_guarded != 0 {
                *flags |= StatusCode::JointLimit.flag();
            }
            self.prev_accel = shaped.acceleration;
            published = shaped.qdot;
        }
        self.prev_qdot = published;
        (published, limited.velocity_scale)
    }

    /// The message to publish when the daemon stops: zero rates, the last status, and
    /// [`crate::contract::FLAG_FINAL`].
    pub fn final_rates(&mut self, now_ns: u64) -> JointRates {
        self.out_seq += 1;
        self.prev_qdot = JointVec::zeros();
        self.prev_accel = JointVec::zeros();
        let (command_seq, _) = self.command.seq_stamp();
        let (js_seq, js_stamp) = self.joint_state.map(|j| (j.seq, j.stamp_ns)).unwrap_or((0, 0));
        // Also the last output: the final status reports what was published last.
        self.last = JointRates {
            seq: self.out_seq,
            stamp_ns: now_ns,
            joint_state_seq: js_seq,
            joint_state_stamp_ns: js_stamp,
            command_seq,
            dof: self.robot.dof() as u32,
            status: self.last_status as u32,
            flags: self.last_status.flag() | crate::contract::FLAG_FINAL,
            sigma_min: -1.0,
            scale: 1.0,
            ..JointRates::default()
        };
        self.last
    }
}
