//! The flight recorder through the real binary: `demo --record` on every shipped robot
//! (twist, jog and pose commands and an obstacle table the collision damper meets),
//! `replay` identical on this build and the first differing tick named when one
//! configuration value changes; the black box on a fault and on SIGUSR1; the disk bound
//! of a rotated recording.

use super::common::ipc::{PrefixGuard, unique_prefix};
use super::common::{SHIPPED, TempDir, servoloop, spawn};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Twist, jog and pose for `dof` joints, the twist toward a ball 8 cm ahead of the tool
/// (the collision damper holds it off): about 3.3 s.
fn scenario(dof: usize) -> String {
    let jog: Vec<String> = (0..dof)
        .map(|i| if i == 0 { "0.2".into() } else { "0.0".into() })
        .collect();
    format!(
        r#"name = "record"
description = "twist toward a ball, jog, pose"
command_rate_hz = 100.0

[[obstacles]]
name = "ball"
sphere = {{ center = [0.11, 0.0, 0.0], radius = 0.03 }}

[[segments]]
name = "toward_the_ball"
kind = "twist"
duration = 1.0
linear = [0.1, 0.0, 0.0]

[[segments]]
name = "jog"
kind = "jog"
duration = 0.8
velocity = [{}]

[[segments]]
name = "pose"
kind = "pose"
duration = 1.5
offset = [-0.03, 0.02, 0.02]
rotation = [0.0, 0.0, 0.1]
"#,
        jog.join(", ")
    )
}

fn robot_toml(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("config/robots/{name}.toml"))
}

