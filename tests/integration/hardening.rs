//! What a careless user or a local attacker can do to the real binary, and what it must
//! do then: a daemon that always stops, files that follow no symlink, values that cannot
//! switch a safety rule off, robot files that cannot exhaust it, command-line tools that
//! exit cleanly on a closed pipe, limits that hold in wall-clock time.

use crate::common::ipc::{PrefixGuard, started, unique_prefix};
use crate::common::{TempDir, assert_refused, servoloop, spawn};
use std::os::unix::fs::PermissionsExt as _;
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

/// Exit code and stderr of `servoloop ARGS`.
fn run_tool(args: &[&str]) -> (Option<i32>, String) {
    let out = servoloop().args(args).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `servoloop check --config FILE` on `toml` written to a file of its own: exit code and
/// stderr.
fn check_toml(dir: &TempDir, name: &str, toml: &str) -> (Option<i32>, String) {
    let path = dir.0.join(name);
    std::fs::write(&path, toml).unwrap();
    run_tool(&["check", "--config", path.to_str().unwrap()])
}

/// The histogram directory vanishes under a running daemon (the probe's repro: `rm -rf`
/// it, a 4 KiB log cap, 10 ms intervals): the write error is logged and counted in the
/// status, the loop goes on, and SIGTERM still ends the process within a second.
#[test]
fn a_vanished_histogram_directory_is_counted_and_the_daemon_still_stops() {
    let tmp = TempDir::new("hdgone");
    let dir = tmp.0.join("hd");
    let dir_arg = dir.to_str().unwrap().to_string();
    let (_g, d, mut c) = started(
        "hdgone",
        &[
            "--histogram-dir",
            &dir_arg,
            "--histogram-log-max-bytes",
            "4096",
            "--summary-interval",
            "0.01",
        ],
        true,
    );
    c.pump_until(
        Duration::from_secs(10),
        "serving",
        |_| {},
        |r, _| r.joint_state_seq > 50,
    );
    std::fs::remove_dir_all(&dir).unwrap();
    let status = c.pump_until(
        Duration::from_secs(10),
        "a status that counts the failed writes",
        |_| {},
        |_, s| s.is_some_and(|s| s.histogram_write_failures > 0),
    );
    let ticks_then = c.last_status.unwrap().ticks;
    // The loop goes on: more ticks, rates still answered.
    let after = c.pump_until(
        Duration::from_secs(10),
        "ticks after the failure",
        |_| {},
        |_, s| s.is_some_and(|s| s.ticks > ticks_then + 100),
    );
    assert!(after.joint_state_seq > status.joint_state_seq);
    let t = Instant::now();
    d.signal(libc::SIGTERM);
    let (code, stderr) = d.wait(Duration::from_secs(5));
    let stopped_in = t.elapsed();
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stopped_in < Duration::from_secs(1),
        "SIGTERM took {stopped_in:?} to end the daemon"
    );
    assert!(
        stderr.contains("writing the histogram files failed"),
        "the write error is logged: {stderr}"
    );
}

/// A histogram directory that cannot be made at start (below a regular file) is a
/// warning and the daemon drives the robot; with `--strict-rt` it is refused (exit 2).
#[test]
fn an_unwritable_histogram_directory_warns_unless_strict() {
    let tmp = TempDir::new("hdbad");
    let file = tmp.0.join("file");
    std::fs::write(&file, "").unwrap();
    let bad = file.join("hd");
    let bad_arg = bad.to_str().unwrap().to_string();
    let (_g, d, mut c) = started("hdbad", &["--histogram-dir", &bad_arg], true);
    c.pump_until(
        Duration::from_secs(10),
        "a status with the failure counted",
        |_| {},
        |r, s| r.joint_state_seq > 10 && s.is_some_and(|s| s.histogram_write_failures > 0),
    );
    d.signal(libc::SIGTERM);
    let (code, stderr) = d.wait(Duration::from_secs(5));
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stderr.contains("driving the robot without histogram files"),
        "{stderr}"
    );

    let prefix = unique_prefix("hdstrict");
    let _g = PrefixGuard(prefix.clone());
    let out = servoloop()
        .args(crate::common::ipc::daemon_args(
            &prefix,
            &[
                "--histogram-dir",
                bad.to_str().unwrap(),
                "--strict-rt",
                "--duration",
                "2",
            ],
        ))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("histogram directory"), "{stderr}");
}

