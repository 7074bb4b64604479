//! `bridge --ros2`'s Zenoh side (feature `zenoh`): one robot as one ROS 2 node on
//! rmw_zenoh. The node's and every endpoint's liveliness token are declared for as long
//! as the bridge runs; samples carry rmw_zenoh's attachment. Inbound messages are
//! decoded, translated (`ros2.rs`), gated like the native bridge's commands and
//! published into the robot's local services from Zenoh's callback threads; the
//! outbound loop runs on the calling thread, woken by the rates event.

use super::{self as map, Ros2Options, Ros2Reject};
use crate::bridge::native::{self as session, BridgeError, CommandPorts, SharedNode, zenoh_err};
use crate::bridge::{Arrival, Counters, GateVerdict, InboundGate, PublisherArbiters, StreamState};
use crate::contract::{
    Channel, JointRates, JointState, ServoStatus, TOPIC_JOINT_RATES, TOPIC_JOINT_STATE, TOPIC_STATUS,
};
use crate::ipc::{self, Ipc, Sub, monotonic_ns};
use crate::ros2::msgs::{
    Float64MultiArray, Int8, JointJog, JointStateMsg, Message, PoseStamped, TwistStamped, encode_into,
};
use crate::ros2::rmw_zenoh::{self as rmw, Attachment, EntityKind, NodeInfo};
use iceoryx2::port::listener::Listener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use zenoh::Wait;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

/// The depth every endpoint announces (rclcpp's default `QoS(10)`, reliable, volatile).
const DEPTH: u32 = 10;

/// Nanoseconds since the Unix epoch: the time ROS 2 stamps and attachments carry.
fn wall_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// The node's identity and its entities' numbering (the node is entity 0).
struct Graph {
    info: NodeInfo,
    next_id: u32,
    tokens: Vec<LivelinessToken>,
}

impl Graph {
    /// Declares the token of a new endpoint (or of the node, `topic` None); its GID.
    fn declare(
        &mut self,
        session: &zenoh::Session,
        kind: EntityKind,
        topic: Option<(&str, &str)>,
    ) -> Result<[u8; 16], BridgeError> {
        let id = self.next_id;
        self.next_id += 1;
        let qos = rmw::qos(true, DEPTH);
        let endpoint = topic.map(|(topic, type_name)| rmw::Endpoint {
            topic,
            type_name,
            qos: &qos,
        });
        let key = rmw::token(&self.info, id, kind, endpoint.as_ref())
            .ok_or_else(|| zenoh_err("liveliness token", "a type without a hash"))?;
        let token = session
            .liveliness()
            .declare_token(key.as_str())
            .wait()
            .map_err(|e| zenoh_err(&format!("declaring the token {key}"), e))?;
        self.tokens.push(token);
        Ok(rmw::gid(&key))
    }
}

/// One outbound topic: its Zenoh publisher, its GID and sequence number, a reused buffer.
struct RosPub {
    publisher: Publisher<'static>,
    gid: [u8; 16],
    seq: i64,
    buf: Vec<u8>,
}

impl RosPub {
    fn declare<'m, M: Message<'m>>(
        session: &zenoh::Session,
        graph: &mut Graph,
        topic: &str,
    ) -> Result<Self, BridgeError> {
        let key = rmw::topic_key(graph.info.domain, topic, M::TYPE)
            .ok_or_else(|| zenoh_err(topic, "a type without a hash"))?;
        let publisher = session
            .declare_publisher(key.clone())
            .encoding(Encoding::APPLICATION_CDR)
            .express(true)
            .wait()
            .map_err(|e| zenoh_err(&format!("declaring {key}"), e))?;
        let gid = graph.declare(session, EntityKind::Publisher, Some((topic, M::TYPE)))?;
        Ok(Self {
            publisher,
            gid,
            seq: 0,
            buf: Vec::with_capacity(256),
        })
    }

    fn put<'m, M: Message<'m>>(&mut self, m: &M) {
        encode_into(m, &mut self.buf);
        self.seq += 1;
        let attachment = Attachment {
            sequence_number: self.seq,
            source_timestamp: wall_ns(),
            gid: self.gid,
        };
        // A full network queue drops (congestion control): the bridge never blocks.
        let _ = self
            .publisher
            .put(ZBytes::from(self.buf.clone()))
            .attachment(ZBytes::from(attachment.to_bytes().to_vec()))
            .wait();
    }
}

