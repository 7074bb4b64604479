//! `servoloop bridge`: one or more robots' local services on Zenoh, for fleet telemetry
//! and remote command sources (docs/ipc-contract.md, "Off the host: the Zenoh bridge").
//! A client of the contract like any other: it opens the same iceoryx2 services as a
//! controller or `send` does, never the daemon's internals.
//!
//! - Outbound, always: `status` (every sample), `joint_state` and `joint_rates` (every
//!   sample the latest-value buffer still holds when the bridge wakes on the rates event,
//!   or every `decimate`-th), under `servoloop/<robot>/<topic>`.
//! - Inbound, only with `accept_commands`: `twist_command`, `jog_command`, `pose_command`,
//!   re-stamped on arrival with this host's CLOCK_MONOTONIC (a remote stamp means nothing
//!   here), dropped when their Zenoh timestamp is older than `max_command_age`, and
//!   rate-limited per robot and kind; then published into the local services, where the
//!   daemon validates them like any command. Without `accept_commands` they are counted
//!   and ignored.
//!
//! This module is the part without Zenoh (options, the inbound gate, the counters), so it
//! is built and tested in the default build too; the sessions are in [`native`] and
//! `ros2/session.rs`, behind the `zenoh` feature.

#[cfg(feature = "zenoh")]
pub mod native;
pub mod ros2;

use crate::contract::{CONTRACT_VERSION, Channel};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// Where a payload's contract version travels on Zenoh: the attachment, 4 bytes, u32
/// little-endian (the payload type's name is the encoding's schema).
pub fn version_attachment() -> [u8; 4] {
    CONTRACT_VERSION.to_le_bytes()
}

/// The Zenoh key of a robot's topic: the iceoryx2 service name, `servoloop/<robot>/<topic>`.
pub fn key(robot: &str, topic: &str) -> String {
    crate::contract::service_name(robot, topic)
}

/// The key of the bridge's own counters for a robot (JSON, once per stats interval).
pub fn stats_key(robot: &str) -> String {
    key(robot, "bridge")
}

/// The bridge's settings (`BridgeOptions::new`, from arguments whose ranges clap checked).
#[derive(Clone, Debug, PartialEq)]
pub struct BridgeOptions {
    /// The robots to bridge; empty: every robot whose status service exists under the
    /// prefix (looked for at start and once per `stats_interval`).
    pub robots: Vec<String>,
    pub prefix: Option<String>,
    /// Zenoh endpoints to connect to and to listen on (`tcp/127.0.0.1:7447`).
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    /// A Zenoh configuration file (Zenoh's own JSON5); `connect` and `listen` are added to it.
    pub zenoh_config: Option<std::path::PathBuf>,
    /// Forward every `decimate`-th joint state and joint rates sample (status: all).
    pub decimate: u64,
    /// Republish remote commands into the local services.
    pub accept_commands: bool,
    /// `--insecure`: commands on a listener open to other hosts without TLS or
    /// authentication are allowed.
    pub insecure: bool,
    /// A command whose Zenoh timestamp is older than this on arrival is dropped.
    pub max_command_age: Duration,
    /// The most commands per second per robot and command kind that are forwarded.
    pub max_command_rate: f64,
    /// How often the counters are published and logged.
    pub stats_interval: Duration,
    /// Stop after this long (as on SIGTERM); `None`: run until signalled.
    pub duration: Option<Duration>,
    /// The bridge's nice value (every thread, Zenoh's too): below the daemon's, so that
    /// a flood of remote traffic cannot take CPU time the loop needs.
    pub nice: i32,
    /// CPUs for every thread of the bridge; empty: no pinning.
    pub cpus: Vec<usize>,
}

