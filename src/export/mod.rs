//! The band files' formats: binary PLY and VTK XML PolyData, written
//! through one mapped vertex table, and X3P of grid stores.

mod file;
mod ply;
mod vtp;
pub mod x3p;

pub use file::{Column, OutFile, PendingFaces, write_pending_faces};
pub use ply::*;
pub use vtp::create_vtp_deferred;
pub use x3p::{X3pError, X3pWriter};

use std::path::PathBuf;

/// The type of a vertex property in an output file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueType {
    /// IEEE 754 binary64: PLY `double`, VTK `Float64`.
    F64,
    /// IEEE 754 binary32: PLY `float`, VTK `Float32`.
    F32,
    /// One byte, for flags (0/1): PLY `uchar`, VTK `UInt8`.
    U8,
}

impl ValueType {
    pub fn bytes(self) -> usize {
        match self {
            ValueType::F64 => 8,
            ValueType::F32 => 4,
            ValueType::U8 => 1,
        }
    }
}

/// The file format of the band outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Format {
    /// Binary little-endian PLY (`.ply`).
    #[default]
    Ply,
    /// VTK XML PolyData with raw appended data (`.vtp`).
    Vtp,
}

impl Format {
    /// The file name extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Ply => "ply",
            Format::Vtp => "vtp",
        }
    }
}

/// The type of the band outputs' real-valued properties.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    /// `double`: every value exactly as computed.
    #[default]
    Double,
    /// `float`: each value rounded to the nearest binary32 (about 7
    /// significant digits), half the bytes.
    Float,
}

impl Precision {
    pub fn value_type(self) -> ValueType {
        match self {
            Precision::Double => ValueType::F64,
            Precision::Float => ValueType::F32,
        }
    }
}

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
    /// A `.vtp` needs the points' properties `x`, `y`, `z`, in this order.
    #[error("{}: a vtp file needs the vertex properties x, y, z, in this order", path.display())]
    NoPoints { path: PathBuf },
    /// A per-vertex column whose length is not the vertex count.
    #[error("{}: property {name:?} has {len} values, expected {expected}", path.display())]
    ColumnLength {
        path: PathBuf,
        name: String,
        len: usize,
        expected: usize,
    },
}