/// The inbound side: the options, the gate and the robot's publishers behind one mutex.
struct Inbound {
    o: Arc<Ros2Options>,
    inner: Mutex<(InboundGate, PublisherArbiters, CommandPorts, u64)>,
    node: SharedNode,
    counters: Arc<Counters>,
}

impl Inbound {
    /// One sample of a ROS 2 topic: decoded as `M`, translated by `translate`, gated,
    /// stamped with this host's CLOCK_MONOTONIC and a sequence number, published.
    fn arrive<'s, M, T>(
        &self,
        channel: Channel,
        sample: &'s [u8],
        attachment: Option<&[u8]>,
        translate: fn(&M, &Ros2Options) -> Result<T, Ros2Reject>,
    ) where
        M: Message<'s>,
        T: session::Command + Sequenced,
    {
        let now_ns = monotonic_ns();
        let attachment = attachment.and_then(Attachment::parse);
        let age_ns = attachment.map(|a| wall_ns().saturating_sub(a.source_timestamp).max(0) as u64);
        let decoded = M::decode(sample).ok().filter(|_| attachment.is_some());
        let Ok(mut inner) = self.inner.lock() else {
            Counters::add(&self.counters.commands_lost);
            return;
        };
        let (gate, arbiters, ports, seq) = &mut *inner;
        let translated = decoded.as_ref().map(|m| translate(m, &self.o));
        let mut verdict = match &translated {
            Some(Err(_)) if gate.accepts() => GateVerdict::Rejected,
            Some(Ok(_)) => gate.judge(
                channel,
                Arrival {
                    well_formed: true,
                    age_ns,
                },
                now_ns,
            ),
            _ => gate.judge(
                channel,
                Arrival {
                    well_formed: false,
                    age_ns,
                },
                now_ns,
            ),
        };
        // A command the gate lets through, from a publisher that is not the one in
        // control of its kind (another GID), goes no further.
        if let (GateVerdict::Forward, Some(a)) = (verdict, attachment)
            && !arbiters.admits(channel, u128::from_le_bytes(a.gid), now_ns)
        {
            verdict = GateVerdict::Foreign;
            self.counters.last_foreign_ns.store(now_ns, Ordering::Relaxed);
        }
        self.counters.count_verdict(verdict);
        if let (GateVerdict::Forward, Some(Ok(mut v))) = (verdict, translated) {
            *seq += 1;
            v.sequence(*seq, now_ns);
            if let Err(e) = session::publish(T::slot(ports), &self.node, &self.o.robot, v) {
                Counters::add(&self.counters.commands_lost);
                tracing::warn!(robot = %self.o.robot, "forwarding a ROS 2 message: {e}");
            }
        }
    }
}

/// A contract payload the bridge numbers and stamps on the way in.
trait Sequenced {
    fn sequence(&mut self, seq: u64, now_ns: u64);
}
macro_rules! sequenced {
    ($($ty:ty),*) => {$(
        impl Sequenced for $ty {
            fn sequence(&mut self, seq: u64, now_ns: u64) {
                self.seq = seq;
                self.stamp_ns = now_ns;
            }
        }
    )*};
}
sequenced!(
    crate::contract::TwistCommand,
    crate::contract::JointJogCommand,
    crate::contract::PoseCommand,
    JointState
);

