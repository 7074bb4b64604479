//! `servoloop egm` and `servoloop emulate egm` through the real binaries and a real
//! daemon (feature `egm`): the emulated controller at EGM's 4 ms cycle, the adapter, the
//! daemon at 1 kHz, a twist from `send`. The wire format is checked independently in the
//! Python suite (clients/python/tests/test_egm.py, Google's protobuf).

use crate::common::ipc::{Daemon, PrefixGuard, unique_prefix};
use crate::common::{free_udp_port, json_line as json, spawn};
use std::time::Duration;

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
    let adapter = spawn(
        "egm",
        &[
            "egm",
            "--iceoryx-prefix",
            &prefix,
            "--listen",
            &listen,
            "--fifo-priority",
            "70",
        ],
    );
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
