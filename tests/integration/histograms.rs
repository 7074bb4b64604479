//! Histogram files and the tools around them: `.hgrm` and interval logs parse back to the
//! counts recorded, the daemon's files agree with its status, round trips are matched by
//! `joint_state_seq` when samples are dropped, `servoloop stats` and `servoloop bench`.

use crate::common::ipc::{Client, Daemon, PrefixGuard, unique_prefix};
use servoloop::histograms::latency::{LATENCY_NAMES, LatencySet, new_histogram};
use servoloop::histograms::log::{
    DEFAULT_LOG_MAX_BYTES, HistogramFiles, INTERVAL_LOG, INTERVAL_LOG_ROTATED, hgrm_counts,
    read_interval_log, write_hgrm,
};
use servoloop::tools::sim::RoundTrip;
use std::time::Duration;

use crate::common::TempDir;

#[test]
fn hgrm_and_interval_log_parse_back_to_the_same_counts() {
    let dir = TempDir::new("hist");
    let mut a = new_histogram();
    let mut b = new_histogram();
    for i in 0..10_000u64 {
        a.record(1_000 + i * 37 % 50_000).unwrap();
        if i % 3 == 0 {
            b.record(20_000 + i).unwrap();
        }
    }
    let mut text = Vec::new();
    write_hgrm(&mut text, &a, 1000.0).unwrap();
    let text = String::from_utf8(text).unwrap();
    assert_eq!(hgrm_counts(&text), Some((10_000, 10_000)));
    // Two intervals appended to a log, the histograms swapped in the second.
    let mut files = HistogramFiles::create(&dir.0, &LATENCY_NAMES, DEFAULT_LOG_MAX_BYTES).unwrap();
    let mut set = LatencySet::default();
    set.hist[0] = a.clone();
    set.hist[1] = b.clone();
    files
        .append(&set, Duration::from_secs(0), Duration::from_secs(1))
        .unwrap();
    set.hist[0] = b.clone();
    set.hist[1] = a.clone();
    files
        .append(&set, Duration::from_secs(1), Duration::from_secs(1))
        .unwrap();
    let back = read_interval_log(&std::fs::read(dir.0.join(INTERVAL_LOG)).unwrap()).unwrap();
    // One entry per histogram (LATENCY_NAMES, six since contract version 3) and interval.
    assert_eq!(back.len(), 2 * LATENCY_NAMES.len());
    let counts: Vec<(String, u64, u64)> = back
        .iter()
        .map(|(t, s, h)| (t.clone(), s.as_secs(), h.len()))
        .collect();
    assert_eq!(
        counts,
        [
            ("wake".into(), 0, 10_000),
            ("compute".into(), 0, b.len()),
            ("tick".into(), 0, 0),
            ("input_age".into(), 0, 0),
            ("prediction_error".into(), 0, 0),
            ("spin".into(), 0, 0),
            ("wake".into(), 1, b.len()),
            ("compute".into(), 1, 10_000),
            ("tick".into(), 1, 0),
            ("input_age".into(), 1, 0),
            ("prediction_error".into(), 1, 0),
            ("spin".into(), 1, 0),
        ]
    );
    // The values survive too, not only the counts.
    assert_eq!(back[0].2.value_at_quantile(0.99), a.value_at_quantile(0.99));
}