/// Runs the ROS 2 node until `shutdown` (or the duration); the counters at the end.
pub fn run(o: &Ros2Options, shutdown: &AtomicBool) -> Result<serde_json::Value, BridgeError> {
    let b = &o.bridge;
    session::lower_priority(b)?;
    let cfg = ipc::iceoryx_config(b.prefix.as_deref())?;
    let node = ipc::create_node("servoloop-bridge-ros2", &cfg)?;
    session::clean_dead_nodes(&node);
    let z = zenoh::open(session::zenoh_config(b)?)
        .wait()
        .map_err(|e| zenoh_err("opening the session", e))?;
    let mut graph = Graph {
        info: NodeInfo {
            domain: o.domain,
            zid: z.zid().to_string(),
            node_id: 0,
            namespace: o.namespace.clone(),
            name: o.node.clone(),
        },
        next_id: 0,
        tokens: Vec::new(),
    };
    graph.declare(&z, EntityKind::Node, None)?;
    let counters = Arc::new(Counters::default());
    let inbound = Arc::new(Inbound {
        o: Arc::new(o.clone()),
        inner: Mutex::new((
            InboundGate::new(b, monotonic_ns()),
            PublisherArbiters::new(o.source_timeout_ns),
            CommandPorts::default(),
            0,
        )),
        node: Arc::new(ipc::create_node_of("servoloop-bridge-ros2-in", &cfg)?),
        counters: counters.clone(),
    });
    let mut subscribers: Vec<Subscriber<()>> = Vec::new();
    macro_rules! subscribe {
        ($msg:ident, $topic:expr, $channel:expr, $translate:expr) => {{
            let topic: &str = $topic;
            let key = rmw::topic_key(o.domain, topic, $msg::TYPE)
                .ok_or_else(|| zenoh_err(topic, "a type without a hash"))?;
            let side = inbound.clone();
            subscribers.push(
                z.declare_subscriber(key.clone())
                    .callback(move |s: Sample| {
                        let payload = s.payload().to_bytes();
                        let attachment = s.attachment().map(|a| a.to_bytes());
                        side.arrive::<$msg<'_>, _>($channel, &payload, attachment.as_deref(), $translate)
                    })
                    .wait()
                    .map_err(|e| zenoh_err(&format!("subscribing to {key}"), e))?,
            );
            graph.declare(&z, EntityKind::Subscription, Some((topic, $msg::TYPE)))?;
        }};
    }
    subscribe!(TwistStamped, &o.topics.twist, Channel::Twist, map::twist_command);
    subscribe!(JointJog, &o.topics.jog, Channel::Jog, map::jog_command);
    subscribe!(PoseStamped, &o.topics.pose, Channel::Pose, map::pose_command);
    if o.joint_states_in {
        subscribe!(
            JointStateMsg,
            &o.topics.joint_states,
            Channel::JointState,
            map::joint_state
        );
    }
    let mut out = Outbound::open(&node, &z, &mut graph, o, counters.clone())?;
    let z_stats = z
        .declare_publisher(crate::bridge::stats_key(&o.robot))
        .encoding(Encoding::APPLICATION_JSON)
        .wait()
        .map_err(|e| zenoh_err("declaring the stats key", e))?;
    tracing::info!(
        robot = %o.robot,
        "ROS 2 node {}{}{} on domain {}: {} in, {} out",
        o.namespace.trim_end_matches('/'),
        "/",
        o.node,
        o.domain,
        [&o.topics.twist, &o.topics.jog, &o.topics.pose].map(String::as_str).join(" "),
        [&o.topics.status, &o.topics.rates].map(String::as_str).join(" ")
    );
    let start = monotonic_ns();
    let end = b.duration.map(|d| start + d.as_nanos() as u64);
    let interval = b.stats_interval.as_nanos().max(1) as u64;
    let mut next_stats = start;
    loop {
        let now = monotonic_ns();
        if shutdown.load(Ordering::Relaxed) || end.is_some_and(|e| now >= e) {
            break;
        }
        if now >= next_stats {
            next_stats = now + interval;
            let _ = z_stats.put(counters.json(&o.robot).to_string()).wait();
        }
        // The rates event comes every tick; 10 ms bounds the wait without a daemon.
        ipc::wait_events(&[&out.rates_event], 10_000_000);
        out.drain(o, b.decimate);
    }
    let served = counters.json(&o.robot);
    drop(subscribers);
    drop(out);
    drop(graph);
    let _ = z.close().wait();
    Ok(served)
}

/// The robot's services and their ROS 2 topics.
struct Outbound {
    status: Sub<ServoStatus>,
    joint_state: Sub<JointState>,
    rates: Sub<JointRates>,
    rates_event: Listener<Ipc>,
    z_status: RosPub,
    z_rates: RosPub,
    z_joint_states: Option<RosPub>,
    streams: [StreamState; 2],
    counters: Arc<Counters>,
}

