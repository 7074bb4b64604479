//! `servoloop egm` and `servoloop emulate egm` through the real binaries and a real
//! daemon (feature `egm`): the emulated controller at EGM's 4 ms cycle, the adapter, the
//! daemon at 1 kHz, a twist from `send`. The wire format is checked independently in the
//! Python suite (clients/python/tests/test_egm.py, Google's protobuf).

use crate::common::ipc::{Daemon, PrefixGuard, unique_prefix};
use crate::common::{free_udp_port, json_line as json, spawn};
use std::time::Duration;

/// The adapter at SCHED_FIFO 70, as a controller's co-process runs.
fn adapter(prefix: &str, listen: &str) -> servoloop::tools::child::Child {
    spawn(
        "egm",
        &[
            "egm",
            "--iceoryx-prefix",
            prefix,
            "--listen",
            listen,
            "--fifo-priority",
            "70",
        ],
    )
}

/// `servoloop send --twist TWIST --duration S`.
fn send_twist(prefix: &str, twist: &str, duration: &str) -> servoloop::tools::child::Child {
    spawn(
        "send",
        &[
            "send",
            "--iceoryx-prefix",
            prefix,
            "--twist",
            twist,
            "--duration",
            duration,
        ],
    )
}

/// The whole path, emulator -> adapter -> daemon and back, while a twist moves the arm:
/// no stop, every reply on time but for the start and 5% on a loaded VM, the joints moved.
#[test]
fn the_emulated_controller_follows_a_twist_through_the_adapter_without_a_stop() {
    let _serial = crate::common::interface_timing();
    let prefix = unique_prefix("egm");
    let _g = PrefixGuard(prefix.clone());
    // Triggered: each joint state answered when it comes, as an EGM setup runs it
    // (docs/interfaces.md).
    let daemon = Daemon::spawn(&prefix, &["--mode", "triggered"]);
    let port = free_udp_port();
    let listen = format!("127.0.0.1:{port}");
    // Both at SCHED_FIFO, as a controller's co-process and the controller itself are:
    // the suite runs beside other tests on two CPUs.
    let adapter = adapter(&prefix, &listen);
    let send = send_twist(&prefix, "0.03,0,0.02,0,0,0.05", "2.5");
    let emu = spawn(
        "emulate",
        &[
            "emulate",
            "egm",
            "--target",
            &listen,
            "--duration",
            "3",
            "--fifo-priority",
            "60",
        ],
    );
    let e = json(&emu.wait(Duration::from_secs(20)));
    let _ = send.stop(Duration::from_secs(5));
    let a = json(&adapter.stop(Duration::from_secs(5)));
    drop(daemon);
    let cycles = e["cycles"].as_u64().unwrap();
    // 3 s at 4 ms: 750 cycles (a few fewer if the VM stalls the emulator's sleeps).
    assert!((700..=751).contains(&cycles), "{e}");
    assert_eq!(e["stops"], 0, "{e}");
    assert_eq!(e["malformed_replies"], 0, "{e}");
    // No stop is the rule under test (the communication timeout). Late or missing
    // replies: at most 5%, and 3 more at the start (the daemon connects to the adapter's
    // new publisher when it next wakes). 5%, not 1%: the suite runs beside other tests on
    // two CPUs, and in one CI run the daemon missed its half-cycle answer 9 times of 750.
    let on_time = e["replies_on_time"].as_u64().unwrap();
    assert!(cycles - on_time <= cycles / 20 + 3, "{e}");
    // The twist moved the arm: 2.4 s of 0.036 m/s at the tool point turns some joint by
    // several degrees (the start is sim.initial_joints, as the emulator's default).
    let start = *servoloop::config::Config::default_irb1400().sim_initial();
    let moved = (0..6)
        .map(|i| (e["final_deg"][i].as_f64().unwrap() - start[i].to_degrees()).abs())
        .fold(0.0, f64::max);
    assert!(moved > 2.0, "{e}");
    // Every message the adapter read was answered, by the daemon nearly always.
    assert_eq!(a["malformed"], 0, "{a}");
    let (answered, messages) = (a["answered"].as_u64().unwrap(), a["messages"].as_u64().unwrap());
    assert!(messages - answered <= messages / 20 + 3, "{a}");
}

