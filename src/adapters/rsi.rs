//! `servoloop rsi` (feature `rsi`): the sensor side of KUKA RobotSensorInterface over
//! UDP (its ETHERNET object), as a client of the contract like any controller co-process
//! (docs/interfaces.md). Each `<Rob>` message from the controller becomes a joint state;
//! the daemon's answer to that very sample becomes the `<Sen>` reply: the IPOC echoed and
//! the axis correction for the cycle, relative, in degrees (what the AXISCORR object
//! takes): rate x cycle, each axis bounded by the configured maximum (RSI's own limit).
//! No answer in time: a zero correction, never a held one.
//!
//! The messages, with KUKA's element names (the robot's RSI configuration may rename
//! them; `[rsi]` names them the same way):
//!
//! ```xml
//! <Rob Type="KUKA"><AIPos A1="0.0" A2="-90.0" .../><Delay D="0"/><IPOC>4208611008</IPOC></Rob>
//! <Sen Type="ImFree"><AK A1="0.0001" A2="0.0" .../><IPOC>4208611008</IPOC></Sen>
//! ```
//!
//! This module is the wire format without sockets (pure, as a [`Protocol`]); the UDP
//! loop is `adapters::udp`, shared with EGM; `tools::emulate::rsi` is the robot side.

pub use crate::adapters::{MessageReject, Protocol, Sample};
use crate::config::{JointMap, RSI_AXES, RsiSettings};
use crate::contract::{JointRates, MAX_JOINTS};
use quick_xml::events::Event;
use std::cell::Cell;
use std::fmt::Write as _;

/// The attribute names of RSI's axis elements.
pub const AXIS_NAMES: [&str; RSI_AXES] = ["A1", "A2", "A3", "A4", "A5", "A6"];

/// RSI as the adapter speaks it.
#[derive(Debug)]
pub struct Rsi {
    pub settings: RsiSettings,
    /// The RSI cycle (s): the correction is rate x cycle.
    pub cycle_s: f64,
    /// The largest correction per cycle of each RSI axis (deg), A1..A6.
    pub max_correction_deg: [f64; RSI_AXES],
    /// Replies with a correction cut to its bound (an axis or more).
    pub clamped: Cell<u64>,
}

impl Rsi {
    /// `velocity_limits` (rad/s, chain order) bound the correction where `[rsi]` sets no
    /// `max_correction`: an answered rate never exceeds them, so the bound only catches
    /// what should not happen.
    pub fn new(settings: RsiSettings, cycle_s: f64, velocity_limits: &[f64]) -> Self {
        let mut max = [0.0; RSI_AXES];
        let speeds = settings.map.to_axis_speeds(velocity_limits, RSI_AXES);
        for (m, v) in max.iter_mut().zip(&speeds) {
            *m = settings.max_correction_deg.unwrap_or(v.abs() * cycle_s);
        }
        Self {
            settings,
            cycle_s,
            max_correction_deg: max,
            clamped: Cell::new(0),
        }
    }
}

impl Protocol for Rsi {
    fn read(&self, bytes: &[u8]) -> Result<Sample, MessageReject> {
        let r = read_rob(bytes, &self.settings.position_element)?;
        let q = self.settings.map.to_chain(&r.axes).ok_or(MessageReject::Joints)?;
        Ok(Sample {
            id: r.ipoc,
            tm: r.ipoc,
            q,
            axes: RSI_AXES,
        })
    }
    /// IPOC is the controller's clock in ms: it moves by the cycle.
    fn follows(&self, prev: u64, next: u64) -> bool {
        next == prev + (self.cycle_s * 1e3).round() as u64
    }
    fn reply(&self, s: &Sample, answer: Option<&JointRates>, out: &mut Vec<u8>) {
        let (ak, clamped) = correction(
            &self.settings.map,
            answer.map(|r| &r.velocity),
            self.cycle_s,
            &self.max_correction_deg,
        );
        self.clamped.set(self.clamped.get() + u64::from(clamped));
        out.clear();
        out.extend_from_slice(write_sen(&self.settings, &ak, s.id).as_bytes());
    }
    fn dof(&self) -> usize {
        self.settings.map.dof()
    }
    fn counts(&self) -> Vec<(&'static str, u64)> {
        vec![("clamped_corrections", self.clamped.get())]
    }
}

