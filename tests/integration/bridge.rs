//! `servoloop bridge` (feature `zenoh`) with real processes, all on 127.0.0.1: the test's
//! own Zenoh session (peer mode, multicast scouting off) listens on a free port and plays
//! the remote host; each bridge connects to it with `--connect`. The daemon and the
//! simulator are the usual ones, each test on its own iceoryx2 prefix.

use crate::common::ipc::{PrefixGuard, unique_prefix};
use crate::common::spawn;
use servoloop::contract::{
    CONTRACT_VERSION, FRAME_BASE, JointJogCommand, JointRates, JointState, ServoStatus, StatusCode,
    TwistCommand, WirePayload, payload_bytes, payload_from_bytes,
};
use servoloop::ipc::{ClientPorts, receive_each};
use servoloop::tools::bridge::{key, session::encoding_of, stats_key};
use servoloop::tools::child::Child;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// The remote host: a Zenoh session listening on a free loopback port.
struct Remote {
    session: zenoh::Session,
    endpoint: String,
}

impl Remote {
    fn new() -> Self {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"peer\"").unwrap();
        c.insert_json5("scouting/multicast/enabled", "false").unwrap();
        c.insert_json5("listen/endpoints", &format!("[\"{endpoint}\"]"))
            .unwrap();
        c.insert_json5("timestamping/enabled", "true").unwrap();
        let session = zenoh::open(c).wait().unwrap();
        Self { session, endpoint }
    }

    /// Every sample of payload type `T` on `key`, decoded, in arrival order; also checks
    /// that each one carries the contract's encoding and version.
    fn collect<T: WirePayload + Send>(
        &self,
        key: String,
    ) -> (zenoh::pubsub::Subscriber<()>, Arc<Mutex<Vec<T>>>) {
        let got: Arc<Mutex<Vec<T>>> = Arc::default();
        let sink = got.clone();
        let sub = self
            .session
            .declare_subscriber(key)
            .callback(move |s| {
                assert_eq!(*s.encoding(), encoding_of::<T>());
                assert_eq!(
                    s.attachment().map(|a| a.to_bytes().to_vec()),
                    Some(CONTRACT_VERSION.to_le_bytes().to_vec())
                );
                assert!(s.timestamp().is_some(), "the bridge timestamps every sample");
                let v = payload_from_bytes::<T>(&s.payload().to_bytes()).expect("the payload's size");
                sink.lock().unwrap().push(v);
            })
            .wait()
            .unwrap();
        (sub, got)
    }

    /// The bridge's newest counters for `robot`.
    fn stats(
        &self,
        robot: &str,
    ) -> (
        zenoh::pubsub::Subscriber<()>,
        Arc<Mutex<Option<serde_json::Value>>>,
    ) {
        let got: Arc<Mutex<Option<serde_json::Value>>> = Arc::default();
        let sink = got.clone();
        let sub = self
            .session
            .declare_subscriber(stats_key(robot))
            .callback(move |s| {
                let text = s.payload().try_to_string().unwrap().to_string();
                *sink.lock().unwrap() = Some(serde_json::from_str(&text).unwrap());
            })
            .wait()
            .unwrap();
        (sub, got)
    }

    /// Sends one command as a remote source does: the contract's bytes, encoding, version
    /// and a Zenoh timestamp (`age`: that much in the past).
    fn send<T: WirePayload>(&self, robot: &str, topic: &str, value: &T, age: Duration) {
        let mut ts = self.session.new_timestamp();
        if !age.is_zero() {
            let t = ts.get_time().to_duration().saturating_sub(age);
            ts = zenoh::time::Timestamp::new(t.into(), *ts.get_id());
        }
        self.session
            .put(key(robot, topic), payload_bytes(value).to_vec())
            .encoding(encoding_of::<T>())
            .attachment(CONTRACT_VERSION.to_le_bytes().to_vec())
            .timestamp(ts)
            .wait()
            .unwrap();
    }
}

