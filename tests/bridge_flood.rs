//! The bridge under a flood of remote commands (feature `zenoh`), in a test binary of its
//! own: cargo runs test binaries one after another, so this test's idle and flood seconds
//! are measured with no other test's daemons, bridges or benches running beside them (in
//! tests/integration they would be, and the comparison below would measure them).

#[path = "integration/bridge_remote.rs"]
mod bridge_remote;
#[path = "integration/common/mod.rs"]
#[allow(dead_code, unused_imports)]
mod common;

use bridge_remote::{Remote, bridge, counter, eventually, example, free_port};
use common::ipc::{PrefixGuard, unique_prefix};
use common::spawn;
use servoloop::bridge::key;
use servoloop::contract::ServoStatus;
use servoloop::tools::child::Child;
use std::time::{Duration, Instant};

/// 100,000 remote commands in one second, from a sender process: the bridge forwards at
/// most its rate limit (1000 per second, a burst of 100) and counts every other one as
/// rate-limited or (queued behind the flood longer than --max-command-age) stale, and the
/// daemon's missed periods in the flood second are no more than in the worse of two idle
/// seconds (one before, one after) plus `IDLE_NOISE`.
///
/// `IDLE_NOISE` = 16 periods (1.6% of a second's): the largest count of missed periods in
/// an idle second measured on this two-vCPU VM (docs/benchmarks.md, "The Zenoh bridge");
/// without it the comparison would fail on the VM's noise. What it catches: a flood that
/// reaches the daemon's CPU (70 and 35 missed periods in a flood second when the flood
/// still crossed this test process's unpinned Zenoh threads) or starves the loop (most of
/// the 1,000). The layout is the one docs/realtime.md gives for a host that takes remote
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
    // The sender connects to the bridge itself, on an endpoint of its own: the flood then
    // crosses only the CPUs given to the bridge and the sender, not this test process's
    // (unpinned) Zenoh threads.
    let flood_port = free_port();
    let flood_endpoint = format!("tcp/127.0.0.1:{flood_port}");
    let _b = bridge(
        &prefix,
        &remote,
        &[
            "--robot",
            "arm",
            "--accept-commands",
            "--cpu",
            &other,
            "--listen",
            &flood_endpoint,
        ],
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
        &flood_endpoint,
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
    const IDLE_NOISE: u64 = 16;
    assert!(
        flood <= idle + IDLE_NOISE,
        "missed periods: {flood} in the flood, {idle} idle"
    );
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
    let ignored = counter(&stats, "commands_ignored");
    let malformed = counter(&stats, "commands_malformed");
    let allowed = 1000.0 * (sent_in.as_secs_f64() + 0.1) + 100.0;
    eprintln!(
        "flood: {arrived} arrived, {forwarded} forwarded, {limited} rate-limited, {stale} stale, \
         {ignored} ignored, {malformed} malformed"
    );
    // The sender's machine decides how much of the 100,000 arrives (49,000-62,000 on
    // two-vCPU VMs); the rule is the same whatever does. Fewer than four times what the
    // limit lets through would not test it.
    if (arrived as f64) < 4.0 * allowed {
        eprintln!(
            "SKIPPED the rate-limit checks: only {arrived} commands arrived, fewer than 4x the \
             {allowed} the limit allows: this machine's sender cannot flood the bridge"
        );
        return;
    }
    assert!(
        forwarded as f64 <= allowed,
        "{forwarded} forwarded, {allowed} allowed"
    );
    // How many get through depends on how far the bridge falls behind (a command queued
    // longer than the age limit is stale by design), so no lower bound: what is asserted is
    // the limit and that every command that arrived has exactly one outcome.
    assert_eq!(
        forwarded + limited + stale + ignored + malformed,
        arrived,
        "every command that arrived is counted in exactly one outcome"
    );
}
