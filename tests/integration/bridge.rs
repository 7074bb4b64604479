//! `servoloop bridge` (feature `zenoh`) with real processes, all on 127.0.0.1: the test's
//! own Zenoh session (peer mode, multicast scouting off) listens on a free port and plays
//! the remote host; each bridge connects to it with `--connect`. The daemon and the
//! simulator are the usual ones, each test on its own iceoryx2 prefix. The flood test is
//! tests/bridge_flood.rs: it compares missed periods, so it runs alone.

use crate::bridge_remote::{Remote, bridge, counter, eventually, example, free_port};
use crate::common::ipc::{PrefixGuard, unique_prefix};
use crate::common::spawn;
use servoloop::bridge::key;
use servoloop::contract::{
    CONTRACT_VERSION, JointJogCommand, JointRates, JointState, ObstacleEntry, ObstacleTable, ServoStatus,
    StatusCode, TwistCommand, TwistFrame,
};
use servoloop::ipc::{ClientPorts, receive_each};
use servoloop::tools::child::Child;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A base-frame twist as a remote sender sends it (no stamp: the bridge re-stamps).
fn twist(seq: u64, v: [f64; 6]) -> TwistCommand {
    TwistCommand::new(seq, 0, TwistFrame::Base, v)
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

/// A bridge for robot `arm` on `prefix`, connected as the Zenoh configuration `file` says,
/// its counters every 0.2 s.
fn configured_bridge(prefix: &str, file: &std::path::Path, extra: &[&str]) -> Child {
    let mut args = vec![
        "bridge",
        "--iceoryx-prefix",
        prefix,
        "--robot",
        "arm",
        "--zenoh-config",
        file.to_str().unwrap(),
        "--stats-interval",
        "0.2",
    ];
    args.extend_from_slice(extra);
    spawn("bridge", &args)
}

fn sim(prefix: &str, robot: &str) -> Child {
    spawn(
        &format!("sim-{robot}"),
        &["sim", "--robot", robot, "--iceoryx-prefix", prefix],
    )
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
    drop(remote_seen);

    // A remote perception process's obstacle table reaches the daemon through the same
    // gate (contract v7): the status the bridge sends back shows it in force.
    let table = ObstacleTable::new(7, 0, &[ObstacleEntry::sphere(1, [1.5, 1.5, 1.5], 0.1)]);
    eventually(Duration::from_secs(5), "the remote table in force", || {
        remote.send("arm", "obstacles", &table, Duration::ZERO);
        std::thread::sleep(Duration::from_millis(20));
        status
            .lock()
            .unwrap()
            .iter()
            .any(|s| s.obstacle_table_seq == 7 && s.dynamic_obstacles == 1)
    });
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

/// A sender whose session does not stamp its puts: Zenoh's receiving session stamps the
/// sample on arrival, and that stamp must not pass for the sender's. The commands are
/// dropped as stale (they cannot be aged), and the arm does not move.
#[test]
fn a_command_its_sender_did_not_stamp_is_dropped_as_stale() {
    let prefix = unique_prefix("brunst");
    let _g = PrefixGuard(prefix.clone());
    let remote = Remote::unstamped();
    let _d = daemon(&prefix, "arm");
    let (_st, stats) = remote.stats("arm");
    let _b = bridge(&prefix, &remote, &["--robot", "arm", "--accept-commands"]);
    eventually(Duration::from_secs(15), "the bridge's counters", || {
        stats.lock().unwrap().is_some()
    });
    for seq in 1..=20 {
        remote.send_as_configured(
            "arm",
            "twist_command",
            &twist(seq, [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]),
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    eventually(Duration::from_secs(5), "20 stale", || {
        counter(&stats, "commands_stale") == 20
    });
    assert_eq!(counter(&stats, "commands_forwarded"), 0);
}

/// The path to an example binary of this build, `target/<profile>/examples/NAME`: what
/// `cargo build --examples` makes (scripts/test.sh does, before the tests; `cargo test
/// --all-targets` builds examples as test harnesses under hashed names instead).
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
    // The daemon counts the timeout from the command's stamp, this from the first answer
    // that carried it: the bridge's transit in between (11 ms seen under two busy threads)
    // shortens what is seen here. A timeout counted from anything but the stamp, or a
    // shorter one, is off by more than the 25 ms allowed.
    assert!(
        to_timeout >= Duration::from_millis(75),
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
    let _b = configured_bridge(&prefix, &file, &[]);
    eventually(
        Duration::from_secs(15),
        "the bridge's counters over the configured link",
        || stats.lock().unwrap().is_some(),
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `servoloop bench --bridge --json`, with its defaults: every round trip measured (UDP,
/// Zenoh's own ping-pong with and without a spinning thread, the bridge with the echo and
/// with a real daemon, a hand-written UDP bridge to the same daemon), none lost wholesale,
/// and each ratio the p50s' of the same run. No timing is asserted (docs/benchmarks.md has
/// the figures).
#[test]
fn bench_bridge_measures_every_round_trip_beside_udp() {
    let out = crate::common::servoloop()
        .args(["bench", "--bridge", "--duration", "0.5", "--json"])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let udp_p50 = v["round_trips"]["udp"]["p50_ns"].as_u64().unwrap();
    let p50 = |k: &str| v["round_trips"][k]["p50_ns"].as_u64().unwrap() as f64;
    let relay = v["bridge_over_udp_relay"].as_f64().unwrap();
    assert!((relay - p50("bridge_daemon") / p50("udp_daemon")).abs() <= 1e-9 * relay.max(1.0));
    let ros2 = v["ros2_over_bridge_echo"].as_f64().unwrap();
    assert!((ros2 - p50("ros2") / p50("bridge_echo")).abs() <= 1e-9 * ros2.max(1.0));
    for k in [
        "udp",
        "zenoh_pingpong",
        "zenoh_pingpong_spin",
        "bridge_echo",
        "bridge_daemon",
        "udp_daemon",
        "ros2",
    ] {
        let row = &v["round_trips"][k];
        let count = row["count"].as_u64().unwrap_or(0);
        // 0.5 s at up to 1 kHz: about 500 round trips on an idle machine, 68 seen with the
        // idle states left alone and two busy threads (each waits its answer, so a slow
        // machine does fewer). What is asserted is that the path works: enough answers
        // for a median, and at most one in 20 lost.
        assert!(count >= 10, "{k}: {count} round trips");
        let lost = v["lost"][k].as_u64().unwrap_or(0);
        assert!(lost * 20 <= count, "{k}: {lost} lost of {count}");
        let p50 = row["p50_ns"].as_u64().unwrap();
        assert!(p50 > 0 && p50 <= row["p99_ns"].as_u64().unwrap(), "{k}: {row}");
        let ratio = v["p50_over_udp"][k].as_f64().unwrap();
        // The ratio is computed from the same histograms: equal up to float rounding.
        assert!(
            (ratio - p50 as f64 / udp_p50 as f64).abs() <= 1e-9 * ratio.max(1.0),
            "{k}: ratio {ratio}"
        );
    }
}

/// The TCP ports process `pid` listens on (its sockets in LISTEN state, from /proc).
fn listening_ports(pid: u32) -> Vec<u16> {
    let inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read_link(e.path()).ok())
        .filter_map(|l| {
            let l = l.to_string_lossy().into_owned();
            l.strip_prefix("socket:[")
                .and_then(|r| r.strip_suffix(']'))
                .map(String::from)
        })
        .collect();
    let mut ports = Vec::new();
    for table in ["/proc/net/tcp", "/proc/net/tcp6"] {
        for line in std::fs::read_to_string(table).unwrap_or_default().lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            // local_address, state 0A = LISTEN, inode.
            if f.len() > 9 && f[3] == "0A" && inodes.iter().any(|i| i == f[9]) {
                let port = f[1].rsplit(':').next().unwrap();
                ports.push(u16::from_str_radix(port, 16).unwrap());
            }
        }
    }
    ports
}

/// Without --listen the bridge listens nowhere (Zenoh's peer default would listen on
/// every interface at a random port): it only connects.
#[test]
fn the_bridge_listens_only_where_it_is_told() {
    let prefix = unique_prefix("brnl");
    let _g = PrefixGuard(prefix.clone());
    let remote = Remote::new();
    let _d = daemon(&prefix, "arm");
    let (_st, stats) = remote.stats("arm");
    let b = bridge(&prefix, &remote, &["--robot", "arm"]);
    eventually(Duration::from_secs(15), "the bridge's counters", || {
        stats.lock().unwrap().is_some()
    });
    assert_eq!(listening_ports(b.id()), Vec::<u16>::new(), "the bridge listens");
}

/// --accept-commands on a listener any host can reach, without TLS or authentication, is
/// refused (exit 2, naming the endpoint and the ways out); --insecure says it is meant.
#[test]
fn commands_from_an_open_listener_need_tls_authentication_or_insecure() {
    let out = crate::common::servoloop()
        .args([
            "bridge",
            "--listen",
            "tcp/0.0.0.0:0",
            "--accept-commands",
            "--duration",
            "0.5",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("tcp/0.0.0.0:0") && stderr.contains("--insecure"),
        "{stderr}"
    );
    let prefix = unique_prefix("brins");
    let _g = PrefixGuard(prefix.clone());
    let out = crate::common::servoloop()
        .args([
            "bridge",
            "--iceoryx-prefix",
            &prefix,
            "--listen",
            "tcp/0.0.0.0:0",
            "--accept-commands",
            "--insecure",
            "--duration",
            "0.5",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// --accept-commands through a --connect endpoint is refused without TLS, authentication
/// or --insecure, on loopback too (the router there may listen on every interface), and
/// so is a configuration file that leaves multicast scouting on (Zenoh's default).
#[test]
fn commands_through_a_connected_router_or_scouting_need_tls_authentication_or_insecure() {
    let refused = |args: &[&str], expect: &str| {
        let out = crate::common::servoloop()
            .args(["bridge", "--accept-commands", "--duration", "0.5"])
            .args(args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains(expect) && stderr.contains("--insecure"),
            "{args:?}: {stderr}"
        );
    };
    refused(
        &["--connect", "tcp/127.0.0.1:7447"],
        "--connect tcp/127.0.0.1:7447",
    );
    refused(
        &["--connect", "tcp/192.0.2.1:7447"],
        "--connect tcp/192.0.2.1:7447",
    );
    refused(
        &["--ros2", "--connect", "tcp/127.0.0.1:7447"],
        "--connect tcp/127.0.0.1:7447",
    );
    let tmp = crate::common::TempDir::new("brscout");
    let file = tmp.0.join("zenoh.json5");
    std::fs::write(&file, "{ mode: \"peer\", listen: { endpoints: [] } }\n").unwrap();
    refused(&["--zenoh-config", file.to_str().unwrap()], "multicast scouting");
}

/// docs/realtime.md's worked example, as written there: a CA of the cell's own
/// (scripts/bridge-tls-certs.sh), the bridge listening on TLS with mutual authentication
/// and taking commands; a client with a certificate of that CA receives the status and
/// its twist moves the arm; a client whose certificate another CA signed is refused and
/// receives nothing.
#[test]
fn a_tls_bridge_serves_a_client_of_its_ca_and_refuses_any_other() {
    let tmp = crate::common::TempDir::new("brtls");
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/bridge-tls-certs.sh");
    for (dir, what) in [("cell", "the cell's CA"), ("other", "a stranger's CA")] {
        let out = std::process::Command::new("bash")
            .arg(&script)
            .arg(tmp.0.join(dir))
            .output()
            .expect("bash and openssl");
        assert!(
            out.status.success(),
            "{what}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let cell = tmp.0.join("cell");
    let other = tmp.0.join("other");
    let port = free_port();
    let endpoint = format!("tls/localhost:{port}");
    let bridge_config = tmp.0.join("bridge.json5");
    std::fs::write(
        &bridge_config,
        format!(
            "{{\n  mode: \"peer\",\n  listen: {{ endpoints: [\"{endpoint}\"] }},\n  \
             scouting: {{ multicast: {{ enabled: false }} }},\n  \
             transport: {{ link: {{ tls: {{\n    root_ca_certificate: \"{c}/ca.crt\",\n    \
             listen_certificate: \"{c}/bridge.crt\",\n    listen_private_key: \"{c}/bridge.key\",\n    \
             enable_mtls: true,\n  }} }} }},\n}}\n",
            c = cell.display()
        ),
    )
    .unwrap();
    let client = |certs: &std::path::Path| {
        let mut c = zenoh::Config::default();
        c.insert_json5("mode", "\"peer\"").unwrap();
        c.insert_json5("scouting/multicast/enabled", "false").unwrap();
        c.insert_json5("listen/endpoints", "[]").unwrap();
        c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
            .unwrap();
        let tls = format!(
            "{{ root_ca_certificate: \"{}/ca.crt\", connect_certificate: \"{d}/client.crt\", \
             connect_private_key: \"{d}/client.key\", enable_mtls: true }}",
            cell.display(),
            d = certs.display()
        );
        c.insert_json5("transport/link/tls", &tls).unwrap();
        Remote::with_config(c, endpoint.clone())
    };
    let prefix = unique_prefix("brtls");
    let _g = PrefixGuard(prefix.clone());
    let _d = daemon(&prefix, "arm");
    let _s = sim(&prefix, "arm");
    let _b = configured_bridge(&prefix, &bridge_config, &["--accept-commands"]);
    std::thread::sleep(Duration::from_millis(300));
    let stranger = client(&other);
    let friend = client(&cell);
    let (_fs, status) = friend.collect::<ServoStatus>(key("arm", "status"));
    let (_ss, leaked) = stranger.collect::<ServoStatus>(key("arm", "status"));
    eventually(Duration::from_secs(15), "the status over TLS", || {
        !status.lock().unwrap().is_empty()
    });
    let start = Instant::now();
    let moved = loop {
        friend.send(
            "arm",
            "twist_command",
            &twist(1, [0.02, 0.0, 0.0, 0.0, 0.0, 0.0]),
            Duration::ZERO,
        );
        let last = status.lock().unwrap().last().copied().unwrap();
        if last.last_command_seq > 0 && last.ticks > 0 && last.scale > 0.0 {
            break true;
        }
        if start.elapsed() > Duration::from_secs(10) {
            break false;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(moved, "the TLS client's twist never became the daemon's command");
    assert!(
        leaked.lock().unwrap().is_empty(),
        "a client of another CA received the status"
    );
}

/// `--ros2`'s names are checked against ROS 2's rules and the robot's joints before
/// anything starts: a bad one exits 2 naming the option; --ros-joint-states needs
/// --accept-commands; the exposure rule holds for ROS 2 commands too.
#[test]
fn ros2_names_and_joints_are_checked_before_the_node_starts() {
    for (args, expect) in [
        (vec!["--ros-namespace", "/cell 1"], "--ros-namespace"),
        (vec!["--ros-node-name", "a/b"], "--ros-node-name"),
        (vec!["--ros-twist-topic", "/a//b"], "--ros-twist-topic"),
        (vec!["--ros-rates-joints", "axis1,axis2"], "name all 6 joints"),
        (
            vec!["--ros-rates-joints", "axis1,axis1,axis2,axis3,axis4,axis5"],
            "named twice",
        ),
        (vec!["--robot", "a", "--robot", "b"], "one robot per ROS 2 node"),
        (vec!["--ros-joint-states"], "--accept-commands"),
        (
            vec!["--listen", "tcp/0.0.0.0:0", "--accept-commands"],
            "--insecure",
        ),
    ] {
        let out = crate::common::servoloop()
            .args(["bridge", "--ros2", "--duration", "0.5"])
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(expect), "{args:?}: {stderr}");
    }
}
