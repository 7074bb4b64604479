//! Joint-space limits, applied in this order to the solver's rates:
//!
//! 1. **velocity**: one common scale factor `s <= 1` so every `|qdot_i| <= vmax_i`; the
//!    direction of motion is kept;
//! 2. **acceleration**, relative to the previous command: the change `qdot - prev` is
//!    scaled by one common factor so every `|qdot_i - prev_i| <= amax_i * dt`; since both
//!    ends are inside the velocity box, so is the result;
//! 3. **position**: the speed toward a bound is capped by a discrete braking profile (at
//!    `BRAKING_FRACTION` of the acceleration limit) that stops the joint at
//!    `bound - margin`; a joint at rest inside the margin gets no motion toward the bound,
//!    motion away is always allowed. With a previous command the cap never drops faster
//!    than the acceleration limit (measured positions arrive early or late on a real
//!    machine; the joint may then dip into the margin), except where a full-acceleration
//!    profile to the bound itself requires it: the bound is never crossed.
//!
//! Position safety wins over the acceleration limit only there: a state that jumps past
//! what full deceleration can stop before the bound gets its rate cut at once.
//!
//! With jerk limits ([`JointLimits::jerk_limited`]) step 2 is replaced by the output stage in
//! [`super::jerk`],
//! which runs after step 3 and moves the published rates toward the limited target with
//! bounded acceleration and jerk, the whole vector on one time law (docs/output-stage.md
//! gives the rules in one place). Step 3 then plans its braking on a distance shortened by
//! the shaper's worst lag behind a braking profile, and the shaper itself keeps every joint
//! able to stop before its hard bound.
//!
//! Invariant: pure arithmetic on fixed-size vectors; no allocation, clock or I/O.

use crate::kinematics::{JointVec, MAX_DOF};

/// Fraction of the acceleration limit the position stage plans its braking with (see
/// `apply`): the rest is headroom for measured positions that arrive early or late.
pub const BRAKING_FRACTION: f64 = 0.5;

/// Per-joint limits of a robot (validated by `config`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    pub dof: usize,
    /// Position bounds (rad).
    pub lower: JointVec,
    pub upper: JointVec,
    /// Velocity limit (rad/s), > 0.
    pub velocity: JointVec,
    /// Acceleration limit (rad/s^2), > 0.
    pub acceleration: JointVec,
    /// Distance inside each position bound where motion toward it stops (rad), >= 0.
    pub position_margin: f64,
    /// Jerk limit (rad/s^3): every entry > 0 for the first `dof` joints, or all zero (no
    /// jerk limit; `config` accepts all or none).
    pub jerk: JointVec,
}

/// What the limits did, for the status flags.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LimitOutcome {
    /// Limited joint rates (rad/s); entries past `dof` are zero.
    pub qdot: JointVec,
    /// Common velocity scale (1 = velocity limits did nothing).
    pub velocity_scale: f64,
    /// Common factor on the change from the previous command (1 = not limited).
    pub acceleration_scale: f64,
    /// Bit `i` set: joint `i`'s rate was cut by its position limit.
    pub position_limited: u8,
}

impl JointLimits {
    /// `n` joints with every bound zero and no margin, for a configuration to fill in.
    pub fn unset(n: usize) -> Self {
        Self {
            dof: n,
            lower: JointVec::zeros(),
            upper: JointVec::zeros(),
            velocity: JointVec::zeros(),
            acceleration: JointVec::zeros(),
            position_margin: 0.0,
            jerk: JointVec::zeros(),
        }
    }

    /// Jerk limits are set: `apply` leaves the acceleration to the output stage ([`super::jerk::JerkShaper`]).
    pub fn jerk_limited(&self) -> bool {
        self.dof > 0 && self.jerk[0] > 0.0
    }

    /// How far (rad) joint `i` can run past a braking profile at `BRAKING_FRACTION` of its
    /// acceleration limit that it is made to follow through the jerk-limited shaper. The
    /// shaper's acceleration lags the profile's: from `+amax` it swings to the profile's
    /// `-a_b` at the jerk limit and then out-decelerates it (it may use the full `amax`).
    /// The speed excess `e(t) = (amax + a_b) t - j t^2 / 2` integrates, until it is gone, to
    /// `(2/3) (amax + a_b)^3 / j^2`. The caller adds `speed * dt` for the discrete steps.
    pub fn jerk_lag(&self, i: usize) -> f64 {
        let (amax, j) = (self.acceleration[i], self.jerk[i]);
        let swing = amax * (1.0 + BRAKING_FRACTION);
        2.0 / 3.0 * swing * swing * swing / (j * j)
    }

