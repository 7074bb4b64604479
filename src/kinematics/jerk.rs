//! The jerk-limited output stage: the last step between the limits (`limits::apply`) and the
//! published rates, when the robot has jerk limits. docs/output-stage.md states the rules
//! of the whole output stage in one place.
//!
//! Phase-synchronised: the rate vector moves along the straight line from the previous
//! rates to the target with one scalar time law, whose acceleration and jerk bounds are the
//! tightest joint's along that line, so the tool's direction of motion is the commanded one
//! while the speed ramps. The law is the discrete time-optimal one: the largest
//! acceleration from which braking at the jerk bound still stops exactly at the target
//! (`JointLimits::braking_speed`, the position stage's exact discrete profile, one
//! derivative up). An acceleration left over from an earlier line (the target moved
//! mid-ramp) is turned toward the new line within the jerk bound, by one common scale on
//! the wanted change of acceleration, so the bounds always hold.
//!
//! Two per-joint guards follow, each able to stop within the jerk bound: the speed never
//! leaves the velocity box, and a joint moving toward a position bound keeps its
//! jerk-limited stopping distance inside it. They cut only the joints that need it, and
//! give way to the jerk bound when both cannot hold (a joint state that jumped).
//!
//! Invariant: pure arithmetic on fixed-size vectors; no allocation, clock or I/O. Every
//! division by a limit is done once, in [`JerkShaper::new`].

use super::limits::JointLimits;
use super::{JointVec, MAX_DOF};

/// What [`JerkShaper::shape`] produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shaped {
    /// The rates to publish (rad/s).
    pub qdot: JointVec,
    /// `(qdot - prev) / dt` (rad/s^2): the next tick's previous acceleration.
    pub acceleration: JointVec,
    /// The output is not yet the target (a ramp is under way).
    pub ramping: bool,
    /// Bit `i`: joint `i`'s acceleration was cut by its velocity box or its hard position
    /// bound (the direction of the change is then no longer the commanded one).
    pub guarded: u8,
    /// Bit `i`: of those, the cut came from the position bound.
    pub position_guarded: u8,
}

/// One value per joint lane, `MAX_DOF` of them (zero past the robot's dof). The shaper
/// works on plain arrays: fixed-length loops without bounds checks, which the compiler
/// turns into vector instructions (the nalgebra forms cost about twice the instructions).
type Lanes = [f64; MAX_DOF];

/// `N` lanes as a joint vector, zero past them.
#[inline(always)]
fn padded<const N: usize>(v: &[f64; N]) -> JointVec {
    JointVec::from_fn(|i, _| if i < N { v[i] } else { 0.0 })
}

/// `max` of two finite values as one instruction (`f64::max`'s NaN handling costs a
/// compare and a blend; the shaper's values are finite: the goal is sanitised first).
#[inline(always)]
fn fmax(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// The output stage for one robot at one period: its limits and their inverses, computed
/// once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JerkShaper {
    dof: usize,
    dt: f64,
    inv_dt: f64,
    /// All ones on the robot's lanes, zero past dof: the goal's lane selection as one
    /// bitwise and (a per-lane `i < dof` test costs a compare and an insert per lane).
    lane_mask: [u64; MAX_DOF],
    lower: Lanes,
    upper: Lanes,
    velocity: Lanes,
    acceleration: Lanes,
    jerk: Lanes,
    inv_acceleration: Lanes,
    inv_jerk: Lanes,
    /// `jerk * dt`: the most the acceleration may change in a tick (rad/s^2).
    jerk_step: Lanes,
    /// `1 / jerk_step` (zero past dof), for the common scale on the change.
    inv_jerk_step: Lanes,
    /// `min(jerk_step, acceleration)`: the largest acceleration of a landing step.
    land_accel: Lanes,
    /// [`Self::clear_of_bounds`] for a landing, whose acceleration is at most `land_accel`
    /// (`A`): each term taken at that bound, so that only the speed varies (the test's
    /// terms all grow with the acceleration, so this one is stricter). The speed bound
    /// `vmax - A^2 / 2j - A dt`; the peak's excess `A^2 / 2j`; the stopping distance's
    /// factors `(A + amax) / j + 2 dt` and `1 / (2 amax)`.
    land_speed: Lanes,
    land_peak: Lanes,
    land_stop_linear: Lanes,
    land_stop_square: Lanes,
    /// Per joint, `JointLimits::jerk_lag`: how far the position stage plans its braking
    /// early (rad), for `JointLimits::apply_lagged`.
    pub braking_lag: JointVec,
}