impl Rsi {
    /// The configuration's `[rsi]` at `cycle_s`, corrections bounded by the joints'
    /// velocity limits.
    pub fn from_config(config: &crate::config::Config, cycle_s: f64) -> Result<Self, crate::cli::UsageError> {
        let limits: Vec<f64> = (0..config.robot().dof())
            .map(|i| config.robot().limits.velocity[i])
            .collect();
        Ok(Self::new(settings(config)?.clone(), cycle_s, &limits))
    }
}

/// The configuration's `[rsi]`, or the reason there is none: a chain of more than RSI's
/// six axes needs its map (exit 2).
pub fn settings(config: &crate::config::Config) -> Result<&RsiSettings, crate::cli::UsageError> {
    config.rsi().ok_or_else(|| {
        crate::cli::UsageError(format!(
            "rsi: the robot has {} joints and RSI's axis elements carry {RSI_AXES}: map six of \
             them with rsi.axes in the configuration (docs/interfaces.md)",
            config.robot().dof()
        ))
    })
}

/// What a `<Rob>` message holds for the adapter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rob {
    /// The actual axis positions (deg), A1..A6.
    pub axes: [f64; RSI_AXES],
    pub ipoc: u64,
}

/// Reads `<Rob>`: the position element's A1..A6 and the IPOC. The whole document must
/// read: one root `<Rob>`, closed, nothing after it; the position element and `<IPOC>`
/// its children; a truncated message is never read as a whole one.
pub fn read_rob(bytes: &[u8], position: &str) -> Result<Rob, MessageReject> {
    let mut reader = quick_xml::Reader::from_reader(bytes);
    let (mut depth, mut root_closed, mut in_ipoc, mut ipoc_seen) = (0usize, false, false, false);
    let (mut axes, mut ipoc) = (None, None);
    // A second IPOC or position element is not the robot's message.
    fn once<T>(v: &Option<T>) -> Result<(), MessageReject> {
        if v.is_some() {
            Err(MessageReject::Decode)
        } else {
            Ok(())
        }
    }
    loop {
        let event = reader.read_event().map_err(|_| MessageReject::Decode)?;
        match event {
            Event::Start(_) | Event::Empty(_) if root_closed => return Err(MessageReject::Decode),
            Event::Start(e) => {
                check_element(&e, depth)?;
                in_ipoc = depth == 1 && e.name().as_ref() == b"IPOC";
                // One IPOC and one position element: a second one is not the robot's
                // message, whichever of the two a reader would take.
                if in_ipoc && (ipoc_seen || ipoc.is_some()) {
                    return Err(MessageReject::Decode);
                }
                ipoc_seen |= in_ipoc;
                if depth == 1 && e.name().as_ref() == position.as_bytes() {
                    once(&axes)?;
                    axes = Some(read_axes_attr(&e)?);
                }
                depth += 1;
            }
            Event::Empty(e) => {
                check_element(&e, depth)?;
                if depth == 0 {
                    return Err(MessageReject::Missing);
                }
                if depth == 1 && e.name().as_ref() == b"IPOC" {
                    return Err(MessageReject::Missing);
                }
                if depth == 1 && e.name().as_ref() == position.as_bytes() {
                    once(&axes)?;
                    axes = Some(read_axes_attr(&e)?);
                }
            }
            // The IPOC's text in one piece: `12<!--x-->34` is two texts, not 34.
            Event::Comment(_) | Event::CData(_) | Event::GeneralRef(_) if in_ipoc => {
                return Err(MessageReject::Decode);
            }
            Event::Text(t) if in_ipoc => {
                once(&ipoc)?;
                let text = t.decode().map_err(|_| MessageReject::Decode)?;
                ipoc = Some(text.trim().parse::<u64>().map_err(|_| MessageReject::Missing)?);
            }
            Event::End(_) => {
                depth = depth.checked_sub(1).ok_or(MessageReject::Decode)?;
                in_ipoc = false;
                root_closed |= depth == 0;
            }
            Event::Text(t) if t.iter().all(u8::is_ascii_whitespace) => {}
            Event::Text(_) | Event::CData(_) | Event::GeneralRef(_) if depth >= 2 => {}
            Event::Text(_) | Event::CData(_) | Event::GeneralRef(_) => return Err(MessageReject::Decode),
            Event::Eof => break,
            _ => {}
        }
    }
    if !root_closed {
        return Err(MessageReject::Decode);
    }
    Ok(Rob {
        axes: axes.ok_or(MessageReject::Missing)?,
        ipoc: ipoc.ok_or(MessageReject::Missing)?,
    })
}