fn twist(seq: u64, v: [f64; 6]) -> TwistCommand {
    TwistCommand {
        seq,
        stamp_ns: 0,
        frame: FRAME_BASE,
        reserved: 0,
        linear: [v[0], v[1], v[2]],
        angular: [v[3], v[4], v[5]],
    }
}

fn daemon(prefix: &str, robot: &str) -> Child {
    spawn(
        &format!("daemon-{robot}"),
        &[
            "run",
            "--robot",
            robot,
            "--iceoryx-prefix",
            prefix,
            "--summary-interval",
            "0",
        ],
    )
}

fn sim(prefix: &str, robot: &str) -> Child {
    spawn(
        &format!("sim-{robot}"),
        &["sim", "--robot", robot, "--iceoryx-prefix", prefix],
    )
}

fn bridge(prefix: &str, remote: &Remote, extra: &[&str]) -> Child {
    let mut args = vec![
        "bridge",
        "--iceoryx-prefix",
        prefix,
        "--connect",
        &remote.endpoint,
        "--stats-interval",
        "0.2",
    ];
    args.extend_from_slice(extra);
    spawn("bridge", &args)
}

/// Waits up to `timeout` for `f` to hold, polling every 10 ms.
fn eventually(timeout: Duration, what: &str, mut f: impl FnMut() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn counter(stats: &Mutex<Option<serde_json::Value>>, name: &str) -> u64 {
    stats
        .lock()
        .unwrap()
        .as_ref()
        .map_or(0, |v| v[name].as_u64().unwrap())
}

/// A remote twist moves the local robot: the rates the bridge sends back satisfy
/// J(q) qdot = V at the joint state they answer (to 1e-6: the solve is exact to 1e-9 and
/// the twist is small and far from any limit, once the jerk-limited ramp has ended); and a
/// status sample received remotely is bit for bit the one the daemon published locally.
#[test]
fn a_remote_twist_is_tracked_and_the_status_arrives_intact() {
    let prefix = unique_prefix("brt");
    let _g = PrefixGuard(prefix.clone());
    let remote = Remote::new();
    let _d = daemon(&prefix, "arm");
    let _s = sim(&prefix, "arm");
    let _b = bridge(&prefix, &remote, &["--robot", "arm", "--accept-commands"]);
    let (_s1, rates) = remote.collect::<JointRates>(key("arm", "joint_rates"));
    let (_s2, states) = remote.collect::<JointState>(key("arm", "joint_state"));
    let (_s3, status) = remote.collect::<ServoStatus>(key("arm", "status"));
    eventually(Duration::from_secs(15), "the first status over zenoh", || {
        !status.lock().unwrap().is_empty()
    });

    let v = [0.02, 0.0, 0.01, 0.0, 0.0, 0.05];
    let config = crate::common::irb1400();
    let mut checked = 0;
    let start = Instant::now();
    let mut seq = 0;
    while checked < 50 {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "{checked} rates checked"
        );
        seq += 1;
        remote.send("arm", "twist_command", &twist(seq, v), Duration::ZERO);
        std::thread::sleep(Duration::from_millis(10));
        let by_seq: BTreeMap<u64, JointState> = states.lock().unwrap().iter().map(|s| (s.seq, *s)).collect();
        for r in rates.lock().unwrap().drain(..) {
            let steady = r.status == StatusCode::Ok as u32 && r.command_seq > 0;
            if let (true, Some(js)) = (steady, by_seq.get(&r.joint_state_seq)) {
                let q = servoloop::kinematics::joint_vec(&js.position[..6]);
                let j = config.robot().chain.jacobian(&q);
                let qdot = servoloop::kinematics::joint_vec(&r.velocity[..6]);
                let got = j * qdot;
                for (i, want) in v.iter().enumerate() {
                    assert!(
                        (got[i] - want).abs() < 1e-6,
                        "row {i}: {} vs {want} ({r:?})",
                        got[i]
                    );
                }
                checked += 1;
            }
        }
    }

    // The same status sample, remotely and locally.
    let ports = ClientPorts::new("bridge-test", "arm", Some(&prefix)).unwrap();
    let local = ports.status_subscriber().unwrap();
    let mut local_seen: Vec<ServoStatus> = Vec::new();
    eventually(Duration::from_secs(5), "a status seen on both sides", || {
        let _ = receive_each(&local, |_, s| local_seen.push(*s));
        let remote_seen = status.lock().unwrap();
        local_seen
            .iter()
            .any(|l| remote_seen.iter().any(|r| r.seq == l.seq && r == l))
    });
    let remote_seen = status.lock().unwrap();
    assert!(remote_seen.iter().all(|s| s.contract_version == CONTRACT_VERSION));
}

