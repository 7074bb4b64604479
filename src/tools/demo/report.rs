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
    /// Samples left out of the tracking figures because the servo was not serving a fresh
    /// command on fresh data at that moment (COMMAND_TIMEOUT, STALE_JOINT_STATE, INVALID_INPUT,
    /// or no rates for 20 ms: a stalled process on a busy host). The path reference restarts
    /// after each.
    pub untracked_samples: u64,
    pub sigma_min_min: Option<f64>,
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
    pub missed_periods: u64,
    pub ticks: u64,
    /// name -> count and p50, p99, p99.9, max in ns, from the daemon's status.
    pub latency_ns: Vec<(String, LatencySummary)>,
    pub sim: Option<SimSummary>,
    /// What made the run fail (empty: passed).
    pub failures: Vec<String>,
}

/// How long into a segment before velocity errors count (s): the acceleration ramp.
/// The report as text.
impl std::fmt::Display for DemoReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = self;
        writeln!(f, "scenario {} ({:.1} s)", r.scenario, r.duration_s)?;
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
            if g.untracked_samples > 0 {
                write!(f, " ({} samples untracked)", g.untracked_samples)?;
            }
            writeln!(f)?;
        }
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
            "rejected inputs: joint_state {}, twist {}, jog {}; missed periods {} of {} ticks",
            r.rejected_joint_state, r.rejected_twist, r.rejected_jog, r.missed_periods, r.ticks
        )?;
        for (name, l) in &r.latency_ns {
            writeln!(f, "latency {name:<9} {l}")?;
        }
        if let Some(sim) = &r.sim {
            writeln!(
                f,
                "simulator: {} ticks, violations {}, round trip {}",
                sim.ticks,
                sim.violations.total(),
                sim.round_trip
            )?;
        }
        if r.failures.is_empty() {
            writeln!(f, "result: PASS (no limit broken, every rate finite)")?;
        } else {
            writeln!(f, "result: FAIL: {}", r.failures.join("; "))?;
        }
        Ok(())
    }
}
