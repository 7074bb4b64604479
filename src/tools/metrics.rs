//! `servoloop stats --prometheus ADDR:PORT`: a running daemon's status service as a
//! Prometheus scrape target (OpenMetrics text, `GET /metrics`). Its own process, a client
//! of the status service like any other: the daemon never serves HTTP.
//!
//! Counters and gauges are encoded by the Prometheus project's Rust client
//! (`prometheus-client`); it has no summary type, so the latency percentiles (a summary per
//! stage, quantiles 0.5, 0.99, 0.999 and 1 = max, with `_count`) are written here in the
//! same format, before the closing `# EOF`.

use crate::config::LoopMode;
use crate::contract::{LATENCY_COUNT, SEVERITY_ORDER, ServoStatus, StatusCode};
use crate::histograms::latency::LATENCY_NAMES;
use crate::ipc::{ClientPorts, IpcError, receive_newest};
use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// The OpenMetrics content type Prometheus negotiates.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("serving http on {addr}: {reason}")]
    Http { addr: String, reason: String },
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

type Labels = Vec<(String, String)>;

fn counter(registry: &mut Registry, name: &str, help: &str, value: u64) {
    let c: Counter = Counter::default();
    c.inc_by(value);
    registry.register(name, help, c);
}

fn gauge(registry: &mut Registry, name: &str, help: &str, value: f64) {
    let g: Gauge<f64, AtomicU64> = Gauge::default();
    g.set(value);
    registry.register(name, help, g);
}

fn labelled_counter(registry: &mut Registry, name: &str, help: &str, key: &str, values: &[(&str, u64)]) {
    let family = Family::<Labels, Counter>::default();
    for (label, v) in values {
        family
            .get_or_create(&vec![(key.to_string(), label.to_string())])
            .inc_by(*v);
    }
    registry.register(name, help, family);
}

/// The page for one status (`age`: how old it is; `None`: no status received yet).
pub fn render(status: Option<&ServoStatus>, age: Duration) -> String {
    let mut r = Registry::with_prefix("servoloop");
    let up = status.is_some_and(|_| age < Duration::from_secs(1));
    gauge(
        &mut r,
        "up",
        "1 while the daemon's status is fresh (under 1 s old)",
        f64::from(up as u8),
    );
    let mut out = String::new();
    let Some(s) = status else {
        let _ = encode(&mut out, &r);
        return out;
    };
    gauge(
        &mut r,
        "status_age_seconds",
        "Age of the newest status message (s)",
        age.as_secs_f64(),
    );
    counters(&mut r, s);
    gauges(&mut r, s);
    let _ = encode(&mut out, &r);
    let eof = out.rfind("# EOF").unwrap_or(out.len());
    out.insert_str(eof, &latency_summaries(s));
    out
}

/// A status field, as a counter reads it.
type Field = fn(&ServoStatus) -> u64;

/// One metric read off the status: its name (after `servoloop_`), its help, and the
/// status field it reads.
enum Metric {
    Count(&'static str, &'static str, Field),
    Level(&'static str, &'static str, fn(&ServoStatus) -> f64),
    /// One counter per label value, the label named by the third field.
    Labelled(
        &'static str,
        &'static str,
        &'static str,
        &'static [(&'static str, Field)],
    ),
}

