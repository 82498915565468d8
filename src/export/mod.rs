//! Binary PLY output, X3P output of grid stores, and summary.json.

mod ply;
pub mod x3p;

pub use ply::*;
pub use x3p::{X3pError, X3pWriter};

use std::path::PathBuf;

/// Errors of writing an output file. Every variant names the file being written.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    // The I/O error's text is part of the message, so it is not also
    // returned as `source()` (a reporter would print it twice).
    #[error("{}: {error}", path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A PLY face list stores its length in a `uchar`.
    #[error("{}: face {face} has {corners} corners, more than the 255 a ply face can hold", path.display())]
    FaceTooLarge {
        path: PathBuf,
        face: usize,
        corners: usize,
    },
    /// A face refers to a vertex that is not written (or past the `int` range).
    #[error("{}: face {face} refers to vertex {index}, but there are {vertex_count} vertices", path.display())]
    FaceIndex {
        path: PathBuf,
        face: usize,
        index: u32,
        vertex_count: usize,
    },
    /// A property name that is empty, contains whitespace or non-ASCII, or repeats.
    #[error("{}: invalid or repeated vertex property name {name:?}", path.display())]
    PropertyName { path: PathBuf, name: String },
    /// A header comment that would break the header (it contains a line break).
    #[error("{}: comment {index} contains a line break", path.display())]
    Comment { path: PathBuf, index: usize },
    /// A per-vertex column whose length is not the vertex count.
    #[error("{}: property {name:?} has {len} values, expected {expected}", path.display())]
    ColumnLength {
        path: PathBuf,
        name: String,
        len: usize,
        expected: usize,
    },
}