/// `demo --record DIR` of the scenario for `robot`; returns the demo's JSON report.
fn record_demo(robot: &str, dir: &Path) -> serde_json::Value {
    let dof = super::common::shipped(robot).robot().dof();
    let file = dir.join("scenario.toml");
    std::fs::write(&file, scenario(dof)).unwrap();
    let out = servoloop()
        .arg("--config")
        .arg(robot_toml(robot))
        .args(["demo", "--quiet", "--json", "--scenario"])
        .arg(&file)
        .arg("--record")
        .arg(dir.join("rec"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{robot}: demo failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&stdout).unwrap()
}

#[test]
fn every_shipped_robot_replays_its_recorded_demo_bit_for_bit() {
    for robot in SHIPPED {
        let dir = TempDir::new(&format!("rec-{robot}"));
        let report = record_demo(robot, &dir.0);
        let rec = &report["recording"];
        // The demo itself replayed it: identical, every tick.
        let ticks = rec["ticks"].as_u64().unwrap();
        assert_eq!(rec["replay"]["Ok"].as_u64(), Some(ticks), "{robot}: {rec}");
        assert_eq!(rec["records_dropped"], 0, "{robot}");
        // About the scenario's 3.3 s at 1 kHz, from the daemon's first tick.
        assert!(ticks > 3_000, "{robot}: {ticks} ticks");
        // The collision damper acted on the ball the scenario published: the replay went
        // through the obstacle table and the damper, not only free motion.
        let limited = report["status_transitions"]
            .as_array()
            .unwrap()
            .iter()
            .any(|t| t[1] == "COLLISION_LIMITED");
        assert!(
            limited,
            "{robot}: the ball was never met: {}",
            report["status_transitions"]
        );
        // And `replay` on its own says the same, exit 0.
        let out = servoloop().arg("replay").arg(dir.0.join("rec")).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{robot}: {text}");
        assert!(
            text.contains(&format!("identical: {ticks} ticks")),
            "{robot}: {text}"
        );
        assert!(dir.0.join("rec/demo.svg").is_file(), "{robot}: no plot");
    }
}

#[test]
fn a_changed_configuration_value_is_reported_at_the_first_tick_it_changes() {
    let dir = TempDir::new("rec-changed");
    record_demo("ur5e", &dir.0);
    // The pose tracker's gain: it matters only once the pose segment starts (after the
    // twist's 1 s and the jog's 0.8 s), so the ticks before it agree.
    let toml = std::fs::read_to_string(robot_toml("ur5e")).unwrap();
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robots/ur5e.urdf");
    assert!(!toml.contains("[servo.pose]"), "ur5e.toml sets no pose keys");
    let edited = toml.replace(
        "urdf = \"ur5e.urdf\"",
        &format!("urdf = {:?}", urdf.display().to_string()),
    ) + "\n[servo.pose]\ngain_linear = 6.0\n";
    let file = dir.0.join("changed.toml");
    std::fs::write(&file, edited).unwrap();
    let out = servoloop()
        .arg("--config")
        .arg(&file)
        .arg("replay")
        .arg(dir.0.join("rec"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    let first: u64 = text
        .strip_prefix("first difference at tick ")
        .and_then(|t| t.split(':').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        (1_700..2_400).contains(&first),
        "the gain changed the outputs at tick {first}, not at the pose segment's start (about 1800)"
    );
    assert!(text.contains("ticks differ"), "{text}");
}

/// Waits until `dir` holds a file whose name starts with `prefix`, at most `timeout`.
fn wait_for_file(dir: &Path, prefix: &str, count: usize, timeout: Duration) -> Vec<PathBuf> {
    let start = Instant::now();
    loop {
        let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
            .map(|d| {
                d.flatten()
                    .map(|e| e.path())
                    .filter(|p| {
                        p.file_name()
                            .is_some_and(|n| n.to_string_lossy().starts_with(prefix))
                    })
                    .collect()
            })
            .unwrap_or_default();
        found.sort();
        if found.len() >= count || start.elapsed() > timeout {
            return found;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn the_black_box_is_written_when_the_joint_state_goes_stale_and_on_sigusr1() {
    let prefix = unique_prefix("blackbox");
    let _g = PrefixGuard(prefix.clone());
    let dir = TempDir::new("blackbox");
    let bb = dir.0.display().to_string();
    let daemon = spawn(
        "daemon",
        &[
            "run",
            "--iceoryx-prefix",
            &prefix,
            "--black-box-seconds",
            "2",
            "--black-box-dir",
            &bb,
        ],
    );
    let sim = spawn("sim", &["sim", "--iceoryx-prefix", &prefix]);
    std::thread::sleep(Duration::from_secs(3));
    // The controller goes away: STALE_JOINT_STATE after state_timeout, the black box 0.4 s
    // later (a fifth of its 2 s).
    let _ = sim.stop(Duration::from_secs(5));
    let files = wait_for_file(&dir.0, "irb1400blackbox-", 1, Duration::from_secs(5));
    assert_eq!(files.len(), 1, "{files:?}");
    // SIGUSR1: another, at once.
    // SAFETY: kill(2) on the child's pid.
    unsafe { libc::kill(daemon.id() as i32, libc::SIGUSR1) };
    let files = wait_for_file(&dir.0, "irb1400blackbox-", 2, Duration::from_secs(5));
    assert_eq!(files.len(), 2, "{files:?}");
    let out = daemon.stop(Duration::from_secs(10));
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(
        out.stderr.contains("black box written: status STALE_JOINT_STATE"),
        "{}",
        out.stderr
    );
    assert!(
        out.stderr.contains("black box written: SIGUSR1"),
        "{}",
        out.stderr
    );
    let rec = servoloop::recording::read(&files[..1]).unwrap();
    assert!(rec.cut_short.is_empty(), "{:?}", rec.cut_short);
    assert_eq!(rec.meta["kind"], "black_box");
    // The last 2 s at 1 kHz: the window full (the run was longer than it).
    assert_eq!(rec.ticks.len(), 2_000, "ticks in the black box");
    let stale = servoloop::contract::StatusCode::StaleJointState as u32;
    let last = rec.ticks.last().unwrap();
    assert_eq!(last.rates.status, stale, "it ends after the fault");
    assert!(
        rec.ticks.iter().any(|r| r.rates.status != stale),
        "it holds what came before"
    );
    // A black box does not start at the run's first tick: replay says it cannot compare.
    let out = servoloop().arg("replay").arg(&files[0]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not at the run's first"));
}

#[test]
fn a_rotated_recording_keeps_its_directory_within_the_bound() {
    let prefix = unique_prefix("rotate");
    let _g = PrefixGuard(prefix.clone());
    let dir = TempDir::new("rotate");
    let rec = dir.0.join("rec");
    let (file_max, total_max) = (1u64 << 20, 3u64 << 20);
    let daemon = spawn(
        "daemon",
        &[
            "run",
            "--iceoryx-prefix",
            &prefix,
            "--rate",
            "4000",
            "--record",
            &rec.display().to_string(),
            "--record-file-bytes",
            &file_max.to_string(),
            "--record-max-bytes",
            &total_max.to_string(),
        ],
    );
    let sim = spawn("sim", &["sim", "--iceoryx-prefix", &prefix, "--rate", "4000"]);
    // About 200 bytes a tick compressed at 4 kHz: a file every 1-2 s.
    let mut most = 0u64;
    let mut names = std::collections::BTreeSet::new();
    let start = Instant::now();
    let mut rss_early = None;
    while start.elapsed() < Duration::from_secs(12) {
        std::thread::sleep(Duration::from_millis(200));
        if rss_early.is_none() && start.elapsed() > Duration::from_secs(4) {
            rss_early = Some(rss_kib(daemon.id()));
        }
        let listed = servoloop::recording::file::recordings(&rec, "servoloop-").unwrap_or_default();
        most = most.max(listed.iter().map(|(_, n)| n).sum());
        names.extend(listed.into_iter().map(|(p, _)| p));
    }
    let rss_late = rss_kib(daemon.id());
    let _ = sim.stop(Duration::from_secs(5));
    // The joint state goes stale (state_timeout): the log names the file that holds it.
    std::thread::sleep(Duration::from_millis(500));
    let out = daemon.stop(Duration::from_secs(10));
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert!(
        out.stderr.contains("status STALE_JOINT_STATE at tick") && out.stderr.contains("in the recording"),
        "{}",
        out.stderr
    );
    // Memory is flat across rotations: the writer's indexes go with each file. 4 MiB is
    // what a few chunk buffers and the allocator's slack may move; a leak of the records
    // themselves would be 8 MiB more by now (100 bytes a tick at 4 kHz for 8 s).
    let early = rss_early.unwrap();
    assert!(
        rss_late < early + 4096,
        "RSS {early} KiB at 4 s, {rss_late} KiB at 12 s"
    );
    let left = servoloop::recording::file::recordings(&rec, "servoloop-").unwrap();
    assert!(
        names.len() >= 5,
        "only {} files in 12 s: no rotation to test",
        names.len()
    );
    assert!(left.len() < names.len(), "nothing was removed: {left:?}");
    // The bound holds at every look, the file being written included, give or take the
    // chunk that carries a file past --record-file-bytes (1 MiB of messages compressed:
    // well under 1 MiB).
    assert!(
        most <= total_max + (1 << 20),
        "{most} bytes on disk, bound {total_max}"
    );
    // Every file left is complete and readable.
    for (p, _) in &left {
        let r = servoloop::recording::read(std::slice::from_ref(p)).unwrap();
        assert!(r.cut_short.is_empty() && !r.ticks.is_empty(), "{}", p.display());
    }
    // The oldest were removed, so the run's first tick is gone: replay says so.
    let out = servoloop().arg("replay").arg(&rec).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn every_shipped_configuration_comes_back_unchanged_from_what_a_recording_stores() {
    use servoloop::config::{Config, ConfigSource, Overrides};
    let mut configs: Vec<(String, Config)> = SHIPPED
        .iter()
        .map(|r| (r.to_string(), super::common::shipped(r)))
        .collect();
    configs.push(("embedded".into(), Config::default_irb1400()));
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robots/panda.urdf");
    let overrides = Overrides {
        rate_hz: Some(2000.0),
        ..Overrides::default()
    };
    configs.push((
        "--urdf with --rate".into(),
        Config::load(
            &ConfigSource::urdf(&urdf, None, Some("panda_hand_tcp")),
            &overrides,
        )
        .unwrap(),
    ));
    for (name, c) in configs {
        let back = Config::from_recorded(c.recorded(), "recording").unwrap_or_else(|e| panic!("{name}: {e}"));
        // Everything the step uses, exactly (the URDF's path is the recording's now).
        assert_eq!(back.robot().chain, c.robot().chain, "{name}");
        assert_eq!(back.robot().limits, c.robot().limits, "{name}");
        assert_eq!(back.robot().joint_names, c.robot().joint_names, "{name}");
        assert_eq!(back.robot().closed_form, c.robot().closed_form, "{name}");
        assert_eq!(back.servo(), c.servo(), "{name}");
        assert_eq!(back.collision(), c.collision(), "{name}");
        assert_eq!(back.recorded(), c.recorded(), "{name}");
    }
}

/// The resident set of a process (KiB).
fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

#[test]
fn files_that_are_not_servoloop_recordings_are_refused_with_their_name_and_exit_2() {
    let dir = TempDir::new("rec-bad");
    let garbage = dir.0.join("garbage.mcap");
    std::fs::write(&garbage, b"not an mcap file at all").unwrap();
    // The magic and a header, then nothing: an MCAP file that is not ours.
    let foreign = dir.0.join("foreign.mcap");
    {
        let mut w =
            mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(&foreign).unwrap())).unwrap();
        w.finish().unwrap();
    }
    let truncated = dir.0.join("truncated.mcap");
    std::fs::write(&truncated, &mcap::MAGIC[..5]).unwrap();
    for (file, why) in [
        (&garbage, "not an MCAP file"),
        (&foreign, "not a servoloop recording"),
        (&truncated, "not an MCAP file"),
    ] {
        for cmd in ["replay", "plot"] {
            let out = servoloop().arg(cmd).arg(file).output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{cmd} {}: {err}", file.display());
            assert!(
                err.contains(&file.display().to_string()) && err.contains(why),
                "{cmd}: {err}"
            );
        }
    }
    let empty = dir.0.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = servoloop().arg("replay").arg(&empty).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no servoloop recording"));
}

#[test]
fn a_black_box_that_would_not_fit_in_memory_is_refused_before_the_daemon_starts() {
    let out = servoloop()
        .args([
            "run",
            "--rate",
            "20000",
            "--black-box-seconds",
            "600",
            "--duration",
            "1",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--black-box-seconds 600 at 20000 Hz"), "{err}");
    let out = servoloop()
        .args([
            "run",
            "--record",
            "/tmp/x",
            "--record-file-bytes",
            "4194304",
            "--record-max-bytes",
            "4194304",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("less than twice --record-file-bytes"));
}

#[test]
fn a_daemon_dropped_without_finish_still_closes_its_recording() {
    use servoloop::config::{Config, Overrides};
    let prefix = unique_prefix("recdrop");
    let _g = PrefixGuard(prefix.clone());
    let dir = TempDir::new("recdrop");
    let mut args = servoloop::cli::args::RunArgs::default();
    args.ipc.iceoryx_prefix = Some(prefix);
    args.recording.record = Some(dir.0.clone());
    // No SCHED_FIFO and no mlockall for this test's thread: it shares the test binary.
    let overrides = Overrides {
        fifo_priority: Some(0),
        no_mlock: true,
        ..Overrides::default()
    };
    let config =
        Config::from_toml(servoloop::config::DEFAULT_CONFIG_TOML, "irb1400.toml", &overrides).unwrap();
    let never = std::sync::atomic::AtomicBool::new(false);
    let mut daemon = servoloop::daemon::Daemon::start(&config, &args.daemon_options()).unwrap();
    for _ in 0..200 {
        assert!(daemon.tick(&never));
    }
    drop(daemon);
    // The recorder sees the loop's end of the ring gone, drains it and closes the file
    // with its summary, as at a normal stop.
    let start = Instant::now();
    loop {
        let rec = servoloop::recording::read(std::slice::from_ref(&dir.0));
        if let Ok(rec) = &rec
            && rec.cut_short.is_empty()
            && rec.ticks.len() == 200
        {
            let bytes = std::fs::read(&rec.files[0]).unwrap();
            assert!(bytes.ends_with(mcap::MAGIC), "the file has its footer");
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(5), "{rec:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}
