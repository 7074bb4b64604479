//! `servoloop emulate rsi`: the KUKA controller's side of RSI, to test the adapter and
//! the whole chain without a robot. Every cycle (4 ms IPO_FAST or 12 ms IPO) it sends a
//! `<Rob>` with the axes it has and the next IPOC, takes the `<Sen>` that echoes that
//! IPOC before the cycle ends, and moves the axes by the correction through a lag model
//! (a dead time, then a first-order filter: users measure about 120 ms from an RSI
//! correction to the arm's motion). A cycle without its reply is a late packet: it
//! corrects nothing, and `Timeout` late packets in a row stop the motion as the ETHERNET
//! object does, with KUKA's message, and end the RSI session (the controller's program
//! stops; a new session is a new run). Late, missing and malformed replies, corrections
//! beyond the joints' speed limits and the stop are counted and printed as JSON at exit.

use crate::adapters::rsi::{AXIS_NAMES, read_axes_attr};
use crate::config::{RSI_AXES, RsiSettings};
use crate::tools::emulate::cycle::{self, Controller, CycleCounts, Reply};
pub use crate::tools::emulate::motion::Lag;
use crate::tools::emulate::motion::{ArmMotion, start_and_limits};
use quick_xml::events::Event;
use std::fmt::Write as _;
use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// RSI's defaults, set so the whole command-to-motion lag is about 120 ms (what users
/// report): four 12 ms cycles of dead time and a 72 ms time constant.
pub const RSI_LAG: Lag = Lag {
    dead_s: 0.048,
    tau_s: 0.072,
};

/// The message the controller shows when the late packets reach `Timeout` (the
/// emulator's wording of the ETHERNET object's stop).
pub const TIMEOUT_MESSAGE: &str =
    "RSI ETHERNET: limit of late data packets (Timeout) exceeded, motion stopped";

#[derive(Clone, Debug, PartialEq)]
pub struct EmulatorOptions {
    /// The adapter's address.
    pub target: SocketAddr,
    pub cycle: Duration,
    pub names: RsiSettings,
    /// Start axes (deg), A1..A6.
    pub initial_deg: [f64; RSI_AXES],
    pub lag: Lag,
    /// Late packets in a row that stop the motion (the ETHERNET object's `Timeout`).
    pub timeout: u64,
    /// Per-axis speed limit (deg/s): a correction beyond limit x cycle is a violation.
    pub max_speed_deg_s: [f64; RSI_AXES],
    pub duration: Option<Duration>,
}

impl EmulatorOptions {
    /// From the command line: the start joints as given (rad, one per joint) or
    /// `sim.initial_joints`, through `[rsi]`'s map; the speed limits the model's.
    pub fn from_args(
        e: &crate::cli::args::EmulateRsiArgs,
        config: &crate::config::Config,
    ) -> Result<Self, crate::cli::UsageError> {
        let names = crate::adapters::rsi::settings(config)?.clone();
        let (q, limits) = start_and_limits(e.initial.as_deref(), config)?;
        let mut initial_deg = [0.0; RSI_AXES];
        let mut max_speed_deg_s = [f64::INFINITY; RSI_AXES];
        for (i, (d, v)) in names
            .map
            .to_axis_degrees(&q, RSI_AXES)
            .into_iter()
            .zip(names.map.to_axis_speeds(&limits, RSI_AXES))
            .enumerate()
            .take(RSI_AXES)
        {
            initial_deg[i] = d;
            if names.map.joints.iter().any(|j| j.axis == i) {
                max_speed_deg_s[i] = v.abs();
            }
        }
        Ok(Self {
            target: e.target,
            cycle: Duration::from_secs_f64(e.cycle),
            names,
            initial_deg,
            lag: Lag {
                dead_s: e.dead_time,
                tau_s: e.time_constant,
            },
            timeout: e.timeout,
            max_speed_deg_s,
            duration: e.duration.map(Duration::from_secs_f64),
        })
    }
}

/// What the emulated controller saw.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct EmulatorReport {
    #[serde(flatten)]
    pub counts: CycleCounts,
    /// Cycles that ended without their reply: RSI's late packets.
    pub late_packets: u64,
    /// The longest run of late packets in a row.
    pub late_in_a_row_max: u64,
    pub speed_limit_violations: u64,
    /// 0 or 1: the late-packet stop ends the session.
    pub stops: u64,
    /// KUKA's message when the motion stopped.
    pub stop_message: Option<String>,
    /// The axes (deg) at the end, A1..A6.
    pub final_deg: Vec<f64>,
}

/// `<Rob Type="KUKA">`: the position element twice (actual and setpoint, AIPos and
/// ASPos in KUKA's names), the late-packet count, the IPOC.
pub(crate) fn rob(names: &RsiSettings, q: &[f64], late: u64, ipoc: u64) -> String {
    let mut out = String::with_capacity(320);
    let axes = |out: &mut String, element: &str| {
        let _ = write!(out, "<{element}");
        for (n, v) in AXIS_NAMES.iter().zip(q) {
            let _ = write!(out, " {n}=\"{v:.6}\"");
        }
        out.push_str("/>");
    };
    out.push_str("<Rob Type=\"KUKA\">");
    axes(&mut out, &names.position_element);
    axes(&mut out, "ASPos");
    let _ = write!(out, "<Delay D=\"{late}\"/><IPOC>{ipoc}</IPOC></Rob>");
    out
}

