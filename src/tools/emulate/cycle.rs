//! The cycle loop every emulated controller runs: at each tick of its clock, one message
//! with the arm's joints to the adapter; until the next tick, the replies, one of which
//! may answer that message; then the arm moves by the answer, or by the interface's rule
//! for a cycle without one. Each interface brings its messages and its stop rules as a
//! [`Controller`].

use crate::ipc::monotonic_ns;
use crate::tools::emulate::motion::{ArmMotion, recv_until};
use std::net::{SocketAddr, UdpSocket};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// What a datagram received during a cycle is to the controller.
pub enum Reply<C> {
    /// The answer to this cycle's message, read into the interface's command.
    Answer(C),
    /// A reply to an earlier message.
    Late,
    /// Not the interface's reply, or one it cannot use.
    Malformed,
}

/// What the loop counts, in each interface's report (flattened into its JSON).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct CycleCounts {
    pub cycles: u64,
    pub replies_on_time: u64,
    /// Replies to an older message than the last one sent.
    pub late_replies: u64,
    pub malformed_replies: u64,
}

/// One interface's side of the loop.
pub trait Controller {
    /// What an answer commands (EGM's speed and position references, RSI's correction).
    type Command;
    /// This cycle's message, a new id each call, from the arm's joints `q` (deg).
    fn message(&mut self, q: &[f64]) -> Vec<u8>;
    /// A datagram received before the cycle ends.
    fn read(&self, bytes: &[u8]) -> Reply<Self::Command>;
    /// The report's counts of the loop.
    fn counts(&mut self) -> &mut CycleCounts;
    /// The cycle ended without its answer: the motion that makes (`Break` ends the run,
    /// as RSI's late-packet stop ends the session).
    fn unanswered(&mut self, motion: &mut ArmMotion, cycle_s: f64) -> ControlFlow<()>;
    /// The cycle's answer came: the motion it makes, after the interface's checks.
    fn answered(&mut self, command: Self::Command, motion: &mut ArmMotion, cycle_s: f64);
}

/// Runs `c` against the adapter at `target` at `cycle` until `shutdown` or `duration`.
pub fn run(
    c: &mut impl Controller,
    motion: &mut ArmMotion,
    (target, cycle, duration): (SocketAddr, Duration, Option<Duration>),
    shutdown: &AtomicBool,
) -> std::io::Result<()> {
    let sock = UdpSocket::bind(("127.0.0.1", 0))?;
    sock.connect(target)?;
    sock.set_nonblocking(true)?;
    let cycle_s = cycle.as_secs_f64();
    let start = monotonic_ns();
    let end = duration.map(|d| start + d.as_nanos() as u64);
    let period = cycle.as_nanos() as u64;
    let mut buf = vec![0u8; 65536];
    let mut next = start;
    while !shutdown.load(Ordering::Relaxed) && end.is_none_or(|e| monotonic_ns() < e) {
        // A controller's cycle is a hardware clock's: after a stall, the next message goes
        // at the next slot, not in a burst that catches up.
        let now = monotonic_ns();
        if now > next + period {
            next = now;
        }
        let _ = sock.send(&c.message(&motion.q));
        c.counts().cycles += 1;
        next += period;
        // Replies until the next cycle: the one for this message is the command.
        let mut command = None;
        while let Some(n) = recv_until(&sock, &mut buf, next) {
            match c.read(&buf[..n]) {
                Reply::Answer(a) => command = Some(a),
                Reply::Late => c.counts().late_replies += 1,
                Reply::Malformed => c.counts().malformed_replies += 1,
            }
        }
        match command {
            Some(a) => {
                c.counts().replies_on_time += 1;
                c.answered(a, motion, cycle_s);
            }
            None => {
                if c.unanswered(motion, cycle_s).is_break() {
                    break;
                }
            }
        }
    }
    Ok(())
}
