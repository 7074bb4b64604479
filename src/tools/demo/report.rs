//! The demo's report: what it measured, per segment and over the run. `--json` prints
//! it as is (the keys are the field names; SI units); without it, its `Display`.

use crate::contract::LatencySummary;
use crate::tools::sim::SimSummary;

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct SegmentReport {
    pub name: String,
    pub kind: String,
    pub start_s: f64,
    pub duration_s: f64,
    /// Status names seen in the rates during the segment, in order of first appearance.
    pub statuses: Vec<String>,
    pub joints_start: Vec<f64>,
    pub joints_end: Vec<f64>,
    /// Tool point tracking for twist and circle segments (m): the largest distance between
    /// the achieved tool point and the commanded path integrated from the segment start.
    pub path_error_max_m: Option<f64>,
    /// Achieved minus commanded tool velocity, RMS, after `SETTLE_S` into the segment.
    pub linear_velocity_error_rms: Option<f64>,
    pub angular_velocity_error_rms: Option<f64>,
    /// Medians of the same errors: what tracking looks like without the host's hiccups.
    pub linear_velocity_error_median: Option<f64>,
    pub angular_velocity_error_median: Option<f64>,
    /// The linear velocity error the daemon's lag estimate predicts (median, m/s): its
    /// model's motion from the rates the daemon published (`lag_model.rs`) against the
    /// command, on the same samples. Beside the measured median it says whether the lag
    /// explains the tracking error; absent without an estimate.
    pub linear_velocity_error_lag_model_median: Option<f64>,
    /// The achieved tool velocity against the model's (median, m/s): what the lag does
    /// not explain (the joints' and their stamps' noise, missed cycles).
    pub linear_velocity_lag_model_residual_median: Option<f64>,
    /// Samples left out of the tracking figures because the servo was not serving a fresh
    /// command on fresh data at that moment (COMMAND_TIMEOUT, STALE_JOINT_STATE, INVALID_INPUT,
    /// or no rates for 20 ms: a stalled process on a busy host). The path reference restarts
    /// after each.
    pub untracked_samples: u64,
    pub sigma_min_min: Option<f64>,
    /// The tool point's displacement over the segment (m, base frame): end minus start.
    pub tool_travel_m: Option<[f64; 3]>,
}

/// Pose tracking in one pose segment, from the joint states the simulator published (the
/// tool pose by the forward kinematics) against the target the demo sent at that time.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct PoseReport {
    pub segment: String,
    /// RMS over the segment of the distance to the target (m) and of the rotation angle
    /// from it (rad), after `SETTLE_S` (a step's first approach is not tracking error).
    pub linear_error_rms_m: f64,
    pub angular_error_rms_rad: f64,
    /// At the segment's end.
    pub final_linear_error_m: f64,
    pub final_angular_error_rad: f64,
    /// For a fixed target: how far the tool point went past it, along the direction of
    /// the initial error (m; 0: no overshoot).
    pub overshoot_m: Option<f64>,
    /// Time from the segment's start until the error stayed within the servo's
    /// tolerances (s); absent when it never did.
    pub arrived_after_s: Option<f64>,
    pub samples: u64,
}

/// The whole report; `--json` prints it as is.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct DemoReport {
    pub scenario: String,
    pub duration_s: f64,
    pub segments: Vec<SegmentReport>,
    /// Closest approach over the run: smallest sigma_min seen, and the IRB 1400's
    /// singularity distances (m; see `Irb1400Params::singularity_distances`).
    pub sigma_min_min: Option<f64>,
    pub wrist_distance_min_m: Option<f64>,
    pub shoulder_distance_min_m: Option<f64>,
    pub elbow_distance_min_m: Option<f64>,
    /// max over time and joints of |rate| / velocity limit.
    pub max_rate_ratio: f64,
    pub max_rate_joint: usize,
    pub non_finite_rates: u64,
    /// (time s, status) at every change.
    pub status_transitions: Vec<(f64, String)>,
    pub rejected_joint_state: u64,
    pub rejected_twist: u64,
    pub rejected_jog: u64,
    pub rejected_pose: u64,
    pub missed_periods: u64,
    pub ticks: u64,
    /// The daemon's last command-to-motion lag estimate of the run (contract v10).
    pub lag: Option<LagReport>,
    /// name -> count and p50, p99, p99.9, max in ns, from the daemon's status.
    pub latency_ns: Vec<(String, LatencySummary)>,
    pub sim: Option<SimSummary>,
    /// The robot's jerk limits (rad/s^3), one per joint; empty when it has none. Beside
    /// the simulator's `max_jerk`, the largest jerk seen per joint.
    pub jerk_limits: Vec<f64>,
    /// Pose segments: tracking figures (see [`PoseReport`]).
    pub pose: Vec<PoseReport>,
    /// Every obstacle of the cell (configured, and the scenario's as published): its
    /// smallest distance to the robot's moving bodies and the samples inside its `d_s`.
    pub obstacles: Vec<super::cell::ObstacleReport>,
    /// The loop's mode as run (`clocked (phase-locked)`, `triggered`, ...).
    pub mode: String,
    /// The iceoryx2 event ping-pong measured right after the run on the same machine: the
    /// floor of the simulator's round trip (it waits for its answers on the event).
    pub floor: Option<crate::contract::LatencySummary>,
    /// `demo --interface`: the adapter's and the emulated controller's counts.
    pub interface: Option<super::InterfaceReport>,
    /// `demo --record`: the recording, its replay and its plot.
    pub recording: Option<RecordingReport>,
    /// What made the run fail (empty: passed).
    pub failures: Vec<String>,
}

