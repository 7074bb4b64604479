//! The bridge's Zenoh side (feature `zenoh`): one Zenoh session, the outbound loop on the
//! calling thread, inbound commands published from Zenoh's callback threads (the gate,
//! then the robot's command publishers, behind one mutex per robot: thread-safe iceoryx2
//! ports, `ipc::SharedIpc`, so a command costs no hand-over to another thread). Nothing
//! here runs on a daemon's loop thread or CPU: the bridge is its own process, at normal
//! priority.

#[cfg(target_endian = "big")]
compile_error!("the bridge carries the contract's little-endian bytes: little-endian hosts only");

use super::{Arrival, BridgeOptions, Counters, GateVerdict, InboundGate, StreamState};
use crate::contract::{
    Channel, JointJogCommand, JointRates, JointState, ObstacleTable, PoseCommand, ServoStatus,
    TOPIC_JOG_COMMAND, TOPIC_JOINT_RATES, TOPIC_JOINT_STATE, TOPIC_OBSTACLES, TOPIC_POSE_COMMAND,
    TOPIC_STATUS, TOPIC_TWIST_COMMAND, TwistCommand, WirePayload, payload_bytes, payload_from_bytes,
};
use crate::ipc::{self, Ipc, IpcError, SharedIpc, Sub, monotonic_ns};
use iceoryx2::port::listener::Listener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::Wait;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;