/// A symlink planted where the daemon writes a histogram file is replaced, never
/// followed: the file it points to is untouched, and the daemon's file is a regular one.
#[test]
fn histogram_files_replace_a_planted_symlink_instead_of_following_it() {
    let tmp = TempDir::new("hdlink");
    let dir = tmp.0.join("hd");
    std::fs::create_dir_all(&dir).unwrap();
    let victim = tmp.0.join("victim");
    std::fs::write(&victim, "precious").unwrap();
    for name in ["wake.hgrm", "servoloop.hlog", ".wake.hgrm.tmp"] {
        std::os::unix::fs::symlink(&victim, dir.join(name)).unwrap();
    }
    let prefix = unique_prefix("hdlink");
    let _g = PrefixGuard(prefix.clone());
    let out = servoloop()
        .args(crate::common::ipc::daemon_args(
            &prefix,
            &["--histogram-dir", dir.to_str().unwrap(), "--duration", "1.5"],
        ))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    for name in ["wake.hgrm", "servoloop.hlog"] {
        let meta = std::fs::symlink_metadata(dir.join(name)).unwrap();
        assert!(meta.file_type().is_file(), "{name} is a regular file now");
    }
}

/// A symlink planted at the instance lock's path is refused (the open does not follow
/// it): the daemon does not start, and the file the link points to keeps its content.
#[test]
fn the_instance_lock_refuses_a_planted_symlink() {
    let prefix = unique_prefix("locklink");
    let _g = PrefixGuard(prefix.clone());
    let tmp = TempDir::new("locklink");
    let victim = tmp.0.join("victim");
    std::fs::write(&victim, "precious").unwrap();
    let cfg = servoloop::ipc::iceoryx_config(Some(&prefix)).unwrap();
    let root = servoloop::ipc::root_path(&cfg);
    std::fs::create_dir_all(&root).unwrap();
    let lock = root.join(format!("{prefix}servoloop_irb1400.lock"));
    std::os::unix::fs::symlink(&victim, &lock).unwrap();
    let out = servoloop()
        .args(crate::common::ipc::daemon_args(&prefix, &["--duration", "1"]))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let _ = std::fs::remove_file(&lock);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("lock file"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
}

/// iceoryx2 0.10 creates the prefix's global management segment writable by every user
/// (writing 16 bytes into it makes every later start fail): once a daemon has started,
/// no user but its own can write it.
#[test]
fn the_global_management_segment_is_not_writable_by_other_users() {
    let (g, d, c) = started("gmgmt", &[], true);
    let prefix = g.0.clone();
    let cfg = servoloop::ipc::iceoryx_config(Some(&prefix)).unwrap();
    let files = servoloop::ipc::global_mgmt_files(&cfg);
    assert_eq!(files.len(), 1, "{files:?}");
    let mode = std::fs::metadata(&files[0]).unwrap().permissions().mode();
    assert_eq!(
        mode & 0o002,
        0,
        "{} has mode {:o}",
        files[0].display(),
        mode & 0o7777
    );
    drop(c);
    drop(d);
}

/// A global management segment that another user planted first is refused at start,
/// naming the file and the way out, instead of failing with iceoryx2's
/// `UnableToGenerateUniqueNodeId` later.
#[test]
fn a_global_management_segment_of_another_user_is_refused_by_name() {
    let prefix = unique_prefix("gmforeign");
    let _g = PrefixGuard(prefix.clone());
    // A node makes the segment; then it is handed to `nobody` (the tests run as root:
    // the CI machine and docs/realtime.md's real-time setup).
    let cfg = servoloop::ipc::iceoryx_config(Some(&prefix)).unwrap();
    drop(servoloop::ipc::create_node("gmforeign", &cfg).unwrap());
    let files = servoloop::ipc::global_mgmt_files(&cfg);
    assert_eq!(files.len(), 1, "{files:?}");
    let path = std::ffi::CString::new(files[0].to_str().unwrap()).unwrap();
    // SAFETY: chown on a path we own.
    let rc = unsafe { libc::chown(path.as_ptr(), 65534, 65534) };
    if rc != 0 {
        // Not root: this process cannot play the other user.
        eprintln!("SKIPPED: chown needs root ({})", std::io::Error::last_os_error());
        return;
    }
    let out = servoloop()
        .args(crate::common::ipc::daemon_args(&prefix, &["--duration", "1"]))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(files[0].to_str().unwrap()), "{stderr}");
    assert!(stderr.contains("uid 65534"), "{stderr}");
}