/// `demo --record DIR`: what the daemon recorded and what `replay` made of it.
/// The daemon's command-to-motion lag estimate (docs/interfaces.md, "The lag, measured").
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LagReport {
    pub lag_s: f64,
    pub dead_time_s: f64,
    pub time_constant_s: f64,
    pub confidence: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct RecordingReport {
    pub dir: String,
    pub files: usize,
    pub ticks: u64,
    pub records_dropped: u64,
    /// Ok(ticks replayed, every output identical) or what differed.
    pub replay: Result<u64, String>,
    /// The SVG drawn from it.
    pub plot: Option<String>,
}

impl Default for RecordingReport {
    fn default() -> Self {
        Self {
            dir: String::new(),
            files: 0,
            ticks: 0,
            records_dropped: 0,
            replay: Err("not replayed".into()),
            plot: None,
        }
    }
}

/// The report as text.
impl std::fmt::Display for DemoReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = self;
        writeln!(f, "scenario {} ({:.1} s)", r.scenario, r.duration_s)?;
        segments(f, r)?;
        summary(f, r)?;
        interface(f, r)?;
        poses_and_obstacles(f, r)?;
        simulator(f, r)?;
        recording(f, r)
    }
}

/// One line per segment: its statuses, errors and the tool's travel.
fn segments(f: &mut std::fmt::Formatter<'_>, r: &DemoReport) -> std::fmt::Result {
    for g in &r.segments {
        write!(
            f,
            "  {:<22} {:>5.1}s  {:<32}",
            g.name,
            g.start_s,
            g.statuses.join(",")
        )?;
        if let Some(e) = g.path_error_max_m {
            write!(f, " path err max {:.2} mm", e * 1e3)?;
        }
        if let Some(e) = g.linear_velocity_error_rms {
            write!(f, ", vel err rms {:.2} mm/s", e * 1e3)?;
        }
        if let Some(e) = g.angular_velocity_error_rms {
            write!(f, " {:.3} rad/s", e)?;
        }
        if let (Some(m), Some(p)) = (
            g.linear_velocity_error_median,
            g.linear_velocity_error_lag_model_median,
        ) {
            write!(
                f,
                ", median {:.2} mm/s (the lag predicts {:.2})",
                m * 1e3,
                p * 1e3
            )?;
        }
        if g.untracked_samples > 0 {
            write!(f, " ({} samples untracked)", g.untracked_samples)?;
        }
        if let Some([x, y, z]) = g.tool_travel_m {
            write!(
                f,
                ", tool moved [{:.1}, {:.1}, {:.1}] mm",
                x * 1e3,
                y * 1e3,
                z * 1e3
            )?;
        }
        writeln!(f)?;
    }
    Ok(())
}

/// The closest approaches, the largest rate, the transitions, rejects and the lag.
fn summary(f: &mut std::fmt::Formatter<'_>, r: &DemoReport) -> std::fmt::Result {
    let opt = |v: Option<f64>, scale: f64| v.map_or("-".to_string(), |v| format!("{:.4}", v * scale));
    writeln!(
        f,
        "closest approach: sigma_min {}, wrist {} mm, shoulder {} mm, elbow {} mm",
        opt(r.sigma_min_min, 1.0),
        opt(r.wrist_distance_min_m, 1e3),
        opt(r.shoulder_distance_min_m, 1e3),
        opt(r.elbow_distance_min_m, 1e3)
    )?;
    writeln!(
        f,
        "largest joint rate: {:.1}% of joint {}'s limit",
        r.max_rate_ratio * 100.0,
        r.max_rate_joint + 1
    )?;
    let trans: Vec<String> = r
        .status_transitions
        .iter()
        .map(|(t, n)| format!("{t:.2}s {n}"))
        .collect();
    writeln!(f, "status transitions: {}", trans.join(" -> "))?;
    writeln!(
        f,
        "rejected inputs: joint_state {}, twist {}, jog {}, pose {}; missed periods {} of {} ticks",
        r.rejected_joint_state, r.rejected_twist, r.rejected_jog, r.rejected_pose, r.missed_periods, r.ticks
    )?;
    match &r.lag {
        Some(l) => writeln!(
            f,
            "command-to-motion lag {:.1} ms (dead time {:.1} + time constant {:.1}), confidence {:.3}",
            l.lag_s * 1e3,
            l.dead_time_s * 1e3,
            l.time_constant_s * 1e3,
            l.confidence
        )?,
        None => writeln!(
            f,
            "command-to-motion lag: no estimate (the motion said nothing about it)"
        )?,
    }
    Ok(())
}