/// Without --accept-commands nothing reaches the daemon: it stays at NO_COMMAND, and the
/// bridge counts every command as ignored (exactly: Zenoh over TCP loses none). With it, a
/// command whose Zenoh timestamp is older than --max-command-age is dropped and counted.
#[test]
fn remote_commands_are_refused_unless_accepted_and_stale_ones_are_dropped() {
    let prefix = unique_prefix("bri");
    let _g = PrefixGuard(prefix.clone());
    let remote = Remote::new();
    let _d = daemon(&prefix, "arm");
    let _s = sim(&prefix, "arm");
    let (_st, stats) = remote.stats("arm");
    let (_sr, rates) = remote.collect::<JointRates>(key("arm", "joint_rates"));
    {
        let b = bridge(&prefix, &remote, &["--robot", "arm"]);
        eventually(Duration::from_secs(15), "the bridge's counters", || {
            stats.lock().unwrap().is_some()
        });
        for seq in 1..=50 {
            remote.send(
                "arm",
                "twist_command",
                &twist(seq, [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]),
                Duration::ZERO,
            );
        }
        eventually(Duration::from_secs(5), "50 ignored", || {
            counter(&stats, "commands_ignored") == 50
        });
        std::thread::sleep(Duration::from_millis(100));
        rates.lock().unwrap().clear();
        std::thread::sleep(Duration::from_millis(100));
        let after = rates.lock().unwrap().clone();
        assert!(!after.is_empty());
        assert!(
            after
                .iter()
                .all(|r| r.command_seq == 0 && r.status == StatusCode::NoCommand as u32),
            "{:?}",
            after.last()
        );
        assert_eq!(counter(&stats, "commands_forwarded"), 0);
        let out = b.stop(Duration::from_secs(5));
        assert!(out.success(), "{}", out.stderr);
        // The exit line: the same counters.
        let last: serde_json::Value = serde_json::from_str(out.stdout.lines().last().unwrap()).unwrap();
        assert_eq!(last["commands_ignored"], 50);
        assert_eq!(last["robot"], "arm");
    }
    *stats.lock().unwrap() = None;
    let _b = bridge(
        &prefix,
        &remote,
        &["--robot", "arm", "--accept-commands", "--max-command-age", "0.05"],
    );
    eventually(Duration::from_secs(15), "the bridge's counters", || {
        stats.lock().unwrap().is_some()
    });
    for seq in 1..=20 {
        remote.send(
            "arm",
            "twist_command",
            &twist(seq, [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]),
            Duration::from_millis(500),
        );
    }
    eventually(Duration::from_secs(5), "20 stale", || {
        counter(&stats, "commands_stale") == 20
    });
    assert_eq!(counter(&stats, "commands_forwarded"), 0);
}

/// The path to an example binary of this build, `target/<profile>/examples/NAME`: what
/// `cargo build --examples` makes (scripts/test.sh does, before the tests; `cargo test
/// --all-targets` builds examples as test harnesses under hashed names instead).
fn example(name: &str) -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    let path = exe
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("examples")
        .join(name);
    assert!(
        path.exists(),
        "{} is not built: cargo build --release --features zenoh --examples",
        path.display()
    );
    path
}