impl BridgeOptions {
    /// The bridge's settings from its arguments (every range was checked by clap).
    pub fn new(a: &crate::cli::args::BridgeArgs) -> Self {
        let secs = Duration::from_secs_f64;
        Self {
            robots: a.robots.clone(),
            prefix: a.iceoryx_prefix.clone(),
            connect: a.connect.clone(),
            listen: a.listen.clone(),
            zenoh_config: a.zenoh_config.clone(),
            decimate: a.decimate,
            accept_commands: a.accept_commands,
            insecure: a.insecure,
            max_command_age: secs(a.max_command_age),
            max_command_rate: a.max_command_rate,
            stats_interval: secs(a.stats_interval),
            duration: a.duration.map(secs),
            nice: a.nice,
            cpus: a.cpu.clone(),
        }
    }
}

/// Why an inbound command was not forwarded (or that it was).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GateVerdict {
    Forward,
    /// `accept_commands` is off.
    Ignored,
    /// Wrong size, encoding schema or contract version.
    Malformed,
    /// Its Zenoh timestamp is older than `max_command_age`.
    Stale,
    /// Over `max_command_rate`.
    RateLimited,
    /// Well formed, but what it says cannot be forwarded (`--ros2`: an unknown frame or
    /// joint, a non-finite number).
    Rejected,
}

/// A token bucket: `rate` tokens per second, at most `burst` stored. Time is injected.
#[derive(Clone, Copy, Debug)]
pub struct TokenBucket {
    rate: f64,
    burst: f64,
    tokens: f64,
    last_ns: u64,
}

impl TokenBucket {
    pub fn new(rate: f64, burst: f64, now_ns: u64) -> Self {
        Self {
            rate,
            burst,
            tokens: burst,
            last_ns: now_ns,
        }
    }