/// The root is `<Rob>`; deeper elements are anything.
fn check_element(e: &quick_xml::events::BytesStart, depth: usize) -> Result<(), MessageReject> {
    if depth == 0 && e.name().as_ref() != b"Rob" {
        return Err(MessageReject::Decode);
    }
    Ok(())
}

/// A1..A6 of an axis element (deg), each there once and finite.
pub(crate) fn read_axes_attr(e: &quick_xml::events::BytesStart) -> Result<[f64; RSI_AXES], MessageReject> {
    let mut axes = [f64::NAN; RSI_AXES];
    // Duplicates are this function's to find: a repeated axis is a bad joint value.
    for a in e.attributes().with_checks(false) {
        let a = a.map_err(|_| MessageReject::Decode)?;
        let Some(i) = AXIS_NAMES.iter().position(|n| n.as_bytes() == a.key.as_ref()) else {
            continue;
        };
        let v = a.unescape_value().map_err(|_| MessageReject::Joints)?;
        let v: f64 = v.trim().parse().map_err(|_| MessageReject::Joints)?;
        if !axes[i].is_nan() || !v.is_finite() {
            return Err(MessageReject::Joints);
        }
        axes[i] = v;
    }
    if axes.iter().any(|v| v.is_nan()) {
        return Err(MessageReject::Joints);
    }
    Ok(axes)
}

/// The correction of one cycle per RSI axis (deg): `rate * cycle` in degrees through the
/// map, each cut to `max`; and whether any was cut. No rates: zero.
pub fn correction(
    map: &JointMap,
    rates: Option<&[f64; MAX_JOINTS]>,
    cycle_s: f64,
    max: &[f64; RSI_AXES],
) -> ([f64; RSI_AXES], bool) {
    let mut ak = [0.0; RSI_AXES];
    let Some(rates) = rates else {
        return (ak, false);
    };
    let speeds = map.to_axis_speeds(&rates[..map.dof()], RSI_AXES);
    let mut clamped = false;
    for i in 0..RSI_AXES {
        let v = speeds[i] * cycle_s;
        ak[i] = v.clamp(-max[i], max[i]);
        clamped |= ak[i] != v;
    }
    (ak, clamped)
}