/// A bridge failure: which step, and why.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The Zenoh configuration (the file, or an endpoint given on the command line).
    #[error("zenoh configuration {what}: {reason}")]
    Config { what: String, reason: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

pub(super) fn zenoh_err(what: &str, e: impl std::fmt::Display) -> BridgeError {
    BridgeError::Zenoh(format!("{what}: {e}"))
}

/// The Zenoh configuration: the file if given (Zenoh's own JSON5), else peer mode without
/// multicast scouting (nothing is announced on the network unless asked for); then the
/// `connect` and `listen` endpoints, and timestamps on (the inbound age check, and the
/// wall-clock time remote dashboards see on every sample).
pub fn zenoh_config(o: &BridgeOptions) -> Result<zenoh::Config, BridgeError> {
    let (mut c, what) = match &o.zenoh_config {
        Some(p) => (
            // The configuration's own cap first: a FIFO or /dev/zero is not read until
            // memory runs out.
            crate::config::read_bytes_bounded(p, crate::config::MAX_CONFIG_BYTES, "a Zenoh configuration")
                .and_then(|_| zenoh::Config::from_file(p).map_err(|e| e.to_string()))
                .map_err(|reason| BridgeError::Config {
                    what: p.display().to_string(),
                    reason,
                })?,
            p.display().to_string(),
        ),
        None => {
            let mut c = zenoh::Config::default();
            set(&mut c, "defaults", "mode", "\"peer\"")?;
            set(&mut c, "defaults", "scouting/multicast/enabled", "false")?;
            (c, "defaults".to_string())
        }
    };
    if !o.connect.is_empty() {
        let v = serde_json::to_string(&o.connect).expect("strings serialise");
        set(&mut c, "--connect", "connect/endpoints", &v)?;
    }
    // Zenoh's peer default listens on every interface at a random port: without --listen
    // (and without a file that names listeners) the bridge listens nowhere.
    if !o.listen.is_empty() || o.zenoh_config.is_none() {
        let v = serde_json::to_string(&o.listen).expect("strings serialise");
        set(&mut c, "--listen", "listen/endpoints", &v)?;
    }
    set(&mut c, &what, "timestamping/enabled", "true")?;
    let exposure = super::Exposure {
        listen: endpoints(&c, "listen/endpoints"),
        connect: endpoints(&c, "connect/endpoints"),
        scouting: multicast_scouting(&c),
        auth: auth_configured(&c),
    };
    super::check_exposure(&exposure, o.accept_commands, o.insecure)
        .map_err(|reason| BridgeError::Config { what, reason })?;
    Ok(c)
}

/// Whether the session scouts by multicast (Zenoh's default is on: only an explicit
/// `false` turns it off).
fn multicast_scouting(c: &zenoh::Config) -> bool {
    c.get_json("scouting/multicast/enabled")
        .map_or(true, |v| v.trim() != "false")
}

/// The endpoints the session will listen on or connect to (`key`), as the configuration
/// says (a file's per-mode form `{ peer: [...] }` included).
fn endpoints(c: &zenoh::Config, key: &str) -> Vec<String> {
    let Ok(v) = c.get_json(key) else {
        return Vec::new();
    };
    let v: serde_json::Value = serde_json::from_str(&v).unwrap_or_default();
    let mut out = Vec::new();
    let mut push = |v: &serde_json::Value| {
        if let Some(a) = v.as_array() {
            out.extend(a.iter().filter_map(|e| e.as_str().map(String::from)));
        }
    };
    match &v {
        serde_json::Value::Object(per_mode) => per_mode.values().for_each(&mut push),
        other => push(other),
    }
    out
}

/// Zenoh authenticates the peers that connect: a user-password dictionary, or the public
/// keys it knows.
fn auth_configured(c: &zenoh::Config) -> bool {
    let set = |key: &str| {
        c.get_json(key)
            .ok()
            .and_then(|v| serde_json::from_str::<serde_json::Value>(&v).ok())
            .is_some_and(|v| !v.is_null())
    };
    set("transport/auth/usrpwd/dictionary_file") || set("transport/auth/pubkey/known_keys_file")
}

fn set(c: &mut zenoh::Config, what: &str, key: &str, value: &str) -> Result<(), BridgeError> {
    c.insert_json5(key, value).map_err(|e| BridgeError::Config {
        what: what.to_string(),
        reason: format!("{key} = {value}: {e}"),
    })
}

/// The encoding of payload type `T` on Zenoh: `application/octet-stream;<type name>`
/// (`application/octet-stream;servoloop::TwistCommand`).
pub fn encoding_of<T: WirePayload>() -> Encoding {
    Encoding::APPLICATION_OCTET_STREAM.with_schema(T::TYPE_NAME)
}

/// The robots whose status service exists under the prefix (a daemon runs, or ran, there).
pub fn discover(cfg: &iceoryx2::config::Config) -> Vec<String> {
    use iceoryx2::prelude::CallbackProgression;
    use iceoryx2::service::Service as _;
    let mut robots = Vec::new();
    let _ = Ipc::list(cfg, |s| {
        let name = s.static_details.name().as_str();
        if let Some(rest) = name.strip_prefix("servoloop/")
            && let Some(robot) = rest.strip_suffix(&format!("/{TOPIC_STATUS}"))
            && !robot.contains('/')
            && !robots.iter().any(|r| r == robot)
        {
            robots.push(robot.to_string());
        }
        CallbackProgression::Continue
    });
    robots.sort();
    robots
}

/// A robot's command publishers, made on the first forwarded command of each kind (so a
/// bridge that never forwards one is never a command source).
#[derive(Default)]
pub(super) struct CommandPorts {
    twist: Option<SharedPub<TwistCommand>>,
    jog: Option<SharedPub<JointJogCommand>>,
    pose: Option<SharedPub<PoseCommand>>,
    obstacles: Option<SharedPub<ObstacleTable>>,
    /// `--ros2 --ros-joint-states` only.
    joint_state: Option<SharedPub<JointState>>,
}

type SharedPub<T> = iceoryx2::port::publisher::Publisher<SharedIpc, T, ()>;
pub(super) type SharedNode = Arc<iceoryx2::node::Node<SharedIpc>>;

/// The inbound side of one robot: its gate and its publishers, behind one mutex (Zenoh may
/// call back on more than one thread; the robot's commands stay one source, in order).
struct Gated {
    gate: InboundGate,
    ports: CommandPorts,
}

/// A command kind: which of the robot's publishers carries it.
pub(super) trait Command: WirePayload + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend {
    const TOPIC: &'static str;
    fn slot(p: &mut CommandPorts) -> &mut Option<SharedPub<Self>>;
    fn restamp(&mut self, now_ns: u64);
}

macro_rules! command {
    ($ty:ty, $topic:expr, $field:ident) => {
        impl Command for $ty {
            const TOPIC: &'static str = $topic;
            fn slot(p: &mut CommandPorts) -> &mut Option<SharedPub<Self>> {
                &mut p.$field
            }
            fn restamp(&mut self, now_ns: u64) {
                self.stamp_ns = now_ns;
            }
        }
    };
}
command!(TwistCommand, TOPIC_TWIST_COMMAND, twist);
command!(JointJogCommand, TOPIC_JOG_COMMAND, jog);
command!(PoseCommand, TOPIC_POSE_COMMAND, pose);
// Not commands, but inputs the same gate guards: a remote perception process, and a
// ROS 2 robot's joint states.
command!(ObstacleTable, TOPIC_OBSTACLES, obstacles);
command!(JointState, TOPIC_JOINT_STATE, joint_state);

/// The arrival side of one robot's inbound commands.
struct InboundSide {
    robot: String,
    inner: Mutex<Gated>,
    node: SharedNode,
    counters: Arc<Counters>,
    session: zenoh::Session,
}

impl InboundSide {
    /// Whether `ts` is the sender's own stamp ([`super::stamped_by_sender`]); the routers
    /// are asked per sample, since the session may reconnect to another.
    fn stamped_by_sender(&self, ts: &zenoh::time::Timestamp) -> bool {
        use zenoh::time::TimestampId;
        let own: TimestampId = self.session.zid().into();
        let routers: Vec<TimestampId> = self.session.info().routers_zid().wait().map(Into::into).collect();
        super::stamped_by_sender(ts.get_id(), &own, &routers)
    }

    /// One sample on `servoloop/<robot>/<kind>`: checked, gated, re-stamped, published.
    fn arrive<T: Command>(&self, channel: Channel, sample: &Sample) {
        let now_ns = monotonic_ns();
        let bytes = sample.payload().to_bytes();
        let value = payload_from_bytes::<T>(&bytes);
        // `application/octet-stream;servoloop::TwistCommand`: the contract's bytes of that type.
        let schema_ok = *sample.encoding() == encoding_of::<T>();
        let version_ok = sample
            .attachment()
            .is_some_and(|a| a.to_bytes().as_ref() == super::version_attachment());
        let age_ns = sample
            .timestamp()
            .filter(|ts| self.stamped_by_sender(ts))
            .map(|ts| {
                let now = self.session.new_timestamp();
                now.get_time()
                    .to_duration()
                    .saturating_sub(ts.get_time().to_duration())
                    .as_nanos() as u64
            });
        let arrival = Arrival {
            well_formed: value.is_some() && schema_ok && version_ok,
            age_ns,
        };
        let Ok(mut inner) = self.inner.lock() else {
            Counters::add(&self.counters.commands_lost);
            return;
        };
        let verdict = inner.gate.judge(channel, arrival, now_ns);
        self.counters.count_verdict(verdict);
        if let (GateVerdict::Forward, Some(mut v)) = (verdict, value) {
            v.restamp(now_ns);
            if let Err(e) = publish(T::slot(&mut inner.ports), &self.node, &self.robot, v) {
                Counters::add(&self.counters.commands_lost);
                tracing::warn!(robot = %self.robot, "forwarding a command: {e}");
            }
        }
    }
}

pub(super) fn publish<T: Command>(
    slot: &mut Option<SharedPub<T>>,
    node: &iceoryx2::node::Node<SharedIpc>,
    robot: &str,
    v: T,
) -> Result<(), IpcError> {
    let p = match slot {
        Some(p) => p,
        None => slot.insert(ipc::publisher(node, robot, T::TOPIC)?),
    };
    ipc::send(p, v)
}

/// One robot's outbound side.
struct Outbound {
    robot: String,
    status: Sub<ServoStatus>,
    joint_state: Sub<JointState>,
    rates: Sub<JointRates>,
    rates_event: Listener<Ipc>,
    z_status: Publisher<'static>,
    z_joint_state: Publisher<'static>,
    z_rates: Publisher<'static>,
    z_stats: Publisher<'static>,
    streams: [StreamState; 2],
    counters: Arc<Counters>,
    // Kept: dropping them undeclares the subscriptions.
    _inbound: Vec<Subscriber<()>>,
}

fn put<T: WirePayload>(session: &zenoh::Session, p: &Publisher<'static>, value: &T) {
    // A full network queue drops (the publishers' congestion control): the bridge never blocks.
    let _ = p
        .put(ZBytes::from(payload_bytes(value).to_vec()))
        .attachment(ZBytes::from(super::version_attachment().to_vec()))
        .timestamp(session.new_timestamp())
        .wait();
}

fn declare<T: WirePayload>(
    session: &zenoh::Session,
    robot: &str,
    topic: &str,
) -> Result<Publisher<'static>, BridgeError> {
    session
        .declare_publisher(super::key(robot, topic))
        .encoding(encoding_of::<T>())
        .express(true)
        .wait()
        .map_err(|e| zenoh_err(&format!("declaring {}", super::key(robot, topic)), e))
}