/// The interval log is rotated at its cap: the disk holds at most two logs, every entry of
/// each readable, and no interval is split between them.
#[test]
fn interval_log_rotates_at_its_cap() {
    let dir = TempDir::new("rotate");
    let cap = 20_000;
    let mut files = HistogramFiles::create(&dir.0, &LATENCY_NAMES, cap).unwrap();
    let mut set = LatencySet::default();
    for k in 0..300u64 {
        set.record(0, 1000 + k);
        files
            .append(&set, Duration::from_millis(k), Duration::from_millis(1))
            .unwrap();
    }
    assert!(files.rotations >= 2, "{} rotations", files.rotations);
    for name in [INTERVAL_LOG, INTERVAL_LOG_ROTATED] {
        let bytes = std::fs::read(dir.0.join(name)).unwrap();
        // A log is closed at the first append past the cap: at most one entry over it.
        assert!(bytes.len() < 2 * cap as usize, "{name}: {} bytes", bytes.len());
        let entries = read_interval_log(&bytes).unwrap();
        assert!(
            !entries.is_empty() && entries.len().is_multiple_of(LATENCY_NAMES.len()),
            "{name}"
        );
    }
    let names: Vec<_> = std::fs::read_dir(&dir.0)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

/// A real daemon with --histogram-dir: its files agree with each other and with its final
/// status, exactly (they are the same samples).
#[test]
fn daemon_histogram_files_agree_with_its_status() {
    let dir = TempDir::new("daemonhist");
    let prefix = unique_prefix("hist");
    let _g = PrefixGuard(prefix.clone());
    let d = Daemon::spawn(
        &prefix,
        &[
            "--histogram-dir",
            dir.0.to_str().unwrap(),
            "--summary-interval",
            "0.3",
            "--duration",
            "1.5",
        ],
    );
    let mut c = Client::new(&prefix, "test-client");
    c.q = servoloop::kinematics::joint_vec(&[0.3, 0.2, -0.3, 0.4, 0.9, 0.2]);
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(3) {
        c.publish_joint_state();
        c.poll();
        if c.last_rates
            .is_some_and(|r| r.flags & servoloop::contract::FLAG_FINAL != 0)
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let (code, stderr) = d.wait(Duration::from_secs(10));
    assert_eq!(code, Some(0), "{stderr}");
    c.poll();
    let status = c.last_status.expect("final status");
    let log = read_interval_log(&std::fs::read(dir.0.join("servoloop.hlog")).unwrap()).unwrap();
    for (i, name) in servoloop::histograms::latency::LATENCY_NAMES.iter().enumerate() {
        let text = std::fs::read_to_string(dir.0.join(format!("{name}.hgrm"))).unwrap();
        let (total, last_row) = hgrm_counts(&text).unwrap();
        assert_eq!(total, last_row, "{name}");
        let from_log: u64 = log
            .iter()
            .filter(|(t, _, _)| t == name)
            .map(|(_, _, h)| h.len())
            .sum();
        assert_eq!(from_log, total, "{name}: interval log vs .hgrm");
        assert_eq!(total, status.latency[i].count, "{name}: files vs status");
    }
    assert!(
        log.iter().filter(|(t, _, _)| t == "tick").count() >= 3,
        "several intervals"
    );
    assert!(status.latency[2].count > 1000);
}

/// Matching answers to samples by joint_state_seq: dropped samples, dropped answers,
/// repeated answers and answers to unknown samples never pair wrongly.
#[test]
fn round_trip_matching_survives_dropped_samples() {
    let mut m = RoundTrip::new(8);
    for seq in 1..=20u64 {
        m.sent(seq, seq * 1000);
    }
    // Samples 1..12 fell out of the window (overwritten): no pair.
    assert_eq!(m.answered(3, 99_000), None);
    // An answer to sample 15, arriving at 15_250: 250 ns.
    assert_eq!(m.answered(15, 15_250), Some(250));
    // Answered again (a faster daemon): counted once.
    assert_eq!(m.answered(15, 16_000), None);
    // Sample 16's answer was dropped; 17's arrives: it pairs with 17, not 16.
    assert_eq!(m.answered(17, 17_400), Some(400));
    // Never sent, and seq 0 (no sample yet).
    assert_eq!(m.answered(25, 30_000), None);
    assert_eq!(m.answered(0, 30_000), None);
}

/// The controller's tally: counted from the first answered sample; an answer after the
/// next sample was sent is late, a sample no answer named is never answered, and the last
/// sample sent is left out while its answer may still be on its way.
#[test]
fn the_answer_tally_counts_in_time_late_and_never_answered_samples() {
    use servoloop::tools::sim::AnswerTally;
    let mut m = RoundTrip::new(64);
    m.sent(1, 1000); // before the servo's first tick: never answered, not counted
    m.sent(2, 2000);
    assert!(m.answered(2, 2100).is_some()); // in time
    m.sent(3, 3000);
    m.sent(4, 4000);
    assert!(m.answered(3, 4100).is_some()); // after 4 was sent: late
    assert!(m.answered(4, 4200).is_some()); // in time
    m.sent(5, 5000); // never answered
    m.sent(6, 6000);
    assert!(m.answered(6, 6100).is_some());
    m.sent(7, 7000); // the last one, unanswered: left out
    let t = m.tally();
    assert_eq!(
        t,
        AnswerTally {
            counted: 5,
            in_time: 3,
            late: 1,
            never: 1
        }
    );
    assert!(m.answered(7, 7100).is_some());
    assert_eq!((m.tally().counted, m.tally().in_time), (6, 4));
}

/// `servoloop stats --once --json` from another process shows the daemon's counters.
#[test]
fn stats_shows_a_running_daemon() {
    let prefix = unique_prefix("stats");
    let _g = PrefixGuard(prefix.clone());
    let _d = Daemon::spawn(&prefix, &[]);
    let mut c = Client::new(&prefix, "test-client");
    c.q = servoloop::kinematics::joint_vec(&[0.3, 0.2, -0.3, 0.4, 0.9, 0.2]);
    // A status that counts more than 100 ticks has been published (the status comes every
    // 20 ms, so the rates alone would say nothing of it): `stats` reads that one or a
    // newer one.
    c.pump_until(
        Duration::from_secs(10),
        "a status after 100 ticks",
        |_| {},
        |_, s| s.is_some_and(|s| s.ticks > 100),
    );
    let seen = c.last_status.unwrap().ticks;
    let out = crate::common::servoloop()
        .args(["stats", "--once", "--json", "--iceoryx-prefix", &prefix])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ticks = v["ticks"].as_u64().unwrap();
    assert!(
        ticks >= seen,
        "stats showed {ticks} ticks, an older status than the {seen} already seen"
    );
    for name in ["wake", "compute", "tick", "input_age"] {
        assert!(v["latency"][name]["count"].as_u64().is_some(), "{name}");
    }
    let text = crate::common::servoloop()
        .args(["stats", "--once", "--iceoryx-prefix", &prefix])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&text.stdout).contains("missed periods"));
}