/// `<Sen Type="..."><AK A1=".." .../><IPOC>n</IPOC></Sen>`: ten decimals of a degree
/// (1e-10 deg), fixed notation as KUKA's parser reads it.
pub fn write_sen(s: &RsiSettings, ak: &[f64; RSI_AXES], ipoc: u64) -> String {
    let mut out = String::with_capacity(192);
    let _ = write!(out, "<Sen Type=\"{}\"><{}", s.sensor_type, s.correction_element);
    for (name, v) in AXIS_NAMES.iter().zip(ak) {
        // -0.0 prints as 0.0000000000.
        let _ = write!(out, " {name}=\"{:.10}\"", v + 0.0);
    }
    let _ = write!(out, "/><IPOC>{ipoc}</IPOC></Sen>");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> RsiSettings {
        RsiSettings {
            map: JointMap::identity(6),
            sensor_type: "ImFree".into(),
            position_element: "AIPos".into(),
            correction_element: "AK".into(),
            max_correction_deg: None,
        }
    }

    fn rob(axes: &str, ipoc: &str) -> String {
        format!(
            "<Rob Type=\"KUKA\"><RIst X=\"1\" Y=\"2\" Z=\"3\" A=\"0\" B=\"0\" C=\"0\"/>\
             <AIPos {axes}/><Delay D=\"0\"/><IPOC>{ipoc}</IPOC></Rob>"
        )
    }

    const SIX: &str = "A1=\"10\" A2=\"-90\" A3=\"90\" A4=\"0\" A5=\"45.5\" A6=\"-1e-3\"";

    #[test]
    fn a_robot_message_reads_its_axes_and_ipoc() {
        let r = read_rob(rob(SIX, "4208611008").as_bytes(), "AIPos").unwrap();
        assert_eq!(r.ipoc, 4208611008);
        assert_eq!(r.axes, [10.0, -90.0, 90.0, 0.0, 45.5, -1e-3]);
        // Another element name, as a renamed RSI configuration sends it.
        let renamed = rob(SIX, "7").replace("AIPos", "AxisAct");
        assert_eq!(read_rob(renamed.as_bytes(), "AxisAct").unwrap().ipoc, 7);
        assert_eq!(read_rob(renamed.as_bytes(), "AIPos"), Err(MessageReject::Missing));
    }

    /// The issue's unit check: the correction per cycle is rate x cycle in degrees (to
    /// 1e-9), at both cycles, and the bound cuts it.
    #[test]
    fn the_correction_is_rate_times_cycle_in_degrees_and_bounded() {
        let map = JointMap::identity(6);
        let mut rates = [0.0; MAX_JOINTS];
        rates[0] = 1.0;
        rates[2] = -0.25;
        for cycle in [0.004, 0.012] {
            let (ak, cut) = correction(&map, Some(&rates), cycle, &[1.0; 6]);
            assert!(!cut);
            assert!((ak[0] - 57.29577951308232 * cycle).abs() < 1e-9, "{ak:?}");
            assert!((ak[2] + 0.25f64.to_degrees() * cycle).abs() < 1e-9, "{ak:?}");
        }
        let (ak, cut) = correction(&map, Some(&rates), 0.012, &[0.5; 6]);
        assert!(cut && ak[0] == 0.5 && (ak[2] + 0.25f64.to_degrees() * 0.012).abs() < 1e-12);
        assert_eq!(correction(&map, None, 0.004, &[1.0; 6]), ([0.0; 6], false));
        let text = write_sen(&settings(), &[0.2291831180523293, -0.0, 0.0, 0.0, 0.0, 1.0], 42);
        assert_eq!(
            text,
            "<Sen Type=\"ImFree\"><AK A1=\"0.2291831181\" A2=\"0.0000000000\" \
             A3=\"0.0000000000\" A4=\"0.0000000000\" A5=\"0.0000000000\" \
             A6=\"1.0000000000\"/><IPOC>42</IPOC></Sen>"
        );
    }

    #[test]
    fn garbage_truncated_and_non_finite_messages_are_refused() {
        let full = rob(SIX, "100");
        for n in 0..full.len() {
            if let Ok(r) = read_rob(&full.as_bytes()[..n], "AIPos") {
                panic!("{n} bytes read as {r:?}");
            }
        }
        let e = |m: &str| read_rob(m.as_bytes(), "AIPos").unwrap_err();
        assert_eq!(e("\u{0}\u{1}garbage"), MessageReject::Decode);
        assert_eq!(e("<Sen><IPOC>1</IPOC></Sen>"), MessageReject::Decode);
        assert_eq!(e(&format!("{full}<Rob/>")), MessageReject::Decode);
        assert_eq!(e(&rob(SIX, "-1")), MessageReject::Missing);
        assert_eq!(e(&rob(SIX, "x")), MessageReject::Missing);
        assert_eq!(e(&rob("A1=\"1\" A2=\"2\"", "1")), MessageReject::Joints);
        assert_eq!(e(&rob(&SIX.replace("45.5", "NaN"), "1")), MessageReject::Joints);
        assert_eq!(e(&rob(&SIX.replace("45.5", "inf"), "1")), MessageReject::Joints);
        // A repeated axis is a bad joint value, as docs/interfaces.md says.
        assert_eq!(e(&rob(&format!("{SIX} A1=\"3\""), "1")), MessageReject::Joints);
        // One IPOC and one position element, the IPOC's text in one piece.
        assert_eq!(e(&rob(SIX, "12<!--x-->34")), MessageReject::Decode);
        assert_eq!(e(&rob(SIX, "12<![CDATA[34]]>")), MessageReject::Decode);
        let twice_ipoc = full.replace("</Rob>", "<IPOC>200</IPOC></Rob>");
        assert_eq!(e(&twice_ipoc), MessageReject::Decode);
        let twice_axes = full.replace("<Delay", &format!("<AIPos {SIX}/><Delay"));
        assert_eq!(e(&twice_axes), MessageReject::Decode);
        assert_eq!(e(&full.replace("<IPOC>100</IPOC>", "")), MessageReject::Missing);
    }

    #[test]
    fn ipoc_follows_by_the_cycle() {
        let r = Rsi::new(settings(), 0.012, &[1.0; 6]);
        assert!(r.follows(1000, 1012) && !r.follows(1000, 1004) && !r.follows(1012, 1000));
        assert!((r.max_correction_deg[0] - 1f64.to_degrees() * 0.012).abs() < 1e-12);
    }
}
