//! Files other users cannot redirect: a new file is never opened through a symlink, a
//! file is replaced by renaming a new one over its name, and a directory the daemon writes
//! into is one no other user could have made or can change.

use std::io::Write as _;
use std::os::unix::fs::MetadataExt as _;
use std::path::Path;

/// Creates `path` as a new file, never through a symlink: `O_CREAT | O_EXCL` fails on any
/// existing name, a planted symlink included, and `O_NOFOLLOW` says so for the last
/// component. A stale file of ours (a crash between create and rename) is removed first:
/// unlinking a symlink removes the link, never its target.
pub fn create_new(path: &Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt as _;
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e),
        _ => {}
    }
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o644)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(path)
}

/// Replaces `dir/name` with `bytes`: written to a new temporary file, then renamed over
/// the name. A reader sees the old file or the new one, never half of one, and a symlink
/// planted at `name` is replaced, not followed (rename acts on the name itself).
pub fn replace_file(dir: &Path, name: &str, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = dir.join(format!(".{name}.tmp"));
    let mut f = create_new(&tmp)?;
    f.write_all(bytes)?;
    drop(f);
    std::fs::rename(&tmp, dir.join(name))
}

/// Whether `dir` is one this process may write its files into: not a symlink, owned by
/// this user or by root, and not writable by every user (a group-writable one, as
/// docs/realtime.md's group setup makes, is fine). Anything else means another user could
/// have made it first, or can replace the files in it. The error says which, naming it.
pub fn trusted_dir(dir: &Path) -> Result<(), String> {
    let meta = std::fs::symlink_metadata(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    // SAFETY: geteuid cannot fail.
    let me = unsafe { libc::geteuid() };
    let why = if meta.file_type().is_symlink() {
        "is a symlink".to_string()
    } else if !meta.is_dir() {
        "is not a directory".to_string()
    } else if meta.uid() != me && meta.uid() != 0 {
        format!("is owned by uid {}, not by this user ({me}) or root", meta.uid())
    } else if meta.mode() & 0o002 != 0 {
        format!("is writable by every user (mode {:o})", meta.mode() & 0o7777)
    } else {
        return Ok(());
    };
    Err(format!("{} {why}", dir.display()))
}

/// Creates `dir` (and its parents) when it is missing, then checks it with
/// [`trusted_dir`]: the directory a recording or a black box is written into.
pub fn trusted_dir_created(dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    trusted_dir(dir)
}

#[cfg(test)]
mod tests {
    use super::trusted_dir;
    use std::os::unix::fs::PermissionsExt as _;

    #[test]
    fn a_directory_writable_by_every_user_a_symlink_or_a_file_is_refused_by_name() {
        let base = std::env::temp_dir().join(format!("servoloop-trusted-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let dir = base.join("d");
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o750)).unwrap();
        assert_eq!(trusted_dir(&dir), Ok(()));
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o770)).unwrap();
        assert_eq!(trusted_dir(&dir), Ok(()), "group-writable is fine");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o1777)).unwrap();
        let e = trusted_dir(&dir).unwrap_err();
        assert!(
            e.contains(&dir.display().to_string()) && e.contains("writable by every user"),
            "{e}"
        );
        let link = base.join("link");
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        let e = trusted_dir(&link).unwrap_err();
        assert!(e.contains("is a symlink"), "{e}");
        let file = base.join("f");
        std::fs::write(&file, "").unwrap();
        assert!(trusted_dir(&file).unwrap_err().contains("is not a directory"));
        let _ = std::fs::remove_dir_all(&base);
    }
}
