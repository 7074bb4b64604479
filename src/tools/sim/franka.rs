//! `sim --limits franka`: the Franka Control Interface's checks on a joint-velocity
//! command stream, as the Panda's controller applies them every 1 kHz cycle. A commanded
//! velocity, its difference from the last one (acceleration) and that difference's
//! difference (jerk) must stay within the Panda's published joint limits, or the robot's
//! discontinuity reflexes stop it; and a cycle without a new command is a missed one, 20
//! in a row aborting the motion (libfranka's communication-constraints violation). Pure:
//! the cycle's command (or its absence) and the cycle time enter as values.

/// The Panda's joint limits, as Franka publishes them for FCI ("Robot and interface
/// specifications"): velocity (rad/s), acceleration (rad/s^2), jerk (rad/s^3).
pub const DQ_MAX: [f64; 7] = [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100];
pub const DDQ_MAX: [f64; 7] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
pub const DDDQ_MAX: [f64; 7] = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];

/// Missed cycles in a row that abort the motion.
pub const MAX_MISSED_IN_A_ROW: u32 = 20;

/// What the checks counted (`SimSummary::franka`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct FrankaCounts {
    /// Cycles whose command broke a limit, per limit (one count per cycle).
    pub velocity_violations: u64,
    pub acceleration_violations: u64,
    pub jerk_violations: u64,
    /// Of the acceleration and jerk violations, those in the first two commands after a
    /// missed cycle: the robot held the last command through the miss, so the next one
    /// brings two cycles of change at once. The reflex is as real (FCI stops the motion);
    /// the cause is the missed cycle (the machine, the network), not the servo's output.
    pub violations_after_missed: u64,
    /// Cycles without a new command.
    pub missed_cycles: u64,
    /// Motions aborted: `MAX_MISSED_IN_A_ROW` missed cycles in a row.
    pub aborts: u64,
}

/// The checker's state between cycles.
#[derive(Clone, Debug, Default)]
pub struct FrankaChecks {
    pub counts: FrankaCounts,
    prev: Option<[f64; 7]>,
    prev_acc: Option<[f64; 7]>,
    missed_in_a_row: u32,
    /// Commands since the last missed cycle (the first two see the miss's jump).
    since_missed: u32,
    /// The first command came: a control loop runs (cycles before it are not missed).
    started: bool,
}

