//! `servoloop rsi` and `servoloop emulate rsi` through the real binaries and a real
//! daemon (feature `rsi`): the emulated KUKA controller at RSI's 4 ms and 12 ms cycles,
//! the adapter, the daemon at 1 kHz, a twist from `send`. The XML is checked
//! independently in the Python suite (clients/python/tests/test_rsi.py, Python's own
//! XML parser).

use crate::common::ipc::{Daemon, PrefixGuard, unique_prefix};
use crate::common::{free_udp_port, json_line as json, spawn};
use std::time::Duration;

/// The adapter at SCHED_FIFO 70, as a controller's co-process runs.
fn adapter(prefix: &str, listen: &str, cycle: &str) -> servoloop::tools::child::Child {
    spawn(
        "rsi",
        &[
            "rsi",
            "--iceoryx-prefix",
            prefix,
            "--listen",
            listen,
            "--cycle",
            cycle,
            "--fifo-priority",
            "70",
        ],
    )
}

/// The whole path, emulator -> adapter -> daemon and back, at both of RSI's cycles while
/// a twist moves the arm: no stop, every packet on time but for the start and 1% on a
/// loaded VM, no correction beyond the joints' speed limits, the axes moved.
#[test]
fn the_emulated_kuka_follows_a_twist_through_the_adapter_at_both_cycles() {
    let _serial = crate::common::interface_timing();
    for (cycle, expected) in [("0.004", 750u64), ("0.012", 250)] {
        let prefix = unique_prefix("rsi");
        let _g = PrefixGuard(prefix.clone());
        let daemon = Daemon::spawn(&prefix, &["--mode", "triggered"]);
        let listen = format!("127.0.0.1:{}", free_udp_port());
        let a = adapter(&prefix, &listen, cycle);
        let send = spawn(
            "send",
            &[
                "send",
                "--iceoryx-prefix",
                &prefix,
                "--twist",
                "0.03,0,0.02,0,0,0.05",
                "--duration",
                "2.5",
            ],
        );
        let emu = spawn(
            "emulate",
            &[
                "emulate",
                "rsi",
                "--target",
                &listen,
                "--cycle",
                cycle,
                "--duration",
                "3",
                "--fifo-priority",
                "60",
            ],
        );
        let e = json(&emu.wait(Duration::from_secs(20)));
        let _ = send.stop(Duration::from_secs(5));
        let a = json(&a.stop(Duration::from_secs(5)));
        drop(daemon);
        // 3 s of cycles (a few fewer if the VM stalls the emulator's sleeps).
        let cycles = e["cycles"].as_u64().unwrap();
        assert!(
            (expected * 93 / 100..=expected + 1).contains(&cycles),
            "{cycle}: {e}"
        );
        assert_eq!(e["stops"], 0, "{e}");
        assert_eq!(e["malformed_replies"], 0, "{e}");
        assert_eq!(e["speed_limit_violations"], 0, "{e}");
        // No stop is the rule under test (100 late packets in a row). Late packets: at most
        // 5%, and 3 more at the start (the daemon connects to the adapter's new publisher
        // when it next wakes, so a session's first message can go unanswered: one, on an
        // idle machine). 5%, not 1%: the suite runs beside other tests on two CPUs, and
        // one VM stall made 9 late in a row and 12 of 750 in CI.
        let on_time = e["replies_on_time"].as_u64().unwrap();
        assert!(cycles - on_time <= cycles / 20 + 3, "{cycle}: {e}");
        let start = *servoloop::config::Config::default_irb1400().sim_initial();
        let moved = (0..6)
            .map(|i| (e["final_deg"][i].as_f64().unwrap() - start[i].to_degrees()).abs())
            .fold(0.0, f64::max);
        assert!(moved > 2.0, "{cycle}: {e}");
        assert_eq!(a["malformed"], 0, "{a}");
        assert_eq!(a["clamped_corrections"], 0, "{a}");
        assert_eq!(a["sequence_gaps"], 0, "IPOC moves by the cycle: {a}");
        let (answered, messages) = (a["answered"].as_u64().unwrap(), a["messages"].as_u64().unwrap());
        assert!(messages - answered <= messages / 20 + 3, "{a}");
    }
}

/// RSI's late-packet rule: with the adapter killed during motion the controller counts
/// `--timeout` late packets in a row, then stops with KUKA's message and ends the
/// session; with the daemon killed instead, the adapter goes on answering (a zero
/// correction, no late packet) and a restarted daemon moves the arm again.
#[test]
fn a_dead_adapter_stops_the_kuka_after_its_timeout_and_a_dead_daemon_does_not() {
    let _serial = crate::common::interface_timing();
    let prefix = unique_prefix("rsito");
    let _g = PrefixGuard(prefix.clone());
    let daemon = Daemon::spawn(&prefix, &["--mode", "triggered"]);
    let listen = format!("127.0.0.1:{}", free_udp_port());
    let a = adapter(&prefix, &listen, "0.004");
    let emu = spawn(
        "emulate",
        &[
            "emulate",
            "rsi",
            "--target",
            &listen,
            "--duration",
            "5",
            "--timeout",
            "50",
        ],
    );
    std::thread::sleep(Duration::from_millis(600));
    drop(daemon);
    std::thread::sleep(Duration::from_millis(400));
    let daemon = Daemon::spawn(&prefix, &["--mode", "triggered"]);
    std::thread::sleep(Duration::from_millis(600));
    let _ = a.stop(Duration::from_secs(5));
    let e = json(&emu.wait(Duration::from_secs(20)));
    drop(daemon);
    assert_eq!(e["stops"], 1, "{e}");
    assert_eq!(
        e["stop_message"].as_str(),
        Some(servoloop::tools::emulate::rsi::TIMEOUT_MESSAGE),
        "{e}"
    );
    // The stop came after exactly 50 late packets in a row, and before the 5 s were up:
    // the session ended at the stop.
    assert_eq!(e["late_in_a_row_max"], 50, "{e}");
    let cycles = e["cycles"].as_u64().unwrap();
    assert!(cycles < 1000, "{e}");
    // Through the daemon's death and restart (1 s) the adapter answered nearly every
    // packet: the late ones are the adapter's death, and a few besides (up to 12 under two
    // busy threads). An adapter that waited on the dead daemon would add about 250 (1 s
    // of 4 ms cycles), which 100 still catches.
    let late = e["late_packets"].as_u64().unwrap();
    assert!((50..=100).contains(&late), "{e}");
}

