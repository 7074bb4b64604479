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

/// The output stage for one robot at one period: its limits and their inverses, computed
/// once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JerkShaper {
    dof: usize,
    dt: f64,
    inv_dt: f64,
    lower: JointVec,
    upper: JointVec,
    velocity: JointVec,
    acceleration: JointVec,
    jerk: JointVec,
    inv_acceleration: JointVec,
    inv_jerk: JointVec,
    /// `jerk * dt`: the most the acceleration may change in a tick (rad/s^2).
    jerk_step: JointVec,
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
        let inv = |v: &JointVec| JointVec::from_fn(|i, _| if i < n { 1.0 / v[i] } else { 0.0 });
        Some(Self {
            dof: n,
            dt,
            inv_dt: 1.0 / dt,
            lower: limits.lower,
            upper: limits.upper,
            velocity: limits.velocity,
            acceleration: limits.acceleration,
            jerk: limits.jerk,
            inv_acceleration: inv(&limits.acceleration),
            inv_jerk: inv(&limits.jerk),
            jerk_step: limits.jerk * dt,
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
    /// Non-finite target entries are treated as zero motion, as in `apply`.
    pub fn shape(&self, q: &JointVec, target: &JointVec, prev: &JointVec, prev_accel: &JointVec) -> Shaped {
        let (n, dt, inv_dt) = (self.dof, self.dt, self.inv_dt);
        let goal = if target.iter().all(|x| x.is_finite()) {
            *target
        } else {
            JointVec::from_fn(|i, _| {
                if i < n && target[i].is_finite() {
                    target[i]
                } else {
                    0.0
                }
            })
        };
        let d = goal - prev;
        // The last step: when the whole remaining change fits one tick, with both its
        // acceleration and the return to zero acceleration next tick inside the jerk bound,
        // land on the target exactly (the law would land there too, up to rounding, which
        // could leave a tail of steps of 1e-8 rad/s wandering about it). Whole vectors:
        // lanes past `dof` are zero and pass.
        let a_land = d * inv_dt;
        let lands = (0..MAX_DOF).all(|i| {
            let step = self.jerk_step[i];
            a_land[i].abs() <= step.min(self.acceleration[i]) && (a_land[i] - prev_accel[i]).abs() <= step
        });
        let wanted = if lands {
            a_land
        } else {
            let x = d.norm();
            if x > 0.0 {
                let u = d * (1.0 / x);
                // The line's bounds: the tightest joint's, `1 / max_i (|u_i| / limit_i)`.
                let (mut a_inv, mut j_inv) = (0.0f64, 0.0f64);
                for i in 0..n {
                    let ui = u[i].abs();
                    a_inv = a_inv.max(ui * self.inv_acceleration[i]);
                    j_inv = j_inv.max(ui * self.inv_jerk[i]);
                }
                let (a_line, j_line) = (1.0 / a_inv, 1.0 / j_inv);
                let a0 = prev_accel.dot(&u);
                let hi = a_line
                    .min(a0 + j_line * dt)
                    .min(JointLimits::braking_speed(x, j_line, dt));
                // The acceleration left from the previous line, projected on this one, may
                // exceed this line's bound: the wanted one stays inside it (the common scale
                // below then takes the jerk bound into account).
                let lo = (-a_line).max(a0 - j_line * dt).min(a_line);
                u * hi.max(lo)
            } else {
                JointVec::zeros()
            }
        };
        // One common scale on the change of acceleration: within the jerk box; both ends in
        // the acceleration box, so the result is too.
        let change = wanted - prev_accel;
        let mut s: f64 = 1.0;
        if (0..MAX_DOF).any(|i| change[i].abs() > self.jerk_step[i]) {
            for i in 0..n {
                let c = change[i].abs();
                if c > self.jerk_step[i] {
                    s = s.min(self.jerk_step[i] / c);
                }
            }
        }
        let mut accel = prev_accel + change * s;
        let (mut guarded, mut position_guarded) = (0u8, 0u8);
        if !self.clear_of_bounds(q, prev, &accel) {
            for i in 0..n {
                let (cut, by_position) = self.guard(i, q[i], prev[i], prev_accel[i], &mut accel[i]);
                guarded |= (cut as u8) << i;
                position_guarded |= (by_position as u8) << i;
            }
        }
        // Landing: the target itself, not `prev + (target - prev) / dt * dt`, which can miss
        // it by an ulp (a client waiting for exactly its jog rate would wait forever).
        let qdot = if lands && guarded == 0 {
            goal
        } else {
            prev + accel * dt
        };
        let acceleration = (qdot - prev) * inv_dt;
        let ramping = qdot != goal;
        Shaped {
            qdot,
            acceleration,
            ramping,
            guarded,
            position_guarded,
        }
    }

    /// Every joint far enough from its velocity and position bounds that neither guard can
    /// cut it: the guards' sufficient tests (below) made stricter still (speed and
    /// acceleration in either direction, the nearer position bound), on whole vectors at
    /// once. The common case in tracking; `guard` runs only when this fails. Lanes past
    /// `dof` are zero throughout and pass.
    #[inline(always)]
    fn clear_of_bounds(&self, q: &JointVec, prev: &JointVec, accel: &JointVec) -> bool {
        let dt = self.dt;
        let v1 = (prev + accel * dt).abs();
        let a = accel.abs();
        let peak = v1 + a.component_mul(&a).component_mul(&self.inv_jerk) * 0.5;
        let speed = peak + a * dt;
        let dist = (self.upper - q).inf(&(q - self.lower));
        let stop = peak
            .component_mul(&(a + self.acceleration))
            .component_mul(&self.inv_jerk)
            + peak.component_mul(&peak).component_mul(&self.inv_acceleration) * 0.5
            + peak * (2.0 * dt);
        (0..MAX_DOF).all(|i| speed[i] <= self.velocity[i] && stop[i] <= dist[i])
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