/// Values that passed `check` and defeated a safety rule: each is refused at load, with
/// exit 2, the key and the range.
#[test]
fn values_that_would_switch_a_safety_rule_off_are_refused_by_key() {
    let tmp = TempDir::new("bounds");
    let cases = [
        (
            "command_timeout = 0.1",
            "command_timeout = 1e308",
            "servo.command_timeout",
        ),
        (
            "state_timeout = 0.05",
            "state_timeout = 1e308",
            "servo.state_timeout",
        ),
        (
            "prefault_stack_kib = 256",
            "prefault_stack_kib = 8192",
            "realtime.prefault_stack_kib",
        ),
        ("d = 0.475\n", "d = 1e308\n", "joints[0].d"),
        (
            "d = 0.085\ntheta_offset = 0.0\nposition_min = -5.235987755982989    # -300 deg\n\
             position_max = 5.235987755982989     # +300 deg\n\
             velocity_limit = 4.886921905584122",
            "d = 0.085\ntheta_offset = 0.0\nposition_min = -5.235987755982989    # -300 deg\n\
             position_max = 5.235987755982989     # +300 deg\nvelocity_limit = 1e308",
            "joints[5].velocity_limit",
        ),
    ];
    for (i, (from, to, key)) in cases.iter().enumerate() {
        let toml = crate::common::default_toml_with(from, to);
        let (code, stderr) = check_toml(&tmp, &format!("case{i}.toml"), &toml);
        assert_refused(code, &stderr, &[key, "at most"]);
    }
    // The null-space gain, on the Panda (7 joints, null space on).
    let panda =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robots/panda.toml"))
            .unwrap()
            .replacen("gain = 1.0\n", "gain = 1e308\n", 1)
            .replace(
                "urdf = \"panda.urdf\"",
                &format!(
                    "urdf = {:?}",
                    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robots/panda.urdf")
                ),
            );
    let (code, stderr) = check_toml(&tmp, "panda.toml", &panda);
    assert_refused(code, &stderr, &["servo.nullspace.gain", "at most"]);
}

/// A URDF joint's velocity of 1e308 (which made an infinite acceleration limit) and a
/// link offset of 1e308 are refused, naming the URDF file and the joint.
#[test]
fn a_urdf_with_absurd_limits_or_offsets_is_refused_by_joint() {
    let tmp = TempDir::new("urdfbounds");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/robots/ur5e.urdf");
    let text = std::fs::read_to_string(&src).unwrap();
    let velocity = regex_free_replace_first(&text, "velocity=\"", "1e308");
    let path = tmp.0.join("fast.urdf");
    std::fs::write(&path, velocity).unwrap();
    let (code, stderr) = run_tool(&["--urdf", path.to_str().unwrap(), "check"]);
    assert_refused(code, &stderr, &["fast.urdf", "<limit velocity> must be at most"]);

    let offset = regex_free_replace_first(&text, "xyz=\"", "1e308 ");
    let path = tmp.0.join("far.urdf");
    std::fs::write(&path, offset).unwrap();
    let (code, stderr) = run_tool(&["--urdf", path.to_str().unwrap(), "check"]);
    assert_refused(code, &stderr, &["far.urdf", "origin xyz must be within"]);
}