/// The status's counters (and the recorder's and the lag's gauges beside theirs).
const COUNTERS: &[Metric] = &[
    Metric::Count("ticks", "Loop ticks since start", |s| s.ticks),
    Metric::Count(
        "missed_periods",
        "Periods the clocked loop woke too late to serve",
        |s| s.missed_periods,
    ),
    Metric::Labelled(
        "rejected_messages",
        "Input messages rejected as invalid, per channel",
        "channel",
        &[
            ("joint_state", |s| s.rejected_joint_state),
            ("twist_command", |s| s.rejected_twist),
            ("jog_command", |s| s.rejected_jog),
            ("pose_command", |s| s.rejected_pose),
            ("obstacles", |s| s.rejected_obstacles),
        ],
    ),
    Metric::Count(
        "hard_stops",
        "Ticks the rates dropped to zero at once, outside the acceleration and jerk limits (a stale joint state; contract v4)",
        |s| s.hard_stops,
    ),
    Metric::Count(
        "histogram_write_failures",
        "Failed attempts to write the histogram files (contract v5)",
        |s| s.histogram_write_failures,
    ),
    Metric::Count(
        "coalesced_ticks",
        "Ticks answered with the previous rates, sooner than the output stage may step (contract v5)",
        |s| s.coalesced_ticks,
    ),
    Metric::Count(
        "solve_failures",
        "Ticks whose Jacobian or solve was not finite (contract v5)",
        |s| s.solve_failures,
    ),
    Metric::Count(
        "collision_limited_ticks",
        "Ticks the velocity damper changed the rates (COLLISION_LIMITED; contract v6)",
        |s| s.collision_limited_ticks,
    ),
    Metric::Count(
        "tool_speed_limited_ticks",
        "Ticks the tool speed cap scaled the rates down (contract v6)",
        |s| s.tool_speed_limited_ticks,
    ),
    Metric::Count(
        "obstacle_tables",
        "Obstacle tables taken from the obstacles service (contract v7)",
        |s| s.obstacle_tables,
    ),
    Metric::Labelled(
        "joint_states",
        "Joint states by how they were answered: answered (in time or late), late (after the next sample was due), skipped (never answered) (contract v8)",
        "answer",
        &[
            ("answered", |s| s.samples_answered),
            ("late", |s| s.samples_answered_late),
            ("skipped", |s| s.samples_skipped),
        ],
    ),
    Metric::Count(
        "wake_fallbacks",
        "Times predictive mode went over to the event wait alone, the machine's wake-ups too slow for the prediction (contract v8)",
        |s| s.wake_fallbacks,
    ),
    Metric::Count(
        "records_dropped",
        "Tick records the flight recorder lost because its ring was full (contract v9)",
        |s| s.records_dropped,
    ),
    Metric::Count(
        "record_write_failures",
        "Recording or black-box files that could not be written (contract v9)",
        |s| s.record_write_failures,
    ),
    Metric::Level(
        "recorder",
        "The flight recorder: 0 off, 1 black box in memory, 2 every tick to files (contract v9)",
        |s| f64::from(s.recorder),
    ),
    Metric::Level(
        "lag_seconds",
        "Command-to-motion lag estimated from the rates and the joint states that followed: dead time plus time constant; -1 none (contract v10)",
        |s| s.lag,
    ),
    Metric::Level(
        "lag_dead_time_seconds",
        "The lag estimate's dead time; -1 none (contract v10)",
        |s| s.lag_dead_time,
    ),
    Metric::Level(
        "lag_time_constant_seconds",
        "The lag estimate's first-order time constant; -1 none (contract v10)",
        |s| s.lag_time_constant,
    ),
    Metric::Level("lag_confidence", "The lag fit's R2, 0 to 1 (contract v10)", |s| {
        s.lag_confidence
    }),
    Metric::Count(
        "rejected_foreign_source",
        "Command samples rejected because another publisher is in control",
        |s| s.rejected_foreign_source,
    ),
    Metric::Count(
        "source_takeovers",
        "Times control of a command kind passed to another publisher",
        |s| s.source_takeovers,
    ),
    Metric::Labelled(
        "joint_state_arrivals",
        "Joint states by how the predictive wait saw them arrive (contract v3)",
        "seen",
        &[
            ("on_time", |s| s.arrivals_on_time),
            ("early", |s| s.arrivals_early),
            ("late", |s| s.arrivals_late),
        ],
    ),
    Metric::Count(
        "send_failures",
        "Rates or status samples the daemon could not publish",
        |s| s.send_failures,
    ),
    Metric::Count("notify_failures", "Failed joint_rates notifications", |s| {
        s.notify_failures
    }),
    Metric::Count("receive_failures", "Failed receives on an input channel", |s| {
        s.receive_failures
    }),
    Metric::Count("status_changes", "Times the status code changed", |s| {
        s.status_changes
    }),
    Metric::Count("publisher_restarts", "Times an input's seq went backwards", |s| {
        s.publisher_restarts
    }),
];

/// The status's gauges, after `status_code` and `status_active`.
const GAUGES: &[Metric] = &[
    Metric::Level(
        "sigma_min",
        "Smallest singular value of the Jacobian (mixed m/rad units)",
        |s| s.sigma_min,
    ),
    Metric::Level("damping", "Damping lambda in use (0: undamped)", |s| s.damping),
    Metric::Level(
        "scale",
        "Common velocity scale applied by the limits (1: none)",
        |s| s.scale,
    ),
    Metric::Level("rate_hz", "Configured loop rate (Hz)", |s| s.rate_hz),
    Metric::Level(
        "wake_state",
        "0: the loop waits as its mode says; 1: predictive mode behaving as triggered (contract v8)",
        |s| f64::from(s.wake_state),
    ),
    Metric::Level(
        "pose_error_meters",
        "Distance from the tool point to the pose target (m; -1: no pose command in force; contract v4)",
        |s| s.pose_error_linear,
    ),
    Metric::Level(
        "pose_error_radians",
        "Rotation angle from the tool orientation to the pose target (rad; -1: no pose command; contract v4)",
        |s| s.pose_error_angular,
    ),
    Metric::Level(
        "joint_state_period_seconds",
        "Joint-state period learned from the samples (0: not learned; contract v3)",
        |s| s.joint_state_period,
    ),
    Metric::Level(
        "clock_drift_ppm",
        "The controller's clock against the loop's (ppm; contract v3)",
        |s| s.clock_drift_ppm,
    ),
    Metric::Level(
        "min_distance_meters",
        "Smallest distance of the robot's bodies to anything checked (m; 1e9: nothing near; -1: collision checking off; contract v6)",
        |s| s.min_distance,
    ),
    Metric::Level(
        "min_pair_kind",
        "What the nearest pair is: 0 none, 1 self, 2 obstacle, 3 workspace, 4 obstacle table entry (contract v7)",
        |s| f64::from(s.min_pair_kind),
    ),
    Metric::Level(
        "dynamic_obstacles",
        "Entries of the obstacle table in force that are checked (contract v7)",
        |s| f64::from(s.dynamic_obstacles),
    ),
    Metric::Level(
        "contract_version",
        "IPC contract version the daemon speaks",
        |s| f64::from(s.contract_version),
    ),
];

