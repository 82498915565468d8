//! Temporaries that a killed run of ours left behind: telling them from
//! those of a run still alive, and removing them.
//!
//! A temporary file is named `.NAME.tmp-PID` after the process writing it.
//! It is stale when that process is not running on this host *and* no one
//! holds a lock on it: the big ones (the bands' PLYs) are locked by their
//! writer for their whole life ([`claim`]), which also protects a live
//! run that `/proc` cannot see (another host on a shared file system,
//! another PID namespace). Where neither can be told (no `/proc`), nothing
//! is removed.

use std::fs::File;
use std::path::{Path, PathBuf};

/// A temporary of a run that is gone, and its size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Leftover {
    pub path: PathBuf,
    pub bytes: u64,
}

/// Marks `file` (a temporary being written) as in use for as long as it is
/// open: an advisory lock that [`remove_stale`] respects. Best effort: a
/// file system without locks leaves the PID rule alone to decide.
pub fn claim(file: &File) {
    let _ = file.try_lock();
}

/// Whether process `pid` runs on this host; `None` if this cannot be told
/// (no `/proc`).
pub fn pid_is_running(pid: u32) -> Option<bool> {
    if !Path::new("/proc/self").exists() {
        return None;
    }
    Some(pid == std::process::id() || Path::new(&format!("/proc/{pid}")).exists())
}

/// `NAME` and `PID` of a temporary file name `.NAME.tmp-PID`.
pub fn parse_temp_name(file_name: &str) -> Option<(&str, u32)> {
    let rest = file_name.strip_prefix('.')?;
    let (name, pid) = rest.rsplit_once(".tmp-")?;
    if name.is_empty() || pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((name, pid.parse().ok()?))
}

/// Removes the regular files `.NAME.tmp-PID` of `dir` whose `NAME` is one
/// of ours (`ours(NAME)`), whose process is not running and which no one
/// holds ([`claim`]). Returns what was removed.
pub fn remove_stale(dir: &Path, ours: impl Fn(&str) -> bool) -> Vec<Leftover> {
    let mut removed = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return removed;
    };
    for e in entries.flatten() {
        let file_name = e.file_name().to_string_lossy().into_owned();
        let Some((name, pid)) = parse_temp_name(&file_name) else {
            continue;
        };
        if !ours(name) || pid_is_running(pid) != Some(false) {
            continue;
        }
        let Ok(meta) = e.metadata() else { continue };
        if !meta.is_file() || held(&e.path()) {
            continue;
        }
        if std::fs::remove_file(e.path()).is_ok() {
            removed.push(Leftover {
                path: e.path(),
                bytes: meta.len(),
            });
        }
    }
    removed
}

/// Whether another open file holds the lock of [`claim`] on `path`.
fn held(path: &Path) -> bool {
    let Ok(f) = File::open(path) else {
        return false;
    };
    matches!(f.try_lock(), Err(std::fs::TryLockError::WouldBlock))
}

/// "3 files, 207.4 MB": what a list of leftovers amounts to.
pub fn describe(leftovers: &[Leftover]) -> String {
    let bytes: u64 = leftovers.iter().map(|l| l.bytes).sum();
    let files = leftovers.len();
    format!(
        "{files} file{}, {:.1} MB",
        if files == 1 { "" } else { "s" },
        bytes as f64 / 1e6
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names_are_parsed() {
        assert_eq!(
            parse_temp_name(".roughness.ply.tmp-123"),
            Some(("roughness.ply", 123))
        );
        assert_eq!(parse_temp_name(".a.tmp-b.tmp-7"), Some(("a.tmp-b", 7)));
        for not in ["roughness.ply", ".x.tmp-", ".tmp-5", "x.tmp-5", ".x.tmp-5a"] {
            assert_eq!(parse_temp_name(not), None, "{not}");
        }
    }

    /// A file that a live writer holds is kept even when the PID in its
    /// name is gone (another host, another PID namespace).
    #[test]
    fn a_claimed_temporary_is_kept_whatever_its_pid() {
        let dir = tempfile::tempdir().unwrap();
        let dead = dead_pid();
        let held_path = dir.path().join(format!(".a.ply.tmp-{dead}"));
        let free_path = dir.path().join(format!(".b.ply.tmp-{dead}"));
        let other_path = dir.path().join(format!(".c.txt.tmp-{dead}"));
        for p in [&held_path, &free_path, &other_path] {
            std::fs::write(p, b"ply\n").unwrap();
        }
        let holder = File::options().write(true).open(&held_path).unwrap();
        claim(&holder);
        let removed = remove_stale(dir.path(), |n| n.ends_with(".ply"));
        assert_eq!(
            removed,
            vec![Leftover {
                path: free_path.clone(),
                bytes: 4
            }]
        );
        assert!(held_path.exists() && other_path.exists() && !free_path.exists());
        drop(holder);
        let removed = remove_stale(dir.path(), |n| n.ends_with(".ply"));
        assert_eq!(removed.len(), 1);
        assert!(!held_path.exists());
    }

    /// The PID of a process that has exited.
    fn dead_pid() -> u32 {
        let mut c = std::process::Command::new("true").spawn().unwrap();
        let pid = c.id();
        c.wait().unwrap();
        pid
    }
}
