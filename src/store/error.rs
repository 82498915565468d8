//! The store's error type: every variant names the file, most the place in it.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    // The I/O error's text is part of the message, so it is not also
    // returned as `source()` (a reporter would print it twice).
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{}: {msg}", path.display())]
    Corrupt { path: PathBuf, msg: String },
    #[error("{}: format version {found} is not readable by this release (it reads versions {oldest}..={current} of this kind of file); {}", path.display(), if found > current { "the file is newer: use a later meshbands release" } else { "use the meshbands release that wrote it, or import again" })]
    Version {
        path: PathBuf,
        found: u32,
        oldest: u32,
        current: u32,
    },
    #[error("{}: frame {frame} (byte {offset}): {msg}", path.display())]
    Frame {
        path: PathBuf,
        frame: usize,
        offset: u64,
        msg: String,
    },
    #[error("{}: not a meshbands store (no manifest.mb)", path.display())]
    NotAStore { path: PathBuf },
    #[error("{}: store is locked by another decompose, or by an import replacing it (pid in the lock file); wait for it to finish", path.display())]
    Locked { path: PathBuf },
}

impl StoreError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        StoreError::Io {
            path: path.into(),
            error: source,
        }
    }

    pub(super) fn corrupt(path: &Path, msg: impl Into<String>) -> Self {
        StoreError::Corrupt {
            path: path.to_path_buf(),
            msg: msg.into(),
        }
    }
}