impl JerkShaper {
    /// `None` when the limits have no jerk limits.
    pub fn new(limits: &JointLimits, dt: f64) -> Option<Self> {
        if !limits.jerk_limited() {
            return None;
        }
        let n = limits.dof.min(MAX_DOF);
        let lanes =
            |f: &dyn Fn(usize) -> f64| -> Lanes { std::array::from_fn(|i| if i < n { f(i) } else { 0.0 }) };
        // The largest acceleration of a landing step: it must also return to zero within
        // the jerk bound next tick.
        let land = |i: usize| (limits.jerk[i] * dt).min(limits.acceleration[i]);
        // How far the speed can still rise while the jerk bound brings that acceleration
        // to zero.
        let land_excess = |i: usize| land(i) * land(i) / (2.0 * limits.jerk[i]);
        Some(Self {
            dof: n,
            dt,
            inv_dt: 1.0 / dt,
            lane_mask: std::array::from_fn(|i| if i < n { u64::MAX } else { 0 }),
            lower: lanes(&|i| limits.lower[i]),
            upper: lanes(&|i| limits.upper[i]),
            velocity: lanes(&|i| limits.velocity[i]),
            acceleration: lanes(&|i| limits.acceleration[i]),
            jerk: lanes(&|i| limits.jerk[i]),
            inv_acceleration: lanes(&|i| 1.0 / limits.acceleration[i]),
            inv_jerk: lanes(&|i| 1.0 / limits.jerk[i]),
            jerk_step: lanes(&|i| limits.jerk[i] * dt),
            inv_jerk_step: lanes(&|i| 1.0 / (limits.jerk[i] * dt)),
            land_accel: lanes(&|i| land(i)),
            land_speed: lanes(&|i| limits.velocity[i] - land_excess(i) - land(i) * dt),
            land_peak: lanes(&land_excess),
            land_stop_linear: lanes(&|i| (land(i) + limits.acceleration[i]) / limits.jerk[i] + 2.0 * dt),
            land_stop_square: lanes(&|i| 0.5 / limits.acceleration[i]),
            braking_lag: JointVec::from_fn(|i, _| if i < n { limits.jerk_lag(i) } else { 0.0 }),
        })
    }

    /// The distance (>= 0) a joint moving at `v` toward a bound (positive: toward it) with
    /// acceleration `a` (positive: speeding up toward it) covers before its speed first
    /// reaches zero, braking at jerk `j` until the deceleration is `amax` and at `amax`
    /// from then on (continuous time; the caller adds the discrete steps' excess).
    pub fn stopping_distance(v: f64, a: f64, amax: f64, j: f64) -> f64 {
        let a = a.clamp(-amax, amax);
        if v < 0.0 {
            // Moving away: it comes back only if the acceleration toward the bound outlasts
            // the speed away; from the speed's peak (where the braking jerk has brought the
            // acceleration to zero) on, it is a stop from zero acceleration. The way out
            // and back is ignored: conservative.
            let peak = if a > 0.0 { v + a * a / (2.0 * j) } else { v };
            return if peak > 0.0 {
                Self::stopping_distance(peak, 0.0, amax, j)
            } else {
                0.0
            };
        }
        let t_a = (a + amax) / j;
        let v1 = v + a * t_a - j * t_a * t_a / 2.0;
        if v1 <= 0.0 {
            let t = (a + (a * a + 2.0 * j * v).sqrt()) / j;
            (v * t + a * t * t / 2.0 - j * t * t * t / 6.0).max(0.0)
        } else {
            v * t_a + a * t_a * t_a / 2.0 - j * t_a * t_a * t_a / 6.0 + v1 * v1 / (2.0 * amax)
        }
    }