impl Outbound {
    fn open(
        node: &iceoryx2::node::Node<Ipc>,
        session: &zenoh::Session,
        robot: &str,
        o: &BridgeOptions,
        inbound_node: &SharedNode,
        counters: Arc<Counters>,
    ) -> Result<Self, BridgeError> {
        let side = Arc::new(InboundSide {
            robot: robot.to_string(),
            inner: Mutex::new(Gated {
                gate: InboundGate::new(o, monotonic_ns()),
                ports: CommandPorts::default(),
            }),
            node: inbound_node.clone(),
            counters: counters.clone(),
            session: session.clone(),
        });
        let mut inbound = Vec::new();
        macro_rules! subscribe {
            ($ty:ty, $channel:expr) => {{
                let side = side.clone();
                let topic = <$ty as Command>::TOPIC;
                inbound.push(
                    session
                        .declare_subscriber(super::key(robot, topic))
                        .callback(move |s: Sample| side.arrive::<$ty>($channel, &s))
                        .wait()
                        .map_err(|e| zenoh_err(&format!("subscribing to {}", super::key(robot, topic)), e))?,
                );
            }};
        }
        subscribe!(TwistCommand, Channel::Twist);
        subscribe!(JointJogCommand, Channel::Jog);
        subscribe!(PoseCommand, Channel::Pose);
        subscribe!(ObstacleTable, Channel::Obstacles);
        Ok(Self {
            robot: robot.to_string(),
            status: ipc::subscriber(node, robot, TOPIC_STATUS)?,
            joint_state: ipc::subscriber(node, robot, TOPIC_JOINT_STATE)?,
            rates: ipc::subscriber(node, robot, TOPIC_JOINT_RATES)?,
            rates_event: ipc::listener(node, robot, TOPIC_JOINT_RATES)?,
            z_status: declare::<ServoStatus>(session, robot, TOPIC_STATUS)?,
            z_joint_state: declare::<JointState>(session, robot, TOPIC_JOINT_STATE)?,
            z_rates: declare::<JointRates>(session, robot, TOPIC_JOINT_RATES)?,
            z_stats: session
                .declare_publisher(super::stats_key(robot))
                .encoding(Encoding::APPLICATION_JSON)
                .wait()
                .map_err(|e| zenoh_err("declaring the stats key", e))?,
            streams: [StreamState::default(); 2],
            counters,
            _inbound: inbound,
        })
    }