/// Watches the local rates (every sample the latest-value buffer holds when woken), calls
/// `kill` once it has watched for 50 ms (so the last command's first tick is seen), and goes
/// on until the daemon flags COMMAND_TIMEOUT and its rates reach zero. Returns (time from the first
/// tick that answered the last command to the first COMMAND_TIMEOUT tick, from there to
/// the first all-zero tick, the joint speeds when the timeout came), from the rates' own
/// tick stamps.
fn watch_timeout_stop(
    ports: &ClientPorts,
    within: Duration,
    kill: impl FnOnce(),
) -> (Duration, Duration, [f64; 8]) {
    let rates = ports.rates_subscriber().unwrap();
    let event = ports.rates_listener().unwrap();
    let start = Instant::now();
    let mut kill = Some(kill);
    let (mut seq_first_ns, mut last_seq) = (0u64, 0u64);
    let mut timed_out: Option<(u64, [f64; 8])> = None;
    loop {
        assert!(start.elapsed() < within, "no timeout stop within {within:?}");
        servoloop::ipc::wait_event(&event, 5_000_000);
        if start.elapsed() > Duration::from_millis(50)
            && let Some(k) = kill.take()
        {
            k();
        }
        let mut done = None;
        let _ = receive_each(&rates, |_, r: &JointRates| {
            if done.is_some() {
                return;
            }
            let timeout = r.flags & StatusCode::CommandTimeout.flag() != 0;
            match timed_out {
                None if timeout && last_seq > 0 => timed_out = Some((r.stamp_ns, r.velocity)),
                None if r.command_seq != last_seq => (last_seq, seq_first_ns) = (r.command_seq, r.stamp_ns),
                Some((t, v)) if r.velocity.iter().all(|x| *x == 0.0) => {
                    done = Some((
                        Duration::from_nanos(t - seq_first_ns),
                        Duration::from_nanos(r.stamp_ns - t),
                        v,
                    ))
                }
                _ => {}
            }
        });
        if let Some(d) = done {
            return d;
        }
    }
}

/// The jerk-limited stop's bound from joint speeds `v` (IRB 1400 limits): the time-optimal
/// stop of one joint from speed v at zero acceleration takes v/a + a/j (a/j = 20 ms on every
/// axis, config/irb1400.toml); the line law along the joints' common direction takes the
/// tightest joint's bounds, so twice the worst joint's figure plus 3 ticks covers it.
fn stop_bound(v: &[f64; 8]) -> Duration {
    let accel = [8.0, 8.0, 8.0, 20.0, 20.0, 20.0];
    let worst = (0..6).map(|i| v[i].abs() / accel[i]).fold(0.0, f64::max);
    Duration::from_secs_f64(2.0 * (worst + 0.02) + 0.003)
}