/// Replaces the value of the first attribute that starts with `attr` (up to its quote)
/// by `value` followed by what remains of it after the first space (or nothing).
fn regex_free_replace_first(text: &str, attr: &str, value: &str) -> String {
    let start = text.find(attr).unwrap() + attr.len();
    let end = start + text[start..].find('"').unwrap();
    let old = &text[start..end];
    let rest = if value.ends_with(' ') {
        old.split_whitespace().skip(1).collect::<Vec<_>>().join(" ")
    } else {
        String::new()
    };
    format!("{}{value}{rest}{}", &text[..start], &text[end..])
}

/// Robot files made to exhaust the reader: deep nesting (which overflowed the parser's
/// stack), an endless file (`/dev/zero`, which read until memory ran out) and one past
/// the size cap, a chain of
/// 20,000 joints (the cycle check was quadratic: 10,000 took 13 s), and an HTML page.
/// Each is refused with exit 2, naming the file and the limit; the timeouts below only
/// bound a hang.
#[test]
fn hostile_robot_files_are_refused_with_the_limit_they_break() {
    let tmp = TempDir::new("hostile");
    let deep = tmp.0.join("deep.urdf");
    let mut text = String::from("<robot name=\"r\">");
    text.push_str(&"<a>".repeat(20_000));
    text.push_str(&"</a>".repeat(20_000));
    text.push_str("</robot>");
    std::fs::write(&deep, text).unwrap();
    let (code, stderr) = run_tool(&["--urdf", deep.to_str().unwrap(), "check"]);
    assert_refused(code, &stderr, &["deep.urdf", "nested more than 64 deep"]);

    // An endless file is not a regular file, refused unread; a regular one past the cap
    // (a sparse 8 MiB file: over both the configuration's 1 MiB and the URDF's 4 MiB) is
    // refused by its size.
    let sparse = tmp.0.join("sparse");
    std::fs::File::create(&sparse).unwrap().set_len(8 << 20).unwrap();
    for flag in ["--urdf", "--config"] {
        let (code, stderr) = run_tool(&[flag, "/dev/zero", "check"]);
        assert_refused(code, &stderr, &["/dev/zero", "not a regular file"]);
        let (code, stderr) = run_tool(&[flag, sparse.to_str().unwrap(), "check"]);
        assert_refused(code, &stderr, &["sparse", "larger than"]);
    }

    let html = tmp.0.join("page.urdf");
    std::fs::write(&html, "<html><body>hello</body></html>").unwrap();
    let (code, stderr) = run_tool(&["--urdf", html.to_str().unwrap(), "check"]);
    assert_refused(code, &stderr, &["page.urdf", "not a URDF", "<html>"]);

    let long = tmp.0.join("long.urdf");
    let n = 20_000;
    let mut text = String::from("<robot name=\"r\"><link name=\"l0\"/>");
    for i in 1..=n {
        text.push_str(&format!(
            "<link name=\"l{i}\"/><joint name=\"j{i}\" type=\"fixed\"><parent link=\"l{}\"/><child link=\"l{i}\"/></joint>",
            i - 1
        ));
    }
    text.push_str("</robot>");
    std::fs::write(&long, text).unwrap();
    let child = spawn("check-long", &["--urdf", long.to_str().unwrap(), "check"]);
    let out = child.wait(Duration::from_secs(60));
    assert!(!out.timed_out, "checking a 20,000-joint chain hung");
    assert_refused(out.code, &out.stderr, &["long.urdf", "only fixed joints"]);
}

