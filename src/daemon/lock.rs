//! One daemon per robot and prefix: an exclusive `flock` on a file under the iceoryx2 root
//! path. The kernel drops the lock when the process dies, even by SIGKILL, so a stale file
//! never blocks a start; a clean exit removes the file.
//!
//! Removing a lock file races with a daemon that opened it just before: it would lock an
//! unlinked file while a third daemon creates a new one. So after locking, a daemon checks
//! that the path still names the file it locked (same device and inode), and starts over
//! if not; and a daemon unlinks the file while it still holds the lock.

use super::DaemonError;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{MetadataExt as _, OpenOptionsExt as _};
use std::path::PathBuf;

pub(super) struct InstanceLock {
    file: std::fs::File,
    path: PathBuf,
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
        trusted_dir(&dir).map_err(|reason| DaemonError::Lock {
            path: shown.clone(),
            source: std::io::Error::new(std::io::ErrorKind::PermissionDenied, reason),
        })?;
        loop {
            // O_NOFOLLOW: a symlink planted at the name fails the open (ELOOP) instead of
            // letting us truncate whatever it points to.
            let file = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o644)
                .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
                .open(&path)
                .map_err(lock_err)?;
            let meta = file.metadata().map_err(lock_err)?;
            // SAFETY: geteuid cannot fail.
            let me = unsafe { libc::geteuid() };
            if meta.uid() != me || meta.nlink() != 1 {
                return Err(DaemonError::Lock {
                    path: shown.clone(),
                    source: std::io::Error::new(
                        std::io::ErrorKind::PermissionDenied,
                        format!(
                            "owned by uid {} (this process runs as {me}) or a hard link ({} names): \
                             another user made it first; remove it, or use an --iceoryx-prefix \
                             of your own",
                            meta.uid(),
                            meta.nlink()
                        ),
                    ),
                });
            }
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
            let locked = file.metadata().map_err(lock_err)?;
            let current = std::fs::metadata(&path);
            if !current.is_ok_and(|m| m.dev() == locked.dev() && m.ino() == locked.ino()) {
                continue; // the previous holder removed it meanwhile: lock the new one
            }
            let _ = file.set_len(0);
            let _ = std::io::Write::write_all(&mut &file, std::process::id().to_string().as_bytes());
            return Ok(Self { file, path });
        }
    }
}

/// The lock's directory checked by `sys::files::trusted_dir`: another user who could have
/// made it, or can replace the files in it, could plant the lock.
fn trusted_dir(dir: &std::path::Path) -> Result<(), String> {
    crate::sys::files::trusted_dir(dir).map_err(|why| {
        format!(
            "the lock directory {why}: remove it and start again, or use an --iceoryx-prefix \
             and an iceoryx2 root path of your own"
        )
    })
}

impl Drop for InstanceLock {
    /// At a clean exit: remove the file while still holding the lock (then unlock by
    /// closing it).
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
        let _ = &self.file;
    }
}
