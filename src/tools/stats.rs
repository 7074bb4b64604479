//! `servoloop stats`: a running daemon's status (counters and latency percentiles) from
//! another process, refreshing in place. A client of the status service like any other.

use crate::config::LoopMode;
use crate::contract::{SEVERITY_ORDER, ServoStatus, StatusCode, WAKE_STATE_AS_TRIGGERED};
use crate::histograms::latency::LATENCY_NAMES;
use crate::ipc::{ClientPorts, IpcError, receive_newest};
use crate::tools::report::{latency_header, latency_row};
use std::fmt::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// The status as a screen of text.
pub fn render(s: &ServoStatus) -> String {
    let mut out = String::new();
    let status = StatusCode::from_u32(s.status)
        .map(StatusCode::name)
        .unwrap_or("?");
    let active: Vec<&str> = SEVERITY_ORDER
        .iter()
        .filter(|c| s.flags & c.flag() != 0)
        .map(|c| c.name())
        .collect();
    let _ = writeln!(
        out,
        "servoloop status #{}  {} Hz {}  status {status} [{}]",
        s.seq,
        s.rate_hz,
        LoopMode::from_wire_code(s.mode).map_or("?", LoopMode::as_str),
        active.join(" ")
    );
    let _ = writeln!(
        out,
        "ticks {}  missed periods {}  status changes {}  publisher restarts {}",
        s.ticks, s.missed_periods, s.status_changes, s.publisher_restarts
    );
    let _ = writeln!(
        out,
        "rejected: joint_state {}  twist {}  jog {}  pose {}  obstacles {}  (last reason {} on channel {})",
        s.rejected_joint_state,
        s.rejected_twist,
        s.rejected_jog,
        s.rejected_pose,
        s.rejected_obstacles,
        s.last_reject_reason,
        s.last_reject_channel
    );
    let _ = writeln!(
        out,
        "hard stops (stale joint state while moving) {}",
        s.hard_stops
    );
    if s.pose_error_linear >= 0.0 {
        let _ = writeln!(
            out,
            "pose error {:.2} mm  {:.4} rad",
            s.pose_error_linear * 1e3,
            s.pose_error_angular
        );
    }
    let _ = writeln!(
        out,
        "command sources: foreign samples rejected {}  takeovers {}",
        s.rejected_foreign_source, s.source_takeovers
    );
    let _ = writeln!(
        out,
        "failures: send {}  notify {}  receive {}  histogram writes {}  solves {}",
        s.send_failures, s.notify_failures, s.receive_failures, s.histogram_write_failures, s.solve_failures
    );
    health_lines(&mut out, s);
    let _ = writeln!(out, "{}", latency_header("latency", 16));
    for (name, l) in LATENCY_NAMES.iter().zip(s.latency.iter()) {
        let _ = writeln!(out, "{}", latency_row(name, 16, l));
    }
    out
}

/// The solve, the answers, the recorder, the lag and the joint states' timing.
fn health_lines(out: &mut String, s: &ServoStatus) {
    let _ = writeln!(
        out,
        "coalesced ticks (samples faster than the rate) {}",
        s.coalesced_ticks
    );
    let _ = writeln!(out, "{}", collision_line(s));
    let _ = writeln!(
        out,
        "sigma_min {:.5}  damping {:.5}  scale {:.4}",
        s.sigma_min, s.damping, s.scale
    );
    let _ = writeln!(
        out,
        "joint states answered {}  late {}  never {}{}",
        s.samples_answered,
        s.samples_answered_late,
        s.samples_skipped,
        match (s.wake_state, s.wake_fallbacks) {
            (WAKE_STATE_AS_TRIGGERED, n) =>
                format!("  predictive mode behaving as triggered (fallbacks {n})"),
            (_, 0) => String::new(),
            (_, n) => format!("  predictive fallbacks {n}"),
        }
    );
    let _ = writeln!(
        out,
        "recorder {}  records dropped {}  write failures {}",
        match s.recorder {
            crate::contract::RECORDER_FILES => "recording every tick",
            crate::contract::RECORDER_BLACK_BOX => "black box",
            _ => "off",
        },
        s.records_dropped,
        s.record_write_failures
    );
    let _ = writeln!(out, "{}", lag_line(s));
    if s.joint_state_period > 0.0 || s.phase_lock != 0 {
        let _ = writeln!(
            out,
            "joint states: period {:.3} ms (drift {:+.0} ppm)  on time {}  early {}  late {}{}",
            s.joint_state_period * 1e3,
            s.clock_drift_ppm,
            s.arrivals_on_time,
            s.arrivals_early,
            s.arrivals_late,
            if s.phase_lock != 0 { "  phase-locked" } else { "" }
        );
    }
}

