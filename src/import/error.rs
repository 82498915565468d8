//! Errors of reading a mesh file and building a store from it.

use std::fmt;
use std::path::PathBuf;

/// Where in an input file something went wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Place {
    /// 1-based line of a text file.
    Line(u64),
    /// Byte offset from the start of the file.
    Byte(u64),
    /// 0-based face index.
    Face(u64),
    /// 0-based vertex index.
    Vertex(u64),
    /// The file as a whole (empty mesh, missing property, ...).
    File,
}

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Place::Line(l) => write!(f, "line {l}"),
            Place::Byte(b) => write!(f, "byte {b}"),
            Place::Face(i) => write!(f, "face {i}"),
            Place::Vertex(i) => write!(f, "vertex {i}"),
            Place::File => write!(f, "file"),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    // The I/O error's text is part of the message, so it is not also
    // returned as `source()` (a reporter would print it twice).
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The file's content is not a valid mesh at `place`.
    #[error("{}: {place}: {msg}", path.display())]
    Invalid {
        path: PathBuf,
        place: Place,
        msg: String,
    },
    /// The reference surface cannot be fitted, or a vertex has no foot point on it.
    // The fit's error is part of the message, not a source, so that error
    // chains do not print it twice.
    #[error("{}: {place}: {error}", path.display())]
    Reference {
        path: PathBuf,
        place: Place,
        error: crate::reference::FitError,
    },
    /// Options that cannot go together for this input.
    #[error("{}: {msg}", path.display())]
    Options { path: PathBuf, msg: String },
    #[error("{}: store already exists (use --force to replace it)", path.display())]
    StoreExists { path: PathBuf },
    /// `--force` found something at the store path that is not a store.
    #[error("{}: not a meshbands store ({why}); --force replaces only a store", path.display())]
    NotAStore { path: PathBuf, why: String },
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// Stopped between stages because [`crate::progress::Progress::interrupted`]
    /// said so; the store being built and its scratch files are removed.
    #[error("{}: interrupted before the store was written", path.display())]
    Interrupted { path: PathBuf },
}

impl ImportError {
    pub fn invalid(path: impl Into<PathBuf>, place: Place, msg: impl Into<String>) -> Self {
        ImportError::Invalid {
            path: path.into(),
            place,
            msg: msg.into(),
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ImportError::Io {
            path: path.into(),
            error: source,
        }
    }
}
