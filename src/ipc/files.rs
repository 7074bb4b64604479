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