impl FrankaChecks {
    /// One controller cycle of `dt` seconds: the new command (rad/s, 7 joints), or
    /// `None` when none came. True while the motion runs (false once aborted, until the
    /// next command: a restarted control loop).
    pub fn cycle(&mut self, cmd: Option<&[f64; 7]>, dt: f64) -> bool {
        let Some(v) = cmd else {
            if !self.started {
                return true;
            }
            self.counts.missed_cycles += 1;
            self.missed_in_a_row += 1;
            self.since_missed = 0;
            if self.missed_in_a_row == MAX_MISSED_IN_A_ROW {
                self.counts.aborts += 1;
                // The aborted motion restarts from rest.
                self.prev = None;
                self.prev_acc = None;
            }
            return self.missed_in_a_row < MAX_MISSED_IN_A_ROW;
        };
        self.missed_in_a_row = 0;
        if !self.started {
            self.since_missed = 2;
        }
        self.started = true;
        let after_miss = self.since_missed < 2;
        self.since_missed = self.since_missed.saturating_add(1);
        let before = self.counts.acceleration_violations + self.counts.jerk_violations;
        let over = |x: f64, max: f64| x.abs() > max * (1.0 + 1e-9);
        if (0..7).any(|i| over(v[i], DQ_MAX[i])) {
            self.counts.velocity_violations += 1;
        }
        let acc = self.prev.map(|p| std::array::from_fn(|i| (v[i] - p[i]) / dt));
        if let Some(a) = acc {
            if (0..7).any(|i| over(a[i], DDQ_MAX[i])) {
                self.counts.acceleration_violations += 1;
            }
            if let Some(pa) = self.prev_acc
                && (0..7).any(|i| over((a[i] - pa[i]) / dt, DDDQ_MAX[i]))
            {
                self.counts.jerk_violations += 1;
            }
        }
        if after_miss && self.counts.acceleration_violations + self.counts.jerk_violations > before {
            self.counts.violations_after_missed += 1;
        }
        self.prev = Some(*v);
        self.prev_acc = acc;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    #[test]
    fn a_smooth_ramp_within_the_limits_passes() {
        let mut c = FrankaChecks::default();
        // Joint 2's jerk limit 3750 rad/s^3 over 2 ms, then constant acceleration.
        let mut v = [0.0; 7];
        let mut a = 0.0;
        for k in 0..200 {
            if k < 2 {
                a += 3.75;
            }
            v[1] += a * DT;
            assert!(c.cycle(Some(&v), DT));
        }
        assert_eq!(c.counts, FrankaCounts::default(), "{:?}", c.counts);
    }

    #[test]
    fn a_step_breaks_the_acceleration_and_jerk_limits_and_a_fast_joint_the_velocity_limit() {
        let mut c = FrankaChecks::default();
        c.cycle(Some(&[0.0; 7]), DT);
        c.cycle(Some(&[0.0; 7]), DT);
        c.cycle(Some(&[0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), DT);
        assert_eq!(
            (c.counts.acceleration_violations, c.counts.jerk_violations),
            (1, 1)
        );
        c.cycle(Some(&[0.1, 0.0, 0.0, 0.0, 0.0, 2.7, 0.0]), DT);
        assert_eq!(c.counts.velocity_violations, 1);
    }

    /// A ramp at the jerk limit is fine cycle by cycle; a missed cycle in it makes the
    /// next command carry two cycles of change: a violation, counted as after a miss.
    #[test]
    fn a_missed_cycle_in_a_ramp_breaks_the_limits_and_is_counted_as_after_a_miss() {
        let mut c = FrankaChecks::default();
        // Joint 1 ramps its acceleration at 7500 rad/s^3 (its jerk limit) up to 15 rad/s^2.
        let mut v = [0.0; 7];
        let mut a = 0.0f64;
        let step = |c: &mut FrankaChecks, v: &mut [f64; 7], a: &mut f64, send: bool| {
            *a = (*a + 7500.0 * DT).min(15.0);
            v[0] += *a * DT;
            c.cycle(send.then_some(&*v), DT);
        };
        for _ in 0..4 {
            step(&mut c, &mut v, &mut a, true);
        }
        assert_eq!(c.counts.acceleration_violations + c.counts.jerk_violations, 0);
        step(&mut c, &mut v, &mut a, false);
        step(&mut c, &mut v, &mut a, true);
        step(&mut c, &mut v, &mut a, true);
        let broke = c.counts.acceleration_violations + c.counts.jerk_violations;
        assert!(broke > 0, "{:?}", c.counts);
        assert!(c.counts.violations_after_missed > 0 && c.counts.violations_after_missed <= broke);
    }

    #[test]
    fn twenty_missed_cycles_in_a_row_abort_the_motion_nineteen_do_not() {
        let mut c = FrankaChecks::default();
        for _ in 0..100 {
            assert!(c.cycle(None, DT), "before the first command no cycle is missed");
        }
        assert_eq!(c.counts.missed_cycles, 0);
        assert!(c.cycle(Some(&[0.0; 7]), DT));
        for _ in 0..19 {
            assert!(c.cycle(None, DT));
        }
        assert!(c.cycle(Some(&[0.0; 7]), DT));
        assert_eq!(c.counts.aborts, 0);
        for k in 0..25 {
            assert_eq!(c.cycle(None, DT), k < 19, "missed {}", k + 1);
        }
        assert_eq!((c.counts.aborts, c.counts.missed_cycles), (1, 44));
        assert!(c.cycle(Some(&[0.0; 7]), DT), "a new command restarts the motion");
    }
}