    /// The rates to publish this tick, moving from `prev` (last tick's rates) toward
    /// `target` (the output of `JointLimits::apply`, inside the velocity box) so that, at
    /// the period `dt`, every `|a_i| <= amax_i` and `|a_i - prev_accel_i| <= jmax_i dt` with
    /// `a = (qdot - prev) / dt`. `q` is the measured position (for the position guard).
    /// Non-finite target entries (and lanes past dof) are treated as zero motion, as in
    /// `apply`.
    pub fn shape(&self, q: &JointVec, target: &JointVec, prev: &JointVec, prev_accel: &JointVec) -> Shaped {
        // Six lanes for arms of up to six joints (most of them): a quarter less lane work
        // than `MAX_DOF`, the same arithmetic on every lane either way.
        if self.dof <= 6 {
            self.shape_lanes::<6>(q, target, prev, prev_accel)
        } else {
            self.shape_lanes::<MAX_DOF>(q, target, prev, prev_accel)
        }
    }

    /// [`Self::shape`] on `N >= dof` lanes (lanes past dof are zero and pass every test).
    #[inline(always)]
    fn shape_lanes<const N: usize>(
        &self,
        q: &JointVec,
        target: &JointVec,
        prev: &JointVec,
        prev_accel: &JointVec,
    ) -> Shaped {
        let (n, dt, inv_dt) = (self.dof, self.dt, self.inv_dt);
        let lanes = |v: &JointVec| -> [f64; N] {
            let v: Lanes = (*v).into();
            std::array::from_fn(|i| v[i])
        };
        let (q, target, prev, pa) = (lanes(q), lanes(target), lanes(prev), lanes(prev_accel));
        // Vector operations, not a branch per lane: a compare for the finite test (NaN
        // fails it too), a bitwise and for the lanes past dof.
        let goal: [f64; N] = std::array::from_fn(|i| {
            let t = target[i];
            let t = if t.abs() < f64::INFINITY { t } else { 0.0 };
            f64::from_bits(t.to_bits() & self.lane_mask[i])
        });
        let d: [f64; N] = std::array::from_fn(|i| goal[i] - prev[i]);
        // The last step: when the whole remaining change fits one tick, with both its
        // acceleration and the return to zero acceleration next tick inside the jerk bound,
        // land on the target exactly (the law would land there too, up to rounding, which
        // could leave a tail of steps of 1e-8 rad/s wandering about it). Lanes past `dof`
        // are zero and pass; `&`, not `&&`, so the test is one vector pass.
        let a_land: [f64; N] = std::array::from_fn(|i| d[i] * inv_dt);
        let mut lands = true;
        for i in 0..N {
            lands &=
                (a_land[i].abs() <= self.land_accel[i]) & ((a_land[i] - pa[i]).abs() <= self.jerk_step[i]);
        }
        // Landing clear of every bound (the common case while tracking): the target itself
        // (see below), with the landing acceleration, which the test put inside both bounds.
        if lands && self.landing_clear_of_bounds(&q, &prev, &a_land) {
            return Shaped {
                qdot: padded(&goal),
                acceleration: padded(&a_land),
                ramping: false,
                guarded: 0,
                position_guarded: 0,
            };
        }
        let wanted: [f64; N] = if lands {
            a_land
        } else {
            self.along_the_line(&d, &pa)
        };
        // One common scale on the change of acceleration: within the jerk box; both ends in
        // the acceleration box, so the result is too. `1 / max_i (|c_i| / step_i)`, at most 1.
        let change: [f64; N] = std::array::from_fn(|i| wanted[i] - pa[i]);
        let mut worst = 0.0f64;
        for i in 0..N {
            worst = fmax(worst, change[i].abs() * self.inv_jerk_step[i]);
        }
        let s = if worst > 1.0 { 1.0 / worst } else { 1.0 };
        let mut accel: [f64; N] = std::array::from_fn(|i| pa[i] + change[i] * s);
        let (mut guarded, mut position_guarded) = (0u8, 0u8);
        if !self.clear_of_bounds(&q, &prev, &accel) {
            for i in 0..n {
                let (cut, by_position) = self.guard(i, q[i], prev[i], pa[i], &mut accel[i]);
                guarded |= (cut as u8) << i;
                position_guarded |= (by_position as u8) << i;
            }
        }
        // Landing: the target itself, not `prev + (target - prev) / dt * dt`, which can miss
        // it by an ulp (a client waiting for exactly its jog rate would wait forever).
        let qdot: [f64; N] = if lands && guarded == 0 {
            goal
        } else {
            std::array::from_fn(|i| prev[i] + accel[i] * dt)
        };
        let acceleration: [f64; N] = std::array::from_fn(|i| (qdot[i] - prev[i]) * inv_dt);
        let mut ramping = false;
        for i in 0..N {
            ramping |= qdot[i] != goal[i];
        }
        Shaped {
            qdot: padded(&qdot),
            acceleration: padded(&acceleration),
            ramping,
            guarded,
            position_guarded,
        }
    }

