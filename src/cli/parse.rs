//! The value parsers of the command line's types (`cli::args`): each checks one value at
//! parse time and returns the reason clap prints after "invalid value for --flag".

use crate::config::{MAX_RATE_HZ, MIN_RATE_HZ};

pub(super) fn number(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("must be a finite number, got {v}"))
    }
}

pub(super) fn non_negative(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("must be >= 0, got {v}"))
    }
}

/// A duration in seconds: finite, >= 0, below 1e9 s (so it fits a `Duration`).
pub(super) fn seconds(s: &str) -> Result<f64, String> {
    let v = non_negative(s)?;
    if v < 1e9 {
        Ok(v)
    } else {
        Err(format!("must be a number of seconds below 1e9, got {v}"))
    }
}

fn rate_within(s: &str, max: f64) -> Result<f64, String> {
    let v = number(s)?;
    if (MIN_RATE_HZ..=max).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be within {MIN_RATE_HZ}..={max} Hz, got {v}"))
    }
}

/// A loop rate: the same bounds as `servo.rate_hz`.
pub(super) fn loop_rate(s: &str) -> Result<f64, String> {
    rate_within(s, MAX_RATE_HZ)
}

/// A command source's publication rate: faster than 10 kHz only floods the servo.
pub(super) fn command_rate(s: &str) -> Result<f64, String> {
    rate_within(s, 10_000.0)
}

/// Six comma-separated finite numbers.
pub(super) fn vector6(s: &str) -> Result<[f64; 6], String> {
    let values = s.split(',').map(number).collect::<Result<Vec<f64>, String>>()?;
    values
        .as_slice()
        .try_into()
        .map_err(|_| format!("expected 6 values, got {}", values.len()))
}

pub(super) fn pose7(s: &str) -> Result<[f64; 7], String> {
    let values = s.split(',').map(number).collect::<Result<Vec<f64>, String>>()?;
    let pose: [f64; 7] = values
        .as_slice()
        .try_into()
        .map_err(|_| format!("expected 7 values (x,y,z,qx,qy,qz,qw), got {}", values.len()))?;
    let norm = pose[3..].iter().map(|x| x * x).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > 1e-3 {
        return Err(format!(
            "qx,qy,qz,qw must be a unit quaternion, its norm is {norm}"
        ));
    }
    Ok(pose)
}

pub(super) fn bridge_command_rate(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if (1.0..=1e6).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be 1 to 1e6 commands per second, got {v}"))
    }
}

pub(super) fn positive_seconds(s: &str) -> Result<f64, String> {
    let v = seconds(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("must be more than 0 s, got {v}"))
    }
}

pub(super) fn robot_name(s: &str) -> Result<String, String> {
    crate::config::validate_name(s).map(|()| s.to_string())
}

pub(super) fn iceoryx_prefix(s: &str) -> Result<String, String> {
    crate::ipc::validate_prefix(s).map(|()| s.to_string())
}