    /// Forwards what the robot's services hold now.
    fn drain(&mut self, session: &zenoh::Session, decimate: u64) {
        let c = self.counters.clone();
        let _ = ipc::receive_each(&self.status, |_, s| {
            put(session, &self.z_status, s);
            Counters::add(&c.status_out);
        });
        let (z_js, st) = (&self.z_joint_state, &mut self.streams[0]);
        let _ = ipc::receive_each(&self.joint_state, |_, s| {
            forward(session, z_js, st, s, s.seq, decimate, &c, &c.joint_state_out)
        });
        let (z_r, st) = (&self.z_rates, &mut self.streams[1]);
        let _ = ipc::receive_each(&self.rates, |_, s| {
            forward(session, z_r, st, s, s.seq, decimate, &c, &c.joint_rates_out)
        });
    }
}

#[allow(clippy::too_many_arguments)]
fn forward<T: WirePayload>(
    session: &zenoh::Session,
    p: &Publisher<'static>,
    stream: &mut StreamState,
    value: &T,
    seq: u64,
    decimate: u64,
    c: &Counters,
    out: &std::sync::atomic::AtomicU64,
) {
    let (send, missed) = stream.next(seq, decimate);
    c.overwritten.fetch_add(missed, Ordering::Relaxed);
    if send {
        put(session, p, value);
        Counters::add(out);
    } else {
        Counters::add(&c.decimated);
    }
}

