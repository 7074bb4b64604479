//! The robot-controller adapters: the processes a plant runs between a robot controller's
//! external-motion interface and the daemon (`servoloop egm`, `servoloop rsi`). Each is a
//! client of the contract like any controller co-process. This module holds what they
//! share: the sample a controller's message becomes, and the UDP loop that turns each
//! message into a joint state and the daemon's answer into a reply ([`udp`]). Each
//! interface brings its wire format as a [`Protocol`] ([`egm`], [`rsi`]).
//!
//! Words: an *interface* is the robot maker's protocol (EGM, RSI); an *adapter* is this
//! crate's process that speaks it; an *emulator* (`tools::emulate`) is the robot side,
//! for tests and demos.

#[cfg(feature = "egm")]
pub mod egm;
#[cfg(feature = "rsi")]
pub mod rsi;
pub mod udp;

use crate::contract::{JointRates, JointState, MAX_JOINTS};

/// `servoloop egm` and `servoloop rsi`: the adapter `name` speaking `proto` on the
/// session `a` describes (`port` and `cycle` the interface's defaults) until `shutdown`;
/// its report. The loop thread takes the tool real-time settings `a.rt` asks for.
pub fn serve(
    name: &str,
    proto: &dyn Protocol,
    (a, port, cycle): (&crate::cli::args::AdapterArgs, u16, f64),
    config: &crate::config::Config,
    shutdown: &std::sync::atomic::AtomicBool,
) -> Result<udp::AdapterReport, crate::cli::ToolError> {
    let o = udp::AdapterOptions::from_args(a, port, cycle, config)?;
    crate::sys::rt::apply_tool(&format!("{name} adapter"), a.rt.cpu, a.rt.fifo_priority)?;
    let servo = crate::servo::step::Servo::new(config);
    udp::run(&format!("servoloop-{name}"), proto, &servo, &o, shutdown)
        .map_err(crate::cli::ToolError::failed(name))
}

/// `servoloop egm`: [`serve`] with EGM's wire format and default port.
#[cfg(feature = "egm")]
pub fn serve_egm(
    a: &crate::cli::adapters::EgmArgs,
    config: &crate::config::Config,
    shutdown: &std::sync::atomic::AtomicBool,
) -> Result<udp::AdapterReport, crate::cli::ToolError> {
    let proto = egm::Egm::new(config, a.cycle);
    let port = crate::cli::adapters::DEFAULT_EGM_PORT;
    serve("egm", &proto, (&a.adapter, port, a.cycle), config, shutdown)
}

/// `servoloop rsi`: [`serve`] with RSI's wire format and default port.
#[cfg(feature = "rsi")]
pub fn serve_rsi(
    a: &crate::cli::adapters::RsiArgs,
    config: &crate::config::Config,
    shutdown: &std::sync::atomic::AtomicBool,
) -> Result<udp::AdapterReport, crate::cli::ToolError> {
    let proto = rsi::Rsi::from_config(config, a.cycle)?;
    let port = crate::cli::adapters::DEFAULT_RSI_PORT;
    serve("rsi", &proto, (&a.adapter, port, a.cycle), config, shutdown)
}

/// Why a controller message was not turned into a joint state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageReject {
    /// Not the interface's format (not protobuf, not XML, not the robot's message).
    Decode,
    /// A field the adapter needs is absent (a sequence number, the positions).
    Missing,
    /// Fewer axes than the map needs, or a NaN, infinite or unreadable value.
    Joints,
}

/// What the adapter takes from one controller message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// The message's own count: EGM's header seqno, RSI's IPOC; echoed in the reply.
    pub id: u64,
    /// The controller's clock (ms) where the message has one (EGM's header tm).
    pub tm: u64,
    /// Positions in chain order (rad).
    pub q: [f64; MAX_JOINTS],
    /// The number of axes the robot sent (the reply sends as many).
    pub axes: usize,
}

/// An interface's wire format: how a controller message is read, how ids follow each
/// other, and how the reply is written.
pub trait Protocol {
    /// Reads one datagram.
    fn read(&self, bytes: &[u8]) -> Result<Sample, MessageReject>;
    /// Whether `next` is the id that follows `prev` (anything else is a gap or a
    /// reorder, counted).
    fn follows(&self, prev: u64, next: u64) -> bool;
    /// Writes the reply to `s` into `out` (cleared first): with the daemon's answer, or
    /// without one (`None`: no motion).
    fn reply(&self, s: &Sample, answer: Option<&JointRates>, out: &mut Vec<u8>);
    /// The chain's joint count.
    fn dof(&self) -> usize;
    /// The interface's own counts, for the adapter's report.
    fn counts(&self) -> Vec<(&'static str, u64)> {
        Vec::new()
    }
}

/// The joint state published for a sample (stamped by the caller).
pub fn joint_state(s: &Sample, dof: usize, seq: u64, stamp_ns: u64) -> JointState {
    JointState {
        seq,
        stamp_ns,
        dof: dof as u32,
        position: s.q,
        ..Default::default()
    }
}
