//! The output stage, the step's last part (docs/output-stage.md): the velocity,
//! acceleration and position limits on the desired rates (a null-space motion giving way
//! first), the jerk-limited shaper when the robot has jerk limits, the wall-clock budget
//! that paces its steps, and the final message.
//!
//! Invariant: no allocation, no clock, no I/O, no panic on any input.

use super::Servo;
use crate::contract::{JointRates, StatusCode};
use crate::kinematics::JointVec;

/// The most output steps the budget banks: after a pause, the next step may come at
/// `COALESCE_PERIOD_FRACTION` of a period after the one before it, never sooner.
/// A new servo starts with the bank full.
pub(super) const STEP_BUDGET_MAX: f64 = 2.0 - crate::contract::COALESCE_PERIOD_FRACTION;

impl Servo {
    /// Whether the output stage may step at `now_ns`: always in the clocked mode; in the
    /// modes that tick on the controller's samples, when the budget the wall-clock time
    /// since the previous tick earned (one step per period) holds a whole step.
    pub(super) fn take_step(&mut self, now_ns: u64) -> bool {
        let elapsed = self.last_tick_ns.map(|t| now_ns.saturating_sub(t));
        self.last_tick_ns = Some(now_ns);
        let Some(budget) = &mut self.step_budget else {
            return true;
        };
        if let Some(e) = elapsed {
            *budget = (*budget + e as f64 * 1e-9 / self.dt).min(STEP_BUDGET_MAX);
        }
        if *budget >= 1.0 {
            *budget -= 1.0;
            true
        } else {
            false
        }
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