/// What the bridge served, per robot, when it stopped.
pub type Served = Vec<(String, serde_json::Value)>;

/// Runs the bridge until `shutdown` (or `o.duration`). Robots found later (with
/// `o.robots` empty) are added as they appear.
pub fn run(o: &BridgeOptions, shutdown: &AtomicBool) -> Result<Served, BridgeError> {
    lower_priority(o)?;
    let cfg = ipc::iceoryx_config(o.prefix.as_deref())?;
    let node = ipc::create_node("servoloop-bridge", &cfg)?;
    clean_dead_nodes(&node);
    let session = zenoh::open(zenoh_config(o)?)
        .wait()
        .map_err(|e| zenoh_err("opening the session", e))?;
    let start = monotonic_ns();
    let end = o.duration.map(|d| start + d.as_nanos() as u64);
    let mut robots: Vec<Outbound> = Vec::new();
    let inbound_node: SharedNode = Arc::new(ipc::create_node_of("servoloop-bridge-in", &cfg)?);
    let interval = o.stats_interval.as_nanos().max(1) as u64;
    let mut next_stats = start;
    let result: Result<(), BridgeError> = 'run: loop {
        let now = monotonic_ns();
        if shutdown.load(Ordering::Relaxed) || end.is_some_and(|e| now >= e) {
            break 'run Ok(());
        }
        if now >= next_stats {
            next_stats = now + interval;
            let wanted: Vec<String> = if o.robots.is_empty() {
                discover(&cfg)
            } else {
                o.robots.clone()
            };
            for name in wanted {
                if robots.iter().any(|r| r.robot == name) {
                    continue;
                }
                let counters = Arc::new(Counters::default());
                match Outbound::open(&node, &session, &name, o, &inbound_node, counters) {
                    Ok(r) => {
                        tracing::info!(robot = %name, "bridging servoloop/{name}/* on zenoh");
                        robots.push(r);
                    }
                    Err(e) => break 'run Err(e),
                }
            }
            for r in &robots {
                let json = r.counters.json(&r.robot);
                let _ = r.z_stats.put(json.to_string()).wait();
                tracing::debug!(robot = %r.robot, "bridge counters: {json}");
            }
        }
        if robots.is_empty() {
            std::thread::sleep(Duration::from_millis(10));
            continue;
        }
        let listeners: Vec<&Listener<Ipc>> = robots.iter().map(|r| &r.rates_event).collect();
        // The rates event comes every tick; 10 ms bounds the wait when no daemon runs (the
        // status of a stopped daemon, the shutdown flag).
        ipc::wait_events(&listeners, 10_000_000);
        for r in &mut robots {
            r.drain(&session, o.decimate);
        }
    };
    let served = robots
        .iter()
        .map(|r| (r.robot.clone(), r.counters.json(&r.robot)))
        .collect();
    // Undeclaring the subscriptions drops the callbacks (and the inbound publishers with
    // them) before the nodes go.
    drop(robots);
    let _ = session.close().wait();
    result.map(|()| served)
}

/// The bridge's CPUs and nice value, before any thread exists: Zenoh's threads inherit
/// both (Linux: nice and affinity are per thread, copied at creation).
pub(super) fn lower_priority(o: &BridgeOptions) -> Result<(), BridgeError> {
    if !o.cpus.is_empty() {
        let rt = crate::config::RtOptions {
            cpus: o.cpus.clone(),
            ..Default::default()
        };
        let report = crate::sys::rt::apply(&rt).map_err(|e| zenoh_err("pinning", e))?;
        for e in &report.failed {
            tracing::warn!("{}: {}", e.step, e.reason);
        }
    }
    // SAFETY: setpriority on this thread only.
    if o.nice != 0 && unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, o.nice) } != 0 {
        tracing::warn!(
            "could not set nice {}: {}",
            o.nice,
            std::io::Error::last_os_error()
        );
    }
    Ok(())
}

/// A bridge killed with SIGKILL leaves its ports behind: remove them before opening ours.
pub(super) fn clean_dead_nodes(node: &iceoryx2::node::Node<Ipc>) {
    let cleaned = node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 {
        tracing::info!(cleaned = cleaned.cleanups, "removed dead iceoryx2 nodes");
    }
}
