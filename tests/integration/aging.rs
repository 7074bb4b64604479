//! Accelerated aging of the daemon: thousands of histogram intervals (`--summary-interval
//! 0.002`, histograms on, a live simulator) in seconds. Memory stays flat, the telemetry
//! thread's CPU per interval stays flat, and the interval log reads back with every
//! interval and every sample. `SERVOLOOP_AGING_SECONDS` sets the length (the test: 6 s,
//! about 2,000 intervals; `scripts/aging.sh`: 25 s, over 10,000, and prints the figures).

use crate::common::ipc::{PrefixGuard, unique_prefix};
use crate::common::spawn;
use servoloop::histograms::log::{hgrm_counts, read_interval_log};
use servoloop::ipc::{ClientPorts, receive_newest};
use std::time::{Duration, Instant};

/// RSS of a process (bytes).
fn rss(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .unwrap()
        .trim()
        .trim_end_matches(" kB")
        .trim()
        .parse()
        .unwrap();
    kb * 1024
}

/// The thread called `name` of `pid`, and its CPU time so far (ns, from schedstat).
fn thread_cpu_ns(pid: u32, name: &str) -> Option<u64> {
    for e in std::fs::read_dir(format!("/proc/{pid}/task")).ok()?.flatten() {
        let comm = std::fs::read_to_string(e.path().join("comm")).ok()?;
        if comm.trim() == name {
            let s = std::fs::read_to_string(e.path().join("schedstat")).ok()?;
            return s.split_whitespace().next()?.parse().ok();
        }
    }
    None
}

/// Interval-log entries written so far (one line per histogram and interval).
fn intervals_written(log: &std::path::Path) -> usize {
    std::fs::read_to_string(log)
        .map(|t| t.lines().filter(|l| l.starts_with("Tag=wake,")).count())
        .unwrap_or(0)
}

#[test]
fn thousands_of_intervals_keep_memory_and_cpu_flat() {
    let seconds: f64 = std::env::var("SERVOLOOP_AGING_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(6.0);
    let prefix = unique_prefix("aging");
    let _g = PrefixGuard(prefix.clone());
    let dir = std::env::temp_dir().join(format!("servoloop-aging-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let dir_s = dir.display().to_string();
    let duration = format!("{seconds}");
    let daemon = spawn(
        "daemon",
        &[
            "run",
            "--iceoryx-prefix",
            &prefix,
            "--summary-interval",
            "0.002",
            "--histogram-dir",
            &dir_s,
            "--duration",
            &duration,
        ],
    );
    let _sim = spawn("sim", &["sim", "--iceoryx-prefix", &prefix]);
    let pid = daemon.id();
    let ports = ClientPorts::new("test-aging", "irb1400", Some(&prefix)).unwrap();
    let status = ports.status_subscriber().unwrap();
    let log = dir.join("servoloop.hlog");
    // (elapsed s, rss, telemetry cpu ns, intervals written)
    let mut samples: Vec<(f64, u64, u64, usize)> = Vec::new();
    let mut last_ticks = 0;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs_f64(seconds - 0.3) {
        std::thread::sleep(Duration::from_millis(250));
        if let (Some(st), _) = receive_newest(&status) {
            last_ticks = st.ticks;
        }
        if let Some(cpu) = thread_cpu_ns(pid, "servoloop-telem") {
            samples.push((
                start.elapsed().as_secs_f64(),
                rss(pid),
                cpu,
                intervals_written(&log),
            ));
        }
    }
    let out = daemon.wait(Duration::from_secs(30));
    assert_eq!(out.code, Some(0), "{}", out.stderr);

    // Memory: flat after a 2 s warm-up, within 2 MB.
    let steady: Vec<u64> = samples.iter().filter(|s| s.0 > 2.0).map(|s| s.1).collect();
    let (lo, hi) = (*steady.iter().min().unwrap(), *steady.iter().max().unwrap());
    // CPU per interval, between consecutive samples (~125 intervals each): its lower
    // quartile over the first 40% of the intervals (after the first tenth, a warm-up)
    // against the last 40%. Contention from other processes only ever adds CPU time
    // per interval (cold caches, migrations: under two busy threads a one-second mean
    // moved by 1.55x with no growth), so the lower quartile is what a cost that grows
    // with the intervals written would move, and the noise does not.
    let total = samples.last().unwrap().3;
    let window = total * 2 / 5;
    let rates: Vec<(usize, f64)> = samples
        .windows(2)
        .filter(|w| w[1].3 > w[0].3)
        .map(|w| (w[1].3, (w[1].2 - w[0].2) as f64 / (w[1].3 - w[0].3) as f64))
        .collect();
    let lower_quartile = |from: usize, to: usize| -> f64 {
        let mut v: Vec<f64> = rates
            .iter()
            .filter(|r| r.0 > from && r.0 <= to)
            .map(|r| r.1)
            .collect();
        assert!(
            v.len() >= 3,
            "{} samples of CPU per interval in ({from}, {to}]",
            v.len()
        );
        v.sort_by(f64::total_cmp);
        v[v.len() / 4]
    };
    let first = lower_quartile(total / 10, total / 10 + window);
    let last = lower_quartile(total - window, total);
    eprintln!(
        "aging: {seconds} s, {total} intervals, RSS after warm-up {:.1}..{:.1} MB (spread {:.2} MB), \
         telemetry CPU per interval (lower quartile) first {window}: {:.1} us, last {window}: {:.1} us (ratio {:.2})",
        lo as f64 / 1e6,
        hi as f64 / 1e6,
        (hi - lo) as f64 / 1e6,
        first / 1e3,
        last / 1e3,
        last / first
    );
    assert!(
        total as f64 > 0.8 * seconds / 0.002,
        "{total} intervals in {seconds} s"
    );
    assert!(hi - lo <= 2 << 20, "RSS grew from {lo} to {hi} bytes");
    assert!(
        last / first < 1.5 && first / last < 1.5,
        "CPU per interval {first} ns then {last} ns"
    );

    // The log reads back with every interval, and every sample: the tick histogram's
    // counts over all intervals add up to the daemon's ticks (its final summary).
    let entries = read_interval_log(&std::fs::read(&log).unwrap()).unwrap();
    let ticks: Vec<u64> = entries
        .iter()
        .filter(|e| e.0 == "tick")
        .map(|e| e.2.len())
        .collect();
    assert!(
        ticks.len() >= total,
        "{} intervals read back, {total} seen written",
        ticks.len()
    );
    // Every interval's samples are in the log: they add up to the cumulative histogram
    // the daemon wrote at exit (tick.hgrm), and to at least the ticks of the last status
    // seen while it ran.
    let (hgrm_total, _) = hgrm_counts(&std::fs::read_to_string(dir.join("tick.hgrm")).unwrap()).unwrap();
    let logged: u64 = ticks.iter().sum();
    assert_eq!(logged, hgrm_total);
    assert!(
        logged >= last_ticks && last_ticks > 0,
        "{logged} logged, {last_ticks} in the last status"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
