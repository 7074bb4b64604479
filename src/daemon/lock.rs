//! One daemon per robot and prefix.

use super::DaemonError;
use std::os::fd::AsRawFd;

/// One daemon per robot and prefix: an exclusive `flock` on a file under the iceoryx2
/// root path. The kernel drops it when the process dies, even by SIGKILL, so a restart
/// after a crash is never blocked by a stale lock.
pub(super) struct InstanceLock {
    _file: std::fs::File,
}

impl InstanceLock {
    pub(super) fn acquire(
        cfg: &iceoryx2::config::Config,
        prefix: &str,
        robot: &str,
    ) -> Result<Self, DaemonError> {
        let dir = crate::ipc::root_path(cfg);
        let path = dir.join(format!("{prefix}servoloop_{robot}.lock"));
        let shown = path.display().to_string();
        let lock_err = |source| DaemonError::Lock {
            path: shown.clone(),
            source,
        };
        std::fs::create_dir_all(&dir).map_err(lock_err)?;
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(lock_err)?;
        // SAFETY: flock on a descriptor we own.
        let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if rc != 0 {
            let pid = std::fs::read_to_string(&path)
                .unwrap_or_default()
                .trim()
                .to_string();
            return Err(DaemonError::AlreadyRunning {
                robot: robot.to_string(),
                pid: if pid.is_empty() { "unknown".into() } else { pid },
                lock: shown,
            });
        }
        let _ = file.set_len(0);
        let _ = std::io::Write::write_all(&mut &file, std::process::id().to_string().as_bytes());
        Ok(Self { _file: file })
    }
}