/// Why `stats` stopped.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("writing to standard output: {0}")]
    Output(#[from] std::io::Error),
}

/// `servoloop stats`: the status line (or `/metrics` with `--prometheus`) of the robot
/// `config` names until `shutdown`.
pub fn command(
    a: &crate::cli::args::StatsArgs,
    config: &crate::config::Config,
    shutdown: &AtomicBool,
) -> Result<(), crate::cli::ToolError> {
    use crate::cli::ToolError;
    let (robot, prefix) = (&config.robot().name, a.ipc.iceoryx_prefix.as_deref());
    match a.prometheus {
        Some(addr) => super::metrics::serve(robot, prefix, &addr.to_string(), shutdown)
            .map_err(ToolError::failed("stats --prometheus")),
        None => run(
            robot,
            prefix,
            a.once,
            a.json,
            Duration::from_secs_f64(a.interval),
            shutdown,
        )
        .map_err(ToolError::failed("stats")),
    }
}

pub fn run(
    robot: &str,
    prefix: Option<&str>,
    once: bool,
    json: bool,
    interval: Duration,
    shutdown: &AtomicBool,
) -> Result<(), StatsError> {
    let ports = ClientPorts::new("servoloop-stats", robot, prefix)?;
    let sub = ports.status_subscriber()?;
    let tty = std::io::IsTerminal::is_terminal(&std::io::stdout());
    let waiting_since = Instant::now();
    let mut shown = false;
    while !shutdown.load(Ordering::Relaxed) {
        match receive_newest(&sub) {
            (Some(s), _) => {
                shown = true;
                if once {
                    if json {
                        super::write_stdout(format_args!("{}\n", status_json(&s)))?;
                    } else {
                        super::write_stdout(format_args!("{}", render(&s)))?;
                    }
                    return Ok(());
                }
                if tty {
                    // Home, clear: refresh in place.
                    super::write_stdout(format_args!("\x1b[H\x1b[2J{}", render(&s)))?;
                } else {
                    super::write_stdout(format_args!("{}\n", render(&s)))?;
                }
            }
            (None, _) if once && waiting_since.elapsed() > Duration::from_secs(5) => {
                return Err(StatsError::Ipc(IpcError {
                    what: format!("no status from robot {robot:?} within 5 s"),
                    detail: "is `servoloop run` running with the same --robot and --iceoryx-prefix?".into(),
                }));
            }
            _ => {}
        }
        std::thread::sleep(if shown {
            interval
        } else {
            Duration::from_millis(20)
        });
    }
    Ok(())
}

