//! What the robot interfaces' co-processes share (`servoloop egm`, `servoloop rsi`, and
//! their emulators): the sample a controller's message becomes, the UDP loop that turns
//! each message into a joint state and the daemon's answer into a reply
//! ([`adapter`]), and the emulated robot's motion and timing ([`motion`]). Each
//! interface brings its wire format as a [`Protocol`].

pub mod adapter;
pub mod motion;

use crate::contract::{JointRates, JointState, MAX_JOINTS};

/// Why a controller message was not turned into a joint state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reject {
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
    fn read(&self, bytes: &[u8]) -> Result<Sample, Reject>;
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