/// A `<Sen>` reply: its IPOC and the correction element's A1..A6 (deg), if it reads.
pub(crate) fn read_sen(bytes: &[u8], names: &RsiSettings) -> Option<(u64, [f64; RSI_AXES])> {
    let mut reader = quick_xml::Reader::from_reader(bytes);
    let (mut depth, mut in_ipoc) = (0usize, false);
    let (mut ipoc, mut ak) = (None, None);
    loop {
        match reader.read_event().ok()? {
            Event::Start(e) | Event::Empty(e) if depth == 0 && e.name().as_ref() != b"Sen" => return None,
            Event::Start(e) => {
                in_ipoc = depth == 1 && e.name().as_ref() == b"IPOC";
                depth += 1;
            }
            Event::Empty(e) if depth == 1 && e.name().as_ref() == names.correction_element.as_bytes() => {
                ak = Some(read_axes_attr(&e).ok()?);
            }
            Event::Text(t) if in_ipoc => ipoc = t.decode().ok()?.trim().parse().ok(),
            Event::End(_) => {
                depth = depth.checked_sub(1)?;
                in_ipoc = false;
            }
            Event::Eof => break,
            _ => {}
        }
    }
    Some((ipoc?, ak?))
}

/// Runs the controller's side until `shutdown`, the duration, or the late-packet stop.
pub fn run(o: &EmulatorOptions, shutdown: &AtomicBool) -> std::io::Result<EmulatorReport> {
    let cycle_s = o.cycle.as_secs_f64();
    let mut motion = ArmMotion::new(o.initial_deg.to_vec(), o.lag, cycle_s);
    let mut c = Rsi {
        o,
        report: EmulatorReport::default(),
        cycle_ms: (cycle_s * 1e3).round() as u64,
        // IPOC is the controller's clock in ms; any start will do.
        ipoc: 1_000_000,
        in_a_row: 0,
    };
    cycle::run(&mut c, &mut motion, (o.target, o.cycle, o.duration), shutdown)?;
    c.report.final_deg = motion.q.clone();
    Ok(c.report)
}

/// RSI's side of the cycle loop: the IPOC matches a reply to its message, and the
/// late-packet stop of the module's header.
struct Rsi<'a> {
    o: &'a EmulatorOptions,
    report: EmulatorReport,
    cycle_ms: u64,
    ipoc: u64,
    /// Late packets in a row, against `Timeout`.
    in_a_row: u64,
}

impl Controller for Rsi<'_> {
    /// The axis correction of this cycle (deg).
    type Command = [f64; RSI_AXES];

    fn message(&mut self, q: &[f64]) -> Vec<u8> {
        self.ipoc += self.cycle_ms;
        rob(&self.o.names, q, self.report.late_packets, self.ipoc).into_bytes()
    }

    fn read(&self, bytes: &[u8]) -> Reply<Self::Command> {
        match read_sen(bytes, &self.o.names) {
            Some((i, ak)) if i == self.ipoc => Reply::Answer(ak),
            Some(_) => Reply::Late,
            None => Reply::Malformed,
        }
    }

    fn counts(&mut self) -> &mut CycleCounts {
        &mut self.report.counts
    }

    fn unanswered(&mut self, motion: &mut ArmMotion, cycle_s: f64) -> ControlFlow<()> {
        let r = &mut self.report;
        r.late_packets += 1;
        self.in_a_row += 1;
        r.late_in_a_row_max = r.late_in_a_row_max.max(self.in_a_row);
        if self.in_a_row >= self.o.timeout {
            r.stops = 1;
            r.stop_message = Some(TIMEOUT_MESSAGE.into());
            motion.stop();
            return ControlFlow::Break(());
        }
        motion.step(vec![0.0; RSI_AXES], cycle_s);
        ControlFlow::Continue(())
    }

    fn answered(&mut self, ak: Self::Command, motion: &mut ArmMotion, cycle_s: f64) {
        self.in_a_row = 0;
        let speed: Vec<f64> = ak.iter().map(|c| c / cycle_s).collect();
        let over = speed
            .iter()
            .zip(&self.o.max_speed_deg_s)
            .any(|(v, m)| v.abs() > *m);
        self.report.speed_limit_violations += u64::from(over);
        motion.step(speed, cycle_s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The emulator's message reads as the adapter reads a controller's, and a reply as
    /// the adapter writes it reads back.
    #[test]
    fn the_emulators_messages_are_what_the_adapter_reads_and_writes() {
        let names = RsiSettings {
            map: crate::config::JointMap::identity(6),
            sensor_type: "ImFree".into(),
            position_element: "AIPos".into(),
            correction_element: "AK".into(),
            max_correction_deg: None,
        };
        let q = [1.0, -2.0, 3.5, 0.0, 90.0, -180.0];
        let r = crate::adapters::rsi::read_rob(rob(&names, &q, 3, 77).as_bytes(), "AIPos").unwrap();
        assert_eq!((r.ipoc, r.axes), (77, q));
        let ak = [0.001, 0.0, -0.002, 0.0, 0.0, 0.25];
        let sen = crate::adapters::rsi::write_sen(&names, &ak, 77);
        assert_eq!(read_sen(sen.as_bytes(), &names), Some((77, ak)));
        assert_eq!(read_sen(b"<Rob/>", &names), None);
    }
}
