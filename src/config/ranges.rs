//! The physically meaningful range of every configuration value, and the checks that
//! hold a value to one: each failure a `(key, reason)` pair naming the range.

use super::validate::Invalid;

pub(super) fn finite(key: &str, v: f64) -> Result<f64, Invalid> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err((key.into(), format!("must be a finite number, got {v}")))
    }
}

pub(super) fn positive(key: &str, v: f64) -> Result<f64, Invalid> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err((key.into(), format!("must be > 0, got {v}")))
    }
}

pub(super) fn non_negative(key: &str, v: f64) -> Result<f64, Invalid> {
    finite(key, v)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err((key.into(), format!("must be >= 0, got {v}")))
    }
}

/// The physically meaningful ranges. A value past one is a unit error (mm for m, deg for
/// rad) or a way to switch a safety rule off (a dead-man timeout of 1e308 s), never a
/// robot: each is refused at load, naming the key. docs/configuration.md lists them.
pub mod bounds {
    /// Link offsets, joint origins, the tool offset (m): the largest serial arms and
    /// gantries measure tens of metres.
    pub const LENGTH_M: f64 = 100.0;
    /// Joint position limits (rad or m): a multi-turn joint of 150 turns, a 1 km axis.
    pub const POSITION: f64 = 1000.0;
    /// Joint velocity limits (rad/s or m/s): the fastest arms' joints turn at 10-30 rad/s.
    pub const VELOCITY: f64 = 100.0;
    /// Joint acceleration limits (rad/s^2 or m/s^2).
    pub const ACCELERATION: f64 = 1.0e4;
    /// Joint jerk limits (rad/s^3 or m/s^3): the Panda's, the stiffest shipped, are 7,500.
    pub const JERK: f64 = 1.0e7;
    /// `servo.command_timeout` and `servo.state_timeout` (s): the dead-man stops. A second
    /// is already a long way at full speed; past it the rule is switched off in effect.
    pub const TIMEOUT_S: f64 = 1.0;
    /// Gains of the null-space and pose tasks (1/s): the error's time constant is 1/gain,
    /// and 10 ms is faster than any arm follows.
    pub const GAIN_PER_S: f64 = 100.0;
    /// Tool speeds (m/s) of the input checks and the pose tracker.
    pub const LINEAR_SPEED: f64 = 10.0;
    /// Tool angular speeds (rad/s).
    pub const ANGULAR_SPEED: f64 = 100.0;
    /// `servo.damping.eps` and `lambda_max` (the Jacobian's singular values are metres
    /// and dimensionless, of order 1).
    pub const DAMPING: f64 = 10.0;
    /// `servo.input.max_future_stamp` (s).
    pub const FUTURE_STAMP_S: f64 = 1.0;
    /// `servo.input.max_jog_factor`.
    pub const JOG_FACTOR: f64 = 100.0;
    /// `realtime.prefault_stack_kib`: the loop needs tens of KiB; a quarter of the default
    /// 8 MiB main-thread stack leaves the rest of the program room (the run also checks
    /// RLIMIT_STACK).
    pub const PREFAULT_STACK_KIB: i64 = 2048;
}

/// `v` within `(0, max]` (`positive`) or `[0, max]`, else why not.
pub(super) fn at_most(key: &str, v: f64, max: f64, what: &str) -> Result<f64, Invalid> {
    if v <= max {
        Ok(v)
    } else {
        Err((key.into(), format!("must be at most {max} ({what}), got {v}")))
    }
}

pub(super) fn positive_at_most(key: &str, v: f64, max: f64, what: &str) -> Result<f64, Invalid> {
    at_most(key, positive(key, v)?, max, what)
}

pub(super) fn non_negative_at_most(key: &str, v: f64, max: f64, what: &str) -> Result<f64, Invalid> {
    at_most(key, non_negative(key, v)?, max, what)
}

/// A length (m) within `[-LENGTH_M, LENGTH_M]`.
pub(super) fn length(key: &str, v: f64) -> Result<f64, Invalid> {
    finite(key, v)?;
    at_most(
        key,
        v.abs(),
        bounds::LENGTH_M,
        "in metres; a longer link is a unit error",
    )
    .map(|_| v)
}

pub(super) fn position_bound(key: &str, v: f64) -> Result<f64, Invalid> {
    finite(key, v)?;
    at_most(key, v.abs(), bounds::POSITION, "in rad or m").map(|_| v)
}

pub(super) fn velocity_limit(key: &str, v: f64) -> Result<f64, Invalid> {
    positive_at_most(key, v, bounds::VELOCITY, "rad/s or m/s; no arm's joint is faster")
}

pub(super) fn acceleration_limit(key: &str, v: f64) -> Result<f64, Invalid> {
    positive_at_most(key, v, bounds::ACCELERATION, "rad/s^2 or m/s^2")
}

pub(super) fn jerk_limit(key: &str, v: f64) -> Result<f64, Invalid> {
    positive_at_most(key, v, bounds::JERK, "rad/s^3 or m/s^3")
}