/// The status as JSON (stable keys, SI units, ns for latencies).
pub fn status_json(s: &ServoStatus) -> serde_json::Value {
    let lat: serde_json::Map<String, serde_json::Value> = LATENCY_NAMES
        .iter()
        .zip(s.latency.iter())
        .map(|(n, l)| (n.to_string(), serde_json::to_value(l).unwrap_or_default()))
        .collect();
    let mut v = serde_json::json!({
        "seq": s.seq, "status": s.status, "flags": s.flags, "ticks": s.ticks,
        "missed_periods": s.missed_periods, "rejected_joint_state": s.rejected_joint_state,
        "rejected_twist": s.rejected_twist, "rejected_jog": s.rejected_jog,
        "status_changes": s.status_changes, "publisher_restarts": s.publisher_restarts,
        "sigma_min": s.sigma_min, "damping": s.damping, "scale": s.scale, "rate_hz": s.rate_hz,
        "contract_version": s.contract_version,
        "rejected_foreign_source": s.rejected_foreign_source, "source_takeovers": s.source_takeovers,
        "send_failures": s.send_failures, "notify_failures": s.notify_failures,
        "receive_failures": s.receive_failures,
        "mode": s.mode, "joint_state_period": s.joint_state_period,
        "clock_drift_ppm": s.clock_drift_ppm, "arrivals_on_time": s.arrivals_on_time,
        "arrivals_early": s.arrivals_early, "arrivals_late": s.arrivals_late,
        "phase_lock": s.phase_lock != 0,
        "rejected_pose": s.rejected_pose, "hard_stops": s.hard_stops,
        "pose_error_linear": s.pose_error_linear, "pose_error_angular": s.pose_error_angular,
        "histogram_write_failures": s.histogram_write_failures,
        "coalesced_ticks": s.coalesced_ticks, "solve_failures": s.solve_failures,
        "min_distance": s.min_distance, "min_pair_kind": s.min_pair_kind,
        "min_pair_body": s.min_pair_body, "min_pair_other": s.min_pair_other,
        "collision_limited_ticks": s.collision_limited_ticks,
        "tool_speed_limited_ticks": s.tool_speed_limited_ticks,
        "latency": lat,
    });
    // Contract version 7 (apart: one `json!` of every field passes the macro's recursion
    // limit).
    for (k, x) in [
        ("obstacle_tables", s.obstacle_tables),
        ("rejected_obstacles", s.rejected_obstacles),
        ("obstacle_table_seq", s.obstacle_table_seq),
        ("dynamic_obstacles", u64::from(s.dynamic_obstacles)),
        // Contract version 8.
        ("samples_answered", s.samples_answered),
        ("samples_answered_late", s.samples_answered_late),
        ("samples_skipped", s.samples_skipped),
        ("wake_fallbacks", s.wake_fallbacks),
        ("wake_state", u64::from(s.wake_state)),
        // Contract version 9.
        ("records_dropped", s.records_dropped),
        ("record_write_failures", s.record_write_failures),
        ("recorder", u64::from(s.recorder)),
    ] {
        v[k] = x.into();
    }
    // Contract version 10.
    for (k, x) in [
        ("lag", s.lag),
        ("lag_dead_time", s.lag_dead_time),
        ("lag_time_constant", s.lag_time_constant),
        ("lag_confidence", s.lag_confidence),
    ] {
        v[k] = x.into();
    }
    v
}

/// The lag line of the live view: the estimate and its parts, or why there is none.
fn lag_line(s: &ServoStatus) -> String {
    if s.lag < 0.0 {
        let why = if s.recorder == crate::contract::RECORDER_OFF {
            "needs the flight recorder"
        } else {
            "none yet: needs commanded motion that changes"
        };
        return format!("command-to-motion lag: {why}");
    }
    format!(
        "command-to-motion lag {:.1} ms (dead time {:.1} + time constant {:.1})  confidence {:.3}",
        s.lag * 1e3,
        s.lag_dead_time * 1e3,
        s.lag_time_constant * 1e3,
        s.lag_confidence
    )
}

/// The collision line of the live view: the nearest pair and the counters.
fn collision_line(s: &ServoStatus) -> String {
    use crate::contract::{MIN_DISTANCE_NONE, PairKind};
    let pair = match s.min_pair_kind {
        k if k == PairKind::SelfCollision as u32 => {
            format!("body {} - body {}", s.min_pair_body, s.min_pair_other)
        }
        k if k == PairKind::Obstacle as u32 => {
            format!("body {} - obstacle {}", s.min_pair_body, s.min_pair_other)
        }
        k if k == PairKind::Workspace as u32 => format!("tool point - workspace face {}", s.min_pair_other),
        k if k == PairKind::DynamicObstacle as u32 => {
            format!(
                "body {} - obstacle table slot {}",
                s.min_pair_body, s.min_pair_other
            )
        }
        _ => "none near".into(),
    };
    let distance = if s.min_distance < 0.0 && s.min_pair_kind == PairKind::None as u32 {
        "off".to_string()
    } else if s.min_distance >= MIN_DISTANCE_NONE {
        "none within reach".to_string()
    } else {
        format!("{:.1} mm ({pair})", s.min_distance * 1e3)
    };
    format!(
        "collision: nearest {distance}  limited ticks {}  tool speed capped ticks {}  obstacle table \
         seq {} ({} checked, {} taken, {} rejected)",
        s.collision_limited_ticks,
        s.tool_speed_limited_ticks,
        s.obstacle_table_seq,
        s.dynamic_obstacles,
        s.obstacle_tables,
        s.rejected_obstacles
    )
}
