//! The files the recorder and `plot` write, through the real binary: no symlink followed,
//! no directory another user could have made, a name per dump however many come in a
//! second, and no empty file a second when the disk is full.

use crate::common::ipc::{PrefixGuard, daemon_args, unique_prefix};
use crate::common::{TempDir, servoloop, spawn};
use std::os::unix::fs::PermissionsExt as _;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A recording of a daemon that ran 1.5 s without a controller, in `dir`.
fn record(dir: &Path) -> PathBuf {
    let prefix = unique_prefix("plotlink");
    let _g = PrefixGuard(prefix.clone());
    let out = servoloop()
        .args(daemon_args(
            &prefix,
            &["--duration", "1.5", "--record", dir.to_str().unwrap()],
        ))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    servoloop::recording::files(&[dir.to_path_buf()])
        .unwrap()
        .remove(0)
}

/// `plot`'s default output (the recording's name with .svg) is a symlink planted by
/// someone else: it is replaced by the SVG, and the file it pointed to keeps its content.
#[test]
fn plot_replaces_a_planted_symlink_instead_of_following_it() {
    let tmp = TempDir::new("plotlink");
    let file = record(&tmp.0.join("rec"));
    let victim = tmp.0.join("victim");
    std::fs::write(&victim, "precious").unwrap();
    let svg = file.with_extension("svg");
    std::os::unix::fs::symlink(&victim, &svg).unwrap();
    let out = servoloop().arg("plot").arg(&file).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    let meta = std::fs::symlink_metadata(&svg).unwrap();
    assert!(meta.file_type().is_file(), "the SVG is a regular file now");
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
}

/// A black-box or recording directory that is a symlink, or writable by every user, is
/// refused before the daemon starts (exit 2, naming it and why).
#[test]
fn a_recorder_directory_another_user_could_control_is_refused_by_name() {
    let tmp = TempDir::new("bbdir");
    let open = tmp.0.join("open");
    std::fs::create_dir_all(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o1777)).unwrap();
    let link = tmp.0.join("link");
    std::os::unix::fs::symlink(&open, &link).unwrap();
    for (flag, dir, why) in [
        ("--black-box-dir", &open, "writable by every user"),
        ("--black-box-dir", &link, "is a symlink"),
        ("--record", &link, "is a symlink"),
    ] {
        let prefix = unique_prefix("bbdir");
        let _g = PrefixGuard(prefix.clone());
        let out = servoloop()
            .args(daemon_args(
                &prefix,
                &["--duration", "1", flag, dir.to_str().unwrap()],
            ))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flag} {}: {stderr}", dir.display());
        assert!(
            stderr.contains(&dir.display().to_string()) && stderr.contains(why),
            "{flag}: {stderr}"
        );
    }
}

/// Two SIGUSR1 20 ms apart while the window is not yet full: both dumps start at the
/// run's first tick, in the same second; each gets its own file.
#[test]
fn two_dumps_in_one_second_get_two_files() {
    let prefix = unique_prefix("bbtwice");
    let _g = PrefixGuard(prefix.clone());
    let dir = TempDir::new("bbtwice");
    let daemon = spawn(
        "daemon",
        &daemon_args(&prefix, &["--black-box-dir", dir.0.to_str().unwrap()])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    std::thread::sleep(Duration::from_millis(1500));
    for _ in 0..2 {
        // SAFETY: kill(2) on the child's pid.
        unsafe { libc::kill(daemon.id() as i32, libc::SIGUSR1) };
        std::thread::sleep(Duration::from_millis(20));
    }
    let start = Instant::now();
    let mut files = Vec::new();
    while start.elapsed() < Duration::from_secs(5) {
        files = servoloop::recording::file::recordings(&dir.0, "irb1400blackbox-").unwrap();
        if files.len() >= 2 {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = daemon.stop(Duration::from_secs(10));
    assert_eq!(out.code, Some(0), "{}", out.stderr);
    assert_eq!(files.len(), 2, "{files:?}\n{}", out.stderr);
    assert_eq!(
        out.stderr.matches("black box written: SIGUSR1").count(),
        2,
        "{}",
        out.stderr
    );
}

/// `--record` where every write past 64 KiB fails (RLIMIT_FSIZE, the way a full disk
/// fails a write: the header fits, the first chunk does not): the failures are counted
/// and retried each second, and no file without a tick is left behind.
#[test]
fn a_full_disk_leaves_no_file_without_ticks() {
    let prefix = unique_prefix("fulldisk");
    let _g = PrefixGuard(prefix.clone());
    let tmp = TempDir::new("fulldisk");
    let dir = tmp.0.join("rec");
    let mut cmd = servoloop();
    cmd.args(daemon_args(
        &prefix,
        &["--duration", "4.5", "--record", dir.to_str().unwrap()],
    ));
    // SAFETY: signal and setrlimit are async-signal-safe; nothing else runs between fork
    // and exec. SIGXFSZ ignored: a write past the limit fails (EFBIG) instead of killing.
    unsafe {
        cmd.pre_exec(|| {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            let lim = libc::rlimit {
                rlim_cur: 64 << 10,
                rlim_max: 64 << 10,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let out = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("recording: "), "the failure is logged: {stderr}");
    let left = servoloop::recording::file::recordings(&dir, "servoloop-").unwrap();
    for (file, _) in &left {
        let rec = servoloop::recording::read(std::slice::from_ref(file)).unwrap();
        assert!(!rec.ticks.is_empty(), "{} holds no tick", file.display());
    }
}