    /// Largest speed toward a bound `dist` away (rad) such that, slowing by `amax * dt`
    /// per tick from the next tick on, the joint stops before the bound. Moving at
    /// `v = x * amax dt` now and `v - amax dt`, `v - 2 amax dt`, ... while positive covers
    /// `D = amax dt^2 ((m + 1) x - m (m + 1) / 2)` with `m = ceil(x) - 1`; this inverts
    /// that piecewise-linear, increasing `D`. Because the profile is exact in discrete
    /// time, a joint that follows it never needs more than `amax`, which keeps step 2's
    /// guarantee, and never covers more than `dist`.
    pub(crate) fn braking_speed(dist: f64, amax: f64, dt: f64) -> f64 {
        // `!(dist > 0)` also catches NaN: an unknown distance allows no motion toward the bound.
        if dist.is_nan() || dist <= 0.0 {
            return 0.0;
        }
        // The distance in units of amax dt^2; the speed comes out in units of amax dt.
        Self::braking_units(dist / (amax * dt * dt)) * amax * dt
    }

    /// `braking_speed` in units: `u` the distance in units of `amax dt^2` (> 0), the result
    /// in units of `amax dt`. Split out for the jerk shaper, which knows `u` without a
    /// division by a bound that itself needs one.
    pub(crate) fn braking_units(u: f64) -> f64 {
        // Far from the bound the discrete profile is the continuous one to 1e-7 relative,
        // `sqrt(2 u)`; this also keeps the step counting below finite for any input.
        if u.is_nan() || u > 1e15 {
            return (2.0 * u).sqrt();
        }
        // Smallest m >= 0 with (m + 1)(m + 2) / 2 >= u, from the quadratic, then corrected
        // for rounding (at most a step either way).
        // `ceil` by conversion (two instructions; `f64::ceil` is a library call on baseline
        // x86-64, without SSE4.1), exact for the values here (far below 2^53).
        let r = (-3.0 + (1.0 + 8.0 * u).sqrt()) / 2.0;
        let t = r as i64 as f64;
        let mut m = if t < r { t + 1.0 } else { t }.max(0.0);
        while m > 0.0 && m * (m + 1.0) / 2.0 >= u {
            m -= 1.0;
        }
        while (m + 1.0) * (m + 2.0) / 2.0 < u {
            m += 1.0;
        }
        (u + m * (m + 1.0) / 2.0) / (m + 1.0)
    }

