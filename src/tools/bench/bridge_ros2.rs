//! `bench --bridge`'s `ros2` row: the `bridge_echo` path through `bridge --ros2` instead
//! of servoloop's own keys. The remote side is a ROS 2 participant as rmw_zenoh makes one
//! (TwistStamped in CDR on `~/delta_twist_cmds`, the attachment on every sample, the
//! rates back as Float64MultiArray); the local echo answers each twist at once. A ROS 2
//! rates message has no command number: each twist carries its number in `linear.x`,
//! which the echo returns as the first joint's rate.

use super::BenchError;
use super::pacing::{answered_round_trips, warm_up};
use crate::ipc::monotonic_ns;
use crate::ros2::msgs::{Float64MultiArray, Header, Message, TwistStamped, encode_into};
use crate::ros2::rmw_zenoh::{Attachment, topic_key};
use hdrhistogram::Histogram;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;
use zenoh::Wait;

fn failed(what: &str, e: impl std::fmt::Display) -> BenchError {
    BenchError::Failed(format!("{what}: {e}"))
}

/// The ROS 2 side: a listening session, the twist publisher, the rates that come back.
pub(super) struct RosRemote {
    pub endpoint: String,
    publisher: zenoh::pubsub::Publisher<'static>,
    answers: Receiver<(u64, u64)>,
    seq: AtomicI64,
    _sub: zenoh::pubsub::Subscriber<()>,
    _session: zenoh::Session,
}

impl RosRemote {
    /// Listens on a free loopback port; the node's topics are `bridge --ros2`'s defaults.
    pub fn new() -> Result<Self, BenchError> {
        let (session, endpoint) = super::bridge::loopback_session()?;
        let key =
            |topic: &str, ty: &str| topic_key(0, topic, ty).ok_or_else(|| failed(topic, "no type hash"));
        let (tx, answers) = channel();
        let sub = session
            .declare_subscriber(key("/servoloop/joint_rates", Float64MultiArray::TYPE)?)
            .callback(move |s| {
                let now = monotonic_ns();
                let bytes = s.payload().to_bytes();
                if let Ok(m) = Float64MultiArray::decode(&bytes)
                    && let Some(&seq) = m.data.as_slice().first()
                {
                    let _ = tx.send((seq as u64, now));
                }
            })
            .wait()
            .map_err(|e| failed("zenoh subscriber", e))?;
        let publisher = session
            .declare_publisher(key("/servoloop/delta_twist_cmds", TwistStamped::TYPE)?)
            .express(true)
            .wait()
            .map_err(|e| failed("zenoh publisher", e))?;
        Ok(Self {
            endpoint,
            publisher,
            answers,
            seq: AtomicI64::new(0),
            _sub: sub,
            _session: session,
        })
    }

    fn send(&self, seq: u64) -> Result<(), BenchError> {
        let mut buf = Vec::with_capacity(96);
        encode_into(
            &TwistStamped {
                header: Header {
                    frame_id: crate::bridge::ros2::DH_BASE_FRAME,
                    ..Default::default()
                },
                linear: [seq as f64, 0.0, 0.0],
                angular: [0.0; 3],
            },
            &mut buf,
        );
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
        let attachment = Attachment {
            sequence_number: self.seq.fetch_add(1, Ordering::Relaxed) + 1,
            source_timestamp: wall,
            gid: [0; 16],
        };
        self.publisher
            .put(buf)
            .attachment(attachment.to_bytes().to_vec())
            .wait()
            .map_err(|e| failed("zenoh put", e))
    }

    pub fn warm_up(&self) -> Result<(), BenchError> {
        warm_up(|seq| self.send(seq), &self.answers)
    }

    pub fn round_trips(&self, rate_hz: f64, duration: Duration) -> Result<(Histogram<u64>, u64), BenchError> {
        answered_round_trips(
            rate_hz,
            duration,
            1000,
            false,
            |seq| self.send(seq),
            &self.answers,
        )
    }
}