/// A second sender on the adapter's port, spoofing EgmRobot messages with joint 1 at 90°
/// at 1 kHz during a robot session (issue 43's probe: it turned axis 1 by -20.7° in 4 s):
/// every spoofed datagram dropped unread and counted, none answered, and the robot's own
/// session as without it: no stop, replies on time, axis 1 where the twist leaves it.
#[test]
fn a_stranger_spoofing_joints_neither_moves_the_arm_nor_is_answered() {
    use prost::Message as _;
    let _serial = crate::common::interface_timing();
    let prefix = unique_prefix("egmspoof");
    let _g = PrefixGuard(prefix.clone());
    let daemon = Daemon::spawn(&prefix, &["--mode", "triggered"]);
    let listen = format!("127.0.0.1:{}", free_udp_port());
    let adapter = adapter(&prefix, &listen);
    let send = send_twist(&prefix, "0.03,0,0,0,0,0", "2.5");
    let emu = spawn(
        "emulate",
        &[
            "emulate",
            "egm",
            "--target",
            &listen,
            "--duration",
            "3",
            "--fifo-priority",
            "60",
        ],
    );
    // The robot's session is open before the stranger starts (its first message reads).
    std::thread::sleep(Duration::from_millis(300));
    let start = *servoloop::config::Config::default_irb1400().sim_initial();
    let mut spoofed: Vec<f64> = (0..6).map(|i| start[i].to_degrees()).collect();
    spoofed[0] = 90.0;
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_nonblocking(true).unwrap();
    let (mut sent, mut replies, mut buf) = (0u64, 0u64, [0u8; 2048]);
    let t0 = std::time::Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        let m = servoloop::tools::emulate::egm::robot_message(sent as u32 + 1, 0, &spoofed);
        if sock.send_to(&m.encode_to_vec(), &listen).is_ok() {
            sent += 1;
        }
        while sock.recv_from(&mut buf).is_ok() {
            replies += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let e = json(&emu.wait(Duration::from_secs(20)));
    while sock.recv_from(&mut buf).is_ok() {
        replies += 1;
    }
    let _ = send.stop(Duration::from_secs(5));
    let a = json(&adapter.stop(Duration::from_secs(5)));
    drop(daemon);
    assert!(sent > 500, "the stranger sent {sent}");
    assert_eq!(replies, 0, "the stranger was answered: {a}");
    // Loopback UDP loses nothing unless the adapter's receive buffer overflows (212 kB,
    // about 1,300 of these): every spoofed datagram is counted.
    assert_eq!(a["strangers"].as_u64().unwrap(), sent, "{a}");
    assert_eq!(a["sessions"], 1, "{a}");
    assert_eq!(e["stops"], 0, "{e}");
    let (cycles, on_time) = (
        e["cycles"].as_u64().unwrap(),
        e["replies_on_time"].as_u64().unwrap(),
    );
    // The same bound as without a stranger (the test above).
    assert!(cycles - on_time <= cycles / 20 + 3, "{e}");
    // Only the robot's messages were read: at most one per cycle.
    assert!(a["messages"].as_u64().unwrap() <= cycles, "{a} {e}");
    // A +x twist of 0.03 m/s leaves axis 1 within a few degrees (the spoofed joints
    // turned it by 20.7° in 4 s); 3° is that margin, the arm itself moved by the twist.
    let d1 = (e["final_deg"][0].as_f64().unwrap() - start[0].to_degrees()).abs();
    assert!(d1 < 3.0, "axis 1 turned {d1}°: {e}");
}

/// A joint state the daemon would refuse (axis 1 at 200°, beyond the IRB 1400's ±170°),
/// 500 a second: each answered at once without motion, none waiting for the daemon's
/// answer (issue 43's probe: each cost the full answer timeout, and the robot stopped).
#[test]
fn a_joint_state_the_daemon_would_refuse_is_answered_at_once_without_motion() {
    use prost::Message as _;
    let _serial = crate::common::interface_timing();
    let prefix = unique_prefix("egmrefuse");
    let _g = PrefixGuard(prefix.clone());
    let daemon = Daemon::spawn(&prefix, &["--mode", "triggered"]);
    let listen = format!("127.0.0.1:{}", free_udp_port());
    let adapter = spawn("egm", &["egm", "--iceoryx-prefix", &prefix, "--listen", &listen]);
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
    let q = [200.0, 0.0, 0.0, 0.0, 30.0, 0.0];
    let mut buf = [0u8; 2048];
    let mut zero_speed = 0;
    // The adapter binds after it starts: the first messages may find no one.
    let mut seqno = 0u32;
    while zero_speed == 0 && seqno < 100 {
        seqno += 1;
        let m = servoloop::tools::emulate::egm::robot_message(seqno, 0, &q);
        sock.send_to(&m.encode_to_vec(), &listen).unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        if sock.recv_from(&mut buf).is_ok() {
            zero_speed += 1;
        }
    }
    sock.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
    for _ in 0..500 {
        seqno += 1;
        let m = servoloop::tools::emulate::egm::robot_message(seqno, 0, &q);
        sock.send_to(&m.encode_to_vec(), &listen).unwrap();
        let (n, _) = sock.recv_from(&mut buf).expect("a reply to every message");
        let r = servoloop::adapters::egm::wire::EgmSensor::decode(&buf[..n]).unwrap();
        let speed = r.speed_ref.unwrap().joints.unwrap().joints;
        assert!(speed.iter().all(|v| *v == 0.0), "{speed:?}");
        zero_speed += 1;
        std::thread::sleep(Duration::from_millis(2));
    }
    // A reply that came after the first loop's 50 ms (a loaded machine) was read in the
    // second as another's: the last replies are still queued. Every reply counts once.
    sock.set_read_timeout(Some(Duration::from_millis(300))).unwrap();
    while let Ok((n, _)) = sock.recv_from(&mut buf) {
        let r = servoloop::adapters::egm::wire::EgmSensor::decode(&buf[..n]).unwrap();
        assert!(
            r.speed_ref
                .unwrap()
                .joints
                .unwrap()
                .joints
                .iter()
                .all(|v| *v == 0.0)
        );
        zero_speed += 1;
    }
    let a = json(&adapter.stop(Duration::from_secs(5)));
    drop(daemon);
    assert_eq!(a["refused"].as_u64().unwrap(), zero_speed, "{a}");
    // Not one waited for the daemon: neither answered nor timed out.
    assert_eq!(a["answered"], 0, "{a}");
    assert_eq!(a["unanswered"], 0, "{a}");
}

/// EGM's communication timeout: with the adapter gone the emulated controller stops once,
/// after `--comm-timeout`, and resumes when an adapter answers again.
#[test]
fn without_replies_the_controller_stops_after_its_timeout_and_resumes_with_a_new_adapter() {
    let _serial = crate::common::interface_timing();
    let prefix = unique_prefix("egmto");
    let _g = PrefixGuard(prefix.clone());
    let daemon = Daemon::spawn(&prefix, &[]);
    let port = free_udp_port();
    let listen = format!("127.0.0.1:{port}");
    let args = ["egm", "--iceoryx-prefix", &prefix, "--listen", &listen];
    let adapter = spawn("egm", &args);
    let emu = spawn(
        "emulate",
        &[
            "emulate",
            "egm",
            "--target",
            &listen,
            "--duration",
            "3",
            "--comm-timeout",
            "0.3",
        ],
    );
    std::thread::sleep(Duration::from_millis(800));
    let _ = adapter.stop(Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(800));
    let again = spawn("egm", &args);
    let e = json(&emu.wait(Duration::from_secs(20)));
    let _ = again.stop(Duration::from_secs(5));
    drop(daemon);
    assert_eq!(e["comm_timeouts"], 1, "{e}");
    assert_eq!(e["stops"], 1, "{e}");
    // About 0.8 s without replies (200 cycles), and replies before and after it.
    let missing = e["missing_replies"].as_u64().unwrap();
    assert!((150..=260).contains(&missing), "{e}");
    let on_time = e["replies_on_time"].as_u64().unwrap();
    assert!(on_time >= 400, "resumed after the restart: {e}");
}

/// `bench --interface egm` measures the adapter beside its parts in one run: every row
/// there, the ratios computed from them.
#[test]
fn bench_interface_egm_measures_the_adapter_beside_its_parts() {
    let _serial = crate::common::interface_timing();
    let out = crate::common::servoloop()
        .args(["bench", "--interface", "egm", "--duration", "0.5", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let p50 = |k: &str| v["round_trips"][k]["p50_ns"].as_u64().unwrap();
    for k in ["udp", "daemon_triggered", "egm_round_trip", "egm_in_to_out"] {
        let row = &v["round_trips"][k];
        // 0.5 s at the 4 ms cycle: about 125 round trips; what is asserted is that the
        // path works (enough answers for a median, at most one in 20 lost).
        let count = row["count"].as_u64().unwrap();
        assert!(count >= 50, "{k}: {row}");
        assert!(v["lost"][k].as_u64().unwrap_or(0) * 20 <= count, "{k}: {v}");
        assert!(
            p50(k) > 0 && p50(k) <= row["p99_ns"].as_u64().unwrap(),
            "{k}: {row}"
        );
    }
    let ratio = v["round_trip_over_parts"].as_f64().unwrap();
    let want = p50("egm_round_trip") as f64 / (p50("udp") + p50("daemon_triggered")) as f64;
    assert!((ratio - want).abs() <= 1e-9 * want, "{ratio} {want}");
    let frac = v["in_to_out_p99_over_cycle"].as_f64().unwrap();
    assert!((frac - v["round_trips"]["egm_in_to_out"]["p99_ns"].as_f64().unwrap() / 4e6).abs() < 1e-12);
}

/// A bad `[egm]` table exits 2 naming the file, the key and the reason.
#[test]
fn a_bad_egm_joint_map_names_its_key() {
    let (code, stderr) =
        crate::common::check_with("[egm]\naxes = [1, 2, 3, 4, 6, 5]\nsigns = [1, 1, -1, 1, 1, 0.5]\n");
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("robot.toml") && stderr.contains("egm.signs[5]") && stderr.contains("1 or -1"),
        "{stderr}"
    );
}