/// The command-line tools on a closed pipe exit quietly (0, nothing on stderr), and on a
/// full disk exit 1 with a message: never a panic (101).
#[test]
fn tools_exit_cleanly_when_stdout_closes_or_fills() {
    // The reading end closes before the child writes (it is still starting up), so its
    // first write meets EPIPE: `| head -c 10` does the same to any output longer than
    // what the pipe takes before head exits.
    let mut child = servoloop()
        .args(["contract", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");

    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let out = servoloop().arg("check").stdout(full).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
}

/// `analyze` applies the daemon's input checks: a twist the daemon would reject is an
/// error (exit 2), not infinite rates printed as null.
#[test]
fn analyze_refuses_a_twist_the_daemon_would_reject() {
    let (code, stderr) = run_tool(&[
        "analyze",
        "--joints",
        "0.3,0.2,-0.3,0.4,0.9,0.2",
        "--twist",
        "1e308,0,0,0,0,0",
    ]);
    assert_refused(code, &stderr, &["--twist", "OUT_OF_RANGE", "max_linear_speed"]);
}

/// A controller that ticks a triggered 1 kHz daemon as fast as it answers (tens of kHz,
/// the probe's `sim --on-rates`) must not make the output stage act faster in real time:
/// the time law steps at most once per 0.75 period (the step budget), every other sample
/// is answered with the previous rates (counted as coalesced), and over any stretch of
/// L seconds between two answers the rates change by at most `amax (L + 1.25 T)` (a
/// budget earned at one step per period, 1.25 banked at most). Without the budget the
/// ramp ran 20 times faster than its limits.
#[test]
fn a_controller_faster_than_the_rate_cannot_speed_up_the_limits() {
    let (_g, _d, mut c) = crate::common::ipc::started("fastctl", &["--mode", "triggered"], false);
    let config = crate::common::irb1400();
    let limits = &config.robot().limits;
    let period_ns = 1_000_000u64; // the default 1 kHz
    let answers = twist_answers(&mut c, Duration::from_millis(800), 0, Duration::ZERO);
    let span_s = (answers.last().unwrap().0 - answers[0].0) as f64 * 1e-9;
    let rate = answers.len() as f64 / span_s;
    if rate < 3000.0 {
        eprintln!("SKIPPED: this machine answered only {rate:.0} samples/s, too few to outpace 1 kHz");
        return;
    }
    // The newest status (published every 20 ms of ticks).
    let notifier = c.ports.joint_state_notifier().unwrap();
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut coalesced = 0;
    while Instant::now() < deadline && coalesced == 0 {
        c.publish_joint_state();
        notifier.notify().unwrap();
        std::thread::sleep(Duration::from_millis(1));
        c.poll();
        coalesced = c.last_status.map_or(0, |s| s.coalesced_ticks);
    }
    assert!(coalesced > 0, "no tick was coalesced at {rate:.0} samples/s");
    let moved = answers.iter().any(|(_, v)| v.iter().any(|x| x.abs() > 1e-3));
    assert!(moved, "the twist never moved the arm");
    let t = period_ns as f64 * 1e-9;
    // Two pointers: for each answer i, the latest answer k at least a period before it.
    let mut k = 0;
    let mut windows = 0;
    for i in 0..answers.len() {
        while k + 1 < i && answers[k + 1].0 + period_ns <= answers[i].0 {
            k += 1;
        }
        if answers[k].0 + period_ns > answers[i].0 {
            continue;
        }
        windows += 1;
        let l = (answers[i].0 - answers[k].0) as f64 * 1e-9;
        for j in 0..config.robot().dof() {
            let dv = (answers[i].1[j] - answers[k].1[j]).abs();
            let allowed = limits.acceleration[j] * (l + 1.25 * t);
            assert!(
                dv <= allowed * (1.0 + 1e-9) + 1e-12,
                "joint {j}: the rate changed {dv} in {l} s, {allowed} allowed ({rate:.0} samples/s)"
            );
        }
    }
    assert!(windows > 100, "{windows} windows checked");
    // The time law's steps: never closer than 0.75 of a period in the daemon's clock.
    let changes: Vec<(u64, [f64; 8])> = answers
        .windows(2)
        .filter(|w| w[0].1 != w[1].1)
        .map(|w| (w[1].0, std::array::from_fn(|j| w[1].1[j] - w[0].1[j])))
        .collect();
    for w in changes.windows(2) {
        let gap = w[1].0 - w[0].0;
        assert!(
            gap as f64 >= 0.75 * period_ns as f64 - 1.0,
            "two output steps {gap} ns apart"
        );
        // The jerk law per step, `|d_next - d| <= jmax T^2`, twice over: a step that
        // changed nothing does not show between two that did. With the spacing above,
        // the jerk in real time is bounded by (2 / 0.75^2) jmax.
        for j in 0..config.robot().dof() {
            let dd = (w[1].1[j] - w[0].1[j]).abs();
            let allowed = 2.0 * limits.jerk[j] * t * t;
            assert!(
                dd <= allowed * (1.0 + 1e-9) + 1e-12,
                "joint {j}: consecutive steps differ by {dd}, {allowed} allowed"
            );
        }
    }
}

/// A controller pushing a 0.3 m/s base twist (refreshed every 10 ms, from `quiet` on) for
/// `run`, one joint state every `cycle_ns` (0: as soon as the previous one is answered);
/// the (stamp, rates) of every answer that named its sample.
fn twist_answers(
    c: &mut crate::common::ipc::Client,
    run: Duration,
    cycle_ns: u64,
    quiet: Duration,
) -> Vec<(u64, [f64; 8])> {
    let mut wait = c.ports.answer_wait(Duration::from_micros(200)).unwrap();
    let notifier = c.ports.joint_state_notifier().unwrap();
    let mut ticker = (cycle_ns > 0)
        .then(|| servoloop::sys::clock::Ticker::new(cycle_ns, servoloop::sys::clock::monotonic_ns()));
    let mut answers = Vec::new();
    let start = Instant::now();
    let mut last_command = Instant::now() - Duration::from_secs(1);
    while start.elapsed() < run {
        if let Some(t) = ticker.as_mut() {
            t.wait();
        }
        if start.elapsed() >= quiet && last_command.elapsed() > Duration::from_millis(10) {
            c.publish_base_twist([0.3, 0.0, 0.0, 0.0, 0.0, 0.0]);
            last_command = Instant::now();
        }
        c.publish_joint_state();
        notifier.notify().unwrap();
        let want = c.js_seq;
        if let Some(r) = wait.wait_for(want, Duration::from_millis(50))
            && r.joint_state_seq == want
        {
            answers.push((r.stamp_ns, r.velocity));
        }
    }
    answers
}

/// A controller slower than the rate (a 4 ms cycle, as EGM's, in front of the shipped
/// 1 kHz triggered daemon): each answer advances the time law by the controller's cycle,
/// so the ramp's peak acceleration in wall-clock time reaches the configured limit (it was
/// a quarter of it: one 1 ms step per 4 ms sample); one answer changes the rates by at most
/// the cycle's four steps, and over any stretch between two answers by at most
/// `amax (L + 1.25 T)`.
#[test]
fn a_controller_slower_than_the_rate_ramps_as_configured() {
    let (_g, _d, mut c) = crate::common::ipc::started("slowctl", &["--mode", "triggered"], false);
    let config = crate::common::irb1400();
    let limits = &config.robot().limits;
    let dof = config.robot().dof();
    let t = 1e-3; // the default 1 kHz
    // As a real controller's, the samples flow before the operator commands: the daemon
    // measures the cycle on them (16 samples, 64 ms).
    let answers = twist_answers(
        &mut c,
        Duration::from_millis(700),
        4_000_000,
        Duration::from_millis(100),
    );
    assert!(answers.len() > 100, "{} answers", answers.len());
    // The peak over consecutive answers of |dv| / (amax dt), dt between their stamps.
    let mut peak: f64 = 0.0;
    for w in answers.windows(2) {
        let l = (w[1].0 - w[0].0) as f64 * 1e-9;
        for j in 0..dof {
            let dv = (w[1].1[j] - w[0].1[j]).abs();
            peak = peak.max(dv / (limits.acceleration[j] * l));
            let allowed = limits.acceleration[j] * (l + 1.25 * t);
            assert!(
                dv <= allowed * (1.0 + 1e-9) + 1e-12,
                "joint {j}: the rate changed {dv} in {l} s, {allowed} allowed"
            );
            let per_cycle = limits.acceleration[j] * 4.0 * t;
            assert!(
                dv <= per_cycle * (1.0 + 1e-9) + 1e-12,
                "joint {j}: the rate changed {dv} in one answer, more than a 4 ms cycle's {per_cycle}"
            );
        }
    }
    // The jerk law needs a few steps to reach the limit and the samples' spacing jitters:
    // 0.8 of it, where one step per sample gives 0.25.
    assert!(
        peak >= 0.8,
        "peak acceleration {peak:.2} of the limit behind a 4 ms controller"
    );
}