impl Outbound {
    /// The robot's services and their topics, declared in the ROS graph.
    fn open(
        node: &iceoryx2::node::Node<Ipc>,
        z: &zenoh::Session,
        graph: &mut Graph,
        o: &Ros2Options,
        counters: Arc<Counters>,
    ) -> Result<Self, BridgeError> {
        Ok(Self {
            status: ipc::subscriber(node, &o.robot, TOPIC_STATUS)?,
            joint_state: ipc::subscriber(node, &o.robot, TOPIC_JOINT_STATE)?,
            rates: ipc::subscriber(node, &o.robot, TOPIC_JOINT_RATES)?,
            rates_event: ipc::listener(node, &o.robot, TOPIC_JOINT_RATES)?,
            z_status: RosPub::declare::<Int8>(z, graph, &o.topics.status)?,
            z_rates: RosPub::declare::<Float64MultiArray>(z, graph, &o.topics.rates)?,
            z_joint_states: if o.joint_states_in {
                None
            } else {
                Some(RosPub::declare::<JointStateMsg>(
                    z,
                    graph,
                    &o.topics.joint_states,
                )?)
            },
            streams: [StreamState::default(); 2],
            counters,
        })
    }

    fn drain(&mut self, o: &Ros2Options, decimate: u64) {
        let c = self.counters.clone();
        let z_status = &mut self.z_status;
        let _ = ipc::receive_each(&self.status, |_, s| {
            let last = c.last_foreign_ns.load(Ordering::Relaxed);
            let conflict = last != 0 && monotonic_ns().saturating_sub(last) <= o.source_timeout_ns;
            z_status.put(&Int8 {
                data: i8::try_from(with_conflict(s.status, conflict)).unwrap_or(i8::MAX),
            });
            Counters::add(&c.status_out);
        });
        let (z_js, st) = (&mut self.z_joint_states, &mut self.streams[0]);
        let _ = ipc::receive_each(&self.joint_state, |_, s| {
            let Some(z) = z_js.as_mut() else { return };
            let (send, missed) = st.next(s.seq, decimate);
            c.overwritten.fetch_add(missed, Ordering::Relaxed);
            if send {
                z.put(&map::joint_state_message(s, &o.joint_names, wall_ns() as u64));
                Counters::add(&c.joint_state_out);
            } else {
                Counters::add(&c.decimated);
            }
        });
        let (z_r, st) = (&mut self.z_rates, &mut self.streams[1]);
        let _ = ipc::receive_each(&self.rates, |_, r| {
            let (send, missed) = st.next(r.seq, decimate);
            c.overwritten.fetch_add(missed, Ordering::Relaxed);
            if send {
                z_r.put(&map::rates_message(r, o));
                Counters::add(&c.joint_rates_out);
            } else {
                Counters::add(&c.decimated);
            }
        });
    }
}

/// The status `~/status` shows: the daemon's, or SOURCE_CONFLICT while the bridge refuses
/// another ROS 2 publisher and the daemon's status is less severe (the daemon sees one
/// source, the bridge).
fn with_conflict(status: u32, conflict: bool) -> u32 {
    use crate::contract::{SEVERITY_ORDER, StatusCode};
    let rank = |code: u32| SEVERITY_ORDER.iter().position(|c| *c as u32 == code);
    let sc = StatusCode::SourceConflict as u32;
    match (conflict, rank(status), rank(sc)) {
        (true, Some(r), Some(c)) if r > c => sc,
        _ => status,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contract::StatusCode;

    #[test]
    fn a_conflict_shows_unless_the_daemon_says_something_more_severe() {
        let (ok, stale, sc) = (
            StatusCode::Ok as u32,
            StatusCode::StaleJointState as u32,
            StatusCode::SourceConflict as u32,
        );
        assert_eq!(with_conflict(ok, true), sc);
        assert_eq!(with_conflict(StatusCode::Damped as u32, true), sc);
        assert_eq!(with_conflict(stale, true), stale);
        assert_eq!(with_conflict(ok, false), ok);
    }
}