/// `servoloop bench --json` with `--arms 2 --all-modes`: every metric and
/// baseline, the ratios at every percentile, the counts from both sides, each arm, each
/// mode, and the files.
#[test]
fn bench_json_has_every_metric_baseline_count_and_arm() {
    let dir = TempDir::new("bench");
    let out = crate::common::servoloop()
        .args([
            "bench",
            "--duration",
            "0.6",
            "--arms",
            "2",
            "--all-modes",
            "--json",
            "--out",
            dir.0.to_str().unwrap(),
        ])
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let keys = |section: &str, want: &[&str]| {
        for k in want {
            let row = &v[section][k];
            for field in ["count", "p50_ns", "p99_ns", "p999_ns", "max_ns"] {
                assert!(row[field].as_u64().is_some(), "{section}.{k}.{field}");
            }
            assert!(row["count"].as_u64().unwrap() > 0, "{section}.{k} has samples");
        }
    };
    keys("metrics", &["wake", "compute", "tick", "input_age", "round_trip"]);
    keys("baselines", &["timer", "iceoryx2_pingpong", "udp_pingpong"]);
    for m in ["wake", "round_trip"] {
        for q in ["p50", "p99", "p999", "max"] {
            assert!(v["ratios"][m][q].as_f64().unwrap() > 0.0, "ratio {m} {q}");
        }
    }
    // What the controller felt, from both sides (contract v8 for the daemon's).
    let tally = |a: &serde_json::Value| {
        let n = |k: &str| a[k].as_u64().unwrap();
        assert!(n("counted") > 0, "{a}");
        assert_eq!(n("in_time") + n("late") + n("never"), n("counted"), "{a}");
    };
    tally(&v["answers"]);
    assert!(v["daemon_answers"]["answered"].as_u64().unwrap() > 0);
    // No `--load` (the load itself is tested in `tools::bench::load`: six seconds of busy
    // threads on every CPU would load every other test running beside this one).
    assert_eq!(v["load_threads"].as_u64(), Some(0));
    // `--arms 2`: two daemons and simulators at once, each with its own counts.
    let arms = v["arms"].as_array().unwrap();
    assert_eq!(arms.len(), 2);
    for (i, a) in arms.iter().enumerate() {
        assert_eq!(a["robot"], format!("arm{}", i + 1));
        assert!(a["round_trip"]["count"].as_u64().unwrap() > 0, "{a}");
        assert!(a["p50_ratio"].as_f64().unwrap() > 0.0);
        tally(&a["answers"]);
        assert!(dir.0.join(format!("arm{}/sim/round_trip.hgrm", i + 1)).exists());
    }
    // `--all-modes`: the four modes, each against its floor of this run.
    let modes: Vec<_> = v["modes"].as_array().unwrap().iter().collect();
    let names: Vec<_> = modes.iter().map(|m| m["mode"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        ["clocked (phase-locked)", "triggered", "predictive", "polling"]
    );
    for m in modes {
        assert!(m["round_trip"]["count"].as_u64().unwrap() > 0, "{m}");
        assert!(m["p99_ratio"].as_f64().unwrap() > 0.0, "{m}");
        tally(&m["answers"]);
    }
    for f in v["files"].as_array().unwrap() {
        assert!(std::path::Path::new(f.as_str().unwrap()).exists(), "{f}");
    }
    let svg = std::fs::read_to_string(dir.0.join("latency.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.matches("<polyline").count() >= 4);
}