/// kill -9 of the remote sender, then of the bridge: each time the daemon flags
/// COMMAND_TIMEOUT within command_timeout (0.1 s) + 2 ticks of the last command, and its
/// jerk-limited stop reaches zero (never a held velocity); a restarted bridge carries the
/// commands again without a restart of the daemon.
#[test]
fn a_killed_sender_or_bridge_ends_in_a_timeout_stop_and_a_new_bridge_resumes() {
    let prefix = unique_prefix("brk");
    let _g = PrefixGuard(prefix.clone());
    let remote = Remote::new();
    let d = daemon(&prefix, "irb1400");
    let _s = sim(&prefix, "irb1400");
    let (_st, stats) = remote.stats("irb1400");
    let b = bridge(&prefix, &remote, &["--robot", "irb1400", "--accept-commands"]);
    eventually(Duration::from_secs(15), "the bridge's counters", || {
        stats.lock().unwrap().is_some()
    });
    let ports = ClientPorts::new("bridge-kill-test", "irb1400", Some(&prefix)).unwrap();
    let tick = Duration::from_millis(1);
    let limit = Duration::from_millis(100) + 2 * tick;

    // 1. The remote sender: the example, a process of its own, killed with SIGKILL.
    let sender = Child::spawn(
        "remote_teleop",
        &example("remote_teleop"),
        &[
            "--connect",
            &remote.endpoint,
            "--robot",
            "irb1400",
            "--rate",
            "200",
        ]
        .map(String::from),
        Some("warn"),
    )
    .unwrap();
    eventually(Duration::from_secs(10), "forwarded commands", || {
        counter(&stats, "commands_forwarded") > 100
    });
    let (to_timeout, to_zero, v) =
        watch_timeout_stop(&ports, Duration::from_secs(5), || sender.signal(libc::SIGKILL));
    assert!(to_timeout <= limit, "timeout after {to_timeout:?}");
    assert!(
        to_timeout >= Duration::from_millis(100) - 2 * tick,
        "timeout early: {to_timeout:?}"
    );
    assert!(
        to_zero <= stop_bound(&v),
        "zero {to_zero:?} after the timeout, from {v:?}"
    );

    // 2. The bridge itself, while the test's own session sends.
    let sending = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let sender = {
        let (sending, endpoint) = (sending.clone(), remote.endpoint.clone());
        let remote = Remote {
            session: remote.session.clone(),
            endpoint,
        };
        std::thread::spawn(move || {
            let mut seq = 1000;
            while sending.load(std::sync::atomic::Ordering::Relaxed) {
                seq += 1;
                remote.send(
                    "irb1400",
                    "twist_command",
                    &twist(seq, [0.02, 0.0, 0.0, 0.0, 0.0, 0.05]),
                    Duration::ZERO,
                );
                std::thread::sleep(Duration::from_millis(5));
            }
        })
    };
    let before = counter(&stats, "commands_forwarded");
    eventually(Duration::from_secs(10), "forwarded again", || {
        counter(&stats, "commands_forwarded") > before + 100
    });
    let (to_timeout, to_zero, v) =
        watch_timeout_stop(&ports, Duration::from_secs(5), || b.signal(libc::SIGKILL));
    assert!(to_timeout <= limit, "timeout after {to_timeout:?}");
    assert!(
        to_zero <= stop_bound(&v),
        "zero {to_zero:?} after the timeout, from {v:?}"
    );

    // 3. A new bridge: the same daemon tracks the remote twist again.
    *stats.lock().unwrap() = None;
    let _b2 = bridge(&prefix, &remote, &["--robot", "irb1400", "--accept-commands"]);
    let rates = ports.rates_subscriber().unwrap();
    eventually(Duration::from_secs(15), "the daemon tracking again", || {
        let mut moving = false;
        let _ = receive_each(&rates, |_, r: &JointRates| {
            moving |= r.command_seq > 1000 && r.flags & StatusCode::CommandTimeout.flag() == 0
        });
        moving
    });
    sending.store(false, std::sync::atomic::Ordering::Relaxed);
    sender.join().unwrap();
    assert!(d.id() > 0 && d_alive(&d), "the daemon was not restarted");
}

fn d_alive(d: &Child) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    unsafe { libc::kill(d.id() as i32, 0) == 0 }
}