    /// The acceleration wanted toward the target along the line of the change `d`: within
    /// the tightest joint's acceleration and jerk bounds on that line and its braking
    /// profile, from the previous acceleration `pa` projected on it.
    #[inline(always)]
    fn along_the_line<const N: usize>(&self, d: &[f64; N], pa: &[f64; N]) -> [f64; N] {
        let (dt, inv_dt) = (self.dt, self.inv_dt);
        // On the line `u = d / x` (x = |d|) the tightest joint's bounds are
        // `1 / max_i (|u_i| / limit_i) = x / max_i (|d_i| / limit_i)`: the maxima need
        // neither the square root nor a division, so the divisions below run side by
        // side instead of one after the other (the inverses are zero past dof).
        let (mut x2, mut a_max, mut j_max, mut a0_x) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for i in 0..N {
            let di = d[i].abs();
            x2 += d[i] * d[i];
            a_max = fmax(a_max, di * self.inv_acceleration[i]);
            j_max = fmax(j_max, di * self.inv_jerk[i]);
            a0_x += pa[i] * d[i];
        }
        if x2 > 0.0 {
            let x = x2.sqrt();
            let inv_x = 1.0 / x;
            let (a_line, j_line) = (x / a_max, x / j_max);
            let a0 = a0_x * inv_x;
            // `braking_speed(x, j_line, dt)`: x in units of j_line dt^2 is j_max / dt^2.
            let brake = JointLimits::braking_units(j_max * inv_dt * inv_dt) * j_line * dt;
            let hi = a_line.min(a0 + j_line * dt).min(brake);
            // The acceleration left from the previous line, projected on this one, may
            // exceed this line's bound: the wanted one stays inside it (the common scale
            // below then takes the jerk bound into account).
            let lo = (-a_line).max(a0 - j_line * dt).min(a_line);
            let scale = hi.max(lo) * inv_x;
            std::array::from_fn(|i| d[i] * scale)
        } else {
            [0.0; N]
        }
    }

    /// Every joint far enough from its velocity and position bounds that neither guard can
    /// cut it: the guards' sufficient tests (below) made stricter still (speed and
    /// acceleration in either direction, the nearer position bound), on all lanes at
    /// once. The common case in tracking; `guard` runs only when this fails. Lanes past
    /// `dof` are zero throughout and pass.
    #[inline(always)]
    fn clear_of_bounds<const N: usize>(&self, q: &[f64; N], prev: &[f64; N], accel: &[f64; N]) -> bool {
        let dt = self.dt;
        let mut clear = true;
        for i in 0..N {
            let v1 = (prev[i] + accel[i] * dt).abs();
            let a = accel[i].abs();
            let peak = v1 + a * a * self.inv_jerk[i] * 0.5;
            let speed = peak + a * dt;
            let dist = (self.upper[i] - q[i]).min(q[i] - self.lower[i]);
            let stop = peak * (a + self.acceleration[i]) * self.inv_jerk[i]
                + peak * peak * self.inv_acceleration[i] * 0.5
                + peak * (2.0 * dt);
            clear &= (speed <= self.velocity[i]) & (stop <= dist);
        }
        clear
    }

