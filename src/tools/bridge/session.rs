//! The bridge's Zenoh side (feature `zenoh`): one Zenoh session, the outbound loop on the
//! calling thread, inbound commands through Zenoh's callback threads (the gate) and one
//! thread that owns the iceoryx2 publishers (iceoryx2 ports stay on the thread that made
//! them). Nothing here runs on a daemon's loop thread or CPU: the bridge is its own
//! process, at normal priority.

#[cfg(target_endian = "big")]
compile_error!("the bridge carries the contract's little-endian bytes: little-endian hosts only");

use super::{Arrival, BridgeOptions, Counters, InboundGate, StreamState, Verdict};
use crate::contract::{
    Channel, JointJogCommand, JointRates, JointState, PoseCommand, ServoStatus, TOPIC_JOG_COMMAND,
    TOPIC_JOINT_RATES, TOPIC_JOINT_STATE, TOPIC_POSE_COMMAND, TOPIC_STATUS, TOPIC_TWIST_COMMAND,
    TwistCommand, WirePayload, payload_bytes, payload_from_bytes,
};
use crate::ipc::{self, Ipc, IpcError, Pub, Sub, monotonic_ns};
use iceoryx2::port::listener::Listener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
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

fn zenoh_err(what: &str, e: impl std::fmt::Display) -> BridgeError {
    BridgeError::Zenoh(format!("{what}: {e}"))
}