/// 100,000 remote commands in one second, from a sender process: the bridge forwards at
/// most its rate limit (1000 per second, a burst of 100) and counts every other one as
/// rate-limited or (queued behind the flood longer than --max-command-age) stale, and the
/// daemon keeps its loop (fewer than 100 of the flood second's 1,000 periods missed: a
/// starved loop misses most of them).
///
/// What this does not assert: "no more missed periods than idle". On this two-vCPU VM the
/// idle figure itself is 0-16 per second and a flood second's 0-70 (eight runs while writing
/// this test, with and without the layout below; docs/benchmarks.md, "The Zenoh bridge"),
/// so that comparison would fail on noise or pass on luck; the figures are measured and
/// quoted instead. The layout is the one docs/realtime.md gives for a host that takes remote
/// traffic: the daemon SCHED_FIFO on a CPU of its own (the last), the simulator, the bridge
/// and the sender on the others.
#[test]
fn a_flood_is_rate_limited_and_does_not_delay_the_loop() {
    let ncpu = std::thread::available_parallelism().map_or(1, |n| n.get());
    assert!(ncpu >= 2, "needs two CPUs: one for the daemon, one for the flood");
    let (rt_cpu, other) = (
        (ncpu - 1).to_string(),
        (0..ncpu - 1).map(|c| c.to_string()).collect::<Vec<_>>().join(","),
    );
    let prefix = unique_prefix("brf");
    let _g = PrefixGuard(prefix.clone());
    let remote = Remote::new();
    let _d = spawn(
        "daemon-arm",
        &[
            "run",
            "--robot",
            "arm",
            "--iceoryx-prefix",
            &prefix,
            "--summary-interval",
            "0",
            "--fifo-priority",
            "80",
            "--cpu",
            &rt_cpu,
        ],
    );
    let _s = spawn(
        "sim-arm",
        &["sim", "--robot", "arm", "--iceoryx-prefix", &prefix, "--cpu", "0"],
    );
    let (_st, stats) = remote.stats("arm");
    let (_ss, status) = remote.collect::<ServoStatus>(key("arm", "status"));
    let _b = bridge(
        &prefix,
        &remote,
        &["--robot", "arm", "--accept-commands", "--cpu", &other],
    );
    eventually(Duration::from_secs(15), "the bridge's counters", || {
        stats.lock().unwrap().is_some()
    });
    let missed = || status.lock().unwrap().last().map(|s| s.missed_periods).unwrap();
    let idle_second = || {
        let from = missed();
        std::thread::sleep(Duration::from_secs(1));
        missed() - from
    };
    std::thread::sleep(Duration::from_millis(500));
    let idle_before = idle_second();

    let flood_start = missed();
    let start = Instant::now();
    let exe = example("remote_teleop");
    let args: Vec<String> = [
        "-c",
        &other,
        exe.to_str().unwrap(),
        "--connect",
        &remote.endpoint,
        "--robot",
        "arm",
        "--rate",
        "100000",
        "--count",
        "100000",
    ]
    .map(String::from)
    .to_vec();
    let sender = Child::spawn("flood", std::path::Path::new("taskset"), &args, Some("warn")).unwrap();
    let out = sender.wait(Duration::from_secs(20));
    let sent_in = start.elapsed();
    assert!(out.success(), "{}", out.stderr);
    std::thread::sleep(Duration::from_millis(300));
    let flood = missed() - flood_start;
    let idle = idle_before.max(idle_second());
    eprintln!("missed periods: {flood} in the flood ({sent_in:?}), {idle} idle");
    // Zenoh's session setup in the sender takes part of that time: the flood itself is
    // paced to one second.
    assert!(sent_in < Duration::from_secs(3), "the flood took {sent_in:?}");
    assert!(flood < 100, "missed periods: {flood} in the flood, {idle} idle");
    // The sender's Zenoh drops puts it cannot send (congestion control "drop", as a real
    // flood would meet): count what arrived, once the counters have settled.
    let mut last = u64::MAX;
    eventually(Duration::from_secs(10), "the counters to settle", || {
        std::thread::sleep(Duration::from_millis(400));
        let now = counter(&stats, "commands_in");
        std::mem::replace(&mut last, now) == now
    });
    let arrived = counter(&stats, "commands_in");
    let forwarded = counter(&stats, "commands_forwarded");
    let limited = counter(&stats, "commands_rate_limited");
    // Commands that sat in a queue longer than --max-command-age are dropped as stale.
    let stale = counter(&stats, "commands_stale");
    let allowed = 1000.0 * (sent_in.as_secs_f64() + 0.1) + 100.0;
    eprintln!("flood: {arrived} arrived, {forwarded} forwarded, {limited} rate-limited, {stale} stale");
    assert!(arrived > 50_000, "only {arrived} of 100,000 arrived: not a flood");
    assert!(
        forwarded as f64 <= allowed,
        "{forwarded} forwarded, {allowed} allowed"
    );
    // How many get through depends on how far the bridge falls behind (a command queued
    // longer than the age limit is stale by design), so no lower bound: what is asserted is
    // the limit and that nothing is lost uncounted.
    assert_eq!(
        forwarded + limited + stale,
        arrived,
        "every command that arrived is forwarded or counted"
    );
}