fn register(r: &mut Registry, table: &[Metric], s: &ServoStatus) {
    for m in table {
        match m {
            Metric::Count(name, help, f) => counter(r, name, help, f(s)),
            Metric::Level(name, help, f) => gauge(r, name, help, f(s)),
            Metric::Labelled(name, help, key, values) => {
                let values: Vec<(&str, u64)> = values.iter().map(|(l, f)| (*l, f(s))).collect();
                labelled_counter(r, name, help, key, &values);
            }
        }
    }
}

fn counters(r: &mut Registry, s: &ServoStatus) {
    register(r, COUNTERS, s);
}

fn gauges(r: &mut Registry, s: &ServoStatus) {
    register(
        r,
        &[Metric::Level(
            "status_code",
            "The most severe active status code (docs/ipc-contract.md)",
            |s| f64::from(s.status),
        )],
        s,
    );
    let active = Family::<Labels, Gauge<f64, AtomicU64>>::default();
    for c in SEVERITY_ORDER.iter().filter(|c| **c != StatusCode::Ok) {
        let on = s.flags & c.flag() != 0;
        active
            .get_or_create(&vec![("status".into(), c.name().into())])
            .set(f64::from(on as u8));
    }
    r.register("status_active", "1 for each active status condition", active);
    register(r, GAUGES, s);
    let mode = Family::<Labels, Gauge<f64, AtomicU64>>::default();
    let name = LoopMode::from_wire_code(s.mode).map_or("unknown", LoopMode::as_str);
    mode.get_or_create(&vec![("mode".into(), name.into())]).set(1.0);
    r.register("mode", "The loop's wake-up mode (label)", mode);
}

/// One summary per stage, in seconds, as OpenMetrics text.
fn latency_summaries(s: &ServoStatus) -> String {
    let mut out = String::new();
    let name = "servoloop_latency_seconds";
    let _ = writeln!(
        out,
        "# HELP {name} Loop stage latencies since start (quantile 1 is the max)."
    );
    let _ = writeln!(out, "# TYPE {name} summary");
    for (stage, l) in LATENCY_NAMES.iter().zip(s.latency.iter()).take(LATENCY_COUNT) {
        let [p50, p99, p999, max] = l.percentiles_us().map(|us| us * 1e-6);
        for (q, v) in [("0.5", p50), ("0.99", p99), ("0.999", p999), ("1.0", max)] {
            let _ = writeln!(out, "{name}{{stage=\"{stage}\",quantile=\"{q}\"}} {v:e}");
        }
        let _ = writeln!(out, "{name}_count{{stage=\"{stage}\"}} {}", l.count);
    }
    out
}

/// Serves `/metrics` on `addr` until `shutdown`, from robot `robot`'s status service.
pub fn serve(
    robot: &str,
    prefix: Option<&str>,
    addr: &str,
    shutdown: &AtomicBool,
) -> Result<(), MetricsError> {
    let http = |reason: String| MetricsError::Http {
        addr: addr.to_string(),
        reason,
    };
    let server = tiny_http::Server::http(addr).map_err(|e| http(e.to_string()))?;
    let ports = ClientPorts::new("servoloop-metrics", robot, prefix)?;
    let sub = ports.status_subscriber()?;
    let mut newest: Option<(ServoStatus, Instant)> = None;
    tracing::info!(robot, addr, "serving Prometheus metrics at http://{addr}/metrics");
    while !shutdown.load(Ordering::Relaxed) {
        let request = server
            .recv_timeout(Duration::from_millis(100))
            .map_err(|e| http(e.to_string()))?;
        if let (Some(s), _) = receive_newest(&sub) {
            newest = Some((s, Instant::now()));
        }
        let Some(request) = request else { continue };
        let response = if request.url() == "/metrics" || request.url().starts_with("/metrics?") {
            let page = render(
                newest.as_ref().map(|(s, _)| s),
                newest.map_or(Duration::MAX, |(_, t)| t.elapsed()),
            );
            let header = tiny_http::Header::from_bytes("Content-Type", CONTENT_TYPE).expect("static header");
            tiny_http::Response::from_string(page).with_header(header)
        } else {
            tiny_http::Response::from_string("servoloop: GET /metrics\n").with_status_code(404)
        };
        let _ = request.respond(response);
    }
    Ok(())
}