    /// How much of a secondary motion `secondary` (rad/s) to add to `primary`: the largest
    /// `s` in `[0, 1]` with every `|primary + s secondary| <= vmax` and, with a previous
    /// command, `|primary + s secondary - prev| <= amax dt`, so the secondary motion never
    /// makes the primary one scale. The acceleration band is relative to the previous
    /// command, which held last tick's share: the share can then only ramp (by `amax dt`
    /// per tick), never jump. When no share satisfies every bound (the primary itself
    /// changes too fast: the limits that follow will scale it), `last` (the previous
    /// tick's share), so the secondary motion stays continuous through the scaling.
    pub fn secondary_share(
        &self,
        primary: &JointVec,
        secondary: &JointVec,
        prev: Option<&JointVec>,
        dt: f64,
        last: f64,
    ) -> f64 {
        // The feasible shares: an interval, the intersection of one per joint.
        let (mut s_lo, mut s_hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..self.dof.min(MAX_DOF) {
            let (p, s) = (primary[i], secondary[i]);
            if !(p.is_finite() && s.is_finite()) {
                return 0.0;
            }
            let (mut lo, mut hi) = (-self.velocity[i], self.velocity[i]);
            if let Some(prev) = prev {
                let step = self.acceleration[i] * dt;
                lo = lo.max(prev[i] - step);
                hi = hi.min(prev[i] + step);
            }
            if s == 0.0 {
                if p < lo || p > hi {
                    return last.clamp(0.0, 1.0);
                }
                continue;
            }
            let inv = 1.0 / s;
            let (a, b) = ((lo - p) * inv, (hi - p) * inv);
            s_lo = s_lo.max(a.min(b));
            s_hi = s_hi.min(a.max(b));
        }
        if s_lo > s_hi {
            return last.clamp(0.0, 1.0);
        }
        // Feasible: the largest feasible share in [0, 1], or the nearest end.
        s_hi.clamp(0.0, 1.0).max(s_lo.clamp(0.0, 1.0))
    }

    /// Applies the limits. `q` is the measured position, `prev` the previous command (`None`:
    /// no previous command, so no acceleration limit), `dt` the tick period (s). Non-finite
    /// `desired` entries are treated as zero motion.
    ///
    /// One function on purpose: the three stages run in a fixed order on one set of
    /// per-joint arrays (velocity scale, then acceleration scale, then position braking),
    /// and the order is the contract the tests pin; split up, each piece would need the
    /// others' intermediate state passed in and out on the hot path.
    pub fn apply(&self, q: &JointVec, desired: &JointVec, prev: Option<&JointVec>, dt: f64) -> LimitOutcome {
        self.apply_lagged(q, desired, prev, dt, None)
    }

    /// `apply`, with the jerk-limited shaper's lags (`jerk_lag` of each joint) computed
    /// once by the caller (`JerkShaper::braking_lag`) instead of per tick.
    pub fn apply_lagged(
        &self,
        q: &JointVec,
        desired: &JointVec,
        prev: Option<&JointVec>,
        dt: f64,
        lags: Option<&JointVec>,
    ) -> LimitOutcome {
        let n = self.dof.min(MAX_DOF);
        let mut qdot = JointVec::zeros();
        for i in 0..n {
            qdot[i] = if desired[i].is_finite() { desired[i] } else { 0.0 };
        }

        // 1. Velocity: common scale.
        let mut velocity_scale: f64 = 1.0;
        for i in 0..n {
            let mag = qdot[i].abs();
            if mag > self.velocity[i] {
                velocity_scale = velocity_scale.min(self.velocity[i] / mag);
            }
        }
        if velocity_scale < 1.0 {
            qdot *= velocity_scale;
        }

        // 2. Acceleration: common scale on the change.
        let mut acceleration_scale: f64 = 1.0;
        let zero = JointVec::zeros();
        let (prev, accel_on) = match prev {
            Some(p) => (p, true),
            None => (&zero, false),
        };
        // With jerk limits the shaper bounds the acceleration (on the published rates).
        let jerk = self.jerk_limited();
        for i in (0..n).filter(|_| accel_on && !jerk) {
            let change = (qdot[i] - prev[i]).abs();
            let max_change = self.acceleration[i] * dt;
            if change > max_change {
                acceleration_scale = acceleration_scale.min(max_change / change);
            }
        }
        if acceleration_scale < 1.0 {
            for i in 0..n {
                qdot[i] = prev[i] + acceleration_scale * (qdot[i] - prev[i]);
            }
        }

        let position_limited = self.cap_toward_bounds(q, &mut qdot, (prev, accel_on), dt, lags);

        LimitOutcome {
            qdot,
            velocity_scale,
            acceleration_scale,
            position_limited,
        }
    }

    /// Step 3 of [`Self::apply_lagged`], position: each joint's rate `qdot` capped where
    /// its braking profile to the bound requires it; which joints were capped, as bits.
    #[inline(always)]
    fn cap_toward_bounds(
        &self,
        q: &JointVec,
        qdot: &mut JointVec,
        (prev, accel_on): (&JointVec, bool),
        dt: f64,
        lags: Option<&JointVec>,
    ) -> u8 {
        let n = self.dof.min(MAX_DOF);
        let jerk = self.jerk_limited();
        // The target is `bound - margin`, approached on a braking profile at
        // BRAKING_FRACTION of the acceleration limit. The profile is exact only if the joint
        // moves exactly `v dt` per tick; on a real (or virtual) machine the measured
        // position can be several ticks early or late, which would make the cap drop
        // faster than the acceleration limit allows. So, with a previous command, the cap
        // never drops below `prev - amax dt` (the joint may then dip into the margin, which
        // is what the margin is for), unless the hard bound itself needs it: a second,
        // full-acceleration profile to `bound` is never exceeded. A joint at rest inside the
        // margin gets no motion toward the bound.
        let mut position_limited = 0u8;
        for i in 0..n {
            let v = qdot[i];
            if v == 0.0 {
                continue;
            }
            let (mut soft_dist, mut hard_dist, toward) = if v > 0.0 {
                (
                    self.upper[i] - self.position_margin - q[i],
                    self.upper[i] - q[i],
                    v,
                )
            } else {
                (
                    q[i] - self.lower[i] - self.position_margin,
                    q[i] - self.lower[i],
                    -v,
                )
            };
            if jerk {
                // The shaper follows this cap with a lag (see `jerk_lag`).
                let lag = lags.map_or_else(|| self.jerk_lag(i), |l| l[i]) + toward * dt;
                soft_dist -= lag;
                hard_dist -= lag;
            }
            let a_soft = BRAKING_FRACTION * self.acceleration[i];
            // Cheap sufficient test first: the discrete stopping distance from `v` is at
            // most v^2 / (2 a) + v dt, so when that fits, the soft profile allows `v`.
            if toward * (toward / (2.0 * a_soft) + dt) <= soft_dist {
                continue;
            }
            let mut cap = Self::braking_speed(soft_dist, a_soft, dt);
            // The early/late relaxation is relative to the previous command; with jerk
            // limits that is the shaper's output, which lags this cap by design: relaxed to
            // it, the cap would never be caught up with. The shaper's own smoothing takes
            // its place.
            if accel_on && !jerk {
                let prev_toward = if v > 0.0 { prev[i] } else { -prev[i] };
                let amax = self.acceleration[i];
                cap = cap
                    .max(prev_toward - amax * dt)
                    .min(Self::braking_speed(hard_dist, amax, dt));
            }
            let cap = cap.max(0.0);
            if toward > cap {
                qdot[i] = cap.copysign(v);
                position_limited |= 1 << i;
            }
        }
        position_limited
    }

    /// The speeds each joint may move at toward its upper and its lower bound (rad/s, at
    /// least 0) that step 3 leaves alone at `q`, whatever the speed: its braking profile
    /// planned for a joint at its full velocity limit (the most lag), without the
    /// early/late relaxation. Rates within them pass step 3 unchanged, which lets the
    /// collision damper solve with the position limits as constraints of its own.
    pub fn position_caps(&self, q: &JointVec, dt: f64, lags: Option<&JointVec>) -> (JointVec, JointVec) {
        let n = self.dof.min(MAX_DOF);
        let (mut up, mut down) = (JointVec::zeros(), JointVec::zeros());
        for i in 0..n {
            let toward = self.velocity[i];
            let lag = if self.jerk_limited() {
                lags.map_or_else(|| self.jerk_lag(i), |l| l[i]) + toward * dt
            } else {
                0.0
            };
            let a_soft = BRAKING_FRACTION * self.acceleration[i];
            let cap = |dist: f64| {
                let soft = dist - self.position_margin - lag;
                if toward * (toward / (2.0 * a_soft) + dt) <= soft {
                    toward
                } else {
                    Self::braking_speed(soft, a_soft, dt).clamp(0.0, toward)
                }
            };
            up[i] = cap(self.upper[i] - q[i]);
            down[i] = cap(q[i] - self.lower[i]);
        }
        (up, down)
    }
}

#[cfg(test)]
mod tests {
    use super::JointLimits;

    /// `braking_units` inverts the discrete braking distance `D(x) = (m + 1) x - m (m + 1) / 2`,
    /// `m = ceil(x) - 1` (units of amax dt^2 and amax dt): to 1e-12 relative over twelve decades
    /// (the rounding of a few products), and past 1e15 (the continuous form) to 1e-7; an
    /// infinite distance gives an infinite speed, not a hang.
    #[test]
    fn braking_units_inverts_the_discrete_distance() {
        let distance = |x: f64| {
            let m = x.ceil() - 1.0;
            (m + 1.0) * x - m * (m + 1.0) / 2.0
        };
        let mut u = 1e-3;
        while u < 1e18 {
            let x = JointLimits::braking_units(u);
            let tol = if u <= 1e15 { 1e-12 } else { 1e-7 };
            assert!(
                (distance(x) - u).abs() <= tol * u,
                "u {u}: x {x}, D(x) {}",
                distance(x)
            );
            u *= 1.37;
        }
        assert_eq!(JointLimits::braking_units(f64::INFINITY), f64::INFINITY);
    }
}