/// Two daemons (two robot names) and one bridge that finds both by itself (no --robot):
/// each robot's traffic arrives under its own key, and a command to one moves only it.
#[test]
fn one_bridge_serves_two_robots_each_under_its_own_key() {
    let prefix = unique_prefix("br2");
    let _g = PrefixGuard(prefix.clone());
    let remote = Remote::new();
    let (_da, _db) = (daemon(&prefix, "arm_a"), daemon(&prefix, "arm_b"));
    let (_sa, _sb) = (sim(&prefix, "arm_a"), sim(&prefix, "arm_b"));
    let (_ra, rates_a) = remote.collect::<JointRates>(key("arm_a", "joint_rates"));
    let (_rb, rates_b) = remote.collect::<JointRates>(key("arm_b", "joint_rates"));
    // Both daemons' services exist before the bridge looks.
    let pa = ClientPorts::new("probe-a", "arm_a", Some(&prefix)).unwrap();
    let pb = ClientPorts::new("probe-b", "arm_b", Some(&prefix)).unwrap();
    let (sa, sb) = (pa.status_subscriber().unwrap(), pb.status_subscriber().unwrap());
    eventually(Duration::from_secs(15), "both daemons up", || {
        servoloop::ipc::receive_newest(&sa).0.is_some() && servoloop::ipc::receive_newest(&sb).0.is_some()
    });
    let _b = bridge(&prefix, &remote, &["--accept-commands"]);
    eventually(Duration::from_secs(15), "rates of both robots", || {
        !rates_a.lock().unwrap().is_empty() && !rates_b.lock().unwrap().is_empty()
    });
    let jog = |seq| JointJogCommand {
        seq,
        stamp_ns: 0,
        dof: 6,
        reserved: 0,
        velocity: [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    };
    let start = Instant::now();
    let mut seq = 0;
    loop {
        assert!(start.elapsed() < Duration::from_secs(10), "arm_a never moved");
        seq += 1;
        remote.send("arm_a", "jog_command", &jog(seq), Duration::ZERO);
        std::thread::sleep(Duration::from_millis(10));
        if rates_a
            .lock()
            .unwrap()
            .iter()
            .any(|r| r.command_seq > 0 && r.velocity[0] == 0.1)
        {
            break;
        }
    }
    // Half a second more of both streams.
    rates_b.lock().unwrap().clear();
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until {
        seq += 1;
        remote.send("arm_a", "jog_command", &jog(seq), Duration::ZERO);
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        rates_a
            .lock()
            .unwrap()
            .iter()
            .rev()
            .take(100)
            .all(|r| r.velocity[0] == 0.1)
    );
    let b = rates_b.lock().unwrap();
    assert!(b.len() > 100, "{} rates of arm_b in 0.5 s", b.len());
    assert!(
        b.iter()
            .all(|r| r.command_seq == 0 && r.velocity.iter().all(|v| *v == 0.0)),
        "arm_b moved"
    );
}

/// `--zenoh-config FILE` (Zenoh's own JSON5) instead of the flags: a file that names the
/// remote's endpoint, with comments as JSON5 allows, connects the bridge like `--connect`.
#[test]
fn a_zenoh_configuration_file_is_used_as_given() {
    let prefix = unique_prefix("brc");
    let _g = PrefixGuard(prefix.clone());
    let remote = Remote::new();
    let dir = std::env::temp_dir().join(format!("servoloop-bridge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("zenoh.json5");
    std::fs::write(
        &file,
        format!(
            "{{\n  // the remote host\n  mode: \"peer\",\n  connect: {{ endpoints: [\"{}\"] }},\n  \
             scouting: {{ multicast: {{ enabled: false }} }},\n}}\n",
            remote.endpoint
        ),
    )
    .unwrap();
    let _d = daemon(&prefix, "arm");
    let (_st, stats) = remote.stats("arm");
    let _b = spawn(
        "bridge",
        &[
            "bridge",
            "--iceoryx-prefix",
            &prefix,
            "--robot",
            "arm",
            "--zenoh-config",
            file.to_str().unwrap(),
            "--stats-interval",
            "0.2",
        ],
    );
    eventually(
        Duration::from_secs(15),
        "the bridge's counters over the configured link",
        || stats.lock().unwrap().is_some(),
    );
    let _ = std::fs::remove_dir_all(&dir);
}