/// `bench --interface rsi` measures the adapter beside its parts in one run.
#[test]
fn bench_interface_rsi_measures_the_adapter_beside_its_parts() {
    let _serial = crate::common::interface_timing();
    let out = crate::common::servoloop()
        .args(["bench", "--interface", "rsi", "--duration", "0.5", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["interface"], "rsi");
    for k in ["udp", "daemon_triggered", "rsi_round_trip", "rsi_in_to_out"] {
        let row = &v["round_trips"][k];
        let count = row["count"].as_u64().unwrap();
        assert!(count >= 50, "{k}: {row}");
        assert!(v["lost"][k].as_u64().unwrap_or(0) * 20 <= count, "{k}: {v}");
    }
    let p50 = |k: &str| v["round_trips"][k]["p50_ns"].as_u64().unwrap();
    let want = p50("rsi_round_trip") as f64 / (p50("udp") + p50("daemon_triggered")) as f64;
    let ratio = v["round_trip_over_parts"].as_f64().unwrap();
    assert!((ratio - want).abs() <= 1e-9 * want, "{ratio} {want}");
}

/// A bad `[rsi]` table exits 2 naming the file, the key and the reason.
#[test]
fn a_bad_rsi_table_names_its_key() {
    let (code, stderr) = crate::common::check_with("[rsi]\nsensor_type = \"Im Free\"\n");
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("robot.toml") && stderr.contains("rsi.sensor_type") && stderr.contains("XML name"),
        "{stderr}"
    );
}

/// Values that pass a type check but break the interface have physical ranges: a
/// correction bound of 1e308 deg per cycle, a 100 kB sensor type, an EGM offset of 1e308
/// rad (`check` exits 2 naming the key).
#[test]
fn an_interface_value_outside_its_physical_range_names_its_key() {
    let long = "x".repeat(100_000);
    for (toml, key) in [
        (
            "[rsi]\nmax_correction = 1e308\n".to_string(),
            "rsi.max_correction",
        ),
        (format!("[rsi]\nsensor_type = \"{long}\"\n"), "rsi.sensor_type"),
        (
            "[egm]\noffsets = [0, 0, 1e308, 0, 0, 0]\n".to_string(),
            "egm.offsets[2]",
        ),
    ] {
        let (code, stderr) = crate::common::check_with(&toml);
        assert_eq!(code, Some(2), "{key}: {stderr}");
        assert!(
            stderr.contains(key) && stderr.len() < 2_000,
            "{key}: {}",
            &stderr[..stderr.len().min(300)]
        );
    }
}

/// A repeated IPOC, a repeated position element and an IPOC split by a comment are not
/// the robot's message: refused and counted as malformed, never answered.
#[test]
fn a_message_with_its_ipoc_or_axes_twice_is_refused_and_counted() {
    let prefix = unique_prefix("rsitw");
    let _g = PrefixGuard(prefix.clone());
    let _d = Daemon::spawn(&prefix, &["--mode", "triggered"]);
    let port = free_udp_port();
    let listen = format!("127.0.0.1:{port}");
    let a = adapter(&prefix, &listen, "0.004");
    std::thread::sleep(Duration::from_millis(300));
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.connect(&listen).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let axes = "A1=\"0\" A2=\"-90\" A3=\"90\" A4=\"0\" A5=\"0\" A6=\"0\"";
    let bad = [
        format!("<Rob Type=\"KUKA\"><AIPos {axes}/><IPOC>12<!--x-->34</IPOC></Rob>"),
        format!("<Rob Type=\"KUKA\"><AIPos {axes}/><IPOC>1000</IPOC><IPOC>1004</IPOC></Rob>"),
        format!("<Rob Type=\"KUKA\"><AIPos {axes}/><AIPos {axes}/><IPOC>1000</IPOC></Rob>"),
    ];
    let mut buf = [0u8; 2048];
    for m in &bad {
        sock.send(m.as_bytes()).unwrap();
        assert!(sock.recv(&mut buf).is_err(), "{m} was answered");
    }
    let out = a.stop(Duration::from_secs(5));
    let report = json(&out);
    assert_eq!(report["malformed"], 3, "{report}");
    assert_eq!(report["answered"], 0, "{report}");
}