/// The Zenoh configuration: the file if given (Zenoh's own JSON5), else peer mode without
/// multicast scouting (nothing is announced on the network unless asked for); then the
/// `connect` and `listen` endpoints, and timestamps on (the inbound age check, and the
/// wall-clock time remote dashboards see on every sample).
pub fn zenoh_config(o: &BridgeOptions) -> Result<zenoh::Config, BridgeError> {
    let (mut c, what) = match &o.zenoh_config {
        Some(p) => (
            zenoh::Config::from_file(p).map_err(|e| BridgeError::Config {
                what: p.display().to_string(),
                reason: e.to_string(),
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
    if !o.listen.is_empty() {
        let v = serde_json::to_string(&o.listen).expect("strings serialise");
        set(&mut c, "--listen", "listen/endpoints", &v)?;
    }
    set(&mut c, &what, "timestamping/enabled", "true")?;
    Ok(c)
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

/// Every robot's counters, by name (the inbound thread counts its losses there).
type AllCounters = Arc<Mutex<Vec<(String, Arc<Counters>)>>>;

/// A command on its way from a Zenoh callback to the local service.
#[derive(Clone, Copy, Debug)]
enum Inbound {
    Twist(TwistCommand),
    Jog(JointJogCommand),
    Pose(PoseCommand),
}

/// The arrival side of one robot's inbound commands: its gate, counters and the queue to
/// the publishing thread.
struct InboundSide {
    robot: Arc<str>,
    gate: Mutex<InboundGate>,
    counters: Arc<Counters>,
    queue: SyncSender<(Arc<str>, Inbound)>,
    session: zenoh::Session,
}

impl InboundSide {
    /// One sample on `servoloop/<robot>/<kind>`: checked, re-stamped, gated, queued.
    fn arrive<T: WirePayload>(&self, channel: Channel, sample: &Sample, wrap: fn(T, u64) -> Inbound) {
        let now_ns = monotonic_ns();
        let bytes = sample.payload().to_bytes();
        let value = payload_from_bytes::<T>(&bytes);
        // `application/octet-stream;servoloop::TwistCommand`: the contract's bytes of that type.
        let schema_ok = *sample.encoding() == encoding_of::<T>();
        let version_ok = sample
            .attachment()
            .is_some_and(|a| a.to_bytes().as_ref() == super::version_attachment());
        let age_ns = sample.timestamp().map(|ts| {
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
        let verdict = self
            .gate
            .lock()
            .map_or(Verdict::Malformed, |mut g| g.judge(channel, arrival, now_ns));
        self.counters.count_verdict(verdict);
        if let (Verdict::Forward, Some(v)) = (verdict, value) {
            match self.queue.try_send((self.robot.clone(), wrap(v, now_ns))) {
                Ok(()) => {}
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                    Counters::add(&self.counters.commands_lost)
                }
            }
        }
    }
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
        queue: &SyncSender<(Arc<str>, Inbound)>,
        counters: Arc<Counters>,
    ) -> Result<Self, BridgeError> {
        let side = Arc::new(InboundSide {
            robot: Arc::from(robot),
            gate: Mutex::new(InboundGate::new(o, monotonic_ns())),
            counters: counters.clone(),
            queue: queue.clone(),
            session: session.clone(),
        });
        let mut inbound = Vec::new();
        macro_rules! subscribe {
            ($topic:expr, $ty:ty, $channel:expr, $variant:ident) => {{
                let side = side.clone();
                inbound.push(
                    session
                        .declare_subscriber(super::key(robot, $topic))
                        .callback(move |s: Sample| {
                            side.arrive::<$ty>($channel, &s, |mut v, now| {
                                v.stamp_ns = now;
                                Inbound::$variant(v)
                            })
                        })
                        .wait()
                        .map_err(|e| {
                            zenoh_err(&format!("subscribing to {}", super::key(robot, $topic)), e)
                        })?,
                );
            }};
        }
        subscribe!(TOPIC_TWIST_COMMAND, TwistCommand, Channel::Twist, Twist);
        subscribe!(TOPIC_JOG_COMMAND, JointJogCommand, Channel::Jog, Jog);
        subscribe!(TOPIC_POSE_COMMAND, PoseCommand, Channel::Pose, Pose);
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

/// The publishing side of inbound commands: its own node and, per robot, publishers made
/// on the first command of each kind (so a bridge that never forwards one is never a
/// command source). Ends when every sender is gone.
fn publish_inbound(
    prefix: Option<String>,
    counters: AllCounters,
    rx: Receiver<(Arc<str>, Inbound)>,
) -> Result<(), BridgeError> {
    let cfg = ipc::iceoryx_config(prefix.as_deref())?;
    let node = ipc::create_node("servoloop-bridge-in", &cfg)?;
    type Ports = (
        Option<Pub<TwistCommand>>,
        Option<Pub<JointJogCommand>>,
        Option<Pub<PoseCommand>>,
    );
    let mut ports: std::collections::HashMap<Arc<str>, Ports> = std::collections::HashMap::new();
    fn publish<T: WirePayload + std::fmt::Debug + iceoryx2::prelude::ZeroCopySend>(
        slot: &mut Option<Pub<T>>,
        node: &iceoryx2::node::Node<Ipc>,
        robot: &str,
        topic: &str,
        v: T,
    ) -> Result<(), IpcError> {
        if slot.is_none() {
            *slot = Some(ipc::publisher(node, robot, topic)?);
        }
        ipc::send(slot.as_ref().expect("made above"), v)
    }
    // `recv` fails once the outbound loop and every callback dropped their senders.
    while let Ok((robot, cmd)) = rx.recv() {
        let p = ports.entry(robot.clone()).or_insert((None, None, None));
        let sent = match cmd {
            Inbound::Twist(v) => publish(&mut p.0, &node, &robot, TOPIC_TWIST_COMMAND, v),
            Inbound::Jog(v) => publish(&mut p.1, &node, &robot, TOPIC_JOG_COMMAND, v),
            Inbound::Pose(v) => publish(&mut p.2, &node, &robot, TOPIC_POSE_COMMAND, v),
        };
        if let Err(e) = sent {
            if let Ok(all) = counters.lock()
                && let Some((_, c)) = all.iter().find(|(r, _)| **r == *robot)
            {
                Counters::add(&c.commands_lost);
            }
            tracing::warn!(robot = %robot, "forwarding a command: {e}");
        }
    }
    Ok(())
}

/// What the bridge served, per robot, when it stopped.
pub type Served = Vec<(String, serde_json::Value)>;

/// Runs the bridge until `shutdown` (or `o.duration`). Robots found later (with
/// `o.robots` empty) are added as they appear.
pub fn run(o: &BridgeOptions, shutdown: &AtomicBool) -> Result<Served, BridgeError> {
    // Before any thread exists: Zenoh's threads inherit both (Linux: nice and affinity are
    // per thread, copied at creation).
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
    let cfg = ipc::iceoryx_config(o.prefix.as_deref())?;
    let node = ipc::create_node("servoloop-bridge", &cfg)?;
    // A bridge killed with SIGKILL leaves its ports behind: remove them before opening ours.
    let cleaned = node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 {
        tracing::info!(cleaned = cleaned.cleanups, "removed dead iceoryx2 nodes");
    }
    let session = zenoh::open(zenoh_config(o)?)
        .wait()
        .map_err(|e| zenoh_err("opening the session", e))?;
    let start = monotonic_ns();
    let end = o.duration.map(|d| start + d.as_nanos() as u64);
    let mut robots: Vec<Outbound> = Vec::new();
    let all_counters: AllCounters = Arc::default();
    let (tx, rx) = sync_channel::<(Arc<str>, Inbound)>(256);
    let inbound = {
        let (prefix, counters) = (o.prefix.clone(), all_counters.clone());
        std::thread::Builder::new()
            .name("bridge-inbound".into())
            .spawn(move || publish_inbound(prefix, counters, rx))
            .map_err(|e| zenoh_err("starting the inbound thread", e))?
    };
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
                match Outbound::open(&node, &session, &name, o, &tx, counters.clone()) {
                    Ok(r) => {
                        tracing::info!(robot = %name, "bridging servoloop/{name}/* on zenoh");
                        if let Ok(mut all) = all_counters.lock() {
                            all.push((name, counters));
                        }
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
    // Undeclaring the subscriptions drops the callbacks' senders; with ours gone too the
    // inbound thread's queue closes and it ends.
    drop(robots);
    drop(tx);
    let _ = session.close().wait();
    match inbound.join() {
        Ok(r) => r?,
        Err(_) => return Err(zenoh_err("the inbound thread", "panicked")),
    }
    result.map(|()| served)
}