/// With `--interface`: the emulated controller's and the adapter's counts.
fn interface(f: &mut std::fmt::Formatter<'_>, r: &DemoReport) -> std::fmt::Result {
    if let Some(i) = &r.interface {
        let (e, a) = (&i.emulator, &i.adapter);
        let n = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap_or(0);
        writeln!(
            f,
            "interface {}: the emulated controller {} cycles, {} replies on time, {} late, {} missing, {} malformed, {} stops",
            i.interface,
            n(e, "cycles"),
            n(e, "replies_on_time"),
            n(e, "late_replies"),
            n(e, "missing_replies") + n(e, "late_packets"),
            n(e, "malformed_replies"),
            n(e, "stops")
        )?;
        writeln!(
            f,
            "interface {}: the adapter {} messages, {} answered, {} with no answer in time; in to out p50 {:.1} us, p99 {:.1} us",
            i.interface,
            n(a, "messages"),
            n(a, "answered"),
            n(a, "unanswered"),
            n(a, "in_to_out_p50_ns") as f64 * 1e-3,
            n(a, "in_to_out_p99_ns") as f64 * 1e-3
        )?;
    }
    Ok(())
}

/// The latencies, then each pose segment's errors and each obstacle's nearest approach.
fn poses_and_obstacles(f: &mut std::fmt::Formatter<'_>, r: &DemoReport) -> std::fmt::Result {
    for (name, l) in &r.latency_ns {
        writeln!(f, "latency {name:<9} {l}")?;
    }
    for p in &r.pose {
        write!(
            f,
            "pose {:<18} rms error {:.2} mm {:.4} rad, final {:.2} mm {:.4} rad",
            p.segment,
            p.linear_error_rms_m * 1e3,
            p.angular_error_rms_rad,
            p.final_linear_error_m * 1e3,
            p.final_angular_error_rad
        )?;
        if let Some(o) = p.overshoot_m {
            write!(f, ", overshoot {:.2} mm", o * 1e3)?;
        }
        if let Some(t) = p.arrived_after_s {
            write!(f, ", arrived after {t:.2} s")?;
        }
        writeln!(f)?;
    }
    for o in &r.obstacles {
        writeln!(
            f,
            "obstacle {:<14} ({}) nearest {:.1} mm, d_s {:.1} mm, {} samples inside d_s",
            o.name,
            o.source,
            o.min_distance_m * 1e3,
            o.security_distance_m * 1e3,
            o.violations
        )?;
    }
    Ok(())
}

/// The simulator's counts, the round trip beside its floor, and the largest jerks.
fn simulator(f: &mut std::fmt::Formatter<'_>, r: &DemoReport) -> std::fmt::Result {
    if let Some(sim) = &r.sim {
        writeln!(
            f,
            "simulator: {} ticks, violations {}, round trip {}",
            sim.ticks,
            sim.violations.total(),
            sim.round_trip
        )?;
        if let Some(fl) = &r.floor {
            let us = |ns: u64| ns as f64 / 1e3;
            let rt = &sim.round_trip;
            writeln!(
                f,
                "round trip ({}) p50 {:.1} us, p99 {:.1} us; its floor, the event ping-pong \
                 measured just after: p50 {:.1} us, p99 {:.1} us (ratio {:.2} / {:.2}); \
                 answered in time {} of {}, late {}, never {}",
                r.mode,
                us(rt.p50_ns),
                us(rt.p99_ns),
                us(fl.p50_ns),
                us(fl.p99_ns),
                rt.p50_ns as f64 / fl.p50_ns.max(1) as f64,
                rt.p99_ns as f64 / fl.p99_ns.max(1) as f64,
                sim.answers.in_time,
                sim.answers.counted,
                sim.answers.late,
                sim.answers.never
            )?;
        }
        if !r.jerk_limits.is_empty() && sim.max_jerk.len() == r.jerk_limits.len() {
            let per_joint: Vec<String> = sim
                .max_jerk
                .iter()
                .zip(&r.jerk_limits)
                .enumerate()
                .map(|(i, (j, l))| format!("j{} {:.0}/{:.0}", i + 1, j, l))
                .collect();
            writeln!(f, "largest jerk (rad/s^3, seen/limit): {}", per_joint.join(", "))?;
        }
    }
    Ok(())
}

/// The recording and its replay, and the verdict.
fn recording(f: &mut std::fmt::Formatter<'_>, r: &DemoReport) -> std::fmt::Result {
    if let Some(rec) = &r.recording {
        write!(
            f,
            "recording {}: {} files, {} ticks ({} dropped); replay: ",
            rec.dir, rec.files, rec.ticks, rec.records_dropped
        )?;
        match &rec.replay {
            Ok(n) => writeln!(f, "identical ({n} ticks)")?,
            Err(e) => writeln!(f, "{e}")?,
        }
        if let Some(p) = &rec.plot {
            writeln!(f, "plot: {p}")?;
        }
    }
    if r.failures.is_empty() {
        writeln!(f, "result: PASS (no limit broken, every rate finite)")?;
    } else {
        writeln!(f, "result: FAIL: {}", r.failures.join("; "))?;
    }
    Ok(())
}
