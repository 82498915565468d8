//! An entry directory's record, `entry.json` (what its outputs were made
//! from, or why it failed; FORMAT.md), and its lock, `entry.lock`, which
//! one process at a time holds while it works on the entry.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::job::SourceId;

/// The `format` of the records this release writes and reads.
pub const RECORD_FORMAT: &str = "meshbands-entry 1";

/// `entry.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    pub format: String,
    pub tool_version: String,
    pub name: String,
    /// The manifest and its line that asked for the entry.
    pub manifest: String,
    pub line: usize,
    pub input: InputRecord,
    /// The settings that decide the outputs, as `JobConfig::settings`
    /// gives them, and the SHA-256 of their JSON text.
    pub settings: serde_json::Value,
    pub settings_sha256: String,
    pub status: Status,
    /// Why it failed (`status` failed).
    pub error: Option<String>,
    /// The files the entry wrote in its directory (bands and summary.json).
    pub outputs: Vec<String>,
    /// When the run started and ended, seconds since the Unix epoch.
    pub started: u64,
    pub finished: u64,
    pub host: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Done,
    Failed,
}

/// What the entry's input was: a mesh file, or a store's `manifest.mb`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputRecord {
    pub path: String,
    /// `mesh` or `store`.
    pub kind: String,
    pub bytes: u64,
    pub mtime_ns: i128,
    /// Of the mesh file, or of the store's `manifest.mb`; `None` when the
    /// entry failed before it was known.
    pub sha256: Option<String>,
    /// A store's decomposed levels when it was banded.
    pub levels: Option<u32>,
}

impl InputRecord {
    pub fn id(&self) -> SourceId {
        SourceId {
            bytes: self.bytes,
            mtime_ns: self.mtime_ns,
        }
    }
}

pub fn path(dir: &Path) -> PathBuf {
    dir.join("entry.json")
}

/// The record in `dir`, if there is one of this format.
pub fn read(dir: &Path) -> Option<Record> {
    let bytes = std::fs::read(path(dir)).ok()?;
    let r: Record = serde_json::from_slice(&bytes).ok()?;
    (r.format == RECORD_FORMAT).then_some(r)
}

/// Writes the record into `dir` (atomically: a reader sees the old one or
/// this one).
pub fn write(dir: &Path, r: &Record) -> Result<(), crate::store::StoreError> {
    let mut json = serde_json::to_vec_pretty(r).expect("a record serialises");
    json.push(b'\n');
    crate::store::write_atomic(&path(dir), &json)
}

/// SHA-256 of the JSON text of `settings`, lower-case hex.
pub fn settings_sha256(settings: &serde_json::Value) -> String {
    use sha2::Digest;
    let text = serde_json::to_string(settings).expect("settings serialise");
    sha2::Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The entry lock: held while this process works on the entry.
pub struct EntryLock {
    _file: File,
}

/// Takes the lock of the entry directory `dir` (created); `Ok(None)` if
/// another process holds it.
pub fn lock(dir: &Path) -> std::io::Result<Option<EntryLock>> {
    std::fs::create_dir_all(dir)?;
    let mut file = File::options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(dir.join("entry.lock"))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => return Ok(None),
        Err(std::fs::TryLockError::Error(e)) => return Err(e),
    }
    let _ = file.set_len(0);
    let _ = writeln!(file, "{} {}", host(), std::process::id());
    Ok(Some(EntryLock { _file: file }))
}

/// Whether some process holds the lock of `dir` now (a status look: takes
/// and drops it).
pub fn is_locked(dir: &Path) -> bool {
    let Ok(file) = File::options().read(true).open(dir.join("entry.lock")) else {
        return false;
    };
    matches!(file.try_lock(), Err(std::fs::TryLockError::WouldBlock))
}

/// This machine's name, for records and lock files.
pub fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_default()
}

/// Seconds since the Unix epoch.
pub fn now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}
