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
//! This module is the part without Zenoh (options, the inbound gate, the publishers'
//! arbitration, the counters), with [`exposure`] (what the bridge may be reached by), so it
//! is built and tested in the default build too; the sessions are in [`native`] and
//! `ros2/session.rs`, behind the `zenoh` feature.

pub mod exposure;
#[cfg(feature = "zenoh")]
pub mod native;
pub mod ros2;

pub use exposure::{Exposure, check_exposure, endpoint_is_local, endpoint_is_tls, stamped_by_sender};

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
    /// From another publisher of its topic while the one in control is live (`--ros2`:
    /// another GID), as the daemon's source rule judges its own publishers.
    Foreign,
}

/// The first publisher of each command kind keeps control until it has been silent for
/// `timeout_ns` ([`SourceArbiter`], the daemon's own rule), by the publisher's id (`--ros2`:
/// its rmw_zenoh GID): the bridge is one source to the daemon, so two ROS 2 publishers on
/// one topic would otherwise drive the arm in turns. Pure: time enters as `now_ns`.
#[derive(Clone, Copy, Debug)]
pub struct PublisherArbiters {
    by_channel: [crate::servo::arbiter::SourceArbiter; Channel::ALL.len()],
}

impl PublisherArbiters {
    pub fn new(timeout_ns: u64) -> Self {
        Self {
            by_channel: [crate::servo::arbiter::SourceArbiter::new(timeout_ns); Channel::ALL.len()],
        }
    }

    /// Whether a sample of `channel` from `publisher`, arriving at `now_ns`, may go on.
    pub fn admits(&mut self, channel: Channel, publisher: u128, now_ns: u64) -> bool {
        let a = &mut self.by_channel[channel as usize - 1];
        a.offer(publisher, now_ns, now_ns) != crate::servo::arbiter::SourceVerdict::Foreign
    }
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
    /// From a publisher other than the one in control (`--ros2`), and when the newest of
    /// them came (CLOCK_MONOTONIC ns; 0: none yet), for `~/status`'s SOURCE_CONFLICT.
    pub commands_foreign: AtomicU64,
    pub last_foreign_ns: AtomicU64,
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
            GateVerdict::Foreign => &self.commands_foreign,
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
            "commands_foreign": g(&self.commands_foreign),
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

    /// The first publisher keeps control while it sends; another is refused until the
    /// first has been silent past the timeout, then takes over; each kind on its own.
    #[test]
    fn the_first_publisher_keeps_control_until_it_times_out() {
        const MS: u64 = 1_000_000;
        let mut a = PublisherArbiters::new(100 * MS);
        assert!(a.admits(Channel::Twist, 1, 0));
        assert!(
            !a.admits(Channel::Twist, 2, 50 * MS),
            "the second while the first is live"
        );
        assert!(a.admits(Channel::Twist, 1, 90 * MS));
        assert!(
            a.admits(Channel::Jog, 2, 95 * MS),
            "another kind has its own owner"
        );
        assert!(
            !a.admits(Channel::Twist, 2, 190 * MS),
            "100 ms after the first's last"
        );
        assert!(a.admits(Channel::Twist, 2, 191 * MS), "the first timed out");
        assert!(!a.admits(Channel::Twist, 1, 200 * MS));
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