    /// Takes a token if there is one.
    pub fn take(&mut self, now_ns: u64) -> bool {
        let dt = now_ns.saturating_sub(self.last_ns) as f64 * 1e-9;
        self.last_ns = self.last_ns.max(now_ns);
        self.tokens = (self.tokens + dt * self.rate).min(self.burst);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// The burst a command rate allows: a tenth of a second's worth, at least one (so a
/// sender's network jitter passes, a flood does not).
pub fn burst_of(rate: f64) -> f64 {
    (rate * 0.1).max(1.0)
}

/// The inbound decision for one robot: pure, time injected.
#[derive(Clone, Debug)]
pub struct InboundGate {
    accept: bool,
    max_age_ns: u64,
    buckets: [TokenBucket; 5],
}

/// Whether a Zenoh endpoint (`proto/address[#config]`) can be reached only from this host:
/// a Unix socket, or an IP listener on a loopback address (127.0.0.0/8, ::1, localhost).
pub fn endpoint_is_local(endpoint: &str) -> bool {
    let locator = endpoint.split(['#', '?']).next().unwrap_or("");
    let Some((proto, address)) = locator.split_once('/') else {
        return false;
    };
    if proto.starts_with("unixsock") || proto == "unixpipe" {
        return true;
    }
    let host = match address.rsplit_once(':') {
        Some((h, _port)) => h.trim_start_matches('[').trim_end_matches(']'),
        None => address,
    };
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Whether an endpoint's link is encrypted and authenticated by certificate (TLS, or QUIC
/// which is TLS).
pub fn endpoint_is_tls(endpoint: &str) -> bool {
    endpoint.starts_with("tls/") || endpoint.starts_with("quic/")
}

/// How the bridge's Zenoh session can be reached: what the exposure rule looks at.
#[derive(Clone, Debug, Default)]
pub struct Exposure {
    /// The endpoints the session listens on.
    pub listen: Vec<String>,
    /// The endpoints it connects to: a router or peer there forwards whatever reaches
    /// it, from hosts the bridge cannot see.
    pub connect: Vec<String>,
    /// Multicast scouting is on: peers found on the network connect to the session.
    pub scouting: bool,
    /// Zenoh authentication is configured (user-password or public keys).
    pub auth: bool,
}

/// The rule for taking commands from the network: with `--accept-commands`, every path a
/// command can arrive by must be vouched for. A listener another host can reach must be
/// TLS; a `--connect` endpoint must be TLS (a router or peer there may take samples from
/// any host, and the bridge cannot know its exposure, loopback included); multicast
/// scouting must be off. Otherwise Zenoh authentication must be configured, or
/// `--insecure` must say that an open path is meant. The error names the path.
pub fn check_exposure(e: &Exposure, accept: bool, insecure: bool) -> Result<(), String> {
    if !accept || e.auth || insecure {
        return Ok(());
    }
    let ways_out = "any host that reaches it could move the robot. Use tls/... with a \
                    certificate, configure Zenoh authentication in --zenoh-config, or say \
                    --insecure (docs/realtime.md, \"Securing the bridge\")";
    if let Some(l) = e
        .listen
        .iter()
        .find(|l| !endpoint_is_local(l) && !endpoint_is_tls(l))
    {
        return Err(format!("--accept-commands on {l}: {ways_out}"));
    }
    if let Some(c) = e.connect.iter().find(|c| !endpoint_is_tls(c)) {
        return Err(format!(
            "--accept-commands with --connect {c}: the router or peer there forwards commands \
             from wherever it is reached, which the bridge cannot know; {ways_out}"
        ));
    }
    if e.scouting {
        return Err(format!(
            "--accept-commands with multicast scouting on: peers found on the network \
             connect to the bridge; turn scouting/multicast off, or {ways_out}"
        ));
    }
    Ok(())
}

/// Whether a sample's Zenoh timestamp, made by the clock `stamp`, is its sender's own:
/// not one this session's clock `own` added on arrival (with timestamping on, Zenoh stamps
/// a sample that comes without one), nor one a router of `routers` (those the session is
/// connected to) added on its way. Only a sender's stamp says how old a command is; a
/// stamp added by a router further away cannot be told from the sender's.
pub fn stamped_by_sender<Id: PartialEq>(stamp: &Id, own: &Id, routers: &[Id]) -> bool {
    stamp != own && !routers.contains(stamp)
}

/// What the gate needs to know of one inbound sample.
#[derive(Clone, Copy, Debug)]
pub struct Arrival {
    /// The payload had the right size, schema and contract version.
    pub well_formed: bool,
    /// Now minus the sample's Zenoh timestamp (ns), when it has one (a negative age, a
    /// sender's clock ahead of ours, is zero).
    pub age_ns: Option<u64>,
}

impl InboundGate {
    pub fn new(o: &BridgeOptions, now_ns: u64) -> Self {
        let bucket = TokenBucket::new(o.max_command_rate, burst_of(o.max_command_rate), now_ns);
        Self {
            accept: o.accept_commands,
            max_age_ns: o.max_command_age.as_nanos() as u64,
            buckets: [bucket; 5],
        }
    }

    /// Whether commands are taken at all (`accept_commands`).
    pub fn accepts(&self) -> bool {
        self.accept
    }

    /// The verdict on one command of kind `channel` (twist, jog or pose), one obstacle
    /// table or one joint state (`--ros2 --ros-joint-states`), each kind with its own rate
    /// budget.
    pub fn judge(&mut self, channel: Channel, a: Arrival, now_ns: u64) -> GateVerdict {
        if !self.accept {
            return GateVerdict::Ignored;
        }
        if !a.well_formed {
            return GateVerdict::Malformed;
        }
        // No timestamp, no age: a command the bridge cannot vouch for is stale (the
        // bridge's own session stamps every sample it sends, and so does any Zenoh
        // session with timestamping on, as servoloop's remote examples and client have).
        if a.age_ns.is_none_or(|age| age > self.max_age_ns) {
            return GateVerdict::Stale;
        }
        let i = match channel {
            Channel::Twist => 0,
            Channel::Jog => 1,
            Channel::Obstacles => 3,
            Channel::JointState => 4,
            Channel::Pose => 2,
        };
        if self.buckets[i].take(now_ns) {
            GateVerdict::Forward
        } else {
            GateVerdict::RateLimited
        }
    }
}

/// One robot's counters, shared between the outbound loop and Zenoh's callback threads
/// (which gate and publish inbound commands). Totals since the bridge started (a dashboard takes differences).
#[derive(Debug, Default)]
pub struct Counters {
    pub status_out: AtomicU64,
    pub joint_state_out: AtomicU64,
    pub joint_rates_out: AtomicU64,
    /// Joint state and rates samples the latest-value buffer overwrote before the bridge
    /// read them (sequence gaps), and ones left out by `decimate`.
    pub overwritten: AtomicU64,
    pub decimated: AtomicU64,
    /// Inbound commands, by verdict.
    pub commands_in: AtomicU64,
    pub commands_forwarded: AtomicU64,
    pub commands_ignored: AtomicU64,
    pub commands_malformed: AtomicU64,
    pub commands_stale: AtomicU64,
    pub commands_rate_limited: AtomicU64,
    pub commands_rejected: AtomicU64,
    /// Forwarded by the gate but lost on the way into the local service (the publish
    /// failed).
    pub commands_lost: AtomicU64,
}

impl Counters {
    pub fn add(c: &AtomicU64) {
        c.fetch_add(1, Ordering::Relaxed);
    }

    /// One inbound command and its outcome: the outcome first, then `commands_in` with
    /// Release, so a reader that loads `commands_in` first (Acquire, as [`Self::json`]
    /// does) never sees a command in and in no outcome, whatever threads count at once.
    pub fn count_verdict(&self, v: GateVerdict) {
        Self::add(match v {
            GateVerdict::Forward => &self.commands_forwarded,
            GateVerdict::Ignored => &self.commands_ignored,
            GateVerdict::Malformed => &self.commands_malformed,
            GateVerdict::Stale => &self.commands_stale,
            GateVerdict::RateLimited => &self.commands_rate_limited,
            GateVerdict::Rejected => &self.commands_rejected,
        });
        self.commands_in.fetch_add(1, Ordering::Release);
    }

    /// The counters as JSON (what `servoloop/<robot>/bridge` carries, and the exit line).
    pub fn json(&self, robot: &str) -> serde_json::Value {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        // Before the outcomes (see `count_verdict`): the outcomes then add up to at least
        // this, and to exactly this once no command is being counted.
        let commands_in = self.commands_in.load(Ordering::Acquire);
        serde_json::json!({
            "robot": robot,
            "contract_version": CONTRACT_VERSION,
            "status_out": g(&self.status_out),
            "joint_state_out": g(&self.joint_state_out),
            "joint_rates_out": g(&self.joint_rates_out),
            "overwritten": g(&self.overwritten),
            "decimated": g(&self.decimated),
            "commands_in": commands_in,
            "commands_forwarded": g(&self.commands_forwarded),
            "commands_ignored": g(&self.commands_ignored),
            "commands_malformed": g(&self.commands_malformed),
            "commands_stale": g(&self.commands_stale),
            "commands_rate_limited": g(&self.commands_rate_limited),
            "commands_rejected": g(&self.commands_rejected),
            "commands_lost": g(&self.commands_lost),
        })
    }
}

/// Counts sequence gaps and applies the decimation for one outbound stream.
#[derive(Clone, Copy, Debug, Default)]
pub struct StreamState {
    last_seq: Option<u64>,
    seen: u64,
}

impl StreamState {
    /// A sample with `seq` was read: (forward it, samples missed before it).
    pub fn next(&mut self, seq: u64, decimate: u64) -> (bool, u64) {
        let missed = match self.last_seq {
            Some(last) if seq > last + 1 => seq - last - 1,
            _ => 0,
        };
        self.last_seq = Some(seq);
        self.seen += 1;
        ((self.seen - 1).is_multiple_of(decimate.max(1)), missed)
    }
}

/// `servoloop bridge`: the robots on Zenoh (`--ros2`: one robot as a ROS 2 node, with
/// the configuration `source` names) until `shutdown`; each robot's counters as one JSON
/// line. The caller installs the signal handlers. A Zenoh configuration or exposure error is a usage error, like any bad argument.
#[cfg(feature = "zenoh")]
pub fn command(
    a: &crate::cli::args::BridgeArgs,
    source: &crate::config::ConfigSource,
    shutdown: &std::sync::atomic::AtomicBool,
) -> Result<Vec<String>, crate::cli::ToolError> {
    use crate::cli::{ToolError, UsageError};
    let kind = |e: native::BridgeError| match e {
        native::BridgeError::Config { .. } => ToolError::Usage(UsageError(e.to_string())),
        e => ToolError::failed("bridge")(e),
    };
    if a.ros2.ros2 {
        let config = crate::config::Config::load(source, &crate::config::Overrides::default())?;
        let o = ros2::Ros2Options::new(a, &config).map_err(UsageError)?;
        return Ok(vec![ros2::session::run(&o, shutdown).map_err(kind)?.to_string()]);
    }
    let served = native::run(&BridgeOptions::new(a), shutdown).map_err(kind)?;
    Ok(served.iter().map(|(_, counters)| counters.to_string()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(accept: bool) -> BridgeOptions {
        BridgeOptions {
            robots: vec![],
            prefix: None,
            connect: vec![],
            listen: vec![],
            zenoh_config: None,
            decimate: 1,
            accept_commands: accept,
            insecure: false,
            max_command_age: Duration::from_millis(100),
            max_command_rate: 1000.0,
            stats_interval: Duration::from_secs(1),
            duration: None,
            nice: 10,
            cpus: vec![],
        }
    }

    const GOOD: Arrival = Arrival {
        well_formed: true,
        age_ns: Some(1_000_000),
    };

    #[test]
    fn only_loopback_and_unix_socket_endpoints_count_as_local() {
        for local in [
            "tcp/127.0.0.1:7447",
            "tcp/127.0.1.2:7447",
            "udp/[::1]:7447",
            "tcp/localhost:7447",
            "unixsock-stream//tmp/z.sock",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert!(endpoint_is_local(local), "{local}");
        }
        for open in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tcp/192.168.1.2:7447",
            "tls/10.0.0.1:7447",
            "tcp",
        ] {
            assert!(!endpoint_is_local(open), "{open}");
        }
    }

    #[test]
    fn commands_on_an_open_listener_need_tls_authentication_or_insecure() {
        let listen = |l: &str| Exposure {
            listen: vec![l.to_string()],
            ..Exposure::default()
        };
        let open = listen("tcp/0.0.0.0:7447");
        let e = check_exposure(&open, true, false).unwrap_err();
        assert!(e.contains("tcp/0.0.0.0:7447") && e.contains("--insecure"), "{e}");
        assert!(check_exposure(&open, false, false).is_ok(), "telemetry only");
        let auth = Exposure {
            auth: true,
            ..open.clone()
        };
        assert!(check_exposure(&auth, true, false).is_ok(), "authentication");
        assert!(check_exposure(&open, true, true).is_ok(), "--insecure");
        assert!(check_exposure(&listen("tls/0.0.0.0:7447"), true, false).is_ok());
        assert!(check_exposure(&listen("tcp/127.0.0.1:7447"), true, false).is_ok());
    }

    /// A connected router's exposure is unknown, on loopback too (a router there may
    /// listen on every interface), and scouting lets any peer on the network in.
    #[test]
    fn commands_through_a_connected_router_or_scouting_need_tls_authentication_or_insecure() {
        for endpoint in ["tcp/127.0.0.1:7447", "tcp/10.0.0.2:7447", "udp/[::1]:7447"] {
            let via = Exposure {
                connect: vec![endpoint.to_string()],
                ..Exposure::default()
            };
            let e = check_exposure(&via, true, false).unwrap_err();
            assert!(e.contains(endpoint) && e.contains("--insecure"), "{e}");
            assert!(check_exposure(&via, true, true).is_ok(), "--insecure");
            assert!(check_exposure(&via, false, false).is_ok(), "telemetry only");
            let auth = Exposure { auth: true, ..via };
            assert!(check_exposure(&auth, true, false).is_ok(), "authentication");
        }
        let tls = Exposure {
            connect: vec!["tls/10.0.0.2:7447".to_string()],
            ..Exposure::default()
        };
        assert!(check_exposure(&tls, true, false).is_ok());
        let scouting = Exposure {
            scouting: true,
            ..Exposure::default()
        };
        let e = check_exposure(&scouting, true, false).unwrap_err();
        assert!(e.contains("scouting"), "{e}");
        assert!(check_exposure(&Exposure::default(), true, false).is_ok());
    }

    #[test]
    fn a_stamp_made_on_arrival_or_by_a_connected_router_is_not_the_senders() {
        let (own, router, sender) = (1u8, 2u8, 3u8);
        assert!(stamped_by_sender(&sender, &own, &[router]));
        assert!(!stamped_by_sender(&own, &own, &[router]), "stamped on arrival");
        assert!(
            !stamped_by_sender(&router, &own, &[router]),
            "stamped by the router"
        );
        assert!(stamped_by_sender(&sender, &own, &[]));
    }

    /// The gate's order: refused before anything else, then malformed, stale, and the rate.
    #[test]
    fn the_gate_refuses_checks_ages_and_limits_in_that_order() {
        let mut off = InboundGate::new(&options(false), 0);
        let bad = Arrival {
            well_formed: false,
            age_ns: Some(u64::MAX),
        };
        assert_eq!(off.judge(Channel::Twist, bad, 0), GateVerdict::Ignored);
        let mut on = InboundGate::new(&options(true), 0);
        assert_eq!(on.judge(Channel::Twist, bad, 0), GateVerdict::Malformed);
        let old = Arrival {
            well_formed: true,
            age_ns: Some(100_000_001),
        };
        assert_eq!(on.judge(Channel::Twist, old, 0), GateVerdict::Stale);
        let no_stamp = Arrival {
            well_formed: true,
            age_ns: None,
        };
        assert_eq!(on.judge(Channel::Twist, no_stamp, 0), GateVerdict::Stale);
        assert_eq!(on.judge(Channel::Twist, GOOD, 0), GateVerdict::Forward);
    }

    /// 1000 per second with a burst of 100: of 10,000 commands in one instant, 100 pass;
    /// then one per millisecond; each command kind has its own bucket.
    #[test]
    fn the_rate_limit_is_a_token_bucket_per_kind() {
        let mut g = InboundGate::new(&options(true), 0);
        let passed = (0..10_000)
            .filter(|_| g.judge(Channel::Twist, GOOD, 0) == GateVerdict::Forward)
            .count();
        assert_eq!(passed, 100);
        assert_eq!(g.judge(Channel::Jog, GOOD, 0), GateVerdict::Forward);
        assert_eq!(g.judge(Channel::Twist, GOOD, 500_000), GateVerdict::RateLimited);
        assert_eq!(g.judge(Channel::Twist, GOOD, 1_000_000), GateVerdict::Forward);
        assert_eq!(g.judge(Channel::Twist, GOOD, 1_000_000), GateVerdict::RateLimited);
        // Over 10 s, at most 1000 per second plus the burst, however many are offered.
        let passed = (0..1_000_000u64)
            .filter(|k| g.judge(Channel::Twist, GOOD, 1_000_000 + k * 10_000) == GateVerdict::Forward)
            .count();
        assert!((9_999..=10_100).contains(&passed), "{passed}");
    }

    /// Sequence gaps are counted as overwritten; decimation keeps every N-th sample read.
    #[test]
    fn streams_count_gaps_and_decimate() {
        let mut s = StreamState::default();
        assert_eq!(s.next(5, 1), (true, 0));
        assert_eq!(s.next(6, 1), (true, 0));
        assert_eq!(s.next(9, 1), (true, 2));
        let mut d = StreamState::default();
        let sent: Vec<bool> = (1..=7).map(|k| d.next(k, 3).0).collect();
        assert_eq!(sent, [true, false, false, true, false, false, true]);
    }
}