    /// [`Self::clear_of_bounds`] for a landing step (`|accel_i| <= land_accel_i`, which the
    /// landing test checked), with the acceleration's terms at that bound, precomputed:
    /// about half the arithmetic, and stricter (every term grows with the acceleration),
    /// so whatever passes here passes there (at the landing's largest acceleration itself
    /// the two are the same bound, equal up to rounding; `clear_of_bounds`'s margin over
    /// the guards is far larger). A landing near a bound that fails here takes the general
    /// path, which lands as well when the guards let it.
    #[inline(always)]
    fn landing_clear_of_bounds<const N: usize>(
        &self,
        q: &[f64; N],
        prev: &[f64; N],
        accel: &[f64; N],
    ) -> bool {
        let dt = self.dt;
        let mut clear = true;
        for i in 0..N {
            let v1 = (prev[i] + accel[i] * dt).abs();
            let peak = v1 + self.land_peak[i];
            let dist = (self.upper[i] - q[i]).min(q[i] - self.lower[i]);
            let stop = peak * (self.land_stop_linear[i] + peak * self.land_stop_square[i]);
            clear &= (v1 <= self.land_speed[i]) & (stop <= dist);
        }
        clear
    }

    /// The two per-joint guards on joint `i`'s acceleration `a`: (cut at all, cut by the
    /// position bound). Each first tries a sufficient test without a square root; the
    /// exact profile runs only near a bound.
    #[inline(always)]
    fn guard(&self, i: usize, q: f64, prev: f64, prev_accel: f64, a: &mut f64) -> (bool, bool) {
        let (dt, amax, j, vmax) = (self.dt, self.acceleration[i], self.jerk[i], self.velocity[i]);
        let inv_j = self.inv_jerk[i];
        let step = self.jerk_step[i];
        let band_lo = (-amax).max(prev_accel - step);
        let band_hi = amax.min(prev_accel + step);
        let mut cut = false;
        // The velocity box: the speed this tick plus what braking the acceleration at the
        // jerk bound adds (a^2 / 2j, and a tick for the discrete steps) must fit.
        let v1 = prev + *a * dt;
        if v1.abs() + *a * *a * 0.5 * inv_j + a.abs() * dt > vmax {
            let v_hi = JointLimits::braking_speed(vmax - prev, j, dt);
            let v_lo = -JointLimits::braking_speed(vmax + prev, j, dt);
            if *a > v_hi || *a < v_lo {
                *a = a.clamp(v_lo, v_hi.max(v_lo));
                cut = true;
            }
        }
        // The hard position bound in the direction of motion.
        let (dist, sign) = if prev + *a * dt >= 0.0 {
            (self.upper[i] - q, 1.0)
        } else {
            (q - self.lower[i], -1.0)
        };
        let fits = |a: f64| {
            let v = sign * (prev + a * dt);
            // A joint already past the bound (a measured position within the input
            // tolerance) may rest or move back; it may not move further out.
            Self::stopping_distance(v, sign * a, amax, j) + 2.0 * v.max(0.0) * dt <= dist.max(0.0)
        };
        // Sufficient: at most the peak speed (v plus a^2 / 2j) for the swing of the
        // acceleration to -amax, then a constant-deceleration stop from that peak.
        let (v_t, a_t) = (sign * (prev + *a * dt), (sign * *a).max(0.0));
        let peak = v_t.max(0.0) + a_t * a_t * 0.5 * inv_j;
        let bound =
            peak * (a_t + amax) * inv_j + peak * peak * 0.5 * self.inv_acceleration[i] + 2.0 * peak * dt;
        let mut by_position = false;
        if dist.is_finite() && bound > dist && !fits(*a) {
            // The largest acceleration toward the bound that still stops before it, by
            // bisection over the band (the stopping distance grows with it).
            let (mut ok, mut bad) = if sign > 0.0 { (band_lo, *a) } else { (band_hi, *a) };
            if fits(ok) {
                for _ in 0..40 {
                    let mid = 0.5 * (ok + bad);
                    if fits(mid) {
                        ok = mid;
                    } else {
                        bad = mid;
                    }
                }
            }
            *a = ok;
            cut = true;
            by_position = true;
        }
        if cut {
            *a = a.clamp(band_lo, band_hi);
        }
        (cut, by_position)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Limits for `dof` joints from per-joint draws: bounds around zero, and velocity,
    /// acceleration and jerk limits of the shipped robots' orders of magnitude.
    fn limits(dof: usize, draws: &[(f64, f64, f64, f64)]) -> JointLimits {
        let mut l = JointLimits::unset(dof);
        for (i, &(range, v, a, j)) in draws.iter().take(dof).enumerate() {
            l.lower[i] = -range;
            l.upper[i] = range;
            l.velocity[i] = v;
            l.acceleration[i] = a;
            l.jerk[i] = j;
        }
        l
    }

    proptest! {
        // Each case is a few microseconds: enough of them that a difference confined to
        // one lane in one kind of tick (a landing missed only by the sixth joint) shows.
        #![proptest_config(ProptestConfig::with_cases(4096))]
        /// The six-lane form that arms of up to six joints run is the eight-lane form
        /// exactly (bit for bit: the extra lanes are zero, and every sum and maximum runs
        /// in lane order, so zeros past dof change nothing); the eight-lane form is the one
        /// the seven-joint property tests (`tests/integration/jerk.rs`) drive. `landing`
        /// draws slow, mid-range states about one tick's landing from their target (some
        /// land, some just miss), else anywhere in the boxes, bounds included, so
        /// landings, ramps and both guards all occur.
        #[test]
        fn six_lanes_are_eight_lanes_for_arms_of_up_to_six_joints(
            dof in 1usize..=6,
            landing in any::<bool>(),
            draws in proptest::collection::vec(
                (0.5f64..3.0, 0.5f64..4.0, 2.0f64..30.0, 50.0f64..5000.0), 6),
            state in proptest::collection::vec(
                (-1.1f64..1.1, -1.2f64..1.2, -1.0f64..1.0, -1.0f64..1.0), 6),
        ) {
            let l = limits(dof, &draws);
            let dt = 1e-3;
            let shaper = JerkShaper::new(&l, dt).unwrap();
            let mut q = JointVec::zeros();
            let (mut target, mut prev, mut accel) = (JointVec::zeros(), JointVec::zeros(), JointVec::zeros());
            for (i, &(pos, t, p, a)) in state.iter().take(dof).enumerate() {
                q[i] = pos * l.upper[i];
                prev[i] = p * l.velocity[i];
                if landing {
                    // Slow and mid-range: clear of the guards, so a landing is possible.
                    q[i] *= 0.5;
                    prev[i] *= 0.1;
                    let step = (l.jerk[i] * dt).min(l.acceleration[i]);
                    accel[i] = 0.5 * a * step;
                    target[i] = prev[i] + t * step * dt;
                } else {
                    accel[i] = a * l.acceleration[i];
                    target[i] = t * l.velocity[i];
                }
            }
            let six = shaper.shape(&q, &target, &prev, &accel);
            let eight = shaper.shape_lanes::<MAX_DOF>(&q, &target, &prev, &accel);
            prop_assert_eq!(six, eight);
        }
    }

    /// The landing's bound test stands in for `clear_of_bounds` on a landing, so it must
    /// be stricter: every state it passes, with any acceleration a landing can have
    /// (`|a_i| <= land_accel_i`), passes `clear_of_bounds` too. 20,000 states from a fixed
    /// generator on random limits: positions and speeds across the boxes, and one joint put
    /// on an edge (the landing test's speed bound after or before the step, its stopping
    /// distance equal to the distance left, the velocity limit itself, or the general
    /// test's distance edge at the landing's largest acceleration), where a term missing
    /// from the landing test would show. Both outcomes must occur often (at least
    /// 10% each), so the implication is not checked on an empty set.
    #[test]
    fn landing_clear_of_bounds_is_stricter_than_clear_of_bounds() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = |lo: f64, hi: f64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            lo + (hi - lo) * (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let dt = 1e-3;
        let (mut passed, cases) = (0usize, 20_000usize);
        for case in 0..cases {
            let draws: Vec<_> = (0..6)
                .map(|_| {
                    (
                        uniform(0.5, 3.0),
                        uniform(0.5, 4.0),
                        uniform(2.0, 30.0),
                        uniform(50.0, 5000.0),
                    )
                })
                .collect();
            let l = limits(6, &draws);
            let shaper = JerkShaper::new(&l, dt).unwrap();
            let mut q = [0.0; MAX_DOF];
            let mut prev = [0.0; MAX_DOF];
            let mut accel = [0.0; MAX_DOF];
            for i in 0..6 {
                q[i] = uniform(-0.9, 0.9) * l.upper[i];
                prev[i] = uniform(-0.6, 0.6) * l.velocity[i];
                accel[i] = uniform(-1.0, 1.0) * shaper.land_accel[i];
            }
            let k = case % 6;
            let sign = if uniform(-1.0, 1.0) < 0.0 { -1.0 } else { 1.0 };
            match case % 5 {
                0 => prev[k] = sign * shaper.land_speed[k] - accel[k] * dt,
                1 => {
                    let peak = (prev[k] + accel[k] * dt).abs() + shaper.land_peak[k];
                    let stop = peak * (shaper.land_stop_linear[k] + peak * shaper.land_stop_square[k]);
                    q[k] = sign * (l.upper[k] - stop);
                }
                // At the velocity limit: past the landing test's speed bound, and past the
                // general one's whenever the acceleration is not zero.
                2 => prev[k] = sign * l.velocity[k] - accel[k] * dt,
                // On the speed bound before this tick's step, the whole landing step adding
                // to it (the edge of a test that left the step out).
                3 => {
                    prev[k] = sign * shaper.land_speed[k];
                    accel[k] = sign * shaper.land_accel[k];
                }
                // Just short of the general test's own distance edge at the landing's largest
                // acceleration, found by bisection on the distance left: the landing test,
                // whose terms are taken there, must fail it too (a test that left out a
                // term would pass it).
                _ => {
                    accel[k] = sign * shaper.land_accel[k];
                    let (mut short, mut enough) = (0.0, 2.0 * l.upper[k]);
                    for _ in 0..100 {
                        let mid = 0.5 * (short + enough);
                        q[k] = sign * (l.upper[k] - mid);
                        if shaper.clear_of_bounds(&q, &prev, &accel) {
                            enough = mid;
                        } else {
                            short = mid;
                        }
                    }
                    // 1e-12 further in: at that acceleration the two tests are the same
                    // bound, computed in a different order, so they may differ by rounding.
                    q[k] = sign * (l.upper[k] - short * (1.0 - 1e-12));
                }
            }
            if shaper.landing_clear_of_bounds(&q, &prev, &accel) {
                passed += 1;
                assert!(
                    shaper.clear_of_bounds(&q, &prev, &accel),
                    "the landing test passed a state the general test fails: q {q:?}, prev {prev:?}, accel {accel:?}, limits {l:?}"
                );
            }
        }
        assert!(
            passed >= cases / 10 && passed <= cases - cases / 10,
            "{passed} of {cases} states passed the landing test: one outcome is too rare to test"
        );
    }
}
