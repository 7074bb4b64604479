//! The files iceoryx2 (and the daemon's instance lock) leave under a prefix, found where
//! iceoryx2's own configuration puts them: its root path (`Config::global.root_path()`,
//! /tmp/iceoryx2/ by default) and the platform's shared-memory directory.

use iceoryx2::config::Config;
use iceoryx2::prelude::SemanticString as _;
use std::path::{Path, PathBuf};

/// iceoryx2's root path for `cfg` (node, service and lock files live below it).
pub fn root_path(cfg: &Config) -> PathBuf {
    PathBuf::from(String::from_utf8_lossy(cfg.global.root_path().as_bytes()).into_owned())
}

/// Where POSIX shared memory appears as files on this platform (/dev/shm/ on Linux).
fn shm_dir() -> PathBuf {
    PathBuf::from(String::from_utf8_lossy(iceoryx2_pal_configuration::SHARED_MEMORY_DIRECTORY).into_owned())
}

fn dirs() -> [PathBuf; 2] {
    [shm_dir(), root_path(&Config::default())]
}

/// Calls `f` on every file below `dir` whose name starts with `prefix`.
fn walk(dir: &Path, prefix: &str, f: &mut impl FnMut(&Path)) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path = e.path();
        if path.is_dir() {
            walk(&path, prefix, f);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            f(&path);
        }
    }
}

/// Removes every file iceoryx2 (and the daemon's instance lock) created under `prefix`,
/// once every process that used it is gone: what a demo, a bench or a test leaves.
pub fn remove_prefix_files(prefix: &str) {
    for dir in dirs() {
        walk(&dir, prefix, &mut |p| {
            let _ = std::fs::remove_file(p);
        });
    }
    // A node's directory is named by its id, not the prefix; once its files are gone it
    // is empty, and rmdir (which refuses non-empty directories) removes only those.
    let cfg = Config::default();
    let nodes = String::from_utf8_lossy(cfg.global.node.directory.as_bytes()).into_owned();
    if let Ok(entries) = std::fs::read_dir(root_path(&cfg).join(nodes)) {
        for e in entries.flatten() {
            let _ = std::fs::remove_dir(e.path());
        }
    }
}

/// Number of files that carry `prefix` (for the no-pile-up checks).
pub fn count_prefix_files(prefix: &str) -> usize {
    let mut n = 0;
    for dir in dirs() {
        walk(&dir, prefix, &mut |_| n += 1);
    }
    n
}

/// iceoryx2's global management segment of `cfg`'s prefix, if it exists:
/// `/dev/shm/<prefix>...<version>.global_mgmt`, a 16-byte counter every node creation
/// increments. iceoryx2 0.10 creates it with mode 0666.
pub fn global_mgmt_files(cfg: &Config) -> Vec<PathBuf> {
    let prefix = String::from_utf8_lossy(cfg.global.prefix.as_bytes()).into_owned();
    let suffix = String::from_utf8_lossy(cfg.global.node.global_mgmt_suffix.as_bytes()).into_owned();
    let Ok(entries) = std::fs::read_dir(shm_dir()) else {
        return Vec::new();
    };
    entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .map(|n| n.to_string_lossy())
                .is_some_and(|n| n.starts_with(&prefix) && n.ends_with(&suffix))
        })
        .collect()
}

/// Makes the global management segment safe before a node is created: one that another
/// user owns is refused (that user could corrupt it and make every node creation fail, as
/// writing 16 bytes into it does), naming the file and the fix; one of ours loses every
/// user's write bit (iceoryx2 0.10 creates it 0666; the owner's group keeps its access,
/// for docs/realtime.md's group setup).
pub fn secure_global_mgmt(cfg: &Config) -> Result<(), String> {
    use std::os::unix::fs::{MetadataExt as _, PermissionsExt as _};
    // SAFETY: geteuid cannot fail.
    let me = unsafe { libc::geteuid() };
    for path in global_mgmt_files(cfg) {
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        if meta.file_type().is_symlink() || meta.uid() != me {
            return Err(format!(
                "{} belongs to uid {} (this process runs as {me}){}: another user could make \
                 every start fail through it. Remove it while no servoloop process runs, or use \
                 an --iceoryx-prefix of your own",
                path.display(),
                meta.uid(),
                if meta.file_type().is_symlink() {
                    " and is a symlink"
                } else {
                    ""
                },
            ));
        }
        let mode = meta.permissions().mode() & 0o7777;
        if mode & 0o002 != 0 {
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode & !0o007))
                .map_err(|e| format!("{}: tightening its mode {mode:o}: {e}", path.display()))?;
        }
    }
    Ok(())
}
