//! `bench`'s table as text: the rows, the ratios to the floors, what the controller felt,
//! the machine state and the arms.

use super::arms::ArmFigures;
use super::{BenchReport, DaemonAnswers, Ratio};
use crate::tools::report::{latency_header, latency_row};
use crate::tools::sim::AnswerTally;

impl std::fmt::Display for Ratio {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.2} / {:.2} / {:.2} / {:.2} ({})",
            self.p50, self.p99, self.p999, self.max, self.baseline
        )
    }
}

/// What the controller felt, and the daemon's own count of it.
pub fn answers_line(published: u64, a: &AnswerTally, d: &DaemonAnswers) -> String {
    let pct = |n: u64| 100.0 * n as f64 / a.counted.max(1) as f64;
    format!(
        "joint states published {published}, counted {} (from the first answer): answered in \
         time {}, late {} ({:.2}%), never {} ({:.2}%); the daemon's count: answered {}, late {}, \
         never {}{}",
        a.counted,
        a.in_time,
        a.late,
        pct(a.late),
        a.never,
        pct(a.never),
        d.answered,
        d.late,
        d.skipped,
        match (d.wake_fallbacks, d.wake_state) {
            (0, _) => String::new(),
            (n, 1) => format!("; predictive mode fell back {n} times, and waits as triggered"),
            (n, _) => format!("; predictive mode fell back {n} times"),
        }
    )
}

/// The machine state every figure of a run was measured in.
pub fn idle_state_line(held: Option<u32>) -> String {
    match held {
        Some(us) => format!(
            "idle states: exit latency <= {us} us requested for the whole run (realtime.cpu_dma_latency_us)"
        ),
        None => "idle states: the machine's own (no cpu_dma_latency request held)".into(),
    }
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = self;
        writeln!(
            f,
            "servoloop bench: mode {}{}, {} Hz, {:.1} s",
            r.mode,
            if r.phase_lock { " (phase-locked)" } else { "" },
            r.rate_hz,
            r.duration_s
        )?;
        writeln!(f, "{}", idle_state_line(r.cpu_dma_latency_us))?;
        let fifo = |p: Option<i64>| p.map_or("normal scheduling".to_string(), |p| format!("SCHED_FIFO {p}"));
        writeln!(
            f,
            "daemon (and the baselines' pong and timer loop): {}; simulator (and the pings): {}; \
             background load: {}",
            fifo(r.daemon_fifo),
            fifo(r.sim_fifo),
            match (r.load_threads, r.load_memory) {
                (0, _) => "none".to_string(),
                (n, false) => format!("{n} busy threads at normal priority, pinned evenly to every CPU"),
                (n, true) =>
                    format!("{n} memory-streaming threads at normal priority, pinned evenly to every CPU"),
            }
        )?;
        writeln!(
            f,
            "{}   ratio p50 / p99 / p99.9 / max (baseline)",
            latency_header("", 28)
        )?;
        for (kind, map) in [("metric", &r.metrics), ("baseline", &r.baselines)] {
            for (name, row) in map.iter() {
                let ratio = match r.ratios.get(name) {
                    Some(x) if kind == "metric" => format!("   {x}"),
                    _ => String::new(),
                };
                writeln!(f, "{}{ratio}", latency_row(&format!("{kind}: {name}"), 28, row))?;
            }
        }
        for (key, what) in [
            ("round_trip_vs_busy_poll", "busy-poll ping-pong"),
            ("round_trip_vs_udp", "UDP ping-pong"),
        ] {
            if let Some(x) = r.ratios.get(key) {
                writeln!(f, "round trip vs {what}: {x}")?;
            }
        }
        writeln!(
            f,
            "{}",
            answers_line(r.sim_published, &r.answers, &r.daemon_answers)
        )?;
        writeln!(
            f,
            "daemon CPU time per tick: {:.1} us; ticks {}, missed periods {} (bare timer loop: {}); joint states published {}",
            r.daemon_cpu_ns_per_tick / 1e3,
            r.ticks,
            r.missed_periods,
            r.timer_missed_periods,
            r.sim_published
        )?;
        let cpu: Vec<String> = r
            .cpu
            .iter()
            .map(|(k, v)| format!("{k} {:.1}%", v * 100.0))
            .collect();
        writeln!(f, "CPU (% of one core): {}", cpu.join(", "))?;
        if !r.modes.is_empty() {
            writeln!(f, "every mode, one after the other, against the floors above:")?;
            for m in &r.modes {
                let what = format!("{:<24}", m.mode);
                writeln!(f, "{}", row(&what, &m.floor, &m.figures))?;
            }
        }
        if !r.arms.is_empty() {
            writeln!(
                f,
                "{} arms at once (after the single arm above), each against it:",
                r.arms.len()
            )?;
            for a in &r.arms {
                writeln!(f, "{}", row(&a.robot, "the single arm", &a.figures))?;
            }
        }
        writeln!(f, "files: {}", r.files.join(", "))
    }
}

/// One arm's or mode's line: the round trip against its reference, the counts, the CPU.
fn row(what: &str, reference: &str, a: &ArmFigures) -> String {
    let us = |ns: u64| ns as f64 / 1e3;
    format!(
        "  {what}: round trip p50 {:.1} us ({:.2}x {reference}), p99 {:.1} us ({:.2}x), max {:.1} us; \
         counted {}, late {}, never {}; missed periods {}; daemon CPU {:.1}%{}",
        us(a.round_trip.p50_ns),
        a.p50_ratio,
        us(a.round_trip.p99_ns),
        a.p99_ratio,
        us(a.round_trip.max_ns),
        a.answers.counted,
        a.answers.late,
        a.answers.never,
        a.missed_periods,
        a.daemon_cpu * 100.0,
        match a.daemon_answers.wake_fallbacks {
            0 => String::new(),
            n => format!("; fell back to the event wait {n} times"),
        }
    )
}
